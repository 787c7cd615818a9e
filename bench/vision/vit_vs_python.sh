#!/usr/bin/env bash
# bench_vit (ragruss, C++) next to the same ViT-B/32 architecture in Python PyTorch, batch 32,
# 2 threads, fp32 and bf16, images/s, in one run. The machine may be shared: note its load.
# Usage: bench/vision/vit_vs_python.sh BUILD_DIR
set -euo pipefail
build=${1:?usage: $0 BUILD_DIR}
here=$(cd "$(dirname "$0")" && pwd)
exe="$build/bench/vision/bench_vit"
threads=${RAGRUSS_BENCH_THREADS:-2}
batch=${RAGRUSS_BENCH_BATCH:-32}
[ -x "$exe" ] || { echo "vit_vs_python: $exe not built (cmake --build $build --target bench_vit)"; exit 1; }
if ! /usr/bin/python3 -c "import torch" 2>/dev/null; then
  echo "vit_vs_python: skipped (/usr/bin/python3 lacks torch; Debian: python3-torch)"
  exit 0
fi
mkdir -p "$build/bench/results"
out="$build/bench/results/vit_vs_python_ours.json"
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
"$exe" --threads="$threads" --batch="$batch" --benchmark_out="$out" --benchmark_out_format=json > /dev/null 2>&1
/usr/bin/python3 "$here/vit_python.py" "$threads" "$batch" "$out"
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
