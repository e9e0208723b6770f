#!/usr/bin/env bash
# The paper's neural configuration on one GPU in at most 8 minutes (docs/gpu.md): step timings
# at K = 1..64 vmapped agents, then a pool and fig5 sized to the measured rate, into a results
# store; the store, plan.json, timing.json, summary.json and the log go to $OUT (default
# out/gpu-neural/collected), and the last line printed is the JSON summary. The exit status
# is not 0 when no timings were measured (a deadline reached before them included).
#
#   bash scripts/gpu_neural.sh --prepare      # with network, once: the wheels the GPU machine lacks
#   bash scripts/gpu_neural.sh                # on the GPU machine, with .gpu-wheels/ copied there
#   GPU_NEURAL_SMOKE=1 bash scripts/gpu_neural.sh   # the same path on the CPU, tiny (< 5 min)
#
# The GPU machine has no network: it runs on that machine's own Python and its CUDA build of
# JAX, plus the pure-Python packages it lacks (gymnasium and farama-notifications), carried as
# wheels that --prepare downloads at the versions and hashes of locks/dev.txt.
# Settings: GPU_NEURAL_BUDGET_S (wall seconds in all, default 480; smoke 270), GPU_NEURAL_WORK
# (store and agents, kept between runs: a second run resumes; default out/gpu-neural, smoke
# out/gpu-neural-smoke),
# GPU_NEURAL_ARGS (more options for scripts/gpu_neural.py run, e.g. "--pool 32 --runs 5"),
# PYTHON (default python3; for the smoke run .venv/bin/python where scripts/setup.sh made it).
set -uo pipefail
cd "$(dirname "$0")/.."
WHEELS=.gpu-wheels
NEEDED="gymnasium farama-notifications"

if [ "${1:-}" = "--prepare" ]; then
  set -e
  PY=${PYTHON:-python3}
  req=$(mktemp)
  "$PY" scripts/lock_inputs.py entries locks/dev.txt $NEEDED > "$req"  # their pins and hashes
  mkdir -p "$WHEELS"
  "$PY" -m pip download --quiet --no-deps --only-binary=:all: --require-hashes -r "$req" \
    --python-version 3.12 --implementation cp --platform manylinux2014_x86_64 -d "$WHEELS"
  rm -f "$req"
  ls -l "$WHEELS"
  echo "gpu_neural: wheels in $WHEELS; copy the checkout with $WHEELS/ to the GPU machine and run 'bash scripts/gpu_neural.sh' there"
  exit 0
fi
[ $# -eq 0 ] || { echo "gpu_neural: unknown argument(s) $*; use --prepare, or none" >&2; exit 2; }

start=$(date +%s)
smoke=${GPU_NEURAL_SMOKE:-0}
budget=${GPU_NEURAL_BUDGET_S:-$([ "$smoke" = 1 ] && echo 270 || echo 480)}
[[ "$budget" =~ ^[0-9]+$ ]] && [ "$budget" -ge 60 ] \
  || { echo "gpu_neural: GPU_NEURAL_BUDGET_S must be whole seconds, at least 60; got '$budget'" >&2; exit 2; }
WORK=${GPU_NEURAL_WORK:-out/gpu-neural$([ "$smoke" = 1 ] && echo -smoke)}
OUTDIR=${OUT:-$WORK/collected}
mkdir -p "$WORK" "$OUTDIR"

main() {
PY=${PYTHON:-$([ "$smoke" = 1 ] && [ -x .venv/bin/python ] && echo .venv/bin/python || echo python3)}
case "$WORK" in /*) cache=$WORK/jax-cache ;; *) cache=$PWD/$WORK/jax-cache ;; esac  # an absolute work folder as it is
export PYTHONUNBUFFERED=1 MULTIADVISOR_DEVICES=1 MULTIADVISOR_JAX_CACHE="$cache"
extra=()
if [ "$smoke" = 1 ]; then
  export JAX_PLATFORMS=${JAX_PLATFORMS:-cpu}
  extra+=(--smoke)
fi
site=/tmp/gpu-neural-site
if ! "$PY" -c 'import gymnasium' 2>/dev/null && ls "$WHEELS"/*.whl >/dev/null 2>&1; then
  PIP_ROOT_USER_ACTION=ignore "$PY" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target "$site" "$WHEELS"/*.whl \
    || { echo "gpu_neural: installing the wheels of $WHEELS failed" >&2; return 1; }
fi
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
[ -d "$site" ] && export PYTHONPATH="$PYTHONPATH:$site"
missing() {
  "$PY" -c 'import importlib.util, sys
print(" ".join(m for m in sys.argv[1:] if importlib.util.find_spec(m) is None))' "$@"
}
lacking=$(missing jax optax numpy tqdm)
if [ -n "$lacking" ]; then
  echo "gpu_neural: $PY lacks $lacking: use a Python with JAX (PYTHON=...: on the GPU machine one with" \
       "JAX's CUDA build; on a CPU, after bash scripts/setup.sh, PYTHON=.venv/bin/python)" >&2
  return 1
fi
lacking=$(missing gymnasium)
if [ -n "$lacking" ]; then
  echo "gpu_neural: $PY lacks $lacking and no wheels are in $WHEELS: on a machine with network run" \
       "'bash scripts/gpu_neural.sh --prepare' and copy $WHEELS/ beside this script's checkout" >&2
  return 1
fi
echo "gpu_neural: $($PY --version) at $(command -v "$PY"); budget ${budget} s; work $WORK; results $OUTDIR"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader

# The run stops by the deadline (a batch in flight is lost; every finished one is recorded);
# 30 s are kept for collecting.
deadline=$((start + budget - 30))
left=$((deadline - $(date +%s)))
[ "$left" -ge 1 ] || left=1  # timeout 0 would mean none
timeout --kill-after=5 "$left" "$PY" scripts/gpu_neural.py run --work "$WORK" --deadline "$deadline" \
  "${extra[@]}" ${GPU_NEURAL_ARGS:-}
rc=$?
if [ $rc -eq 124 ] || [ $rc -eq 137 ]; then
  echo "gpu_neural: the run reached its deadline; what finished is recorded"
  rc=0
fi
echo "gpu_neural: run exit $rc after $(( $(date +%s) - start )) s; collecting into $OUTDIR (the summary is the last line)"
"$PY" scripts/gpu_neural.py collect --work "$WORK" --out "$OUTDIR"
crc=$?
[ $crc -eq 0 ] && [ $rc -eq 0 ]
}

# Everything printed also goes to the log in $OUTDIR; the pipeline ends only once tee has
# written the last line (the summary).
main 2>&1 | tee -a "$OUTDIR/gpu_neural.log"
exit "${PIPESTATUS[0]}"
