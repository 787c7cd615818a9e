# What `make demo` runs: the embedded default end to end on synthetic volunteers, paper protocol
# (the retriever and the VLM train on the experiment's 28 training volunteers only), sized for 2 cores:
#   phantom (32 volunteers, seed 0) -> demos -> dataset (28 train / 4 test) -> features -> train-retriever
#   (and 4 cross-fitting retrievers for icl) -> eval-topk -> icl -> pretrain-lm -> pretrain-projector
#   -> finetune -> eval-answers -> export
#   -> evaluate (closed loop on the 4 test volunteers: rag-only, vlm-only, rag@1, rag@2, and the ablations
#      (ours) rag@2+constrained, rag@2+consistent, rag@2+confirm, rag@2+consistent+confirm,
#      rag@2+confirm-motion, rag@2+consistent+confirm-motion, rag-only@8+confirm and
#      rag-only@8+confirm-motion)
# The encoder is not trained here: like the paper's PubMedCLIP it is a pretrained model given as a
# path, the shipped stand-in models/encoder_tiny (its MODEL_CARD.md names the recipe,
# experiments/encoder_tiny.yaml, on its own cohort of phantom seed 1). The tiny language model is
# pretrained here (pretrain-lm; the paper starts from Vicuna-7B). What this costs against the fuller
# recipe (experiments/default.yaml): fewer projector / fine-tuning samples and test answers.
#   ragruss run experiments/demo.yaml                     # outputs under runs/demo/<step>/, report.md
#   ragruss run experiments/demo.yaml --runs-dir /tmp/r   # elsewhere
#   ragruss run experiments/demo.yaml --set params.seed=1 --set name=demo_seed1   # other volunteers
format: ragruss.experiment
format_version: 1
name: demo
params:
  seed: 0                     # the experiment's volunteers (phantom seed)
steps:
  phantom:
    command: phantom
    args: {subjects: 32, preset: default, seed: "${params.seed}"}
  demos:
    command: demos
    # (ours) the return goes on one 1.5 mm step past its first converged frame before rotating, so the
    # dataset's label delay below has a Return completed frame to hold (demo::ExpertOptions).
    set: {expert.return_beyond_steps: 1}
    args: {subjects: "${phantom}"}
  dataset:
    command: dataset
    args: {demos: "${demos}", recipe: datasets/carotid.yaml}
    # (ours) start_windows: also the examinations' first N - 1 steps as the closed loop queries them, the
    # very first with no previous stage (finetune's keep_first_queries trains on every one of those).
    # (ours) label_delay_steps: in the training split, the first frame of each stage whose answer starts a
    # motion that cannot be taken back (turn back, rotate, stop) keeps the stage before, so the retriever's
    # database and the model call those stages one step late rather than early; the test split keeps
    # the stage rules (experiments/history.md "Calling the irreversible stages one step late").
    # label_delay_rule_previous (ours): half the training windows right after a held frame name the
    # rules' previous stage (the held stage), as the test windows and an on-time closed loop ask
    # (history.md "Asking after a held entry").
    set: {split.train_count: 28, split.test_count: 4, start_windows: true,
          label_delay_steps: {Transverse scan completed: 1, Return completed: 1, Longitudinal scan completed: 1},
          label_delay_rule_previous: 0.5}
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
  # (ours) Cross-fitting: four retrievers, each trained without one quarter of the training subjects
  # (sorted by name, the i-th in fold i mod 4), so that icl retrieves each training sample's contexts
  # with a retriever that never saw its subject, as a test query's are: right for 92 % of the training
  # samples instead of 98 % (the test samples': 90 %), and the model is tuned on contexts as reliable
  # as those it will be given (experiments/history.md "Training contexts as a test query gets them").
  train_retriever_fold0:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    set: {holdout_folds: 4, holdout_fold: 0}
    args: {dataset: "${dataset}", features: "${features}/features.h5"}
  train_retriever_fold1:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    set: {holdout_folds: 4, holdout_fold: 1}
    args: {dataset: "${dataset}", features: "${features}/features.h5"}
  train_retriever_fold2:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    set: {holdout_folds: 4, holdout_fold: 2}
    args: {dataset: "${dataset}", features: "${features}/features.h5"}
  train_retriever_fold3:
    command: train-retriever
    config: configs/train/retriever_tiny.yaml
    set: {holdout_folds: 4, holdout_fold: 3}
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
    args: {dataset: "${dataset}", retriever: "${train_retriever}", features: "${features}/features.h5",
           fold-retriever: ["${train_retriever_fold0}", "${train_retriever_fold1}", "${train_retriever_fold2}",
                            "${train_retriever_fold3}"]}
  pretrain_lm:
    command: pretrain-lm
    config: configs/train/lm_tiny.yaml
    args: {dataset: "${dataset}"}
  pretrain_projector:
    command: pretrain-projector
    config: configs/train/projector_tiny.yaml
    args: {dataset: "${dataset}", features: "${features}/features.h5", llm: "${pretrain_lm}"}
  finetune:
    command: finetune
    config: configs/train/finetune_tiny.yaml
    # (ours) each stage's share of the 2,400 samples, and at least 150 of every stage: the small model
    # learns Return completed (2 % of the windows) from ~50 samples on some draws and not on others
    # (experiments/history.md "How many Return-completed windows fine-tuning sees"). keep_first_queries
    # (ours): all 84 first queries (no previous stage) among them, so the closed loop's first prompt is
    # one the model was tuned on whatever the draw (history.md "Training the first query").
    set: {sampling: stratified, min_per_stage: 150, keep_first_queries: true}
    args: {dataset: "${icl}", features: "${features}/features.h5", init: "${pretrain_projector}"}
  eval_answers:
    command: eval-answers
    # 200 test windows, 25 from each stage (ours): the macro average then rests on 25 answers per stage
    # instead of 2 for Return completed when the 200 are spread evenly over the test split.
    # (ours) free (the paper's), constrained and consistent decoding (README "Stage-consistent answers").
    set: {sampling: per_stage, decodings: [free, constrained, consistent]}
    args: {model: "${finetune}", dataset: "${icl}", features: "${features}/features.h5"}
  export:
    command: export
    args: {encoder: "${encoder}", features: "${features}/features.h5", retriever: "${train_retriever}",
           model: "${finetune}", dataset: "${icl}"}
    out: bundle                          # the bundle verifies that it holds only its own files
    manifest: bundle/bundle.json
  evaluate:
    command: evaluate
    # (ours) +constrained: stage and API decoded over the workflow's allowed answers; +consistent: the
    # same, with the explanation and API the answered stage's; +confirm: a new stage counts at its second
    # consecutive answer; +confirm-motion: only a new stage that changes the next API (turn, rotate,
    # stop) waits for the second; rag-only@8: the stage most of the top 8 contexts name.
    args: {bundle: "${export}/bundle", subjects: "${phantom}", subject_ids: "${dataset:info.subjects.test}",
           modes: "rag-only,vlm-only,rag@1,rag@2,rag@2+constrained,rag@2+consistent,rag@2+confirm,rag@2+consistent+confirm,rag@2+confirm-motion,rag@2+consistent+confirm-motion,rag-only@8+confirm,rag-only@8+confirm-motion"}
