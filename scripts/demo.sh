#!/usr/bin/env bash
# `make demo`: the default pipeline end to end on synthetic volunteers, as far as it is built:
#   phantom -> demos -> dataset -> pretrain-encoder -> features -> train-retriever -> eval-topk
# The embedded default encoder is pretrained on its own synthetic cohort (phantom seed 1, never the
# experiment's subjects, as PubMedCLIP was trained on other images than the paper's volunteers):
# phantom -> demos -> dataset under encoder_cohort/, then pretrain-encoder in three stages
# (configs/train/encoder.yaml to encoder_stage1/, configs/train/encoder_finetune.yaml to
# encoder_stage2/, configs/train/encoder_polish.yaml to encoder/); its features, under
# encoder_cohort/features/, and a retriever-only cohort (seed 2) under retriever_cohort/ give the
# retriever more training subjects.
# A step whose output folder already holds manifest.json (a completed run) of the same arguments is
# skipped; one finished by other arguments stops the demo (delete the folder to redo it). SUBJECTS / TEST_SUBJECTS / PRESET override the size (default: the paper's 32
# volunteers, 28 train / 4 test, default phantom preset); ENCODER_SUBJECTS the cohort (default
# 3 x SUBJECTS; 0 pretrains on the experiment's own training subjects instead).
set -euo pipefail
bin=${1:?usage: demo.sh RAGRUSS_BINARY OUT_DIR}
out=${2:?usage: demo.sh RAGRUSS_BINARY OUT_DIR}
subjects=${SUBJECTS:-32}
test_subjects=${TEST_SUBJECTS:-4}
preset=${PRESET:-default}
train_subjects=$((subjects - test_subjects))
encoder_subjects=${ENCODER_SUBJECTS:-$((3 * subjects))}
mkdir -p "$out"
start=$(date +%s)

step() {  # step NAME OUTPUT_FOLDER -- ragruss arguments...
  local name=$1 folder=$2
  shift 3
  # demo_step.txt records the arguments of the run that finished the folder: a folder finished by
  # other arguments (an older demo.sh, other sizes) is never taken as done.
  local args="$*"
  if [ -f "$folder/manifest.json" ]; then
    if [ -f "$folder/demo_step.txt" ] && [ "$(cat "$folder/demo_step.txt")" = "$args" ]; then
      echo "== $name: done before ($folder/manifest.json); skipped"
      return
    fi
    echo "demo.sh: $folder holds a finished run of other arguments than this step's (ragruss $args);" \
         "delete the folder to redo it, or set another output folder" >&2
    exit 2
  fi
  echo "== $name"
  local t0
  t0=$(date +%s)
  "$bin" "$@"
  printf '%s' "$args" > "$folder/demo_step.txt"
  echo "   ($name took $(( $(date +%s) - t0 )) s)"
}

cohort_steps() {  # cohort_steps NAME FOLDER SUBJECTS SEED TEST_SUBJECTS: a synthetic cohort's phantoms, demos, dataset
  local name=$1 dir=$2 n=$3 seed=$4 test=$5
  step "$name-phantoms" "$dir/phantoms" -- phantom --out "$dir/phantoms" --subjects "$n" --preset "$preset" --seed "$seed"
  step "$name-demos" "$dir/demos" -- demos --subjects "$dir/phantoms" --out "$dir/demos"
  step "$name-dataset" "$dir/dataset" -- dataset --demos "$dir/demos" --recipe datasets/carotid.yaml \
    --out "$dir/dataset" --set split.train_count=$((n - test)) --set split.test_count="$test"
}

step phantom "$out/phantoms" -- phantom --out "$out/phantoms" --subjects "$subjects" --preset "$preset" --seed 0
step demos "$out/demos" -- demos --subjects "$out/phantoms" --out "$out/demos"
step dataset "$out/dataset" -- dataset --demos "$out/demos" --recipe datasets/carotid.yaml --out "$out/dataset" \
  --set split.train_count="$train_subjects" --set split.test_count="$test_subjects"
encoder_dataset="$out/dataset"
if [ "$encoder_subjects" -gt 0 ]; then
  cohort="$out/encoder_cohort"
  cohort_test=$(( encoder_subjects >= 16 ? 4 : 1 ))
  cohort_steps encoder "$cohort" "$encoder_subjects" 1 "$cohort_test"
  encoder_dataset="$cohort/dataset"
fi
step pretrain-encoder "$out/encoder_stage1" -- pretrain-encoder --dataset "$encoder_dataset" --out "$out/encoder_stage1" \
  --config configs/train/encoder.yaml
step pretrain-encoder-finetune "$out/encoder_stage2" -- pretrain-encoder --dataset "$encoder_dataset" \
  --out "$out/encoder_stage2" --config configs/train/encoder_finetune.yaml --set init="$out/encoder_stage1"
step pretrain-encoder-polish "$out/encoder" -- pretrain-encoder --dataset "$encoder_dataset" --out "$out/encoder" \
  --config configs/train/encoder_polish.yaml --set init="$out/encoder_stage2"
step features "$out/features" -- features --dataset "$out/dataset" --encoder "$out/encoder" \
  --config configs/features/default.yaml --out "$out/features/features.h5"
# The retriever also trains on the encoder cohort's training subjects and on a second synthetic
# cohort that only it sees (phantom seed 2, RETRIEVER_SUBJECTS volunteers, default 3 x SUBJECTS):
# --extra-dataset adds their entries to the triplets and the context database; 3 epochs over the three
# training splits (5 over two) are about the steps of 20 over the experiment's own. Measured by
# cross-validation in experiments/README.md (session 10).
retriever_extra=()
if [ "$encoder_subjects" -gt 0 ]; then
  step encoder-features "$cohort/features" -- features --dataset "$cohort/dataset" --encoder "$out/encoder" \
    --config configs/features/default.yaml --out "$cohort/features/features.h5"
  retriever_extra=(--extra-dataset "$cohort/dataset" --extra-features "$cohort/features/features.h5")
  retriever_subjects=${RETRIEVER_SUBJECTS:-$((3 * subjects))}
  if [ "$retriever_subjects" -gt 1 ]; then
    rc="$out/retriever_cohort"
    cohort_steps retriever "$rc" "$retriever_subjects" 2 1
    step retriever-features "$rc/features" -- features --dataset "$rc/dataset" --encoder "$out/encoder" \
      --config configs/features/default.yaml --out "$rc/features/features.h5"
    retriever_extra+=(--extra-dataset "$rc/dataset" --extra-features "$rc/features/features.h5" --set epochs=3)
  else
    retriever_extra+=(--set epochs=5)
  fi
fi
step train-retriever "$out/retriever" -- train-retriever --dataset "$out/dataset" --features "$out/features/features.h5" \
  --config configs/train/retriever_tiny.yaml --out "$out/retriever" "${retriever_extra[@]}"
step eval-topk "$out/topk" -- eval-topk --retriever "$out/retriever" --dataset "$out/dataset" \
  --features "$out/features/features.h5" --out "$out/topk"

echo
echo "demo finished in $(( $(date +%s) - start )) s; outputs under $out:"
echo "  phantoms/   subject folders, subjects.csv, previews"
echo "  demos/      expert demonstrations (frames.h5, trajectory.png per subject)"
echo "  dataset/    frame store, datasets A (a.h5), B and C (JSONL, LLaVA format)"
[ "$encoder_subjects" -gt 0 ] && echo "  encoder_cohort/  the encoder's own synthetic volunteers (features/: the retriever's extra training subjects)"
[ -d "$out/retriever_cohort" ] && echo "  retriever_cohort/  more synthetic volunteers (seed 2) that only the retriever trains on"
echo "  encoder_stage1/, encoder_stage2/, encoder/  the embedded default ViT after each pretraining stage (Hugging Face layout)"
echo "  features/   CLS + patch tokens per frame"
echo "  retriever/  ResMLP weights, context database, metrics.jsonl"
echo "  topk/       retrieval Top@k table (topk.md, topk.json, confusion.csv)"
if [ -f "$out/topk/topk.md" ]; then cat "$out/topk/topk.md"; fi
