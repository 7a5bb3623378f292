#!/usr/bin/env bash
# GPU machine, after `source .devpkg/boot.sh`: one stage of the reduced-budget study (issue 10).
# Usage: bash scripts/gpu_train.sh COMMIT STAGE [ITERATIONS]
#   members N     : kernel tests on CUDA, bench at 4096 worlds (+ dense Jacobian), the 12 members (N iterations each) and
#                   the Table III large/small members; writes $OUT/members.tgz
#   baselines N   : the three baselines, N iterations each (curriculum: N*1200/5200 per scenario)
#   all N B       : members N (without the bench), then baselines B, each stage's archive at its end
#   evaluate E    : Table IV and Table III (E episodes per pose) on the policies trained above;
#                   writes $OUT/results.tgz
# runs/ is git-ignored, so it stays on the (warm) machine between stages.
set -uo pipefail
export WARPFALL_COMMIT="$1" PYTHONUNBUFFERED=1
stage="$2"; n="${3:-0}"; nb="${4:-0}"
P=runs/policies
quiet() { grep -v -E "it/s|s/it|ep/s|^\s*$" || true; }
t0=$(date +%s)
members_stage() {
  nvidia-smi -L
  python -m pytest -q -x tests/test_kernels.py -k cuda 2>&1 | tail -3
  if [ "$stage" = members ]; then
    # this card's figures at 4096 worlds (eager, graph, one PPO iteration), then the dense Jacobian
    python -m warpfall.bench --worlds 4096 --steps 10 --ppo-iterations 2 --out "$OUT/bench" 2>&1 | quiet
    python -m warpfall.bench --worlds 4096 --steps 10 --ppo-iterations 0 --no-eager --jacobian dense 2>&1 | quiet
  fi
  echo "tests + bench: $(( $(date +%s) - t0 )) s"
  python train.py --all-clusters --iterations "$n" --run-dir runs/multi --policy-out $P/multi --overwrite 2>&1 | quiet | tail -30
  echo "members: $(( $(date +%s) - t0 )) s"
  read -r LC SC MC < <(python -c "
import json; d = json.load(open('results/clusters.json'))
c = {k: d['clusterings'][str(v)]['highest_force_cluster'] for k, v in d['metadata']['chosen_sizes'].items()}
print(c['large'], c['small'], c['medium'])")
  mkdir -p $P/table_iii
  python train.py --cluster "$LC" --k 4 --iterations "$n" --run-dir runs/t3_large --policy-out $P/table_iii/large.pt --overwrite 2>&1 | quiet | tail -3
  python train.py --cluster "$SC" --k 52 --iterations "$n" --run-dir runs/t3_small --policy-out $P/table_iii/small.pt --overwrite 2>&1 | quiet | tail -3
  cp $P/multi/cluster_"$MC".pt $P/table_iii/medium.pt
  echo "table iii members: $(( $(date +%s) - t0 )) s"
  tar czf "$OUT/members.tgz" $P runs/multi/*/config.json runs/multi/*/events.* runs/t3_*/config.json runs/t3_*/events.*
}
baselines_stage() {
  cmax=$(( (n * 1200 + 2600) / 5200 ))
  python train.py --mode single-cluster-info --iterations "$n" --run-dir runs/single_cluster_info --policy-out $P/single_cluster_info.pt --overwrite 2>&1 | quiet | tail -3
  echo "single-cluster-info: $(( $(date +%s) - t0 )) s"
  python train.py --mode single --iterations "$n" --run-dir runs/single --policy-out $P/single.pt --overwrite 2>&1 | quiet | tail -3
  echo "single: $(( $(date +%s) - t0 )) s"
  python train.py --mode curriculum --iterations "$n" --curriculum-max-iterations "$cmax" --run-dir runs/curriculum --policy-out $P/curriculum.pt --overwrite 2>&1 | quiet | tail -3
  echo "curriculum (max $cmax per scenario): $(( $(date +%s) - t0 )) s"
  tar czf "$OUT/baselines.tgz" $P/single*.pt $P/curriculum.pt runs/single*/config.json runs/single*/events.* runs/curriculum/config.json runs/curriculum/curriculum.json runs/curriculum/events.*
}
case "$stage" in
members) members_stage ;;
baselines) baselines_stage ;;
all) members_stage; n="$nb"; baselines_stage ;;
evaluate)
  mkdir -p runs/results
  python evaluate.py --all-poses --episodes "$n" --policies $P --out runs/results --no-progress 2>&1 | quiet | tail -12
  echo "table iv: $(( $(date +%s) - t0 )) s"
  python evaluate.py --cluster-groups --episodes "$n" --policies $P --out runs/results --no-progress 2>&1 | quiet | tail -8
  echo "table iii: $(( $(date +%s) - t0 )) s"
  tar czf "$OUT/results.tgz" runs/results
  ;;
esac
ls -la "$OUT"
