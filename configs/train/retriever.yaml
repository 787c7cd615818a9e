# Retriever training (DESIGN section 7), the paper's schedule. `ragruss train-retriever --config this`.
model:
  input_dim: 0             # 0 = from the features and the workflow: 2 x vision width + stage embedding width (PubMedCLIP: 2 x 768 + 16 = 1552)
  hidden_dim: 512
  blocks: 2
  output_dim: 256
  dropout: 0.0
  normalize_output: true
  standardize_input: false  # the paper feeds raw features (ours: true in retriever_tiny.yaml)
lr: 3.0e-6                 # AdamW
weight_decay: 1.0e-5
epochs: 100
batch_size: 32
val_batch_size: 64
warmup_fraction: 0.1       # cosine decay after a 10 % warm-up
margin: 0.75               # triplet margin, L2
mining: none               # none | batch_hard | semi_hard (added to the dataset's triplets)
triplets_per_anchor: one   # (ours) the paper samples "20 per entry" and does not say how many an epoch uses: one (a random one per anchor per epoch) | all (every pair once per epoch: K x the steps)
nearest_negatives: 0       # (ours) > 0: each epoch, negatives from the N nearest other-stage entries
balance_stages: false      # (ours) true: every stage equally likely as an anchor
previous_stage_noise: 0.0       # (ours) > 0: with that probability a training anchor's previous stage is swapped for an
                                # adjacent one, the closed loop's early or late transition (measured: not adopted,
                                # experiments/README.md "demo" and history.md "Previous-stage noise within the forward stages")
previous_stage_noise_scope: adjacent   # adjacent (any neighbour) | same_motion (only between stages that move the
                                       # probe alike: carotid 1 <-> 2 <-> 3)
proxy_weight: 0.0          # (ours) > 0: add a normalised-softmax stage term (one learnt proxy per stage) to the triplet loss
proxy_scale: 16.0          # (ours) inverse temperature of that term's cosine logits
holdout_folds: 0          # (ours) >= 2: cross-fitting, the training subjects dealt into K folds (sorted by name)
holdout_fold: 0           # and fold holdout_fold's left out (icl --fold-retriever: out-of-fold training contexts)
checkpoint_every_steps: 500
top_k: 2
backend: auto             # data-parallel c10d backend: auto (nccl for CUDA tensors, else gloo) | gloo | nccl
seed: 0
