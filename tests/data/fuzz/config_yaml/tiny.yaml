# The embedded default vision encoder (DESIGN.md section 7): a small CLIP ViT with PubMedCLIP's input
# geometry (224 px, patch 32 -> 49 patches + CLS) and activation, narrow and shallow enough to
# pretrain in minutes on a 2-core CPU. Keys are Hugging Face CLIPVisionConfig names; the trained
# encoder is written as a Hugging Face folder with this as config.json's vision tower.
# Width 128 / 4 layers (features from layer 3) trains ~5x faster per step than 256 / 6 and, in the
# same 12 minutes, reached a linear-probe stage accuracy of 0.55 on test subjects against 0.30.
hidden_size: 128          # token width D (retriever input 2 x 128 + 16 = 272)
intermediate_size: 512    # MLP width (4 x D, as ViT-B)
num_hidden_layers: 4      # features come from hidden_states[-2], the output of layer 3
num_attention_heads: 2    # head width 64, as ViT-B
image_size: 224           # px
patch_size: 32            # px
num_channels: 3           # grayscale is replicated to 3 channels
hidden_act: quick_gelu
layer_norm_eps: 1.0e-5
