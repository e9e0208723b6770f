#!/usr/bin/env bash
# Creates .venv (once) and installs the package with its extras: $MULTIADVISOR_EXTRAS, a
# comma-separated list (default: dev; scripts/test.sh asks for dev,ray). Re-installs only
# when pyproject.toml changed or an extra is asked for that is not installed yet; extras
# installed before stay installed. Safe to run any number of times.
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
# The stamp: line 1 the hash of pyproject.toml, line 2 the extras installed (a stamp of
# one line predates extras and means dev).
stamp=.venv/.multiadvisor-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
have=""; have_extras=""
if [ -f "$stamp" ]; then
  have=$(sed -n 1p "$stamp")
  have_extras=$(sed -n 2p "$stamp")
  [ -n "$have_extras" ] || have_extras=dev
fi
list() { tr ', ' '\n\n' | sed '/^$/d' | sort -u; }
asked=$(list <<<"$extras")
missing=$(comm -23 <(echo "$asked") <(list <<<"$have_extras"))
if [ "$have" != "$want" ] || [ -n "$missing" ]; then
  all=$(printf '%s\n%s\n' "$asked" "$(list <<<"$have_extras")" | list | paste -sd, -)
  echo "setup: installing multiadvisor[$all] and its dependencies into .venv" >&2
  .venv/bin/python -m pip install --quiet --upgrade pip >/dev/null 2>&1 || true
  .venv/bin/python -m pip install --quiet -e ".[$all]"
  printf '%s\n%s\n' "$want" "$all" > "$stamp"
fi
