# `ragruss features`: frozen encoder over every frame of a dataset.
encoder:
  precision: fp32          # fp32 | bf16
  bf16_matmul: auto
  layer: -2                # HF hidden_states[-2]: second-last layer, before post_layernorm
  batch_size: 32
  # Test-time shift averaging (lib/vision EncoderOptions): each frame's tokens are the mean over
  # 2 x 2 views shifted by +-8 px, which averages out where the 32 px patch grid falls on the vessel
  # walls. Measured on the default experiment: 87.6 / 90.1 -> 89.3 / 92.5 Top@1 / Top@2 for 3x the
  # encoding time (experiments/README.md). shift_grid: 1 encodes each frame once.
  shift_grid: 2
  shift_step_px: 16
shard_frames: 1024         # frames per resumable shard
dtype: fp32                # stored precision: fp32 or fp16 (half the file; readers return float32)
seed: 0                    # only used when --encoder names an architecture YAML (random weights)
