# The paper's closed-loop table (Table III) at paper scale, paper protocol: PubMedCLIP ViT-B/32
# features, the paper's retriever (configs/train/retriever.yaml), Vicuna-7B v1.5 with the paper's
# projector pre-training (configs/train/projector.yaml) and LoRA instruction tuning with retrieved
# contexts (configs/train/finetune.yaml), all trained on the 28 training volunteers of 32 (phantom
# seed 0), then the bundle examined in closed loop on the 4 test volunteers in the modes rag-only,
# vlm-only, rag@1, rag@2. The language-model steps run on a GPU (llm.device=cuda, bf16; a libtorch
# CUDA build); configs/models/paper.yaml states what the two folders must hold. Not shipped: give
# them by path:
#   ragruss run experiments/paper/closed_loop.yaml --set params.pubmedclip=/models/pubmed-clip-vit-base-patch32 \
#     --set params.vicuna=/models/vicuna-7b-v1.5
format: ragruss.experiment
format_version: 1
name: paper_closed_loop
params:
  seed: 0
  pubmedclip: /path/to/pubmed-clip-vit-base-patch32   # set with --set params.pubmedclip=DIR
  vicuna: /path/to/vicuna-7b-v1.5                      # set with --set params.vicuna=DIR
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
  llm:
    path: "${params.vicuna}"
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
  icl:
    command: icl
    args: {dataset: "${dataset}", retriever: "${train_retriever}", features: "${features}/features.h5"}
  pretrain_projector:
    command: pretrain-projector
    config: configs/train/projector.yaml
    set: {llm.device: cuda, llm.precision: bf16}
    args: {dataset: "${dataset}", features: "${features}/features.h5", llm: "${llm}"}
  finetune:
    command: finetune
    config: configs/train/finetune.yaml
    set: {llm.device: cuda, llm.precision: bf16}
    args: {dataset: "${icl}", features: "${features}/features.h5", init: "${pretrain_projector}"}
  eval_answers:
    command: eval-answers
    set: {llm.device: cuda, llm.precision: bf16}
    args: {model: "${finetune}", dataset: "${icl}", features: "${features}/features.h5"}
  export:
    command: export
    args: {encoder: "${encoder}", features: "${features}/features.h5", retriever: "${train_retriever}",
           model: "${finetune}", dataset: "${icl}"}
    out: bundle
    manifest: bundle/bundle.json
  evaluate:
    command: evaluate
    args: {bundle: "${export}/bundle", subjects: "${phantom}", subject_ids: "${dataset:info.subjects.test}",
           modes: "rag-only,vlm-only,rag@1,rag@2"}
