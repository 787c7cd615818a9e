# ragruss finetune, the paper's schedule (DESIGN section 7): dataset C with retrieved contexts,
# projector + LoRA, the same schedule as projector pretraining (5 epochs, batch 32, lr 1e-5, cosine,
# 3 % warm-up, no weight decay).
lora:                     # (ours: the paper gives no LoRA settings; LLaVA-1.5's LoRA recipe)
  r: 128
  alpha: 256
  dropout: 0.05
  target_modules: [q_proj, k_proj, v_proj, o_proj, gate_proj, up_proj, down_proj]
train:
  lr: 1.0e-5
  weight_decay: 0.0
  warmup_fraction: 0.03
  epochs: 5
  batch_size: 32
  micro_batch_size: 4     # (ours)
  clip_grad_norm: 1.0     # (ours)
  validation_samples: 64
llm:
  precision: fp32
  device: cpu
