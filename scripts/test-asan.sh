#!/usr/bin/env bash
# `make test-asan`: builds the tests of the modules that parse outside data with AddressSanitizer +
# UBSan (gcc, -O1, RAGRUSS_SANITIZE=ON) in BUILD_DIR and runs them (ctest, label unit).
# Usage: scripts/test-asan.sh BUILD_DIR [JOBS]
#   ASAN_TESTS="core_test volume_test" picks tests (default: the list below).
# Suppressions (third-party libraries only, each with its reason): tests/sanitizers/.
set -euo pipefail
build=${1:?usage: scripts/test-asan.sh BUILD_DIR [JOBS]}
jobs=${2:-$(nproc)}
cd "$(dirname "$0")/.."

# The default: the tests verified clean under the sanitizers (core: configs/YAML, --set, atomic files,
# manifests, output locks, bounded reads, hostile environments; h5: the HDF5 layer under every HDF5 file;
# volume: MetaImage, NRRD, HDF5,
# annotation.yaml; workflow; dataset: recipes and JSONL records; experiment files), and the replay of
# every torch-free fuzz corpus (tests/data/fuzz/<target>/, each crash ever found included), and the
# checkpoint readers (safetensors, the restricted unpickler, the PyTorch zip reader: checkpoint_test
# and their corpora), the one torch module built here, and the bundle's parsers (bundle manifests,
# `ask --serve` requests: their corpora, over verify.cpp and request.cpp alone; README, `make test-asan`).
default_tests=(core_test h5_test volume_test workflow_test dataset_test experiment_test
  fuzz_replay_metaimage fuzz_replay_nrrd fuzz_replay_hdf5_volume fuzz_replay_annotation fuzz_replay_workflow
  fuzz_replay_hf_config fuzz_replay_config_yaml fuzz_replay_recipe fuzz_replay_conversations fuzz_replay_experiment
  checkpoint_test fuzz_replay_safetensors fuzz_replay_torch_zip fuzz_replay_pickle
  fuzz_replay_bundle_manifest fuzz_replay_serve_request)
read -r -a tests <<<"${ASAN_TESTS:-${default_tests[*]}}"
targets=()
for t in "${tests[@]}"; do
  case $t in
    fuzz_replay_*) targets+=("${t#fuzz_replay_}_replay") ;;
    *) targets+=("$t") ;;
  esac
done

if [ ! -f "$build/CMakeCache.txt" ]; then
  cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=RelWithDebInfo \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" "-DCMAKE_C_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" \
    -DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DRAGRUSS_SANITIZE=ON -DRAGRUSS_BUILD_BENCHMARKS=OFF ${CMAKE_FLAGS:-}
fi
cmake --build "$build" -j "$jobs" --target "${targets[@]}"

sup=$PWD/tests/sanitizers
export ASAN_OPTIONS=${ASAN_OPTIONS:-detect_leaks=1:abort_on_error=0:strict_string_checks=1:detect_stack_use_after_return=1:check_initialization_order=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$sup/lsan.supp:print_suppressions=0}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-suppressions=$sup/ubsan.supp:print_stacktrace=1:halt_on_error=1}
regex="^($(IFS='|'; echo "${tests[*]}"))\$"
cd "$build"
ctest --output-on-failure -j "$jobs" -L unit -R "$regex"
