# The paper-scale vision-language model (DESIGN section 7): PubMedCLIP ViT-B/32 features, a
# 768 -> 4096 projector, Vicuna v1.5 7B with LoRA, in bf16 on a GPU. The weights are not shipped:
# the user gives two Hugging Face folders,
#   ENCODER  flaviagiammarino/pubmed-clip-vit-base-patch32 (config.json, preprocessor_config.json,
#            pytorch_model.bin: a full CLIPModel, its vision_model.* weights are taken)
#   LLM      lmsys/vicuna-7b-v1.5 (config.json, pytorch_model-0000{1,2}-of-00002.bin with
#            pytorch_model.bin.index.json, or the safetensors shards; tokenizer.model in the folder)
# and runs the same commands as the embedded default (libtorch 2.x CUDA build for device cuda):
#   ragruss features --dataset D --encoder ENCODER --out F.h5
#   ragruss pretrain-projector --dataset D --features F.h5 --llm LLM --out P \
#     --config configs/train/projector.yaml --set llm.device=cuda --set llm.precision=bf16
#   ragruss icl ... ; ragruss finetune --dataset C --features F.h5 --init P --out M \
#     --config configs/train/finetune.yaml --set llm.device=cuda --set llm.precision=bf16
#   ragruss eval-answers --model M --dataset C --features F.h5 --out E --set llm.device=cuda --set llm.precision=bf16
# The projector's widths resolve from the features (768) and the LLM's config.json (4096), so the
# shipped train configs need no width; this file states what those folders must hold. Each section is
# one library options struct (strict keys): tests/vlm/paper_path_test.cpp reads them, checks them
# against each other and against configs/train/finetune.yaml, and runs the same library calls on the
# tiny Hugging Face fixtures (../shared/fixtures/hf_tiny) on the CPU. bench/vlm/paper_estimate.py
# turns these sizes into FLOPs and hours per epoch.

vision:                   # vision::VisionConfig of the ENCODER folder (its config.json vision_config)
  hidden_size: 768        # features and projector input width Dv
  intermediate_size: 3072
  num_hidden_layers: 12   # features from hidden_states[-2], the output of layer 11
  num_attention_heads: 12
  image_size: 224         # px
  patch_size: 32          # px: 7 x 7 = 49 patch tokens per frame
  num_channels: 3
  hidden_act: quick_gelu
  layer_norm_eps: 1.0e-5

language:                 # llm::LlamaConfig of the LLM folder (its config.json)
  vocab_size: 32000       # the LLaMA-2 SentencePiece vocabulary (tokenizer.model)
  hidden_size: 4096       # projector output width D
  intermediate_size: 11008
  num_hidden_layers: 32
  num_attention_heads: 32
  num_key_value_heads: 32
  rms_norm_eps: 1.0e-5
  rope_theta: 10000.0
  max_position_embeddings: 4096  # a dataset-C prompt with 2 contexts: 6 x 49 visual + the text
  hidden_act: silu
  tie_word_embeddings: false
  bos_token_id: 1
  eos_token_id: 2
  pad_token_id: 0

llm:                      # llm::LlamaLoadOptions for every VLM step (the train configs' llm section)
  device: cuda            # "cuda:0"; cpu runs the same code (tests, at fixture size)
  precision: bf16
  bf16_matmul: auto       # native on CUDA

projector:                # vlm::ProjectorOptions (configs/train/projector.yaml leaves the widths at 0 = resolved)
  type: paper             # GELU after both layers as the paper writes it; mlp2x_gelu = LLaVA's
  input_dim: 768
  hidden_dim: 0           # = output_dim (LLaVA)
  output_dim: 4096

lora:                     # llm::LoraOptions, as configs/train/finetune.yaml (ours: the paper gives none)
  r: 128
  alpha: 256
  dropout: 0.05
  target_modules: [q_proj, k_proj, v_proj, o_proj, gate_proj, up_proj, down_proj]
