#!/usr/bin/env bash
# GPU machine, after `source .devpkg/boot.sh`: benchmark, free-fall study and clustering.
# Usage: bash scripts/gpu_freefall_bench.sh COMMIT   (outputs under $OUT)
set -uo pipefail
export WARPFALL_COMMIT="$1" PYTHONUNBUFFERED=1
nvidia-smi -L
python -c "import torch, warp, newton, mujoco_warp; print('torch', torch.__version__, 'warp', warp.__version__, 'newton', newton.__version__)"
mkdir -p "$OUT/results"
t0=$(date +%s)
python -m warpfall.study.freefall --device cuda:0 --csv "$OUT/results/freefall.csv" 2>&1 | grep -v "it/s\]" | tail -5
echo "freefall done in $(( $(date +%s) - t0 )) s"
python -m warpfall.study.freefall --cluster --csv "$OUT/results/freefall.csv" --out "$OUT/results/clusters.json"
echo "clustering done in $(( $(date +%s) - t0 )) s"
python -m warpfall.study.bench --worlds ${BENCH_WORLDS:-1024 4096 8192} --steps 20 --ppo-iterations 3 --out "$OUT/results" 2>&1 | grep -v "it/s\]"
echo "bench done in $(( $(date +%s) - t0 )) s"
ls -la "$OUT/results"
