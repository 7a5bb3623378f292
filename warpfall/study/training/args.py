"""What to train: :class:`TrainArgs`, its defaults and checks, and the errors a user can cause."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from warpfall import paper, paths
from warpfall.paper import CURRICULUM_MAX_ITERATIONS, MEMBER_ITERATIONS, MOTIVATING_JOINTS
from warpfall.ppo.config import PPOConfig
from warpfall.study.training.randomize import parse_randomize, randomize_suffix
from warpfall.study.training.snapshots import check_fractions
from warpfall.study.training.variants import DEFAULT as DEFAULT_VARIANT
from warpfall.study.training.variants import check_variant

MODES = tuple(m.mode for m in paper.METHODS)  # cluster, single-cluster-info, single, curriculum
BASELINE_MODES = MODES[1:]  # --baselines: the three trained together
CURRICULUM_THRESHOLD = 3.0e6  # [N^2]: see Curriculum
DISTILL_ITERATIONS = MEMBER_ITERATIONS  # --distill: DAgger iterations, a member's budget
# --finetune: PPO iterations from the student, a member's budget (the student starts near the members)
FINETUNE_ITERATIONS = MEMBER_ITERATIONS
# --finetune: the action noise σ PPO starts from. The members trained for the full 300 iterations end
# at σ ≈ 0.52-0.53 (results/training_runs/members_300, Policy/mean_std; the committed 75-iteration
# policies/multi at 0.83-0.87). The student's own σ is the untouched initial 1.0 (the DAgger regression
# trains only the mean and the critic), which would swamp the distilled mean with noise.
FINETUNE_NOISE_STD = 0.5
# --finetune: flags whose values come from the student's config.json (its scenario, env and learning)
FROM_STUDENT = (
    "k",
    "randomize",
    "regime",
    "variant",
    "clustering",
    "beta_iterations",
    "curriculum_threshold",
    "curriculum_max_iterations",
    "motivating_joints",
)
CPU_NUM_ENVS = 16  # default on a machine without CUDA (a smoke-sized run)
CPU_MINI_BATCH = 96  # 16 envs * 24 steps / 4 mini-batches
DEFAULT_CLUSTERING = paths.RESULTS / "clusters.json"
RUNS = paths.RUNS
POLICIES = paths.POLICIES
CONFIG_FILE = "config.json"
CURRICULUM_FILE = "curriculum.json"
POLICY_FILE = "policy_file.pt"

# TrainArgs fields a resumed run may change; every other field must match the stored config.
RESUMABLE = ("iterations", "device", "save_interval", "policy_out", "graph_update", "snapshots")
_NOT_CONFIG = (
    "run_dir",
    "resume",
    "overwrite",
    "all_clusters",
    "concurrent",
    "motivating",
    "baselines",
    "variants",
    "motivating_joints",
)


class TrainError(Exception):
    """A mistake in the arguments or the run directory; the message says how to fix it."""


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C ended a training at a checkpoint; ``resume`` is the command that continues it."""

    def __init__(self, resume: str) -> None:
        super().__init__(resume)
        self.resume = resume


def log(message: str, every_rank: bool = False) -> None:
    """Print ``train: message``; under torchrun only rank 0 prints, unless ``every_rank``."""
    rank, world_size = os.environ.get("RANK", "0"), os.environ.get("WORLD_SIZE", "1")
    if world_size in ("", "1"):
        tqdm.write(f"train: {message}")
    elif every_rank or rank == "0":
        tqdm.write(f"train[rank {rank}]: {message}")


# ---------------------------------------------------------------------------- arguments


@dataclass
class TrainArgs:
    """What to train. ``None`` fields get their defaults in :func:`resolve_args`:

    ``k``: the clustering's "medium" size (12); ``iterations``: 300 for a cluster member, 5200 for
    the baselines; ``num_envs``: 4096 (16 on a machine without CUDA, with a 96-sample mini-batch);
    ``mini_batch_size``: Table I's 16384; ``device``: ``cuda:0`` if present, else ``cpu``;
    ``run_dir``: ``runs/<method>``; ``policy_out``: see the module docstring. ``seed`` ``None``
    (a ``--finetune`` whose ``--seed`` is not given): the student's.
    ``curriculum_threshold`` [N^2] and ``curriculum_max_iterations`` only matter in curriculum mode.
    """

    mode: str = "single"
    cluster: int | None = None
    all_clusters: bool = False
    k: int | None = None
    iterations: int | None = None
    num_envs: int | None = None
    mini_batch_size: int | None = None
    device: str | None = None
    seed: int | None = 1
    run_dir: Path | None = None
    resume: bool = False
    overwrite: bool = False
    clustering: Path = DEFAULT_CLUSTERING
    curriculum_threshold: float = CURRICULUM_THRESHOLD
    curriculum_max_iterations: int = CURRICULUM_MAX_ITERATIONS
    save_interval: int = 50
    policy_out: Path | None = None
    concurrent: bool = False  # --all-clusters: all members in one simulation (warpfall.ppo.concurrent)
    randomized_joints: int = 4  # single: the first N of the 4 pose joints drawn at random (§IV-D)
    motivating: bool = False  # §IV-D's experiment: single_j1 and single_j4 in one simulation
    baselines: bool = False  # the three baselines in one simulation, each as alone (training.together)
    motivating_joints: tuple[int, ...] = MOTIVATING_JOINTS  # --motivating: its settings of N
    variant: str = DEFAULT_VARIANT  # learning settings (warpfall/study/training/variants.py)
    variants: tuple[str, ...] | None = None  # --motivating: train each of these variants side by side
    max_learning_rate: float = PPOConfig.max_learning_rate  # cap of the adaptive KL schedule
    # perturbations drawn per episode (warpfall/study/training/randomize.py): a preset name or a knob list
    randomize: str | None = None
    # RunnerConfig.graph_update: the PPO update as CUDA graph replays (float rounding only)
    graph_update: bool = False
    # --distill: the multi-policy folder whose members a student imitates (training.distill)
    distill: Path | None = None
    beta_iterations: int = 10  # --distill: DAgger's teacher share falls from 1 to 0 over these
    # fractions of `iterations` whose policy is kept as <run_dir>/policy_<it>.pt (training.snapshots)
    snapshots: tuple[float, ...] = ()
    # --finetune: a finished --distill run whose student PPO continues (training.finetune)
    finetune: Path | None = None
    finetune_noise_std: float | None = None  # --finetune: σ at the start (None: FINETUNE_NOISE_STD)
    # a regime of the clustering study (warpfall/study/regimes.py): fixed EnvConfig overrides, runs
    # under runs/regimes/<regime>/, the clustering results/regimes/<regime>/clusters.json
    regime: str | None = None

    def __post_init__(self) -> None:
        for name in ("run_dir", "clustering", "policy_out", "distill", "finetune"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, Path(value))
        self.motivating_joints = tuple(int(j) for j in self.motivating_joints)
        if self.variants is not None:
            self.variants = tuple(self.variants)
        self.snapshots = tuple(self.snapshots)

    def to_json(self) -> dict[str, Any]:
        return jsonable(dataclasses.asdict(self))

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> TrainArgs:
        known = {f.name for f in dataclasses.fields(cls)}
        return cls(**{key: value for key, value in data.items() if key in known})


def uses_clustering(mode: str) -> bool:
    return mode in ("cluster", "single-cluster-info")


def method_name(args: TrainArgs) -> str:
    """``single``, ``curriculum``, ``single_cluster_info``, ``multi`` or ``multi/cluster_3``.

    These are the names ``evaluate.py`` looks for under ``policies/``; with another ``k`` than the
    paper's 12, ``_k<k>`` is appended (``multi_k4/cluster_3``), so that runs do not collide.
    """
    suffix = "" if args.k in (None, paper.K) else f"_k{args.k}"
    suffix += randomize_suffix(args.randomize)
    if args.distill is not None:
        return f"student{suffix}{variant_suffix(args.variant)}"
    if args.finetune is not None:  # k, randomize and variant are the student's
        return f"student{suffix}{variant_suffix(args.variant)}_ft"
    if args.mode == "cluster":
        return f"multi{suffix}{variant_suffix(args.variant)}" + (
            "" if args.cluster is None else f"/cluster_{args.cluster}"
        )
    if args.mode == "single-cluster-info":
        return f"single_cluster_info{suffix}" + variant_suffix(args.variant)
    if args.mode == "single" and args.randomized_joints != 4:
        return f"single_j{args.randomized_joints}{randomize_suffix(args.randomize)}" + variant_suffix(
            args.variant
        )
    return args.mode + randomize_suffix(args.randomize) + variant_suffix(args.variant)


def default_run_dir(args: TrainArgs) -> Path:
    """``runs/<method>``, or ``runs/regimes/<regime>/<method>`` for a run in a regime."""
    if args.regime is None:
        return RUNS / method_name(args)
    from warpfall.study.regimes import runs_dir

    return runs_dir(args.regime) / method_name(args)


def check_regime_args(args: TrainArgs) -> None:
    """``--regime``: a known name, and not with ``--randomize`` (a regime is one fixed condition)."""
    if args.regime is None:
        return
    from warpfall.study.regimes import check_regime

    try:
        check_regime(args.regime)
    except ValueError as exc:
        raise TrainError(str(exc)) from None
    if args.randomize is not None:
        raise TrainError(
            f"--regime {args.regime} with --randomize {args.randomize}: a regime trains and evaluates "
            "under one fixed condition, which per-episode draws would blur (and they may set the same "
            "knob); drop one of them (a randomised policy is tested in a regime by evaluate.py --regime)"
        )


def variant_suffix(variant: str) -> str:
    """``""`` for the default learning variant, else ``_<variant>`` (run and policy names)."""
    return "" if variant == DEFAULT_VARIANT else f"_{variant}"


def check_args(args: TrainArgs) -> None:
    """Checks that need neither the clustering nor the device."""
    if args.mode not in MODES:
        raise TrainError(f"unknown mode {args.mode!r}; accepted: {', '.join(MODES)}")
    check_finetune_args(args)
    check_regime_args(args)
    if args.mode == "cluster" and (args.cluster is None) == (not args.all_clusters):
        raise TrainError("the multi-policy method needs exactly one of --cluster K and --all-clusters")
    if args.mode != "cluster" and (args.cluster is not None or args.all_clusters):
        raise TrainError(f"--cluster / --all-clusters select the multi-policy method, not --mode {args.mode}")
    if not 1 <= args.randomized_joints <= 4:
        raise TrainError(
            f"--randomized-joints must be 1..4 (of the 4 pose joints), got {args.randomized_joints}"
        )
    if args.randomized_joints != 4 and args.mode != "single":
        raise TrainError(
            f"--randomized-joints {args.randomized_joints} sets the scenario of --mode single, "
            f"not of --mode {args.mode}"
        )
    for name in (args.variant, *(args.variants or ())):
        try:
            check_variant(name)
        except ValueError as exc:
            raise TrainError(f"--variant: {exc}") from None
    try:
        parse_randomize(args.randomize)
    except ValueError as exc:
        raise TrainError(str(exc)) from None
    if args.variants is not None and not args.motivating:
        raise TrainError(
            "--variants trains several learning variants side by side in --motivating; "
            "for one run give --variant NAME"
        )
    if not args.motivating_joints or not set(args.motivating_joints) <= set(MOTIVATING_JOINTS):
        raise TrainError(
            f"--motivating-joints takes some of {MOTIVATING_JOINTS}, got {args.motivating_joints}"
        )
    if args.motivating and (
        args.mode != "single" or args.randomized_joints != 4 or args.resume or args.concurrent
    ):
        raise TrainError(
            "--motivating trains the single policy with 1 and with 4 randomised joints, "
            "concurrently, and resumes by itself: drop --mode, --randomized-joints, "
            "--concurrent and --resume"
        )
    if args.baselines and (
        args.mode != "single"
        or args.randomized_joints != 4
        or args.resume
        or args.concurrent
        or args.motivating
    ):
        raise TrainError(
            "--baselines trains single-cluster-info, single and curriculum together and resumes by "
            "itself: drop --mode, --randomized-joints, --concurrent, --motivating and --resume"
        )
    if args.distill is not None and (
        args.mode != "single"
        or args.randomized_joints != 4
        or args.motivating
        or args.baselines
        or args.concurrent
    ):
        raise TrainError(
            "--distill trains one student on the single policy's scenario (every joint random): "
            "drop --mode, --randomized-joints, --motivating, --baselines and --concurrent"
        )
    if args.distill is not None and args.graph_update:
        raise TrainError("--graph-update captures PPO's update; --distill has none: drop it")
    try:
        check_fractions(args.snapshots)
    except ValueError as exc:
        raise TrainError(str(exc)) from None
    if args.snapshots and args.distill is not None:
        raise TrainError(
            "--snapshots keeps PPO checkpoints' policies; --distill's student has none: drop --snapshots"
        )
    if args.beta_iterations < 0:
        raise TrainError(f"--beta-iterations must be 0 or more, got {args.beta_iterations}")
    if args.concurrent and not args.all_clusters:
        raise TrainError(
            "--concurrent trains the members of --all-clusters together; add --all-clusters "
            "(the three baselines train together with --baselines, §IV-D's two runs with --motivating)"
        )
    if args.all_clusters and args.resume:
        raise TrainError("--all-clusters resumes unfinished members by itself; run it again without --resume")
    if not (math.isfinite(args.curriculum_threshold) and args.curriculum_threshold > 0):
        raise TrainError(
            f"--curriculum-threshold must be a positive finite mean r_eb in N^2, got "
            f"{args.curriculum_threshold:g} (default {CURRICULUM_THRESHOLD:.3g})"
        )
    initial_lr = PPOConfig().learning_rate
    if not initial_lr <= args.max_learning_rate < math.inf:
        raise TrainError(
            f"--max-learning-rate must be finite and at least the initial learning rate "
            f"{initial_lr:g}, got {args.max_learning_rate:g}"
        )
    for name in ("iterations", "num_envs", "save_interval", "curriculum_max_iterations"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            raise TrainError(f"--{name.replace('_', '-')} must be a positive integer, got {value}")


def check_finetune_args(args: TrainArgs) -> None:
    """``--finetune``'s checks that need neither the student nor the device."""
    if args.finetune is None:
        if args.finetune_noise_std is not None:
            raise TrainError(
                f"--finetune-noise-std {args.finetune_noise_std:g} sets the action noise of a "
                "--finetune run; add --finetune RUN_DIR or drop it"
            )
        if args.seed is None:
            raise TrainError("seed None stands for the student's seed: only with --finetune; give --seed N")
        return
    if (
        args.mode != "single"
        or args.randomized_joints != 4
        or args.cluster is not None
        or args.all_clusters
        or args.motivating
        or args.baselines
        or args.concurrent
        or args.distill is not None
        or args.variants is not None
    ):
        raise TrainError(
            f"--finetune {args.finetune} trains the student with PPO on its own scenario (the single "
            "policy's, every joint random): drop --mode, --cluster, --all-clusters, "
            "--randomized-joints, --motivating, --baselines, --concurrent, --variants and --distill"
        )
    sigma = args.finetune_noise_std
    if sigma is not None and not (math.isfinite(sigma) and sigma > 0):
        raise TrainError(
            f"--finetune-noise-std must be a positive finite action noise σ, got {sigma:g} "
            f"(default {FINETUNE_NOISE_STD:g})"
        )


def new_args_from_cli(given: dict[str, Any]) -> TrainArgs:
    """:class:`TrainArgs` of a new run from the flags given on the command line (absent flags are not
    keys, ``resume`` is not one): the method implied by ``--cluster``, ``--all-clusters``,
    ``--motivating``, ``--baselines``, ``--distill`` or ``--finetune``, else a :class:`TrainError`
    naming them. A ``--finetune`` without ``--seed`` gets seed ``None`` (the student's); one with a
    flag of :data:`FROM_STUDENT` is refused."""
    given = dict(given)
    if given.get("cluster") is not None or given.get("all_clusters"):
        given.setdefault("mode", "cluster")
    if given.get("motivating") or given.get("baselines") or given.get("distill") is not None:
        given.setdefault("mode", "single")
    if given.get("finetune") is not None:
        refuse_student_flags(given)
        given.setdefault("mode", "single")
        given.setdefault("seed", None)
    if given.get("regime") is not None and "clustering" not in given:
        from warpfall.study.regimes import REGIMES, clustering_file

        if given["regime"] in REGIMES:  # an unknown name is refused by check_args, naming it
            given["clustering"] = clustering_file(given["regime"])
    if "mode" not in given:
        raise TrainError(
            "choose a method: --cluster K, --all-clusters, --mode "
            f"{{{','.join(MODES[1:])}}}, --distill FOLDER or --finetune RUN_DIR (or --resume RUN_DIR)"
        )
    return TrainArgs(**given)


def refuse_student_flags(given: dict[str, Any]) -> None:
    """:class:`TrainError` naming the flags of a ``--finetune`` that its student's config decides."""
    found = [name for name in FROM_STUDENT if name in given]
    if found:
        flags = ", ".join(f"--{n.replace('_', '-')} {jsonable(given[n])}" for n in found)
        raise TrainError(
            f"--finetune {given['finetune']} takes the scenario, env and learning settings from the "
            f"student's {CONFIG_FILE}: drop {flags} (to fine-tune a student with other settings, "
            "distil one with them first: --distill FOLDER)"
        )


def check_cli(given: dict[str, Any]) -> None:
    """The checks of :func:`check_args` on the flags of a new run, before torch or the simulator
    loads (a resumed run's settings come from its ``config.json``, read later)."""
    if given.get("resume") is None:
        check_args(new_args_from_cli(given))


def refuse_changes(stored: TrainArgs, wanted: TrainArgs, context: str) -> None:
    """:class:`TrainError` naming every setting of ``wanted`` that a resumed run cannot change."""
    old, new = stored.to_json(), wanted.to_json()
    changed = [name for name in old if name not in RESUMABLE + _NOT_CONFIG and old[name] != new[name]]
    if changed:
        diffs = ", ".join(f"--{n.replace('_', '-')} {new[n]} (stored: {old[n]})" for n in changed)
        allowed = ", ".join("--" + n.replace("_", "-") for n in RESUMABLE)
        raise TrainError(
            f"{context}: the run's {CONFIG_FILE} has other settings: {diffs}. A resumed run "
            f"keeps its settings except {allowed}; drop those flags, or start a new run in "
            "another --run-dir"
        )


def jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value
