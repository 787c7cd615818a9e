#!/usr/bin/env bash
# Installs the Debian 12 packages ragruss needs, only those missing; silent when nothing is.
# `install-deps.sh fuzz` adds clang and its libFuzzer/sanitizer runtimes (make fuzz); `install-deps.sh format`
# adds clang-format (make check-format, make format, .ci/run).
set -euo pipefail
packages=(
  build-essential cmake ccache pkg-config git
  libtorch-dev libopenblas0-openmp libgloo-dev
  libopencv-dev libeigen3-dev libhdf5-dev libyaml-cpp-dev libcli11-dev libgtest-dev libbenchmark-dev
  nlohmann-json3-dev libsentencepiece-dev zlib1g-dev libssl-dev
  python3-h5py python3-numpy python3-torch python3-vtk9 time
)
if [ "${1:-}" = fuzz ]; then
  packages+=(clang libclang-rt-14-dev libomp-dev)
fi
if [ "${1:-}" = format ]; then
  packages+=(clang-format)
fi
missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "installing: ${missing[*]}"
sudo_cmd=()
[ "$(id -u)" -ne 0 ] && sudo_cmd=(sudo)
export DEBIAN_FRONTEND=noninteractive
"${sudo_cmd[@]}" apt-get update -qq
"${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
