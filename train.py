"""Train the paper's arm policies with PPO (§IV): the multi-policy method and its three baselines.

    python train.py --cluster 3                      # one member of the k=12 clustering, 300 its
    python train.py --all-clusters                   # every member in turn (re-run to continue)
    python train.py --all-clusters --concurrent      # all members at once: one sim of 12 x 4096 worlds
    python train.py --mode single                    # one policy, random poses, 5200 its
    python train.py --mode single-cluster-info       # ... with the cluster id in the observation
    python train.py --mode curriculum                # scenarios 1..4, 5200 its
    python train.py --mode single --randomized-joints 1 --iterations 500   # §IV-D: one joint random
    python train.py --motivating                     # §IV-D: 1 and 4 random joints, 500 its, together
    python train.py --baselines                      # the three baselines at once, each as alone
    python train.py --mode single --max-learning-rate 1e-3   # cap the adaptive KL schedule's lr
    python train.py --mode single --variant legacy   # the learning settings before the fixes
    python train.py --motivating --variants legacy default --run-dir runs/ablation   # side by side
    python train.py --mode single --randomize robust # perturbations drawn per episode
    python train.py --distill policies/multi         # one student imitates the members (DAgger)
    python train.py --finetune runs/student          # ... then PPO fine-tunes it (runs/student_ft)
    python train.py --resume runs/single             # continue a run with its stored config
    python train.py --mode single --snapshots 0.25,0.5,0.75  # keep the policy at 25/50/75 % too
    python train.py --mode single --regime coupled_ball   # in a regime: runs/regimes/coupled_ball/single

Several GPUs of one node (torchrun, one process per GPU; warpfall/distributed.py):

    torchrun --nproc-per-node 8 train.py --all-clusters      # members split over the ranks
    torchrun --nproc-per-node 8 train.py --mode single       # data-parallel: 8 x num_envs worlds

Runs go to runs/<name> (config.json, model_<it>.pt, TensorBoard events, policy.pt/.onnx), with the
policy file runs/<name>/policy_file.pt (a set: runs/<name>/policies/). The committed policies/, where
evaluate.py looks (multi/cluster_<K> plus multi/manifest.json, single_cluster_info, single,
curriculum), are replaced only by an explicit --policy-out policies/<name>.pt (a folder for a set),
or evaluated beside them with `evaluate.py --method NAME=runs/<name>/policy_file.pt`. The clustering
comes from results/clusters.json (`python -m warpfall.study.clustering.freefall`, then
`python -m warpfall.study.clustering.freefall --cluster`). Without CUDA the default is a small CPU
run (16 envs). Details: warpfall/study/training/.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from warpfall import paper
from warpfall.study import training
from warpfall.study.regimes import REGIMES
from warpfall.study.training.args import TrainError, TrainingInterrupted, check_cli
from warpfall.study.training.randomize import PRESETS
from warpfall.study.training.snapshots import STUDY_FRACTIONS, parse_fractions
from warpfall.study.training.variants import VARIANTS


def main(argv: list[str] | None = None) -> int:
    """Parse -> build the config -> train. Mistakes exit with code 2 and a message, Ctrl-C with 130.

    Ctrl-C is matched first and by names already loaded: the user errors live in modules that
    load torch and Warp, and naming them while an interrupted import is half done would fail.
    """
    given = vars(build_parser().parse_args(argv))
    main_rank = os.environ.get("RANK", "0") == "0"  # torchrun: every rank raises it, rank 0 tells
    try:
        check_cli(given)  # the flags' own checks, before torch and the simulator load
        args = training.args_from_cli(given)
        training.train(args)
    except TrainingInterrupted as exc:
        if main_rank:
            print(f"interrupted: continue with {exc.resume}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        if main_rank:
            print(
                "interrupted before the first checkpoint: nothing to resume; run the same command "
                "again to start afresh",
                file=sys.stderr,
            )
        return 130
    except TrainError as exc:  # a name loaded already: the flags' checks raise it before the modules
        if main_rank:
            print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if not isinstance(exc, training.USER_ERRORS):
            raise
        if main_rank:
            print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


def snapshot_fractions(text: str) -> tuple[float, ...]:
    """``--snapshots``' value: comma-separated fractions in (0, 1); argparse's error otherwise."""
    try:
        return parse_fractions(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--snapshots: ")) from None


def build_parser() -> argparse.ArgumentParser:
    """Flags left out are absent from the namespace, so that --resume can tell what was given."""
    d = training.TrainArgs()
    ap = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        argument_default=argparse.SUPPRESS,
    )
    method = ap.add_argument_group("method: what to train (one of these seven), and its settings")
    budget = ap.add_argument_group("budget")
    env = ap.add_argument_group("environment")
    out = ap.add_argument_group("output: run directory and policy file")
    speed = ap.add_argument_group("speed")
    one = method.add_mutually_exclusive_group()
    one.add_argument("--cluster", type=int, metavar="K", help="train the policy of cluster K")
    one.add_argument("--all-clusters", action="store_true", help="train every cluster's policy")
    one.add_argument("--mode", choices=training.MODES[1:], help="a baseline method")
    one.add_argument(
        "--motivating",
        action="store_true",
        help="§IV-D's experiment: the single policy "
        "with 1 and with 4 randomised joints (single_j1, single_j4), "
        f"{paper.MOTIVATING_ITERATIONS} iterations each, in one simulation of "
        "2 x num_envs worlds (runs/motivating, policies/motivating)",
    )
    one.add_argument(
        "--baselines",
        action="store_true",
        help="the three baselines (single-cluster-info, single, curriculum) in one simulation of "
        "3 x num_envs worlds, each exactly as when trained alone (runs/<name>; "
        "--policy-out FOLDER puts FOLDER/<name>.pt)",
    )
    one.add_argument(
        "--distill",
        type=Path,
        metavar="FOLDER",
        help="distil the multi-policy FOLDER (e.g. policies/multi) into one student with the paper's "
        "network, DAgger on the single policy's scenario, each world labelled by its start pose's "
        f"cluster member, {training.DISTILL_ITERATIONS} iterations (runs/student; "
        "warpfall/study/training/distill.py)",
    )
    one.add_argument(
        "--finetune",
        type=Path,
        metavar="RUN_DIR",
        help="fine-tune the student of the finished --distill run RUN_DIR (e.g. runs/student) with "
        "PPO on its scenario, env and seed: actor, critic and normaliser from its last checkpoint, "
        f"a fresh optimiser, {training.FINETUNE_ITERATIONS} iterations (runs/student_ft; "
        "warpfall/study/training/finetune.py)",
    )
    speed.add_argument(
        "--concurrent",
        action="store_true",
        help="with --all-clusters: train every member at "
        "once in one simulation of k x num_envs worlds (warpfall/ppo/concurrent.py)",
    )
    method.add_argument(
        "--beta-iterations",
        type=int,
        metavar="N",
        help=f"with --distill: the teacher's share of the actions falls from 1 to 0 over the first N "
        f"iterations (DAgger's beta; default {d.beta_iterations}, 0: the student acts from the start)",
    )
    method.add_argument(
        "--finetune-noise-std",
        type=float,
        metavar="SIGMA",
        help=f"with --finetune: the action noise σ PPO starts from (default {training.FINETUNE_NOISE_STD:g}: "
        "about the σ the members end their 300 iterations with; the student's own σ is the initial "
        "1.0, never trained by the DAgger regression)",
    )
    method.add_argument(
        "--k", type=int, help=f"clustering size (default: the clustering's medium size, {paper.K})"
    )
    budget.add_argument(
        "--iterations",
        type=int,
        help="PPO iterations (default: "
        f"{paper.MEMBER_ITERATIONS} per cluster, {paper.BASELINE_ITERATIONS} for a "
        f"baseline, {training.FINETUNE_ITERATIONS} for --finetune); with --resume, the new total",
    )
    env.add_argument(
        "--num-envs",
        type=int,
        help=f"parallel worlds (default {paper.WORLD_COUNT}; {training.CPU_NUM_ENVS} without CUDA)",
    )
    env.add_argument(
        "--mini-batch-size",
        type=int,
        help="PPO mini-batch in samples, a divisor of "
        "num_envs * 24 (default 16384 where it divides that, else a quarter of it: "
        f"{training.CPU_MINI_BATCH} for the CPU's {training.CPU_NUM_ENVS} envs)",
    )
    env.add_argument("--device", help="cuda:N or cpu (default: cuda:0 if present)")
    env.add_argument(
        "--seed",
        type=int,
        help=f"seed (default {d.seed}; --all-clusters: seed + K; --finetune: the student's)",
    )
    out.add_argument("--run-dir", type=Path, help="run directory (default runs/<method>)")
    out.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue RUN_DIR with its stored config")
    out.add_argument("--overwrite", action="store_true", help="replace the run in the run directory")
    method.add_argument("--clustering", type=Path, help="clustering file (default results/clusters.json)")
    method.add_argument(
        "--curriculum-threshold",
        type=float,
        metavar="N2",
        help="curriculum: next scenario "
        f"when the mean r_eb <= this [N^2] (default {training.CURRICULUM_THRESHOLD:.3g})",
    )
    method.add_argument(
        "--randomized-joints",
        type=int,
        metavar="N",
        help="--mode single: randomise only the "
        "first N of the 4 pose joints, the rest at 0 (default 4; §IV-D's experiment: 1)",
    )
    budget.add_argument(
        "--curriculum-max-iterations",
        type=int,
        help=f"curriculum: iterations per scenario at most (default {paper.CURRICULUM_MAX_ITERATIONS})",
    )
    method.add_argument(
        "--max-learning-rate",
        type=float,
        metavar="LR",
        help="cap of the adaptive KL schedule's "
        f"Adam learning rate (default {d.max_learning_rate:g}, rsl_rl's; at least the initial "
        "1e-3)",
    )
    env.add_argument(
        "--randomize",
        metavar="SPEC",
        help="draw perturbations per episode (warpfall/study/training/randomize.py): a preset "
        f"({', '.join(PRESETS)}) or name=value / name=low:high, comma-separated, e.g. "
        "mass_scale=0.9:1.1,friction=0.5:1.5,action_latency=0:1 (stored in the run's config)",
    )
    env.add_argument(
        "--regime",
        metavar="NAME",
        help="train in a regime of the clustering study (warpfall/study/regimes.py: "
        f"{', '.join(REGIMES)}): its fixed EnvConfig overrides, stored in the run's config; default "
        "run dir runs/regimes/NAME/<method>, clustering results/regimes/NAME/clusters.json; "
        "not with --randomize",
    )
    method.add_argument(
        "--variant",
        choices=list(VARIANTS),
        help="learning settings (warpfall/study/training/variants.py; "
        f"default {d.variant!r}: today's defaults; 'legacy': before the learning fixes)",
    )
    method.add_argument(
        "--variants",
        nargs="+",
        choices=list(VARIANTS),
        metavar="VARIANT",
        help="with --motivating: train these variants side by side (the learning ablation), "
        "in RUN_DIR/<variant>/single_j<N>",
    )
    method.add_argument(
        "--motivating-joints",
        nargs="+",
        type=int,
        choices=list(training.MOTIVATING_JOINTS),
        metavar="N",
        help="with --motivating: only these settings of the randomised joints "
        f"(default {' '.join(map(str, training.MOTIVATING_JOINTS))})",
    )
    speed.add_argument(
        "--graph-update",
        action=argparse.BooleanOptionalAction,
        help="each PPO mini-batch step as the replay of one captured CUDA graph (RunnerConfig."
        "graph_update; the same update up to float rounding; may change on --resume)",
    )
    out.add_argument(
        "--save-interval",
        type=int,
        metavar="N",
        help=f"checkpoint every N iterations (default {d.save_interval})",
    )
    out.add_argument(
        "--snapshots",
        type=snapshot_fractions,
        metavar="Q1,Q2,...",
        help="also keep the policy at these fractions of --iterations as RUN_DIR/policy_<it>.pt "
        "(it: the iteration of its checkpoint, round(q x iterations) - 1), e.g. "
        f"{','.join(f'{q:g}' for q in STUDY_FRACTIONS)}; stored with the run, may change on --resume",
    )
    out.add_argument(
        "--policy-out",
        type=Path,
        help="policy file (default RUN_DIR/policy_file.pt; a "
        "committed policies/<method>.pt is replaced only when named here); a folder with "
        "--all-clusters and --motivating (default RUN_DIR/policies)",
    )
    return ap


if __name__ == "__main__":
    sys.exit(main())
