# The embedded default vision encoder (DESIGN.md section 7): a small CLIP ViT with PubMedCLIP's input
# geometry (224 px, patch 32 -> 49 patches + CLS) and activation, narrow and shallow enough to
# pretrain and run on a laptop CPU. Keys are Hugging Face CLIPVisionConfig names; the trained
# encoder is written as a Hugging Face folder with this as config.json's vision tower.
hidden_size: 256          # token width D
intermediate_size: 1024   # MLP width (4 x D, as ViT-B)
num_hidden_layers: 6      # features come from hidden_states[-2], the output of layer 5
num_attention_heads: 4    # head width 64, as ViT-B
image_size: 224           # px
patch_size: 32            # px
num_channels: 3           # grayscale is replicated to 3 channels
hidden_act: quick_gelu
layer_norm_eps: 1.0e-5
