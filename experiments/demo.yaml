# What `make demo` runs today (scripts/demo.sh, default sizes), as an experiment file:
#   ragruss run experiments/demo.yaml            # outputs under runs/demo/<step>/
# The embedded default encoder is pretrained on its own synthetic cohort (phantom seed 1, never the
# experiment's volunteers, as PubMedCLIP was trained on other images than the paper's) in three stages;
# the retriever trains on the experiment's 28 training volunteers plus the training splits of that
# cohort and of a second one only it sees (phantom seed 2), 3 epochs (experiments/README.md, sessions
# 10-11). Folder names differ from scripts/demo.sh (one folder per step, names with _), so the two do
# not share outputs.
format: ragruss.experiment
format_version: 1
name: demo
params:
  seed: 0                     # the experiment's volunteers
  encoder_seed: 1             # the encoder's cohort
  retriever_seed: 2           # the retriever-only cohort
steps:
  phantom:
    command: phantom
    args: {subjects: 32, preset: default, seed: "${params.seed}"}
  demos:
    command: demos
    args: {subjects: "${phantom}"}
  dataset:
    command: dataset
    args: {demos: "${demos}", recipe: datasets/carotid.yaml}
    set: {split.train_count: 28, split.test_count: 4}

  encoder_phantom:
    command: phantom
    args: {subjects: 96, preset: default, seed: "${params.encoder_seed}"}
  encoder_demos:
    command: demos
    args: {subjects: "${encoder_phantom}"}
  encoder_dataset:
    command: dataset
    args: {demos: "${encoder_demos}", recipe: datasets/carotid.yaml}
    set: {split.train_count: 92, split.test_count: 4}
  encoder_stage1:
    command: pretrain-encoder
    config: configs/train/encoder.yaml
    args: {dataset: "${encoder_dataset}"}
  encoder_stage2:
    command: pretrain-encoder
    config: configs/train/encoder_finetune.yaml
    set: {init: "${encoder_stage1}"}
    args: {dataset: "${encoder_dataset}"}
  encoder:
    command: pretrain-encoder
    config: configs/train/encoder_polish.yaml
    set: {init: "${encoder_stage2}"}
    args: {dataset: "${encoder_dataset}"}

  features:
    command: features
    config: configs/features/default.yaml
    args: {dataset: "${dataset}", encoder: "${encoder}"}
    out: features.h5
  encoder_features:
    command: features
    config: configs/features/default.yaml
    args: {dataset: "${encoder_dataset}", encoder: "${encoder}"}
    out: features.h5

  retriever_phantom:
    command: phantom
    args: {subjects: 96, preset: default, seed: "${params.retriever_seed}"}
  retriever_demos:
    command: demos
    args: {subjects: "${retriever_phantom}"}
  retriever_dataset:
    command: dataset
    args: {demos: "${retriever_demos}", recipe: datasets/carotid.yaml}
    set: {split.train_count: 95, split.test_count: 1}
  retriever_features:
    command: features
    config: configs/features/default.yaml
    args: {dataset: "${retriever_dataset}", encoder: "${encoder}"}
    out: features.h5

  train_retriever:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    set: {epochs: 3}
    args:
      dataset: "${dataset}"
      features: "${features}/features.h5"
      extra_dataset: ["${encoder_dataset}", "${retriever_dataset}"]
      extra_features: ["${encoder_features}/features.h5", "${retriever_features}/features.h5"]
  eval_topk:
    command: eval-topk
    args: {retriever: "${train_retriever}", dataset: "${dataset}", features: "${features}/features.h5"}
