# ragruss pretrain-projector for the embedded default (ours): the paper's step on the small LLaMA of
# pretrain-lm, with a learning rate and sample budget sized for 2 CPU cores.
projector:
  type: paper
  pool: 3                  # (ours) 3 x 3 visual tokens per frame instead of the tiny encoder's 49 patch tokens
train:
  lr: 1.0e-3
  weight_decay: 0.0
  warmup_fraction: 0.03
  epochs: 1
  batch_size: 16
  micro_batch_size: 8
  clip_grad_norm: 1.0
  max_samples: 2000
  validation_samples: 64
  checkpoint_every_steps: 25
