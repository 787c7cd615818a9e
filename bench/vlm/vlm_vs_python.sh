#!/usr/bin/env bash
# bench_vlm (ragruss, C++) next to the same three training steps in Python PyTorch
# (bench/vlm/vlm_step.py: LmStep, ProjectorStep, FinetuneStep on the tiny LLaMA), same threads. Each
# step runs in its own process under /usr/bin/time -v, for its peak RSS. Then the paper-scale
# estimate (bench/vlm/paper_estimate.py) at the measured C++ FinetuneStep rate. The machine may be
# shared: the load is printed before and after, and "cores busy" shows how much CPU each run got.
# Usage: bench/vlm/vlm_vs_python.sh BUILD_DIR   (RAGRUSS_BENCH_THREADS, default 2;
#   RAGRUSS_BENCH_MIN_TIME: seconds of Python timing, default 2 as bench_vlm's MinTime(2.0)). Both sides
# warm up first (bench_vlm: --benchmark_min_warmup_time=1; Python: one step): the first AdamW step
# allocates the optimiser state and costs ~3x a later one.
set -euo pipefail
build=${1:?usage: $0 BUILD_DIR}
here=$(cd "$(dirname "$0")" && pwd)
exe="$build/bench/vlm/bench_vlm"
threads=${RAGRUSS_BENCH_THREADS:-2}
min_time=${RAGRUSS_BENCH_MIN_TIME:-2}
[ -x "$exe" ] || { echo "vlm_vs_python: $exe not built (cmake --build $build --target bench_vlm)"; exit 1; }
if ! /usr/bin/python3 -c "import torch" 2>/dev/null; then
  echo "vlm_vs_python: skipped (/usr/bin/python3 lacks torch; Debian: python3-torch)"
  exit 0
fi
[ -x /usr/bin/time ] || { echo "vlm_vs_python: /usr/bin/time missing (Debian: time)"; exit 1; }
results="$build/bench/results"
mkdir -p "$results"
echo "threads $threads, OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-unset}, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
for step in LmStep ProjectorStep FinetuneStep; do
  rm -f "$results/vlm_${step}_ours.json" "$results/vlm_${step}_python.json"
  RAGRUSS_BENCH_THREADS=$threads /usr/bin/time -v -o "$results/vlm_${step}_ours.time" \
    "$exe" --benchmark_filter="^${step}/" --benchmark_min_warmup_time=1 \
    --benchmark_out="$results/vlm_${step}_ours.json" --benchmark_out_format=json > /dev/null
  /usr/bin/time -v -o "$results/vlm_${step}_python.time" \
    /usr/bin/python3 "$here/vlm_step.py" run "$step" "$threads" "$min_time" > "$results/vlm_${step}_python.json"
done
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 "$here/vlm_step.py" compare "$results"
gflops=$(/usr/bin/python3 -c "import json; print(json.load(open('$results/vlm_vs_python.json'))['FinetuneStep/C++']['gflops'])")
/usr/bin/python3 "$here/paper_estimate.py" --cpu-gflops "$gflops" --cpu-label "this CPU, C++ FinetuneStep, $threads threads"
