# `ragruss pretrain-encoder`: the embedded default vision encoder, trained when no CLIP weights are given.
# experiments/encoder_tiny.yaml runs it in three stages on the encoder's own synthetic cohort (96
# phantoms of seed 1, never the experiment's subjects): this file from random weights, then
# configs/train/encoder_finetune.yaml from its result, then configs/train/encoder_polish.yaml. Both train on dataset A's windows with four
# terms (lib/features encoder_training.h): the frames' stage texts (InfoNCE), the window's stage from
# [h(I_t), h(I_t-D), previous stage], each frame's offset from (and side of) its subject's stage
# boundaries along the scan, and the probe's displacement between the two frames. Measured against
# the frames-only objective (window_weight: 0, 18 epochs) in experiments/README.md.
architecture: configs/models/tiny.yaml
init: ""                   # an encoder folder to fine-tune instead of random weights ("" = random)
init_patch_size: 0         # with init: retrain it on this patch grid (0 = its own; experiments/history.md, the patch-16 retrain)
layer: -2                  # the hidden state the pipeline reads (features, projector)
epochs: 7
max_frames: 8000           # frames-only objective (window_weight: 0): frames sampled (0 = all)
balance_stages: true       # spread the sample evenly over stages
batch_size: 64             # frames per step (32 windows)
lr: 1.0e-3
weight_decay: 0.05
warmup_fraction: 0.1
projection_dim: 128
temperature: 0.07
window_weight: 1.0         # > 0: train on dataset A windows (a.h5) with the window stage term
max_windows: 16000         # windows sampled (0 = all)
window_hidden: 256
position_weight: 2.0       # boundary offset + side terms (0 = off)
position_scale_mm: 8.0     # offsets and displacements in units of this, clipped to [-1, 1]
displacement_weight: 4.0   # displacement term (0 = off)
shape_weight: 0.0          # lumen-shape term (frames.h5 lumen_elongation, lumen_gap_mm; 0 = off)
augment_flip: true         # mirror left-right at random (both frames of a window alike)
augment_shift_px: 16       # random shift up to +-16 px per axis
augment_gain: 0.2          # intensity x U(0.8, 1.2)
augment_scale: 0.0         # zoom about the footprint centre by U(1 - z, 1 + z) (0 = off)
augment_depth_gain: 0.0    # brightness ramp with depth, U(-r, r) grey levels skin to bottom (0 = off)
probe_frames: 3000         # linear-probe frames (and windows) per split (0 = all)
probe_steps: 300
seed: 0
