#!/usr/bin/env bash
# Runs every benchmark program; results also go to <build>/bench/results/*.json.
set -euo pipefail
build=${1:-build}
mkdir -p "$build/bench/results"
shopt -s nullglob
found=0
for exe in "$build"/bench/*/bench_*; do
  [ -x "$exe" ] || continue
  found=1
  name=$(basename "$exe")
  echo "== $name"
  "$exe" --benchmark_out="$build/bench/results/$name.json" --benchmark_out_format=json
done
for script in bench/*/*.sh; do
  echo "== $script"
  bash "$script" "$build"
done
[ "$found" = 1 ] || { echo "no benchmark programs built"; exit 1; }
