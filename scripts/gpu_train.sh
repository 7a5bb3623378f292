#!/usr/bin/env bash
# GPU machine, after `source .devpkg/boot.sh`: the study in stages that each fit one device call.
# Usage: bash scripts/gpu_train.sh COMMIT STAGE [N] [M]
#   probe        : CUDA kernel tests, the pinned free-fall stats on this GPU, kernel profiles at 4096
#                  worlds (contact gap 0.1 m and 0); writes $OUT/probe.tgz
#   bench        : results/bench.{md,json} for 1024/4096/8192 worlds, the old contact gap, the dense
#                  Jacobian, smaller njmax/nconmax, 16384 and 49152 worlds; writes $OUT/bench.tgz
#   speed_ab     : the collection's host syncs before/after in one call: bench --members --baselines
#                  --graph-update --step-series --profile at 4096 worlds with --checked-sampler
#                  (torch.normal), then without; writes $OUT/speed_ab.tgz (runs/speed_ab/{before,after})
#   variants     : bench of the EnvConfig variants of docs/SPEED.md (speed) and their accuracy on 625
#                  free falls and policies/single.pt x 4 (`slim evaluate`); writes $OUT/variants.tgz
#   update       : the first call of a lease, before the bundle is booted (needs no Warp): the CUDA
#                  test of the captured PPO update and scripts/time_update.py (the update alone per
#                  speed option, 4096 and 12288 worlds); writes $OUT/update*.json
#   speed        : the captured update's before/after: the CUDA test of the captured PPO update, then the
#                  4096-world bench (PPO, --members, --baselines) with the default update and the
#                  members' torch profile, and with --graph-update; writes $OUT/speed.tgz
#   members N    : the 12 members concurrently (one simulation of 12 x 4096 worlds), N iterations
#                  each, then 2 iterations of each member one by one (the time of the other way)
#   baselines N M: the three baselines (N iterations; curriculum N*1200/5200 per scenario) and the
#                  Table III members of k = 4 and 52 (M iterations), one after another (five
#                  processes side by side on one GPU were 3x slower each: docs/SPEED.md)
#   motivating N E: §IV-D's experiment: the single policy with 1 and with 4 randomised joints, N
#                  iterations each, trained concurrently (one simulation of 2 x 4096 worlds), TΔM
#                  of each on its own poses (5 and 625), E episodes per pose; T=<s> in the
#                  environment ends the training after T s at the checkpoint it then saves;
#                  writes $OUT/motivating.tgz
#   learning N E : the learning ablation (docs/LEARNING.md): the end rule on the free-fall study
#                  (once), then §IV-D's two settings in each of the VARIANTS (default "legacy
#                  default") side by side, N iterations each, resumed from their checkpoints; with
#                  EVAL=1 the latest checkpoint of every run is evaluated on its poses (j1: 5 x 20,
#                  j4: 625 x E). Every call returns $OUT/ablation.tgz (configs, events, results) and
#                  $OUT/ckpt_<variant>.tgz (each run's latest checkpoint)
#   promote E    : the latest checkpoint of each runs/ablation/${VARIANT:-default}/single_j<N> as §IV-D's
#                  policy $P/motivating/single_j<N>.pt, evaluated as `motivating` does (j1: 5 x 20,
#                  j4: 625 x E); writes $OUT/motivating.tgz
#   randomized N : the training with randomisation: §IV-D's four-joint policy trained as the
#                  committed policies/motivating/single_j4.pt was (default settings, seed 1, 4096
#                  worlds) but with `--randomize robust`, N iterations (111: the committed one's, up to
#                  its model_110.pt; resumed from its checkpoint),
#                  then its policy file $P/randomized/single_j4.pt; writes $OUT/randomized.tgz
#   robustness E : the robustness table (python -m warpfall.study.evaluation.robustness, 625 poses x E episodes,
#                  default 4: its 7 passes share 2 batches of one simulation, docs/SPEED.md; every
#                  row) of the Table IV methods, §IV-D's four-joint policy and the randomised one
#                  (this machine's from `randomized`, else the committed one; `device_tree.py slim
#                  robustness`); continues an unfinished table; writes $OUT/robustness.tgz
#   asymmetric E : the asymmetric-pose table (evaluate.py --asymmetric, 625 samples x E) of the same
#                  methods; writes $OUT/asymmetric.tgz
#   freefall E   : the free-fall study (625 poses x E episodes, default 20) and its clustering (k = 2..68,
#                  the chosen 4/12/52) into runs/freefall/ (freefall.csv + meta, clusters.json, the
#                  silhouette and k = 12 figures); with INSTALL=1 also copied over results/ on this
#                  machine, so that a `study` in the same call trains on the new clusters; writes
#                  $OUT/freefall.tgz
#   oracle       : the open-loop oracle (python -m warpfall.study.evaluation.oracle); writes $OUT/oracle.tgz
#   oracle_wrist : the same with --objective mcf_wrist (every wrist <= 2x its rating); $OUT/oracle_wrist.tgz
#   pack         : $OUT/train.tgz with the policies, configs and TensorBoard events of the above
#   evaluate E   : Table IV, Table III and §IV-D (E episodes per pose) of policies/ (the committed
#                  ones, e.g. the study's once unpacked; EVAL_POLICIES=<dir> for others, with
#                  EVAL_CLUSTERING=<file> for a set trained on another clustering); writes
#                  $OUT/results.tgz (runs/results/ holds what goes into results/ here: table_iv.*,
#                  table_iii.*, motivating/j1/ and motivating/j4/, as scripts/make_report.py reads)
#   study        : the study at the paper's budget, resumable across leases (docs/BUDGET.md): restores
#                  the committed store checkpoints/ into runs/, trains what is next until DEADLINE
#                  (the 12 members together, the Table III members one after another, §IV-D's two
#                  together, then the three baselines together with `train.py --baselines`, each as
#                  alone: 2.30 s per iteration against 3 x 1.04 s one by one on an H100,
#                  results/speed/h100_5839338/bench.md; one by one only where --baselines cannot
#                  continue the three, e.g. a store of the old one-by-one order);
#                  FRACTION=<s> for s >= 0.25 of every budget;
#                  TRAIN_FLAGS adds flags to every train.py command: default --graph-update, the
#                  captured update, 0.216 -> 0.057 s per update on an H100, results/speed/h100_06c4694;
#                  TRAIN_FLAGS= for none), then
#                  writes $OUT/study.json, $OUT/store_<i>.tar (the latest checkpoint of each
#                  unfinished run) and $OUT/done.tgz (finished runs): `python -m
#                  lease.budget unpack DIR` here; EVALUATE=<E> then runs `evaluate E`
#                  in the same call once every run is done, if EVAL_NEEDS (240) s are left before
#                  DEADLINE, on the carried policies/ (`device_tree.py slim study-evaluate`) with
#                  the ones this machine trained over them;
#                  PLAN=<name> (default study) trains another plan of lease/budget/plans.py instead:
#                  regime:NAME (first its free-fall study and clustering where results/regimes/NAME/
#                  has none, returned as $OUT/regime_NAME_freefall.tgz) or seed:N, each the 12
#                  members and the single policy under runs/<prefix> (regimes/NAME/, seeds/seedN/);
#                  or student (the deployable student of docs/DEPLOY.md under runs/student/: the
#                  DAgger student of the committed policies/multi, its PPO fine-tune once it is done,
#                  the student and the single policy with --randomize robust; `slim study:student`
#                  carries policies/multi, its teachers; a fresh student starts only with
#                  60 s + DISTILL_S_PER_IT (1.5) s per iteration left, as it resumes inexactly);
#                  EVALUATE=<E> then gives its Table IV in $OUT/results_<prefix>.tgz
#                  (`slim study-evaluate:<plan>` carries its policies)
#   restore, save: the first and last steps of `study` alone (save: to $OUT)
#   curves E M   : the budget curves (python -m warpfall.study.evaluation.curves): each Table IV
#                  method's snapshots (policies/snapshots/, `device_tree.py slim curves`) on 625
#                  poses x E episodes (default 4) and its final policy x M (default 20); writes
#                  $OUT/curves.tgz (runs/curves/); here `curves --replot DIR/curves.json --out
#                  results/curves` takes the GPU seconds from results/training_runs
#   regime NAME E: one regime of the clustering study (warpfall/study/regimes.py, docs/REGIMES.md):
#                  `study` with PLAN=regime:NAME, FRACTION (default 0.25) and EVALUATE=E (default 20)
#   status       : `[FRACTION=<s>] [PLAN=<name>] bash scripts/gpu_train.sh status` (no COMMIT; here, on the CPU):
#                  per run done / iterations reached / next, the next call's command, GPU time left
# runs/ is git-ignored, so it stays on the (warm) machine between calls; a stage cut by the call's
# time limit continues from its checkpoints when run again. DEADLINE=<epoch s> in the environment
# sends every training SIGINT at that time (it ends the iteration, saves a checkpoint and exits 130),
# so that a call ends at a checkpoint, not at the device tool's kill; SEQ=0 skips the one-by-one
# timing of `members`; END_RULE=0 skips the end-rule check of `learning` (when time is short).
# KCACHE_OUT=1 returns the compiled kernels as $OUT/kcache.tgz.part<i>; copied here into .kcache/
# (git-ignored) and carried, they spare the next machine its ~3 minutes of compilation.
set -uo pipefail
if [ "${1:-}" = status ]; then  # where the study stands: JSON and policy headers only, no GPU, no Warp
  exec python -m lease.budget status --fraction "${FRACTION:-1}" --plan "${PLAN:-study}" \
    --commit "$(git rev-parse --short HEAD 2>/dev/null || echo COMMIT)"
fi
# the commit goes into every table's provenance: a placeholder such as `C` would mislabel them
if ! [[ "${1:-}" =~ ^[0-9a-f]{7,40}$ ]]; then
  echo "gpu_train.sh: COMMIT '${1:-}' is not a commit hash (7 to 40 hex digits); pass the checkout's" \
    "\`git rev-parse --short HEAD\`, e.g. \`bash scripts/gpu_train.sh 1a2b3c4 ${2:-study}\`" >&2
  exit 2
fi
export WARPFALL_COMMIT="$1" PYTHONUNBUFFERED=1 PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
stage="$2"; n="${3:-0}"; m="${4:-0}"
P=runs/policies
quiet() { grep -v -E "it/s|s/it|ep/s|^\s*$" || true; }
# the paper's episodes per pose and the curriculum's and a baseline's iterations (warpfall.paper)
read -r EPISODES CURRICULUM_MAX BASELINE_ITS < <(python -c \
  "from warpfall import paper as p; print(p.EPISODES_PER_POSE, p.CURRICULUM_MAX_ITERATIONS, p.BASELINE_ITERATIONS)")
t0=$(date +%s)
stamp() { echo "[$1: $(( $(date +%s) - t0 )) s]"; }
# the seconds left before DEADLINE (or a day without one); 0 once it has passed
left() { local l=$(( ${DEADLINE:-$(( $(date +%s) + 86400 ))} - $(date +%s) )); echo $(( l > 0 ? l : 0 )); }
# a training command, stopped by SIGINT at DEADLINE; skipped (rc 124) when less than 20 s are left
timed() { local l; l=$(left); [ "$l" -ge 20 ] || { echo "deadline: skipped $*"; return 124; }
          timeout -s INT -k 60 "$l" "$@"; }
# N (or M) of the command line, or the stage's default where it was not given (they read 0 then)
given_or() { if [ "$1" -gt 0 ]; then echo "$1"; else echo "$2"; fi; }
# NAME=PATH of each Table IV method at its committed place (warpfall.paper.METHODS), one per line
paper_methods() { python -m lease.budget methods; }
# the grid pose ids of §IV-D's one-joint scenario (its 5 poses)
scenario1_poses() { python -c "from warpfall.sim.scenarios import pose_grid, scenario_pose_ids; print(*scenario_pose_ids(pose_grid(), 1))"; }
# §IV-D's evaluation of single_j<J> (the policy file POLICY), E episodes per pose: j1 on scenario 1's
# 5 poses, j4 on all 625; into runs/results/motivating/j<J>, the layout scripts/make_report.py reads
# under results/. Usage: evaluate_iv_d J POLICY E
evaluate_iv_d() {
  local poses=(); [ "$1" = 1 ] && poses=(--poses $(scenario1_poses))
  python evaluate.py --all-poses --method "single_j$1=$2" "${poses[@]}" --episodes "$3" \
    --out "runs/results/motivating/j$1" --no-progress 2>&1 | grep -E "^\||error|warning|faulted"
}
# Tables IV and III and §IV-D of the policy folder DIR, E episodes per pose, into runs/results and
# $OUT/results.tgz (the `evaluate` stage); EVAL_CLUSTERING=<clusters.json> routes the folder's
# multi-policy and gives its cluster ids (the legacy set's: results/study_s025_legacy/clusters.json).
# Usage: evaluate_all E DIR
evaluate_all() {
  local e=$1 d=$2 c=(); [ -n "${EVAL_CLUSTERING:-}" ] && c=(--clustering "$EVAL_CLUSTERING")
  mkdir -p runs/results
  python evaluate.py --all-poses --episodes "$e" --policies "$d" "${c[@]}" --out runs/results --no-progress 2>&1 | quiet | tail -12
  stamp "table iv"
  python evaluate.py --cluster-groups --episodes "$e" --policies "$d" "${c[@]}" --out runs/results --no-progress 2>&1 | quiet | tail -8
  stamp "table iii"
  if [ -f "$d/motivating/single_j1.pt" ] && [ -f "$d/motivating/single_j4.pt" ]; then  # §IV-D, as `motivating`
    for j in 1 4; do evaluate_iv_d $j "$d/motivating/single_j$j.pt" "$e"; done
    stamp "section iv-d"
  fi
  tar czf "$OUT/results.tgz" runs/results
}
# the iteration of a run directory's latest model_<it>.pt (empty when it has none)
latest() { ls "$1" 2>/dev/null | sed -n 's/^model_\([0-9]*\)\.pt$/\1/p' | sort -n | tail -1; }
# Warp's compiled kernels (lease/kernel_cache.py): a cache packed by an earlier lease and carried
# in .kcache/ goes back before anything compiles (once per machine), and KCACHE_OUT=1 packs this
# machine's cache into $OUT when the stage ends, in the files $OUT has left of the device's 8
if [ "$stage" != update ]; then
  if [ -f .kcache/kcache.tgz.part0 ] && [ ! -f runs/.kcache_restored ]; then
    python -m lease.kernel_cache unpack .kcache && mkdir -p runs && touch runs/.kcache_restored
    stamp "kernel cache"
  fi
  if [ "${KCACHE_OUT:-0}" = 1 ]; then
    trap 'python -m lease.kernel_cache pack "$OUT" --max-files $(( 8 - $(find "$OUT" -type f | wc -l) ))' EXIT
  fi
fi
case "$stage" in
probe)
  mkdir -p runs/probe
  nvidia-smi -L
  [ -f runs/probe/tests_done ] || { python -m pytest -q -x tests/sim/test_kernels.py -k cuda 2>&1 | tail -2; touch runs/probe/tests_done; }; stamp "kernel tests"
  python scripts/make_freefall_reference.py --check --device cuda:0 2>&1 | tee runs/probe/freefall_check.md
  stamp "free-fall check"
  for gap in 0.1 0.0; do
    python scripts/profile_kernels.py --device cuda:0 --worlds 4096 --steps 3 --gap $gap 2>&1 | quiet \
      | tee runs/probe/profile_gap$gap.txt | head -32
    stamp "profile gap $gap"
  done
  tar czf "$OUT/probe.tgz" runs/probe
  ;;
bench)
  mkdir -p runs/bench
  python -m warpfall.study.evaluation.bench --worlds 1024 4096 8192 --no-eager --steps 10 --ppo-iterations 2 --out runs/bench/results 2>&1 | quiet
  stamp "bench"
  python -m warpfall.study.evaluation.bench --worlds 4096 --no-eager --steps 10 --ppo-iterations 2 --contact-gap 0.1 --out runs/bench/gap0.1 2>&1 | quiet
  python -m warpfall.study.evaluation.bench --worlds 4096 --no-eager --steps 10 --ppo-iterations 0 --jacobian dense --out runs/bench/dense 2>&1 | quiet
  python -m warpfall.study.evaluation.bench --worlds 4096 --no-eager --steps 10 --ppo-iterations 0 --njmax 160 --nconmax 32 --out runs/bench/small_buffers 2>&1 | quiet
  stamp "variants"
  python -m warpfall.study.evaluation.bench --worlds 16384 49152 --no-eager --steps 4 --ppo-iterations 0 --out runs/bench/large 2>&1 | quiet
  stamp "large"
  tar czf "$OUT/bench.tgz" runs/bench
  ;;
speed_ab)
  # the collection's host syncs, before/after in one call: the PPO run, the 12 members and the three
  # baselines with torch.normal's checked sampler, then with sample_gaussian (docs/SPEED.md)
  B=(--worlds 4096 --no-eager --steps 20 --ppo-iterations 2 --members --baselines --graph-update --step-series --profile)
  timed python -m warpfall.study.evaluation.bench "${B[@]}" --checked-sampler --out runs/speed_ab/before 2>&1 | quiet
  stamp "before"
  timed python -m warpfall.study.evaluation.bench "${B[@]}" --out runs/speed_ab/after 2>&1 | quiet
  stamp "after"
  tar czf "$OUT/speed_ab.tgz" runs/speed_ab
  ;;
variants)
  # what the damage does not need, speed and accuracy on the same card (docs/SPEED.md)
  V=(--variant exclude_pairs=left_right --variant joint_friction=damping --variant cone=elliptic --variant "njmax=160;nconmax=32")
  timed python -m warpfall.study.evaluation.bench --worlds 4096 --no-eager --steps 20 --ppo-iterations 0 --step-series \
    "${V[@]}" --out runs/variants/bench 2>&1 | quiet
  stamp "variants: speed"
  timed python -m warpfall.study.evaluation.accuracy --device cuda:0 --episodes 1 --policy policies/single.pt \
    --policy-episodes 4 "${V[@]}" --out runs/variants/accuracy 2>&1 | quiet | tail -12
  stamp "variants: accuracy"
  tar czf "$OUT/variants.tgz" runs/variants
  ;;
update)
  # no bundle needed (no Warp): the captured update's CUDA test and the update alone per option
  PYTHONPATH="$PWD/tests:$PYTHONPATH" python -m pytest -q -p no:cacheprovider --noconftest \
    tests/ppo/test_graphed_update.py 2>&1 | tail -3; stamp "graph test"
  python scripts/time_update.py --out "$OUT/update.json"; stamp "update"
  python scripts/time_update.py --worlds 12288 --updates 3 --out "$OUT/update_12288.json"; stamp "update 12288"
  ;;
speed)
  # the captured update's before/after in one call: its CUDA test, then the 4096-world row
  # (PPO, 12 members, 3 baselines) with the default update (+ the members' torch profile) and with
  # --graph-update; each bench is cut at DEADLINE (it writes its files only at its end)
  python -m pytest -q -p no:cacheprovider tests/ppo/test_graphed_update.py 2>&1 | tail -3; stamp "graph test"
  b=(python -m warpfall.study.evaluation.bench --worlds 4096 --no-eager --steps 10 --ppo-iterations 2 --members --baselines)
  mkdir -p runs/speed
  timed "${b[@]}" --profile --out runs/speed/default 2>&1 | quiet | tail -2; stamp "bench default"
  timed "${b[@]}" --graph-update --out runs/speed/graph 2>&1 | quiet | tail -2; stamp "bench graph"
  tar czf "$OUT/speed.tgz" runs/speed
  ;;
members)
  timed python train.py --all-clusters --concurrent --iterations "$n" --save-interval 5 --run-dir runs/multi \
    --policy-out $P/multi 2>&1 | quiet | tail -8
  stamp "members concurrently, $n iterations each"
  [ "${SEQ:-1}" = 0 ] && exit 0
  timed python train.py --all-clusters --iterations 2 --run-dir runs/multi_sequential --policy-out runs/policies_sequential \
    --overwrite 2>&1 | quiet | grep -E "cluster|multi-policy" | tail -3
  stamp "members one by one, 2 iterations each"
  ;;
baselines)
  cmax=$(( (n * CURRICULUM_MAX + BASELINE_ITS / 2) / BASELINE_ITS ))  # round(n x 1200 / 5200)
  read -r LC SC MC < <(python -m lease.budget clusters large small medium)
  mkdir -p $P/table_iii runs/logs
  resume() { [ -f "$1/config.json" ] && echo "--resume $1" || echo "--run-dir $1"; }
  run() { name=$1; shift; timed python train.py "$@" --save-interval 10 >> runs/logs/$name.log 2>&1; echo "$name: rc $? at $(( $(date +%s) - t0 )) s"; }
  run single_cluster_info $(resume runs/single_cluster_info) --mode single-cluster-info --iterations "$n" --policy-out $P/single_cluster_info.pt
  run single $(resume runs/single) --mode single --iterations "$n" --policy-out $P/single.pt
  run curriculum $(resume runs/curriculum) --mode curriculum --iterations "$n" --curriculum-max-iterations "$cmax" --policy-out $P/curriculum.pt
  run t3_large $(resume runs/t3_large) --cluster "$LC" --k 4 --iterations "$m" --policy-out $P/table_iii/large.pt
  run t3_small $(resume runs/t3_small) --cluster "$SC" --k 52 --iterations "$m" --policy-out $P/table_iii/small.pt
  [ -f $P/multi/cluster_"$MC".pt ] && cp $P/multi/cluster_"$MC".pt $P/table_iii/medium.pt
  for f in runs/logs/*.log; do echo "== $f"; quiet < "$f" | grep -v "^PPO" | tail -3; done
  stamp "baselines and Table III members"
  ;;
motivating)
  mkdir -p $P/motivating runs/results
  mot=(python train.py --motivating --save-interval 10 --run-dir runs/motivating --policy-out $P/motivating)
  # SIGINT after T s: the runner ends the iteration and saves both runs; they are then ended there
  timeout -s INT -k 60 "${T:-100000}" "${mot[@]}" --iterations "$n" 2>&1 | quiet | grep -v "^PPO" | tail -4
  last=$(latest runs/motivating/single_j4)
  [ -n "$last" ] || { echo "motivating: no checkpoint in runs/motivating/single_j4 (raise T)"; exit 1; }
  [ "$last" -lt $(( n - 1 )) ] && "${mot[@]}" --iterations $(( last + 1 )) 2>&1 | quiet | tail -3
  stamp "single_j1 and single_j4 concurrently, $(( last + 1 )) of $n iterations each"
  tar czf "$OUT/motivating_train.tgz" $P/motivating runs/motivating/*/config.json runs/motivating/*/events.*
  for j in 1 4; do evaluate_iv_d $j $P/motivating/single_j$j.pt "$m"; done
  stamp "evaluated"
  tar czf "$OUT/motivating.tgz" $P/motivating runs/motivating/*/config.json runs/motivating/*/events.* runs/results/motivating
  ;;
learning)
  mkdir -p runs/results
  [ "${END_RULE:-1}" = 0 ] || [ -f runs/end_rule/end_rule.json ] || {
    python -m warpfall.study.evaluation.end_rule --out runs/end_rule 2>&1 | grep -v "^$"; stamp "end rule"; }
  variants=(${VARIANTS:-legacy default})
  timed python train.py --motivating --variants "${variants[@]}" --iterations "$n" --save-interval 10 \
    --run-dir runs/ablation --policy-out runs/policies/ablation 2>&1 | quiet | grep -v "^PPO" | tail -6
  stamp "ablation: ${variants[*]}, $n iterations"
  if [ "${EVAL:-0}" = 1 ]; then
    ids1=$(scenario1_poses)
    for j in 1 4; do
      methods=(); for v in "${variants[@]}"; do d=runs/ablation/$v/single_j$j; it=$(latest $d)
        [ -n "$it" ] && methods+=(--method "${v}_j$j=$d/model_$it.pt"); done
      if [ "$j" = 1 ]; then poses=(--poses $ids1 --episodes "$EPISODES"); else poses=(--episodes "$m"); fi
      python evaluate.py --all-poses "${methods[@]}" "${poses[@]}" --out runs/results/ablation_j$j --no-progress \
        2>&1 | grep -E "^\||error|warning|faulted"
    done
    stamp "evaluated"
  fi
  for v in "${variants[@]}"; do
    files=(); for d in runs/ablation/$v/single_j*; do it=$(latest $d); [ -n "$it" ] && files+=("$d/model_$it.pt"); done
    [ ${#files[@]} -gt 0 ] && tar czf "$OUT/ckpt_${v//+/_}.tgz" "${files[@]}"
  done
  tar czf "$OUT/ablation.tgz" $(ls -d runs/end_rule 2>/dev/null) runs/ablation/*/*/config.json runs/ablation/*/*/events.* \
    $(ls -d runs/results/ablation_j* runs/policies/ablation 2>/dev/null)
  ls -la "$OUT"
  ;;
promote)
  # §IV-D's policies from the learning ablation: the latest checkpoint of each
  # runs/ablation/${VARIANT:-default}/single_j<N> becomes $P/motivating/single_j<N>.pt, evaluated as
  # `motivating` does (j1 on its 5 poses x 20, j4 on 625 x E)
  mkdir -p $P/motivating runs/results
  v=${VARIANT:-default}
  for j in 1 4; do
    d=runs/ablation/$v/single_j$j; it=$(latest $d)
    [ -n "$it" ] || { echo "promote: no checkpoint in $d"; exit 1; }
    python -m warpfall.study.training.rundir "$d/model_$it.pt" "$P/motivating/single_j$j.pt" || exit 1
    if [ "$j" = 1 ]; then e=$EPISODES; else e=$(given_or "$n" 10); fi
    evaluate_iv_d $j $P/motivating/single_j$j.pt "$e"
    stamp "single_j$j at iteration $it evaluated"
  done
  tar czf "$OUT/motivating.tgz" $P/motivating runs/results/motivating
  ;;
randomized)
  timed python train.py --motivating --motivating-joints 4 --randomize robust --seed 1 --iterations "$n" \
    --save-interval 10 --run-dir runs/randomized --policy-out $P/randomized 2>&1 | quiet | grep -v "^PPO" | tail -6
  d=runs/randomized/single_j4; it=$(latest $d)
  [ -n "$it" ] || { echo "randomized: no checkpoint in $d"; exit 1; }
  python -m warpfall.study.training.rundir "$d/model_$it.pt" "$P/randomized/single_j4.pt" || exit 1
  stamp "randomized single_j4 at iteration $it"
  tar czf "$OUT/randomized.tgz" $P/randomized $d/config.json $d/events.* "$d/model_$it.pt"
  ;;
robustness|asymmetric)
  # the committed methods of Table IV, then §IV-D's four-joint policy and its randomised twin
  mapfile -t specs < <(paper_methods)
  # the randomised one as this machine trained it (`randomized`), else as committed
  randomized=$P/randomized/single_j4.pt; [ -e "$randomized" ] || randomized=policies/randomized/single_j4.pt
  specs+=("Single policy, 4 joints (§IV-D)=policies/motivating/single_j4.pt" \
    "Single policy, 4 joints, randomised=$randomized")
  methods=(); for spec in "${specs[@]}"; do [ -e "${spec#*=}" ] && methods+=(--method "$spec"); done
  mkdir -p runs/results
  if [ "$stage" = robustness ]; then
    again=(); [ -f runs/robustness/robustness.json ] && again=(--continue)
    timed python -m warpfall.study.evaluation.robustness "${methods[@]}" --episodes "$(given_or "$n" 4)" --out runs/robustness \
      "${again[@]}" --no-progress 2>&1 | grep -v "^$" | grep -v "^|" ; stamp "robustness"
    tar czf "$OUT/robustness.tgz" runs/robustness
  else
    timed python evaluate.py --asymmetric "${methods[@]}" --episodes "$(given_or "$n" "$EPISODES")" --out runs/results/asymmetric \
      --no-progress 2>&1 | grep -E "^\||error|warning|faulted"; stamp "asymmetric"
    tar czf "$OUT/asymmetric.tgz" runs/results/asymmetric
  fi
  ;;
oracle | oracle_wrist)
  objective=mcf; [ "$stage" = oracle_wrist ] && objective=mcf_wrist
  python -m warpfall.study.evaluation.oracle --objective "$objective" --out "runs/$stage" --generations "${GEN:-10}" \
    2>&1 | grep -v "^$"
  stamp "$stage"
  tar czf "$OUT/$stage.tgz" "runs/$stage"
  ;;
pack)
  tar czf "$OUT/train.tgz" $P runs/*/config.json runs/*/events.* runs/multi/*/config.json runs/multi/*/events.* \
    runs/multi_sequential/*/config.json runs/multi_sequential/*/events.* runs/curriculum/curriculum.json runs/logs
  ls -la "$OUT"
  ;;
freefall)
  e=$(given_or "$n" "$EPISODES")
  mkdir -p runs/freefall
  python -m warpfall.study.clustering.freefall --episodes "$e" --csv runs/freefall/freefall.csv 2>&1 | quiet | tail -4
  stamp "free-fall study, $e episodes per pose"
  python -m warpfall.study.clustering.freefall --cluster --csv runs/freefall/freefall.csv --out runs/freefall/clusters.json 2>&1 | tail -4
  stamp "clustering"
  tar czf "$OUT/freefall.tgz" runs/freefall
  if [ "${INSTALL:-0}" = 1 ]; then
    cp runs/freefall/freefall.csv runs/freefall/freefall.meta.json runs/freefall/clusters.json results/
  fi
  ;;
evaluate)
  evaluate_all "$n" "${EVAL_POLICIES:-policies}"  # the committed policies: the study's, once unpacked here
  ;;
regime)
  # the `study` stage of plan regime:NAME at FRACTION (default 0.25), Table IV (E episodes per pose)
  # in the call that ends it: resumable across leases through the store (docs/REGIMES.md)
  PLAN="regime:$3" FRACTION="${FRACTION:-0.25}" EVALUATE="${4:-$EPISODES}" exec bash "$0" "$1" study
  ;;
curves)
  timed python -m warpfall.study.evaluation.curves --episodes "$(given_or "$n" 4)" \
    --final-episodes "$(given_or "$m" "$EPISODES")" --out runs/curves --no-progress 2>&1 | quiet
  stamp "curves"
  tar czf "$OUT/curves.tgz" runs/curves
  ;;
restore)
  python -m lease.budget restore --plan "${PLAN:-study}"
  ;;
save)
  python -m lease.budget save --fraction "${FRACTION:-1}" --plan "${PLAN:-study}" --out "$OUT"
  ;;
study)
  f=${FRACTION:-1}; plan=${PLAN:-study}
  mkdir -p runs/logs
  python -m lease.budget restore --plan "$plan" || exit 1
  stamp "restored"
  if [ "${plan%%:*}" = regime ]; then  # its free-fall study and clustering first, where not committed
    rname=${plan#regime:}; R=results/regimes/$rname
    if [ ! -f "$R/clusters.json" ]; then
      [ -f "$R/freefall.csv" ] || timed python -m warpfall.study.freefall --regime "$rname" \
        --episodes "$EPISODES" 2>&1 | quiet | tail -4
      [ -f "$R/freefall.csv" ] && timed python -m warpfall.study.freefall --regime "$rname" --cluster 2>&1 | tail -4
      [ -d "$R" ] && tar czf "$OUT/regime_${rname}_freefall.tgz" "$R"  # to commit here
      [ -f "$R/clusters.json" ] || { echo "study: no $R/clusters.json yet (cut at DEADLINE?): call again"; exit 1; }
      stamp "regime $rname: free fall and clustering"
    fi
  fi
  # TRAIN_FLAGS go into every command (a DAgger student's without --graph-update, which it refuses)
  python -m lease.budget commands --fraction "$f" --plan "$plan" --train-flags="${TRAIN_FLAGS---graph-update}" \
    > runs/study_units.txt || exit 1
  while read -r unit cmd; do
    [ "$(left)" -ge 120 ] || { echo "deadline: $unit and the rest wait for the next call"; break; }
    # a DAgger student resumes without its training buffer (too large for the store), so it starts
    # only where it can finish: 60 s + DISTILL_S_PER_IT (default 1.5, an unmeasured guess) per iteration
    if [[ "$cmd" == *" --distill "* ]]; then
      its=$(sed -n 's/.*--iterations \([0-9]*\).*/\1/p' <<< "$cmd")
      need=$(python -c "print(int(60 + ${DISTILL_S_PER_IT:-1.5} * ${its:-0}))")
      [ "$(left)" -ge "$need" ] || { echo "deadline: $unit needs ~$need s to finish in one call, $(left) s left: the next call"; break; }
    fi
    eval "timed $cmd" < /dev/null 2>&1 | quiet >> "runs/logs/$unit.log"; rc=$?
    echo "$unit: rc $rc at $(( $(date +%s) - t0 )) s"; grep -v "^PPO" "runs/logs/$unit.log" | tail -2
    [ "$rc" = 0 ] || break  # stopped at DEADLINE (130) or failed: the next call continues it
  done < runs/study_units.txt
  python -m lease.budget save --fraction "$f" --plan "$plan" --out "$OUT"
  stamp "saved"
  # EVALUATE=<E>: once every run is done, the evaluation in the same call when it still fits before
  # DEADLINE; the committed policies/ (carried: `slim study-evaluate`) with this machine's new ones
  if [ "${EVALUATE:-0}" -gt 0 ]; then
    python -m lease.budget commands --fraction "$f" --plan "$plan" > runs/study_units_left.txt || exit 1
    pre=$(python -m lease.budget prefix --plan "$plan") || exit 1
    if [ -s runs/study_units_left.txt ]; then
      echo "evaluate: the study is not done yet ($(cut -d' ' -f1 runs/study_units_left.txt | paste -sd' '))"
    elif [ -n "$pre" ]; then  # an extra plan: its Table IV, on its policies here and on this machine
      rm -rf runs/merged/policies && mkdir -p "runs/merged/policies/$pre" "runs/results/$pre"
      [ -d "policies/$pre" ] && cp -r "policies/$pre." "runs/merged/policies/$pre"
      [ -d "$P/$pre" ] && cp -r "$P/$pre." "runs/merged/policies/$pre"
      missing=$(python -m lease.budget table-iv --plan "$plan" --files | while read -r file; do
        [ -f "runs/merged/policies/$file" ] || echo "$file"; done)
      if [ -n "$missing" ]; then
        echo "evaluate: policies/$pre not in the tree (no $(echo $missing)): slim study-evaluate:$plan, not study:$plan"
      elif [ "$(left)" -lt "${EVAL_NEEDS:-240}" ]; then
        echo "evaluate: $(left) s left before DEADLINE, under EVAL_NEEDS=${EVAL_NEEDS:-240}: the next call"
      else
        eval "$(python -m lease.budget table-iv --plan "$plan" --episodes "$EVALUATE" \
          --policies runs/merged/policies --out "runs/results/${pre%/}")" 2>&1 | quiet | tail -12
        stamp "table iv of $plan"
        name=${pre%/}; tar czf "$OUT/results_${name//\//_}.tgz" "runs/results/$pre"
      fi
    elif [ ! -d policies/multi ]; then
      echo "evaluate: no committed policies/ in the tree: slim study-evaluate, not study"
    elif [ "$(left)" -lt "${EVAL_NEEDS:-240}" ]; then
      echo "evaluate: $(left) s left before DEADLINE, under EVAL_NEEDS=${EVAL_NEEDS:-240}: the next call"
    else
      # a folder named policies: the report maps each evaluated file to policies/<the rest>
      rm -rf runs/merged/policies && mkdir -p runs/merged/policies
      cp -r policies/. runs/merged/policies/ && cp -r $P/. runs/merged/policies/  # this machine's win
      evaluate_all "$EVALUATE" runs/merged/policies
    fi
  fi
  ls -la "$OUT"
  ;;
esac
