# `ragruss pretrain-encoder`: the embedded default vision encoder, trained when no CLIP weights are given.
architecture: configs/models/tiny.yaml
layer: -2                  # the hidden state the pipeline reads (features, projector)
epochs: 18
max_frames: 8000           # training-subject frames sampled (0 = all)
balance_stages: true       # spread them evenly over stages
batch_size: 64
lr: 1.0e-3
weight_decay: 0.05
warmup_fraction: 0.1
projection_dim: 128
temperature: 0.07
augment_flip: true         # mirror left-right at random
augment_shift_px: 16       # random shift up to +-16 px per axis
augment_gain: 0.2          # intensity x U(0.8, 1.2)
probe_frames: 3000         # linear-probe frames per split (0 = all)
probe_steps: 300
seed: 0
