# The embedded default's reference experiment, paper protocol: the retriever and the VLM train on the
# experiment's 28 training volunteers only (32 volunteers of phantom seed 0, 28 train / 4 test); the
# encoder is the shipped stand-in models/encoder_tiny, pretrained on another cohort (phantom seed 1,
# experiments/encoder_tiny.yaml) as PubMedCLIP was. The same chain as experiments/demo.yaml with the
# fuller recipe: more projector samples, twice the fine-tuning samples over 2 epochs, every test
# window answered, and the retriever's 4-fold cross-validation over all 32 volunteers. Beyond `make
# demo`'s 30 minutes on 2 cores.
#   ragruss run experiments/default.yaml                                     # runs/default/, report.md
#   ragruss run experiments/default.yaml --set params.seed=5 --set name=default_seed5
# (the headline on a second subject seed: never 1, the encoder's cohort, nor 2 and 3, development's
# retriever cohorts).
# Where the paper reads two ways, this experiment uses the reading named first for each switch (ours;
# the other reading's numbers are in experiments/README.md, "The paper's ambiguities"):
#   demos          expert.perturbation.mode: per_pose   (or accumulated: "added to the motion commands")
#                  configs/demos/default.yaml
#   train-retriever triplets_per_anchor: one            (or all 20 of dataset A's triplets per epoch)
#                  configs/train/retriever_tiny.yaml
#   dataset        b_questions: stage_specific          (or generic: phrasings that do not name the view)
#                  datasets/carotid.yaml
format: ragruss.experiment
format_version: 1
name: default
params:
  seed: 0                     # the experiment's volunteers (phantom seed)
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
    # (ours) start_windows: also the examinations' first N - 1 steps as the closed loop queries them, the
    # very first with no previous stage (finetune's keep_first_queries trains on every one of those).
    set: {split.train_count: 28, split.test_count: 4, start_windows: true}
  encoder:
    path: models/encoder_tiny
  features:
    command: features
    config: configs/features/default.yaml
    args: {dataset: "${dataset}", encoder: "${encoder}"}
    out: features.h5
  train_retriever:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    args: {dataset: "${dataset}", features: "${features}/features.h5"}
  eval_topk:
    command: eval-topk
    args: {retriever: "${train_retriever}", dataset: "${dataset}", features: "${features}/features.h5"}
  icl:
    command: icl
    # (ours) 30 % of the training samples that stay in one stage name the stage before as previous,
    # as the closed loop's own lagging prediction does (vlm::IclOptions::train_previous_lag); without
    # it the fine-tuned model copies the previous stage and never advances in the closed loop.
    set: {train_previous_lag: 0.3}
    args: {dataset: "${dataset}", retriever: "${train_retriever}", features: "${features}/features.h5"}
  pretrain_lm:
    command: pretrain-lm
    config: configs/train/lm_tiny.yaml
    args: {dataset: "${dataset}"}
  pretrain_projector:
    command: pretrain-projector
    config: configs/train/projector_tiny.yaml
    set: {train.max_samples: 6000}
    args: {dataset: "${dataset}", features: "${features}/features.h5", llm: "${pretrain_lm}"}
  finetune:
    command: finetune
    config: configs/train/finetune_tiny.yaml
    # (ours) keep_first_queries: all 84 first queries (no previous stage) among the 6,000 samples, so the
    # closed loop's first prompt is one the model was tuned on (experiments/history.md "Training the
    # first query").
    set: {train.max_samples: 6000, train.epochs: 2, keep_first_queries: true}
    args: {dataset: "${icl}", features: "${features}/features.h5", init: "${pretrain_projector}"}
  eval_answers:
    command: eval-answers
    set: {max_samples: 0, decodings: [free, constrained, consistent]}   # every test window
    args: {model: "${finetune}", dataset: "${icl}", features: "${features}/features.h5"}
  export:
    command: export
    args: {encoder: "${encoder}", features: "${features}/features.h5", retriever: "${train_retriever}",
           model: "${finetune}", dataset: "${icl}"}
    out: bundle                          # the bundle verifies that it holds only its own files
    manifest: bundle/bundle.json
  evaluate:
    command: evaluate
    args: {bundle: "${export}/bundle", subjects: "${phantom}", subject_ids: "${dataset:info.subjects.test}",
           modes: "rag-only,vlm-only,rag@1,rag@2,vlm-only+constrained,rag@2+constrained,rag@2+consistent,rag@2+confirm,rag@2+consistent+confirm,rag@2+confirm-motion,rag@2+consistent+confirm-motion,rag-only@8+confirm,rag-only@8+confirm-motion"}
  cross_validate:                        # the retriever over 4 folds of all 32 volunteers (8 test each)
    command: cross-validate
    config: configs/train/retriever_tiny.yaml
    args: {demos: "${demos}", features: "${features}/features.h5", recipe: datasets/carotid.yaml, folds: 4}
