# `ragruss pretrain-encoder`: the embedded default vision encoder, trained when no CLIP weights are given.
# Shipped: the frames-only objective (each training frame's CLS against learned stage-text
# embeddings, InfoNCE) on the experiment's own training subjects: 81.9 / 84.9 Top@1 / Top@2.
# The window objective and its position terms (lib/features pretrain.h) are options; the recipes
# measured with them, one of which reached 87.4 / 89.7, are in experiments/README.md
# ("Encoder objectives"). make demo's ENCODER_SUBJECTS=N pretrains on a separate synthetic cohort.
architecture: configs/models/tiny.yaml
init: ""                   # an encoder folder to fine-tune instead of random weights ("" = random)
layer: -2                  # the hidden state the pipeline reads (features, projector)
epochs: 18
max_frames: 8000           # frames-only objective: training-subject frames sampled (0 = all)
balance_stages: true       # spread the sample evenly over stages
batch_size: 64             # frames per step (32 windows with the window objective)
lr: 1.0e-3
weight_decay: 0.05
warmup_fraction: 0.1
projection_dim: 128
temperature: 0.07
window_weight: 0.0         # > 0: train on dataset A windows (a.h5) with the window stage term
max_windows: 16000         # window objective: windows sampled (0 = all)
window_hidden: 256
position_weight: 0.0       # boundary offset + side terms (0 = off)
position_scale_mm: 8.0     # offsets and displacements in units of this, clipped to [-1, 1]
displacement_weight: 0.0   # window objective: displacement term (0 = off)
augment_flip: true         # mirror left-right at random (both frames of a window alike)
augment_shift_px: 16       # random shift up to +-16 px per axis
augment_gain: 0.2          # intensity x U(0.8, 1.2)
probe_frames: 3000         # linear-probe frames (and windows) per split (0 = all)
probe_steps: 300
seed: 0
