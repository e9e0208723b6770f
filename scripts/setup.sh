#!/usr/bin/env bash
# Creates .venv (once) and installs the package with its extras: $MULTIADVISOR_EXTRAS, a
# comma-separated list of dev and ray (default: dev; scripts/test.sh asks for dev,ray). The
# dependencies come from a lock at exact versions and hashes (locks/dev.txt, or
# locks/dev-ray.txt once ray is asked for, after pip from locks/pip.txt; refreshed by
# scripts/lock.sh), the package itself
# as an editable install without dependencies. Re-installs only when pyproject.toml or the
# lock changed or an extra is asked for that is not installed yet; extras installed before
# stay installed. Safe to run any number of times.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-}
if [ -z "$PY" ]; then
  for c in python3.11 python3 python; do
    if command -v "$c" >/dev/null 2>&1; then PY=$c; break; fi
  done
fi
[ -n "$PY" ] || { echo "setup: no python3 found on PATH" >&2; exit 1; }
"$PY" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
  || { echo "setup: Python >= 3.11 needed, $PY is $("$PY" --version 2>&1)" >&2; exit 1; }
extras=${MULTIADVISOR_EXTRAS:-dev}
[[ "$extras" =~ ^[A-Za-z0-9_,\ -]+$ ]] \
  || { echo "setup: MULTIADVISOR_EXTRAS must be extras separated by commas, got '$extras'" >&2; exit 1; }
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv with $PY" >&2
  "$PY" -m venv .venv
fi
# The stamp: line 1 the hash of pyproject.toml and the lock, line 2 the extras installed (a
# stamp of one line predates extras and means dev).
stamp=.venv/.multiadvisor-installed
have=""; have_extras=""
if [ -f "$stamp" ]; then
  have=$(sed -n 1p "$stamp")
  have_extras=$(sed -n 2p "$stamp")
  [ -n "$have_extras" ] || have_extras=dev
fi
list() { tr ', ' '\n\n' | sed '/^$/d' | sort -u; }
asked=$(list <<<"$extras")
unknown=$(comm -23 <(echo "$asked") <(printf 'dev\nray\n'))
[ -z "$unknown" ] || { echo "setup: unknown extra(s) $(paste -sd, - <<<"$unknown"): the locks cover dev and ray" >&2; exit 1; }
all=$(printf '%s\n%s\n' "$asked" "$(list <<<"$have_extras")" | list | paste -sd, -)
lock=locks/dev.txt
if grep -qx ray <<<"$(list <<<"$all")"; then lock=locks/dev-ray.txt; fi
[ -f "$lock" ] || { echo "setup: $lock is missing (bash scripts/lock.sh writes it)" >&2; exit 1; }
want=$(cat pyproject.toml locks/pip.txt "$lock" | sha256sum | cut -d' ' -f1)
missing=$(comm -23 <(echo "$asked") <(list <<<"$have_extras"))
if [ "$have" != "$want" ] || [ -n "$missing" ]; then
  echo "setup: installing multiadvisor[$all] into .venv from $lock" >&2
  # pip first (the venv's own varies), then the lock's build requirements (setuptools and
  # wheel), then the lock without build isolation: rliable, a source archive only, and the
  # editable install build with those pinned versions and fetch nothing unpinned (an isolated
  # build would fetch the newest setuptools).
  .venv/bin/python -m pip install --quiet --require-hashes -r locks/pip.txt
  build=$(mktemp)
  trap 'rm -f "$build"' EXIT
  "$PY" scripts/lock_inputs.py entries "$lock" setuptools wheel > "$build"  # their pins and hashes
  .venv/bin/python -m pip install --quiet --require-hashes --no-deps -r "$build"
  .venv/bin/python -m pip install --quiet --require-hashes --no-build-isolation -r "$lock"
  .venv/bin/python -m pip install --quiet --no-deps --no-build-isolation -e .
  printf '%s\n%s\n' "$want" "$all" > "$stamp"
fi
