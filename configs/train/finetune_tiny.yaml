# ragruss finetune for the embedded default (ours): projector + LoRA on the small LLaMA, with a
# learning rate and sample budget sized for 2 CPU cores (experiments/default.yaml trains on more).
lora:
  r: 16
  alpha: 32
  dropout: 0.05
  target_modules: [q_proj, k_proj, v_proj, o_proj, gate_proj, up_proj, down_proj]
train:
  lr: 2.0e-3
  weight_decay: 0.0
  warmup_fraction: 0.03
  epochs: 1
  batch_size: 4            # (ours) many small steps: the small model learns the stage decision in ~600 steps
  micro_batch_size: 4
  clip_grad_norm: 1.0
  max_samples: 2400        # (ours) ~0.09 s per sample on 2 cores (~270 positions with 2 contexts, BPE + 3 x 3 visual tokens)
  validation_samples: 64
  checkpoint_every_steps: 100
