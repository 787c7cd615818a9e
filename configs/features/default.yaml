# `ragruss features`: frozen encoder over every frame of a dataset.
encoder:
  precision: fp32          # fp32 | bf16
  bf16_matmul: auto
  layer: -2                # HF hidden_states[-2]: second-last layer, before post_layernorm
  batch_size: 32
shard_frames: 1024         # frames per resumable shard
dtype: fp32                # stored precision: fp32 or fp16 (half the file; readers return float32)
seed: 0                    # only used when --encoder names an architecture YAML (random weights)
