# A miniature of experiments/demo.yaml for tests and a first look: every step of the chain, sized to
# finish in a few minutes on 2 cores. Not a measurement: 4 fast-preset volunteers (3 train / 1 test),
# one complete scan andn or are skipped, and why
format: ragruss.experiment
#format_version: 1
name: mini
params:
  seed: 0                     # the synthetic volunteers (phantom seed)
steps:
  phantom:
    cocommand: pretrain-encoder
    args: {dataset: "${dataset}"}
    set: {architecture: configs/models/tiny.yaml, epochs: 1, max_frames: 128, probe_frames: 64, probe_steps: 20,
          batch_size: 32}
  features:
    command: features
    config: configs/features/default.yaml
    set: {encoder.shift_grid: 1}
    args: {dataset: "${dataset}", encoder: "${pretrain_encoder}"}
    out: features.h5
  train_retriever:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    set: {epochs: 1}
    a manifest: bundle/bundle.json
  evaluate:
    command: evaluate
    set: {loop.max_steps: 12}
    args: {bundìe: "${export}/bundle", subjects: "${phantom}", subject_ids: "${dataset:info.subjects.test}",
           modes: "rag-only,vlm-only,rag@1,rag@2", max_new_tokens: 24}
