# The paper's retrieval table (Top@k per stage) at paper scale: PubMedCLIP ViT-B/32 features of the
# 32 synthetic volunteers (28 train / 4 test, phantom seed 0) and the paper's retriever schedule
# (configs/train/retriever.yaml: 1552 -> 256, lr 3e-6, 100 epochs), paper protocol (the retriever
# trains on the 28 training volunteers only). One view per frame as the paper (ours, the embedded
# default: 2 x 2 shifted views). The PubMedCLIP folder is not shipped: give
# flaviagiammarino/pubmed-clip-vit-base-patch32 (config.json, preprocessor_config.json,
# pytorch_model.bin) by its path:
#   ragruss run experiments/paper/topk.yaml --set params.pubmedclip=/models/pubmed-clip-vit-base-patch32
format: ragruss.experiment
format_version: 1
name: paper_topk
params:
  seed: 0
  pubmedclip: /path/to/pubmed-clip-vit-base-patch32   # set with --set params.pubmedclip=DIR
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
  encoder:
    path: "${params.pubmedclip}"
  features:
    command: features
    config: configs/features/default.yaml
    set: {encoder.shift_grid: 1}
    args: {dataset: "${dataset}", encoder: "${encoder}"}
    out: features.h5
  train_retriever:
    command: train-retriever
    config: configs/train/retriever.yaml
    args: {dataset: "${dataset}", features: "${features}/features.h5"}
  eval_topk:
    command: eval-topk
    args: {retriever: "${train_retriever}", dataset: "${dataset}", features: "${features}/features.h5"}
  cross_validate:
    command: cross-validate
    config: configs/train/retriever.yaml
    args: {demos: "${demos}", features: "${features}/features.h5", recipe: datasets/carotid.yaml, folds: 8}
