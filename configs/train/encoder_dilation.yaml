# An ablation of the encoder (ours; experiments/encoder_dilation.yaml): configs/train/encoder_finetune.yaml's
# 2 epochs at lr 3e-4 from the shipped models/encoder_tiny, plus the window dilation term: a linear map of
# h(I_t) - h(I_t-D) regresses log2 of the lumen's area ratio between the two frames, the bulb's onset
# being a dilation of a few percent relative to the examination's own CCA (experiments/history.md, "Why
# the bulb is entered late").
architecture: configs/models/tiny.yaml
init: ""                   # an encoder folder to fine-tune instead of random weights ("" = random)
init_patch_size: 0         # with init: retrain it on this patch grid (0 = its own; experiments/history.md, the patch-16 retrain)
layer: -2                  # the hidden state the pipeline reads (features, projector)
epochs: 2
max_frames: 8000           # frames-only objective (window_weight: 0): frames sampled (0 = all)
balance_stages: true       # spread the sample evenly over stages
batch_size: 64             # frames per step (32 windows)
lr: 3.0e-4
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
dilation_weight: 4.0       # (ours) window dilation term (frames.h5 lumen_area_mm2; 0 = off)
dilation_scale: 0.5        # log2 area ratios in units of this, clipped to [-1, 1]
augment_flip: true         # mirror left-right at random (both frames of a window alike)
augment_shift_px: 16       # random shift up to +-16 px per axis
augment_gain: 0.2          # intensity x U(0.8, 1.2)
augment_scale: 0.0         # zoom about the footprint centre by U(1 - z, 1 + z) (0 = off)
augment_depth_gain: 0.0    # brightness ramp with depth, U(-r, r) grey levels skin to bottom (0 = off)
probe_frames: 3000         # linear-probe frames (and windows) per split (0 = all)
probe_steps: 300
seed: 0
