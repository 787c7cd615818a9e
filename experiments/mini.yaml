# A miniature of experiments/demo.yaml for tests and a first look: every step that exists today, sized
# to finish in about a minute on 2 cores. Not a measurement: 4 fast-preset volunteers (3 train / 1
# test), one complete scan and 4 short scans each, a briefly pretrained tiny encoder, one shift view
# per frame and one retriever epoch.
#   ragruss run experiments/mini.yaml            # outputs under runs/mini/<step>/
#   ragruss run experiments/mini.yaml --dry-run  # the plan: which steps run or are skipped, and why
format: ragruss.experiment
format_version: 1
name: mini
params:
  seed: 0                     # the synthetic volunteers (phantom seed)
steps:
  phantom:
    command: phantom
    args: {subjects: 4, preset: fast, seed: "${params.seed}"}
  demos:
    command: demos
    args: {subjects: "${phantom}"}
    set: {expert.complete_scans: 1, expert.short_scans.count: 4}
  dataset:
    command: dataset
    args: {demos: "${demos}", recipe: datasets/carotid.yaml}
    set: {split.train_count: 3, split.test_count: 1}
  pretrain_encoder:
    command: pretrain-encoder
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
    args: {dataset: "${dataset}", features: "${features}/features.h5"}
  eval_topk:
    command: eval-topk
    args: {retriever: "${train_retriever}", dataset: "${dataset}", features: "${features}/features.h5"}
  cross_validate:
    command: cross-validate
    config: configs/train/retriever_tiny.yaml
    set: {epochs: 1}
    args: {demos: "${demos}", features: "${features}/features.h5", recipe: datasets/carotid.yaml, folds: 2}
