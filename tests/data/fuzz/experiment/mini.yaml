# A miniature of experiments/demo.yaml for tests and a first look: every step of the chain, sized to
# finish in a few minutes on 2 cores. Not a measurement: 4 fast-preset volunteers (3 train / 1 test),
# one complete scan and 4 short scans each, a briefly pretrained tiny encoder, one shift view per
# frame, one retriever epoch, 96 language-model sequences, 32 projector and 8 fine-tuning samples,
# 4 answered test windows and a 12-step closed loop of each mode on the test volunteer.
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
  icl:
    command: icl
    args: {dataset: "${dataset}", retriever: "${train_retriever}", features: "${features}/features.h5"}
  pretrain_lm:
    command: pretrain-lm
    config: configs/train/lm_tiny.yaml
    set: {max_sequences: 96, train.validation_samples: 8}
    args: {dataset: "${dataset}"}
  pretrain_projector:
    command: pretrain-projector
    config: configs/train/projector_tiny.yaml
    set: {train.max_samples: 32, train.validation_samples: 8}
    args: {dataset: "${dataset}", features: "${features}/features.h5", llm: "${pretrain_lm}"}
  finetune:
    command: finetune
    config: configs/train/finetune_tiny.yaml
    set: {train.max_samples: 8, train.batch_size: 8, train.validation_samples: 4}
    args: {dataset: "${icl}", features: "${features}/features.h5", init: "${pretrain_projector}"}
  eval_answers:
    command: eval-answers
    set: {max_samples: 4, max_new_tokens: 24}
    args: {model: "${finetune}", dataset: "${icl}", features: "${features}/features.h5", k: "0,2"}
  export:
    command: export
    args: {encoder: "${pretrain_encoder}", features: "${features}/features.h5", retriever: "${train_retriever}",
           model: "${finetune}", dataset: "${icl}"}
    out: bundle                          # the bundle verifies that it holds only its own files
    manifest: bundle/bundle.json
  evaluate:
    command: evaluate
    set: {loop.max_steps: 12}
    args: {bundle: "${export}/bundle", subjects: "${phantom}", subject_ids: "${dataset:info.subjects.test}",
           modes: "rag-only,vlm-only,rag@1,rag@2", max_new_tokens: 24}
