#!/usr/bin/env bash
# Every check of the project that needs a GPU, in one run of a few minutes, for a machine
# that is lent briefly and has PyTorch but not this project's environment.
#
#   make gpu-wheels                          # here, once: the few packages a bare CUDA
#                                            # image lacks (jsonschema and its needs), in .whl/
#   bash benchmarks/gpu_check.sh             # there; results in $OUT (or results/gpu_check)
#   DEVICE=cpu QUICK=1 bash benchmarks/gpu_check.sh   # the same steps, small, on a CPU
#
# Steps (each under its own time limit, 580 s in all, so the whole script fits one device
# call of 600 s; one failing does not stop the others, and the exit status says whether
# all passed):
#   filter_tests  the grid filter's behaviour checks (wall static, crossing car dynamic and
#                 heading right, free space, shadows, probabilities sum to one) on $DEVICE,
#                 the torch path (grids.backend: torch, what auto picks on CUDA)
#   bench_grids   frames/s of the filter at 0.5 m and at the paper's 0.1 m, the torch path
#                 in cell order and unsorted, interleaved, and where a step's time goes
#                 (the goal: >= 10 frames/s at 0.1 m on a GPU)
#   bench_models  training and inference throughput of the three networks, default and
#                 paper configurations, fp32 and bf16 autocast
#   bench_eval    frames/s of the whole evaluation (MSE, SSIM, LPIPS) on CPU and CUDA
set -uo pipefail

cd "$(dirname "$0")/.."
DEVICE=${DEVICE:-cuda}
QUICK=${QUICK:-0}
PYTHON=${PYTHON:-python3}
DEST=${OUT:-results/gpu_check}
mkdir -p "$DEST"

SITE=${TMPDIR:-/tmp}/allogrid-gpu-check-site
# install the carried wheels only where the interpreter lacks them (a CUDA image does)
if ! "$PYTHON" -c "import jsonschema" 2>/dev/null && compgen -G ".whl/*.whl" >/dev/null; then
    "$PYTHON" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
        --target "$SITE" .whl/*.whl || { echo "gpu_check: installing .whl/ failed" >&2; exit 2; }
fi
export PYTHONPATH="$PWD/src:$SITE${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONUNBUFFERED=1 ALLOGRID_NO_PROGRESS=1

if [ "$QUICK" = 1 ]; then
    grids_args=(--frames 3 --warmup 1 --profiles "default (0.5 m)" --paths torch unsorted)
    models_args=(--config default --amp fp32 --nets prednet --repeats 1)
    eval_args=(--repeats 1 --sizes 64)
else
    grids_args=(--frames 30 --warmup 5)
    models_args=(--config both --amp both)
    eval_args=(--repeats 3)
fi

failed=()
step() {  # step NAME LIMIT_S COMMAND...
    local name=$1 limit=$2
    shift 2
    echo "== $name (limit ${limit} s): $*"
    local t0=$SECONDS
    timeout "$limit" "$@" 2>&1 | tee "$DEST/$name.txt"
    local rc=${PIPESTATUS[0]}
    echo "== $name: exit $rc after $((SECONDS - t0)) s"
    [ "$rc" = 0 ] || failed+=("$name")
}

{
    date -u
    command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv
    "$PYTHON" -c "import sys, torch; print(sys.version.split()[0], 'torch', torch.__version__, 'cuda', torch.cuda.is_available())"
} 2>&1 | tee "$DEST/environment.txt"

step filter_tests 140 env ALLOGRID_TEST_DEVICE="$DEVICE" "$PYTHON" -m pytest -q -p no:cacheprovider \
    tests/test_grids_filter.py tests/test_grids_velocity.py
step bench_grids 170 "$PYTHON" benchmarks/bench_grids.py --device "$DEVICE" --stages "${grids_args[@]}"
step bench_models 200 "$PYTHON" benchmarks/bench_models.py --device "$DEVICE" "${models_args[@]}"
step bench_eval 70 "$PYTHON" benchmarks/bench_eval.py "${eval_args[@]}"

if [ ${#failed[@]} -gt 0 ]; then
    echo "gpu_check: failed: ${failed[*]} (outputs in $DEST)"
    exit 1
fi
echo "gpu_check: all steps passed (outputs in $DEST)"
