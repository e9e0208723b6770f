#!/usr/bin/env bash
# The test suite: sets up .venv if needed (with the dev and ray extras), then runs
# pytest. pytest's exit code 5 ("no tests collected") is turned into a failure so an
# empty suite never passes.
set -uo pipefail
cd "$(dirname "$0")/.."
MULTIADVISOR_EXTRAS=${MULTIADVISOR_EXTRAS:-dev,ray} bash scripts/setup.sh || exit 1
export JAX_PLATFORMS=${JAX_PLATFORMS:-cpu}
.venv/bin/python -m pytest -n 2 --dist loadfile "$@"
rc=$?
if [ "$rc" -eq 5 ]; then
  echo "test.sh: pytest collected no tests; failing on purpose" >&2
  exit 1
fi
exit "$rc"
