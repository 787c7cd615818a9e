#!/usr/bin/env bash
# Fails, listing them, when tracked C++ files differ from what clang-format (the root .clang-format)
# makes of them; `check-format.sh --fix` rewrites them instead. make check-format / make format; .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v clang-format >/dev/null || { echo "check-format: clang-format not found (make check-format installs it)" >&2; exit 2; }
if git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  mapfile -t files < <(git ls-files '*.cpp' '*.h' '*.hpp' '*.cc')
else  # an unpacked tarball: the project's own folders
  mapfile -t files < <(find apps bench cmake lib tests \( -name '*.cpp' -o -name '*.h' \) | sort)
fi
if [ "${1:-}" = --fix ]; then
  clang-format -i "${files[@]}"
  exit 0
fi
bad=()
for f in "${files[@]}"; do
  clang-format --dry-run -Werror "$f" >/dev/null 2>&1 || bad+=("$f")
done
if [ ${#bad[@]} -ne 0 ]; then
  printf 'check-format: %d file(s) not formatted (%s; run make format):\n' "${#bad[@]}" "$(clang-format --version)" >&2
  printf '  %s\n' "${bad[@]}" >&2
  exit 1
fi
echo "check-format: ${#files[@]} C++ files formatted"
