# ragruss pretrain-lm for the embedded default (ours: the paper starts from Vicuna-7B). A SentencePiece
# vocabulary trained on the dataset text, and the small LLaMA of configs/models/llm_tiny.yaml by
# causal-LM pretraining on the same text (datasets B and C as the later steps prompt them).
tokenizer:
  vocab_size: 1000          # an upper bound (hard_vocab_limit false) for texts too repetitive to fill it
  hard_vocab_limit: false
  # (ours) BPE: on this repetitive text every word becomes one piece (the unigram trainer keeps ~420
  # pieces beside the 256 byte pieces and spells "ASSISTANT" letter by letter), so prompts are about
  # half as long, which halves every later step's cost.
  model_type: bpe
model: configs/models/llm_tiny.yaml
max_sequences: 3000
max_tokens: 512
train:
  lr: 1.0e-3
  weight_decay: 0.0
  warmup_fraction: 0.05
  epochs: 1
  batch_size: 16
  micro_batch_size: 8
  clip_grad_norm: 1.0
  validation_samples: 64
  checkpoint_every_steps: 50
