#!/usr/bin/env bash
# Multi-GPU scaling figures (issue 7), for a lent N-GPU kind (NOT run yet: no multi-GPU kind was lent).
# Usage: bash scripts/scale_bench.sh COMMIT [ITERATIONS_SINGLE] [ITERATIONS_MEMBER] [GPU_COUNTS]
#   ITERATIONS_SINGLE (default 30): PPO iterations of each data-parallel `--mode single` run
#   ITERATIONS_MEMBER (default 300, the paper): iterations per member of the `--all-clusters` runs
#   GPU_COUNTS (default "1 2 4 8", capped at the GPUs present)
# Measures, with torchrun (one process per GPU, NCCL):
#   1. `--mode single` data-parallel, 4096 worlds per GPU: PPO steps/s of all ranks together (the
#      runner's Perf/steps_per_s, median over the iterations after the first 5), per GPU count;
#   2. the wall time to train the 12 members of the k=12 clustering with `--all-clusters`, per GPU
#      count (12 members over 8 GPUs: 4 ranks train 2 members, so at most 6x over 1 GPU).
# Writes results/scaling.md (and runs/scale/*, git-ignored) and copies it to $OUT when set.
set -euo pipefail
export WARPFALL_COMMIT="$1" PYTHONUNBUFFERED=1
its_single="${2:-30}"
its_member="${3:-300}"
counts="${4:-1 2 4 8}"
gpus=$(nvidia-smi -L | wc -l)
root=runs/scale
out_md=results/scaling.md
mkdir -p "$root" results
quiet() { grep -v -E "it/s|s/it|^\s*$" || true; }
launch() {  # launch G ARGS...: torchrun on this node with G processes
  local g="$1"; shift
  torchrun --standalone --nnodes 1 --nproc-per-node "$g" train.py "$@"
}

rows_single=()
rows_multi=()
for g in $counts; do
  if [ "$g" -gt "$gpus" ]; then echo "skip $g GPUs: only $gpus here"; continue; fi
  run="$root/single_g$g"
  t0=$(date +%s)
  launch "$g" --mode single --iterations "$its_single" --num-envs 4096 --save-interval 100000 \
    --run-dir "$run" --policy-out "$run/policy_file.pt" --overwrite 2>&1 | quiet | tail -3
  t1=$(date +%s)
  sps=$(python - "$run" <<'EOF'
import sys
import numpy as np
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
events = EventAccumulator(sys.argv[1]); events.Reload()
values = [e.value for e in events.Scalars("Perf/steps_per_s")][5:]
print(f"{np.median(values):.0f}")
EOF
)
  rows_single+=("| $g | $((g * 4096)) | $sps | $((t1 - t0)) |")
  echo "single, $g GPU(s): $sps steps/s"

  run="$root/multi_g$g"
  t0=$(date +%s)
  launch "$g" --all-clusters --iterations "$its_member" --run-dir "$run" --policy-out "$run/policies" \
    --overwrite 2>&1 | quiet | tail -5
  t1=$(date +%s)
  rows_multi+=("| $g | $((t1 - t0)) |")
  echo "all clusters, $g GPU(s): $((t1 - t0)) s"
done

{
  echo "# Multi-GPU scaling (issue 7)"
  echo
  echo "Commit $WARPFALL_COMMIT, $(date -u +%Y-%m-%dT%H:%M:%SZ), $(nvidia-smi -L | head -1 | sed 's/ (UUID.*//') x $gpus."
  echo "Made by \`bash scripts/scale_bench.sh $*\` (torchrun, one process per GPU, NCCL)."
  echo
  echo "## Data-parallel \`--mode single\` (4096 worlds per GPU, $its_single iterations)"
  echo
  echo "Steps/s: all ranks' samples per second (Perf/steps_per_s, median after the first 5 iterations);"
  echo "wall: the whole command, with the simulation build and the export."
  echo
  echo "| GPUs | worlds | steps/s | wall [s] |"
  echo "|---:|---:|---:|---:|"
  printf '%s\n' "${rows_single[@]}"
  echo
  echo "## \`--all-clusters\`: the 12 members of k=12 ($its_member iterations each)"
  echo
  echo "Members split round-robin over the ranks; each member trains as in a sequential run."
  echo
  echo "| GPUs | wall [s] |"
  echo "|---:|---:|"
  printf '%s\n' "${rows_multi[@]}"
} > "$out_md"
cat "$out_md"
if [ -n "${OUT:-}" ]; then cp "$out_md" "$OUT/"; fi
