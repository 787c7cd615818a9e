# Retriever training for the embedded default (tiny encoder, width 128: input 2 x 128 + 16 = 272).
# A larger learning rate and fewer epochs than the paper's, so the default pipeline trains in minutes.
model:
  input_dim: 0   # 0 = from the features and the workflow: 2 x vision width + stage embedding width (272 here)
  hidden_dim: 512
  blocks: 2
  output_dim: 256
  dropout: 0.0
  normalize_output: true
  standardize_input: false  # true: per-dimension mean/std of the training inputs (measured: no gain here, see experiments/README.md)
lr: 3.0e-4
weight_decay: 1.0e-5
epochs: 20
batch_size: 32
val_batch_size: 64
warmup_fraction: 0.1
margin: 0.75
mining: none
triplets_per_anchor: one   # (ours) the paper samples "20 per entry" and does not say how many an epoch uses: one (a random one per anchor per epoch) | all (every pair once per epoch: K x the steps)
nearest_negatives: 0       # > 0: negatives mined from the N nearest other-stage entries each epoch
balance_stages: false      # true: every stage equally likely as an anchor
previous_stage_noise: 0.0       # > 0: with that probability a training anchor's previous stage is swapped for an
                                # adjacent one, the closed loop's early or late transition (measured: not adopted,
                                # experiments/README.md "demo" and history.md "Previous-stage noise within the forward stages")
previous_stage_noise_scope: adjacent   # adjacent (any neighbour) | same_motion (only between stages that move the
                                       # probe alike: carotid 1 <-> 2 <-> 3)
# proxy_weight (ours): a normalised-softmax stage term beside the triplet loss (0 = off). Over four
# test splits of the default experiment (16 subjects): 91.2 / 92.7 Top@1 / Top@2 and Return completed
# 74.1 with 0.25, against 90.1 / 92.6 and 68.7 without (experiments/history.md, the stage-proxy term).
proxy_weight: 0.25
proxy_scale: 16.0          # (ours) inverse temperature of that term's cosine logits
holdout_folds: 0          # (ours) >= 2: cross-fitting, the training subjects dealt into K folds (sorted by name)
holdout_fold: 0           # and fold holdout_fold's left out (icl --fold-retriever: out-of-fold training contexts)
checkpoint_every_steps: 500
top_k: 2
backend: auto
seed: 0
