#!/usr/bin/env bash
# bench_safetensors (ragruss, C++) next to Python's readers on the same ~200 MB files, written once by
# Python (torch.save .bin and safetensors), in one run. The machine may be shared: note its load.
# Usage: bench/checkpoint/load_vs_python.sh BUILD_DIR
set -euo pipefail
build=${1:?usage: $0 BUILD_DIR}
here=$(cd "$(dirname "$0")" && pwd)
exe="$build/bench/checkpoint/bench_safetensors"
[ -x "$exe" ] || { echo "load_vs_python: $exe not built (cmake --build $build --target bench_safetensors)"; exit 1; }
if ! /usr/bin/python3 -c "import torch, numpy" 2>/dev/null; then
  echo "load_vs_python: skipped (/usr/bin/python3 lacks torch or numpy; Debian: python3-torch python3-numpy)"
  exit 0
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
/usr/bin/python3 "$here/load_python.py" "$work" 16 512 5
RAGRUSS_BENCH_CHECKPOINT_DIR="$work" "$exe" --benchmark_filter='Read|Open' 2>/dev/null | grep BM_
echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
