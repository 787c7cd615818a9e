# ragruss pretrain-projector, the paper's schedule (DESIGN section 7): dataset B, LLM and encoder
# frozen, projector only; 5 epochs, batch 32, lr 1e-5, cosine decay, 3 % warm-up, no weight decay.
projector:
  type: paper            # GELU after both layers as the paper writes it; mlp2x_gelu = LLaVA's
  input_dim: 0           # 0 = the features' width (768 for PubMedCLIP ViT-B/32)
  output_dim: 0          # 0 = the LLM width (4096 for Vicuna-7B)
train:
  lr: 1.0e-5
  weight_decay: 0.0
  warmup_fraction: 0.03
  epochs: 5
  batch_size: 32
  micro_batch_size: 4    # (ours) gradient accumulation: 8 micro-batches per step
  clip_grad_norm: 1.0    # (ours)
  validation_samples: 64
llm:
  precision: fp32        # bf16 on a GPU
  device: cpu            # cuda:0 where a GPU exists
