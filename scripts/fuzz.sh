#!/usr/bin/env bash
# `make fuzz`: runs every libFuzzer target of a RAGRUSS_FUZZ build for a set time and prints the
# executions per target. Usage: scripts/fuzz.sh BUILD_DIR SECONDS [TARGET...]
#   seeds:    the files directly in tests/data/fuzz/<target>/ (read only; crash inputs are copied here
#             once fixed), copied to BUILD_DIR/fuzz-seeds/<target>/: libFuzzer reads folders
#             recursively, and crashes/ and upstream/ (unfixed inputs) would stop every run at once
#   corpus:   BUILD_DIR/fuzz-corpus/<target>/ (what libFuzzer found; kept between runs)
#   crashes:  tests/data/fuzz/<target>/crashes/ (crash-*, leak-*, timeout-*, oom-*; not replayed)
#   logs:     BUILD_DIR/fuzz-logs/<target>.log
set -uo pipefail
build=${1:?usage: scripts/fuzz.sh BUILD_DIR SECONDS [TARGET...]}
seconds=${2:?usage: scripts/fuzz.sh BUILD_DIR SECONDS [TARGET...]}
shift 2
cd "$(dirname "$0")/.."
if [ $# -gt 0 ]; then
  targets=("$@")
else
  targets=()
  for bin in "$build"/tests/fuzz/*_fuzz; do
    [ -x "$bin" ] && targets+=("$(basename "$bin" _fuzz)")
  done
fi
[ ${#targets[@]} -gt 0 ] || { echo "no fuzz targets in $build/tests/fuzz (build them with make fuzz)" >&2; exit 2; }

export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:allocator_may_return_null=0}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$PWD/tests/fuzz/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
failed=0
summary=()
for t in "${targets[@]}"; do
  seeds=tests/data/fuzz/$t
  corpus=$build/fuzz-corpus/$t
  crashes=$seeds/crashes
  log=$build/fuzz-logs/$t.log
  top=$build/fuzz-seeds/$t
  rm -rf "$top"
  mkdir -p "$corpus" "$crashes" "$top" "$(dirname "$log")"
  find "$seeds" -maxdepth 1 -type f -exec cp {} "$top"/ \;
  before=$(find "$crashes" -type f | wc -l)
  echo "fuzz $t: ${seconds}s (log $log)"
  # -rss_limit_mb also bounds single allocations: a header that makes a parser ask for more is a crash.
  "$build/tests/fuzz/${t}_fuzz" -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -max_len=65536 \
    -print_final_stats=1 -artifact_prefix="$crashes/" "$corpus" "$top" >"$log" 2>&1
  rc=$?
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  [ -n "$runs" ] || runs=$(grep -oE '^#[0-9]+' "$log" | tail -1 | tr -d '#')
  found=$(( $(find "$crashes" -type f | wc -l) - before ))
  if [ $rc -ne 0 ] || [ $found -gt 0 ]; then
    failed=1
    summary+=("$(printf '%-16s %10s executions  FAILED (rc %d, %d new input(s) in %s)' "$t" "${runs:-?}" $rc $found "$crashes")")
  else
    summary+=("$(printf '%-16s %10s executions  ok' "$t" "${runs:-?}")")
  fi
done
echo
echo "fuzz summary (${seconds}s per target):"
printf '  %s\n' "${summary[@]}"
exit $failed
