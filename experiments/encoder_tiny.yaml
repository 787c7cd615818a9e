# The recipe that regenerates the shipped stand-in encoder models/encoder_tiny (the embedded default's
# "PubMedCLIP"): the tiny ViT of configs/models/tiny.yaml pretrained in three stages on its own
# synthetic cohort, 96 default-preset volunteers of phantom seed 1 (92 train / 4 probe subjects),
# never the volunteers of an experiment that uses it (experiments/demo.yaml and default.yaml use
# phantom seed 0), as PubMedCLIP was trained on other images than the paper's volunteers.
#   stage 1  configs/train/encoder.yaml           from random weights
#   stage 2  configs/train/encoder_finetune.yaml  init: stage 1
#   stage 3  configs/train/encoder_polish.yaml    init: stage 2 -> runs/encoder_tiny/encoder/
# Takes well over 30 minutes on 2 cores, which is why `make demo` starts from the shipped folder:
#   ragruss run experiments/encoder_tiny.yaml
#   cp runs/encoder_tiny/encoder/{config.json,model.safetensors} models/encoder_tiny/
# The folder shipped now holds stage 1's output (runs/encoder_tiny/encoder_stage1/): stages 2 and 3
# did not fit the time available when it was made (models/encoder_tiny/MODEL_CARD.md).
# (and the model card's commit, date and this file). Float sums differ with the thread count, so the
# weights are reproducible bit for bit only at the same --threads.
format: ragruss.experiment
format_version: 1
name: encoder_tiny
params:
  seed: 1                     # the encoder's cohort (phantom seed); not an experiment's volunteers
steps:
  phantom:
    command: phantom
    args: {subjects: 96, preset: default, seed: "${params.seed}"}
  demos:
    command: demos
    args: {subjects: "${phantom}"}
  dataset:
    command: dataset
    args: {demos: "${demos}", recipe: datasets/carotid.yaml}
    set: {split.train_count: 92, split.test_count: 4}
  encoder_stage1:
    command: pretrain-encoder
    config: configs/train/encoder.yaml
    args: {dataset: "${dataset}"}
  encoder_stage2:
    command: pretrain-encoder
    config: configs/train/encoder_finetune.yaml
    set: {init: "${encoder_stage1}"}
    args: {dataset: "${dataset}"}
  encoder:
    command: pretrain-encoder
    config: configs/train/encoder_polish.yaml
    set: {init: "${encoder_stage2}"}
    args: {dataset: "${dataset}"}
