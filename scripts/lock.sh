#!/usr/bin/env bash
# Refreshes the dependency locks from pyproject.toml: every package at an exact version with
# the sha256 of each of its files, resolved from PyPI for CPython 3.11 on Linux x86-64.
#   locks/dev-ray.txt  the package, its build requirements and the dev and ray extras (scripts/test.sh)
#   locks/dev.txt      the same without ray, at the same versions (scripts/main.sh)
#   locks/pip.txt      pip itself, which scripts/setup.sh installs first
# The bench extra (PyTorch, benchmarks/against_original.py) is in no lock and not in the hash
# (scripts/lock_inputs.py, UNLOCKED_EXTRAS): its CPU build is not on PyPI (docs/dependencies.md).
# Run it after changing a dependency, an extra or the build requirements in pyproject.toml
# (tests/test_lock.py fails until then); it needs the network. With --keep, every package
# keeps its version in the present locks/dev-ray.txt and pip its version in locks/pip.txt (for
# a change that needs no upgrade; the resolver fails if those versions no longer fit). The resolver is uv, installed
# at a pinned version into a throwaway venv unless $UV names one. Installing needs only pip
# (scripts/setup.sh): the lock's setuptools and wheel first, then the lock and the package
# without build isolation, so that what is built from source (rliable) builds with them.
set -euo pipefail
cd "$(dirname "$0")/.."
keep=0
case "$*" in
  --keep) keep=1 ;;
  "") ;;
  *) echo "lock: unknown argument(s) $*; use --keep, or none" >&2; exit 2 ;;
esac
UV_VERSION=0.13.15
PY=${PYTHON:-python3}
uv=${UV:-}
if [ -z "$uv" ]; then
  tools=${TMPDIR:-/tmp}/multiadvisor-lock-tools
  if [ ! -x "$tools/bin/uv" ] || [ "$("$tools/bin/uv" --version | cut -d' ' -f2)" != "$UV_VERSION" ]; then
    "$PY" -m venv --clear "$tools"
    "$tools/bin/python" -m pip install --quiet "uv==$UV_VERSION"
  fi
  uv=$tools/bin/uv
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$PY" scripts/lock_inputs.py build > "$work/build.txt"
hash=$("$PY" scripts/lock_inputs.py hash)
resolve() {  # resolve INPUT... [uv options...]: the pins with their hashes
  "$uv" pip compile "$@" --quiet --generate-hashes --no-header \
    --python-version 3.11 --python-platform x86_64-manylinux_2_28 --default-index https://pypi.org/simple
}
pins() {  # pins FILE [NAME-PATTERN]: its pinned lines without their continuation, as constraints
  grep -E "^${2:-[A-Za-z0-9._-]+}==" "$1" | sed 's/ *\\$//'
}
unkept() {  # --keep's constraint left out of the "via" notes, which then read as without it
  awk -v kept="    #   -c $work/kept.txt" '
    $0 == kept {next}
    {line[++n] = $0}
    END {
      for (i = 1; i <= n; i++) {
        if (line[i] == "    # via" && line[i + 1] ~ /^    #   / && line[i + 2] !~ /^    #   /) {
          sub(/^    #   /, "", line[i + 1]); print "    # via " line[i + 1]; i++
        } else print line[i]
      }
    }'
}
compile() {  # compile OUT [uv options...]
  local out=$1; shift
  {
    echo "# pyproject-dependencies-sha256: $hash"
    echo "# CPython 3.11, Linux x86-64, from PyPI. Refresh: bash scripts/lock.sh. Install: bash scripts/setup.sh"
    echo "#   (pip: this lock's setuptools and wheel, then the lock and -e . with --no-build-isolation)"
    resolve pyproject.toml "$work/build.txt" --extra dev "$@" \
      | sed -e "s|$work/build.txt|pyproject.toml (build-system)|" -e "s|-c $work/pins.txt|locks/dev-ray.txt (its versions)|" \
      | unkept
  } > "$work/out.txt"
  mv "$work/out.txt" "$out"
}
kept=()
if [ "$keep" = 1 ]; then
  pins locks/dev-ray.txt > "$work/kept.txt"
  kept=(--constraint "$work/kept.txt")
fi
compile locks/dev-ray.txt --extra ray ${kept[@]+"${kept[@]}"}  # (an empty array is unset to bash < 4.4)
# the dev lock at the versions of the full one: its pins, without their hashes, as constraints
pins locks/dev-ray.txt > "$work/pins.txt"
compile locks/dev.txt --constraint "$work/pins.txt"
if [ "$keep" = 1 ]; then
  pins locks/pip.txt pip > "$work/pip.in"  # pip at its locked version
else
  echo pip > "$work/pip.in"
fi
{
  echo "# pip for scripts/setup.sh (a venv's own pip varies with the Python it came with). Refresh: bash scripts/lock.sh"
  resolve "$work/pip.in" | sed -e "s|$work/pip.in|scripts/lock.sh|"
} > "$work/out.txt"
mv "$work/out.txt" locks/pip.txt
echo "lock: wrote locks/dev-ray.txt ($(grep -cE '^[a-z0-9]' locks/dev-ray.txt) packages) and locks/dev.txt ($(grep -cE '^[a-z0-9]' locks/dev.txt))" >&2
