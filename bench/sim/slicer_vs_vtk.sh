#!/usr/bin/env bash
# Slicer vs VTK's vtkImageReslice (linear interpolation), one thread each, same volume and poses,
# in one run: frames/s side by side (CPU time of the rendering thread, and wall clock; the machine
# may be shared), plus a check that VTK's frames equal ours to within rounding.
# Usage: bench/sim/slicer_vs_vtk.sh BUILD_DIR
set -euo pipefail
build=${1:?usage: $0 BUILD_DIR}
here=$(cd "$(dirname "$0")" && pwd)
exe="$build/bench/sim/bench_slicer"
[ -x "$exe" ] || { echo "slicer_vs_vtk: $exe not built (cmake --build $build --target bench_slicer)"; exit 1; }
if ! /usr/bin/python3 -c "import vtk, numpy" 2>/dev/null; then
  echo "slicer_vs_vtk: skipped (/usr/bin/python3 lacks vtk or numpy; Debian: python3-vtk9 python3-numpy)"
  exit 0
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$exe" --write-fixture "$work/fixture" > /dev/null
mkdir -p "$build/bench/results"
"$exe" --benchmark_filter='BM_Slicer(Transverse|Oblique45)$' --benchmark_min_time=2 \
  --benchmark_out="$build/bench/results/slicer_vs_vtk_ours.json" --benchmark_out_format=json > /dev/null 2>&1
/usr/bin/python3 "$here/slicer_vs_vtk.py" "$work/fixture" "$build/bench/results/slicer_vs_vtk_ours.json"
