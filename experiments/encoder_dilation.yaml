# An ablation of the embedded default's encoder (ours): does a term that asks the features for the
# lumen's dilation between a window's two frames make the bulb's onset visible? Two fine-tunings of the
# shipped models/encoder_tiny on its own cohort (experiments/encoder_tiny.yaml's: 96 default-preset
# volunteers of phantom seed 1, 92 train / 4 probe subjects, never an experiment's volunteers), the same
# schedule (2 epochs at lr 3e-4), one without and one with the dilation term:
#   encoder_finetune  configs/train/encoder_finetune.yaml
#   encoder_dilation  configs/train/encoder_dilation.yaml (+ dilation_weight 4)
# Then the demo on each (features onward; see experiments/README.md, "encoder_dilation"):
#   ragruss run experiments/encoder_dilation.yaml
#   ragruss run experiments/demo.yaml --set name=demo_enc_finetune \
#     --set steps.encoder.path=runs/encoder_dilation/encoder_finetune
#   ragruss run experiments/demo.yaml --set name=demo_enc_dilation \
#     --set steps.encoder.path=runs/encoder_dilation/encoder_dilation
# Then the same term from random weights (experiments/README.md, "encoder_dilation", the from-scratch
# rows): encoder_scratch_dilation is stage 1 of experiments/encoder_tiny.yaml (configs/train/encoder.yaml,
# 3,500 steps, about 25 min on 2 cores) with dilation_weight 4, encoder_scratch_dilation_ft its stage 2
# with the term (configs/train/encoder_dilation.yaml from it); the demo on each as above:
#   ragruss run experiments/demo.yaml --set name=demo_enc_scratch_dilation \
#     --set steps.encoder.path=runs/encoder_dilation/encoder_scratch_dilation
format: ragruss.experiment
format_version: 1
name: encoder_dilation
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
  encoder_finetune:
    command: pretrain-encoder
    config: configs/train/encoder_finetune.yaml
    set: {init: models/encoder_tiny}
    args: {dataset: "${dataset}"}
  encoder_dilation:
    command: pretrain-encoder
    config: configs/train/encoder_dilation.yaml
    set: {init: models/encoder_tiny}
    args: {dataset: "${dataset}"}
  encoder_scratch_dilation:
    command: pretrain-encoder
    config: configs/train/encoder.yaml
    set: {dilation_weight: 4.0}
    args: {dataset: "${dataset}"}
  encoder_scratch_dilation_ft:
    command: pretrain-encoder
    config: configs/train/encoder_dilation.yaml
    set: {init: "${encoder_scratch_dilation}"}
    args: {dataset: "${dataset}"}
