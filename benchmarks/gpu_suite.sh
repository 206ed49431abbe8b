#!/usr/bin/env bash
# JAX-only throughput of jaxrts on a GPU, with big batches; no Java needed.
#
#   bash benchmarks/gpu_suite.sh            # writes docs/BENCHMARKS_GPU.md (+ .json)
#   OUT=/some/dir bash benchmarks/gpu_suite.sh   # writes $OUT/BENCHMARKS_GPU.md (+ .json, log)
#
# Needs a Python with jaxrts' dependencies and a CUDA build of the pinned jax, e.g.
#   pip install -e . "jax[cuda12]==0.10.2"
# It uses ./.venv if that has jax, else $PYTHON, else python3. Set JAXRTS_ALLOW_CPU=1 to run
# it anyway when jax sees no GPU (the numbers are then CPU numbers).
#
# Every setting runs with both slot capacities (CAPACITY, default cells,economic: load_map's
# max_units=None, one slot per cell, and max_units="economic", maps.economic_capacity).
#
# Budget: the whole suite stays under 8 minutes: the env part BUDGET_S + 60 s, then the training
# part (benchmarks/train_throughput.py: GridNet and UECD PPO updates on basesWorkers16x16A at
# TRAIN_ENVS envs x TRAIN_STEPS steps) cut off at TRAIN_BUDGET_S, keeping the rows it finished. Settings run num_envs-major in the order below
# (both maps and both capacities at each num_envs), each in a fresh process (compile time and
# peak memory are its own); a setting not started within BUDGET_S seconds is skipped and reported
# as skipped, and a running one is cut off at BUDGET_S + 60 s. The game-phase run (one whole
# 2000-cycle episode of PHASE_ENVS games per map and capacity) runs last, if time is left. ENVS,
# CAPACITY, WORK, PHASE_ENVS, PHASE_STEPS and BUDGET_S can be overridden from the environment
# (e.g. a tiny CPU smoke test:
# JAXRTS_ALLOW_CPU=1 ENVS=4,1 WORK=400 PHASE_ENVS=2 PHASE_STEPS=40 BUDGET_S=60 OUT=/tmp/g ...).
set -euo pipefail
cd "$(dirname "$0")/.."

BUDGET_S=${BUDGET_S:-300}
TRAIN_BUDGET_S=${TRAIN_BUDGET_S:-110}
TRAIN_ENVS=${TRAIN_ENVS:-1024,4096}
TRAIN_STEPS=${TRAIN_STEPS:-64}
ENVS=${ENVS:-4096,65536,16384,1024,256,1}
CAPACITY=${CAPACITY:-cells,economic}
PHASE_ENVS=${PHASE_ENVS:-4096}
WORK=${WORK:-4000000}
PHASE_STEPS=${PHASE_STEPS:-2000}

if [[ -z "${PYTHON:-}" ]]; then
  if [[ -x .venv/bin/python ]] && .venv/bin/python -c "import jax" 2>/dev/null; then
    PYTHON=.venv/bin/python
  else
    PYTHON=python3
  fi
fi

backend=$("$PYTHON" -c "import jax; print(jax.default_backend())" 2>/dev/null || echo none)
if [[ "$backend" != "gpu" && "${JAXRTS_ALLOW_CPU:-0}" != "1" ]]; then
  echo "gpu_suite.sh: jax (via $PYTHON) has backend '$backend', not gpu;" \
       "install a CUDA jax or set JAXRTS_ALLOW_CPU=1" >&2
  exit 2
fi
"$PYTHON" -c "import jax; print('jax', jax.__version__, jax.devices())"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total,driver_version \
  --format=csv,noheader || true

if [[ -n "${OUT:-}" ]]; then
  dest="$OUT"
else
  dest=docs
fi
mkdir -p "$dest"

# T (cycles per jitted call) = min(500, max(20, WORK / num_envs)): 61 cycles at 65536 games.
"$PYTHON" benchmarks/env_throughput.py --jax-only --interleave \
  --maps maps/8x8/basesWorkers8x8A.xml,maps/16x16/basesWorkers16x16A.xml \
  --jax-envs "$ENVS" --jax-capacity "$CAPACITY" --steps 500 --jax-work "$WORK" --jax-min-steps 20 \
  --jax-repeats 3 --jax-min-time 2 --jax-timeout 150 --budget-s "$BUDGET_S" \
  --phase-envs "$PHASE_ENVS" --phase-steps "$PHASE_STEPS" \
  --title "Env throughput of jaxrts on a GPU (JAX only)" \
  --out "$dest/BENCHMARKS_GPU.md" --json "$dest/BENCHMARKS_GPU.json" \
  2>&1 | tee "$dest/BENCHMARKS_GPU.log"
timeout "$TRAIN_BUDGET_S" "$PYTHON" benchmarks/train_throughput.py --envs "$TRAIN_ENVS" \
  --num-steps "$TRAIN_STEPS" --num-minibatches 4 --warmup --json "$dest/BENCHMARKS_GPU_train.json" \
  2>&1 | tee "$dest/BENCHMARKS_GPU_train.md" || echo "train benchmark cut off after $TRAIN_BUDGET_S s"
echo "wrote $dest/BENCHMARKS_GPU.md and $dest/BENCHMARKS_GPU_train.md"
