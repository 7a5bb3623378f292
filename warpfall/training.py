"""Training of the paper's four methods (§III-A, §IV, Table I): the engine of ``train.py``.

Methods (``TrainArgs.mode``):

* ``cluster`` -- multi-policy approach (§IV-A): one policy per member ``K`` of the ``k``-cluster
  clustering (default ``k`` = the clustering's "medium" size, 12), 300 iterations each. Every reset
  draws one of the member's grid poses and uniform noise inside that pose's midpoint intervals.
* ``single-cluster-info`` -- one policy, every reset a uniform random 4-joint pose, the cluster id
  of its nearest grid pose appended to the observation as a ``k``-wide one-hot (§IV-B), 5200 its.
* ``single`` -- one policy, uniform random 4-joint poses, no cluster id (§IV-C), 5200 iterations.
  ``randomized_joints`` < 4 draws only the first joints (the rest at 0): §IV-D's motivating
  experiment (500 iterations with 1 joint against 4), named ``single_j<N>``. ``motivating`` trains
  both settings of that experiment together (:func:`train_motivating`).
* ``curriculum`` -- one policy over scenarios 1..4 that randomise the first 1..4 pose joints (§IV-D),
  5200 iterations; see :class:`Curriculum` for the switching rule and its threshold.

The paper counts PPO iterations as "episodes"; here they are iterations of 24 steps per env.
Poses are always symmetric (the left arm mirrors the right).

Names (:func:`method_name`): ``multi/cluster_<K>``, ``single_cluster_info``, ``single``,
``curriculum`` (``_k<k>`` appended for another ``k`` than 12). Run directory (``runs/<name>`` by
default): ``config.json`` (the resolved :class:`TrainArgs`, the scenario data,
:class:`~warpfall.env.EnvConfig`, :class:`~warpfall.ppo.TrainConfig`, the model id and
provenance), the runner's ``model_<it>.pt`` checkpoints (``it`` counted from 0, so a run of ``n``
iterations ends with ``model_<n-1>.pt``) and TensorBoard events, ``curriculum.json`` (curriculum
only), and after training ``policy.pt`` (TorchScript) and ``policy.onnx``. The policy file
(:func:`write_policy_file`) goes to ``<run_dir>/policy_file.pt`` (``<run_dir>/policies/`` for a
set), never into the committed ``policies/`` unless ``--policy-out`` says so; ``--all-clusters`` adds
``manifest.json`` to its folder: the layout ``evaluate.py`` reads (``policies/multi/``).

Resuming (``--resume RUN_DIR``) takes every setting from ``RUN_DIR/config.json``. Only
``--iterations`` (a new total), ``--device``, ``--save-interval`` and ``--policy-out`` may change;
any other flag whose value differs from the stored one is refused (exit code 2), a flag repeating the
stored value is accepted. The resumed env is reseeded with ``seed + first iteration`` so that
its episodes do not replay the random stream of the first iterations (the runner's RNG states are
restored from the checkpoint).

Errors a user can cause raise :class:`TrainError` (or one of :data:`USER_ERRORS`); ``train.py``
prints them and exits with code 2.

Several processes (``torchrun --nproc-per-node N train.py ...``, :mod:`warpfall.distributed`):
``--all-clusters`` splits the members over the ranks (round-robin), each rank training its members
exactly as a sequential run does, and rank 0 writes the manifest after a barrier; every other
method trains data-parallel (one policy, ``N x num_envs`` worlds, env seed ``seed + rank *
RANK_SEED_STRIDE``, gradients and KL averaged), rank 0 alone writing the run directory and the
policy file. A data-parallel ``config.json`` records ``world_size``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from warpfall import distributed, robot
from warpfall.clustering import (
    DEFAULT_CHOSEN_SIZES,
    Clustering,
    ClusteringFileError,
    UnknownClusterError,
    load_clustering,
)
from warpfall.env import (
    LEGACY_ENV_DEFAULTS,
    WORLD_OPTIONS,
    EnvConfig,
    FallEnv,
    ModelFileError,
    resolve_device,
)
from warpfall.io import atomic_write_text, check_writable_dir
from warpfall.policies import save_policy_file
from warpfall.ppo import (
    CheckpointError,
    OnPolicyRunner,
    PPOConfig,
    RunnerConfig,
    TrainConfig,
    export_checkpoint,
    find_latest_checkpoint,
    read_checkpoint,
)
from warpfall.ppo.concurrent import ConcurrentRunner
from warpfall.ppo.runner import CHECKPOINT_PATTERN
from warpfall.provenance import provenance
from warpfall.scenarios import cluster_pose_boxes, pose_grid, random_pose_box
from warpfall.variants import DEFAULT as DEFAULT_VARIANT
from warpfall.variants import apply_variant, check_variant

MODES = ("cluster", "single-cluster-info", "single", "curriculum")
PAPER_K = DEFAULT_CHOSEN_SIZES["medium"]  # 12: the paper's clustering (§III-C)
CLUSTER_ITERATIONS = 300  # §III-C / §IV-A: per cluster member
BASELINE_ITERATIONS = 5200  # §IV-B, C, D
CURRICULUM_SCENARIOS = 4
CURRICULUM_MAX_ITERATIONS = 1200  # §IV-D: per scenario
CURRICULUM_THRESHOLD = 3.0e6  # [N^2]: see Curriculum
MOTIVATING_ITERATIONS = 500  # §IV-D: "trained a policy for 500 episodes in two settings"
MOTIVATING_JOINTS = (1, 4)  # §IV-D: only the first joint randomised, and all four
CPU_NUM_ENVS = 16  # default on a machine without CUDA (a smoke-sized run)
CPU_MINI_BATCH = 96  # 16 envs * 24 steps / 4 mini-batches
DEFAULT_CLUSTERING = robot.ROOT / "results" / "clusters.json"
RUNS = robot.ROOT / "runs"
POLICIES = robot.ROOT / "policies"
CONFIG_FILE = "config.json"
CURRICULUM_FILE = "curriculum.json"
POLICY_FILE = "policy_file.pt"
MANIFEST_FILE = "manifest.json"  # of a multi-policy folder (read by warpfall.evaluation.multi_method)
R_EB_SCALAR = "Episode/r_eb"  # the runner's per-iteration mean r_eb of finished episodes [N^2]

# TrainArgs fields a resumed run may change; every other field must match the stored config.
RESUMABLE = ("iterations", "device", "save_interval", "policy_out")
_NOT_CONFIG = ("run_dir", "resume", "overwrite", "all_clusters", "concurrent", "motivating", "variants",
               "motivating_joints")


class TrainError(Exception):
    """A mistake in the arguments or the run directory; the message says how to fix it."""


class TrainingInterrupted(KeyboardInterrupt):
    """Ctrl-C ended a training at a checkpoint; ``resume`` is the command that continues it."""

    def __init__(self, resume: str) -> None:
        super().__init__(resume)
        self.resume = resume


USER_ERRORS = (TrainError, ClusteringFileError, UnknownClusterError, CheckpointError, ModelFileError)
"""Errors that ``train.py`` reports as ``error: <message>`` with exit code 2 (no traceback)."""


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
    ``run_dir``: ``runs/<method>``; ``policy_out``: see the module docstring.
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
    seed: int = 1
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
    motivating_joints: tuple[int, ...] = MOTIVATING_JOINTS  # --motivating: its settings of N
    variant: str = DEFAULT_VARIANT  # learning settings (warpfall/variants.py)
    variants: tuple[str, ...] | None = None  # --motivating: train each of these variants side by side
    max_learning_rate: float = PPOConfig.max_learning_rate  # cap of the adaptive KL schedule

    def __post_init__(self) -> None:
        for name in ("run_dir", "clustering", "policy_out"):
            value = getattr(self, name)
            if value is not None:
                setattr(self, name, Path(value))
        self.motivating_joints = tuple(int(j) for j in self.motivating_joints)
        if self.variants is not None:
            self.variants = tuple(self.variants)

    def to_json(self) -> dict[str, Any]:
        return _jsonable(dataclasses.asdict(self))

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
    suffix = "" if args.k in (None, PAPER_K) else f"_k{args.k}"
    if args.mode == "cluster":
        return f"multi{suffix}{variant_suffix(args.variant)}" + ("" if args.cluster is None
                                                                 else f"/cluster_{args.cluster}")
    if args.mode == "single-cluster-info":
        return f"single_cluster_info{suffix}" + variant_suffix(args.variant)
    if args.mode == "single" and args.randomized_joints != 4:
        return f"single_j{args.randomized_joints}" + variant_suffix(args.variant)
    return args.mode + variant_suffix(args.variant)


def variant_suffix(variant: str) -> str:
    """``""`` for the default learning variant, else ``_<variant>`` (run and policy names)."""
    return "" if variant == DEFAULT_VARIANT else f"_{variant}"


def _check_args(args: TrainArgs) -> None:
    """Checks that need neither the clustering nor the device."""
    if args.mode not in MODES:
        raise TrainError(f"unknown mode {args.mode!r}; accepted: {', '.join(MODES)}")
    if args.mode == "cluster" and (args.cluster is None) == (not args.all_clusters):
        raise TrainError("the multi-policy method needs exactly one of --cluster K and --all-clusters")
    if args.mode != "cluster" and (args.cluster is not None or args.all_clusters):
        raise TrainError(f"--cluster / --all-clusters select the multi-policy method, not --mode {args.mode}")
    if not 1 <= args.randomized_joints <= 4:
        raise TrainError(f"--randomized-joints must be 1..4 (of the 4 pose joints), "
                         f"got {args.randomized_joints}")
    if args.randomized_joints != 4 and args.mode != "single":
        raise TrainError(f"--randomized-joints {args.randomized_joints} sets the scenario of --mode single, "
                         f"not of --mode {args.mode}")
    for name in (args.variant, *(args.variants or ())):
        try:
            check_variant(name)
        except ValueError as exc:
            raise TrainError(f"--variant: {exc}") from None
    if args.variants is not None and not args.motivating:
        raise TrainError("--variants trains several learning variants side by side in --motivating; "
                         "for one run give --variant NAME")
    if not args.motivating_joints or not set(args.motivating_joints) <= set(MOTIVATING_JOINTS):
        raise TrainError(f"--motivating-joints takes some of {MOTIVATING_JOINTS}, "
                         f"got {args.motivating_joints}")
    if args.motivating and (args.mode != "single" or args.randomized_joints != 4 or args.resume
                            or args.concurrent):
        raise TrainError("--motivating trains the single policy with 1 and with 4 randomised joints, "
                         "concurrently, and resumes by itself: drop --mode, --randomized-joints, "
                         "--concurrent and --resume")
    if args.concurrent and not args.all_clusters:
        raise TrainError("--concurrent trains the members of --all-clusters together; add --all-clusters")
    if args.all_clusters and args.resume:
        raise TrainError("--all-clusters resumes unfinished members by itself; run it again without --resume")
    initial_lr = PPOConfig().learning_rate
    if not initial_lr <= args.max_learning_rate:
        raise TrainError(f"--max-learning-rate must be at least the initial learning rate "
                         f"{initial_lr:g}, got {args.max_learning_rate:g}")
    for name in ("iterations", "num_envs", "save_interval", "curriculum_max_iterations"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            raise TrainError(f"--{name.replace('_', '-')} must be a positive integer, got {value}")


def load_args_clustering(args: TrainArgs) -> Clustering:
    """The clustering file of ``args``, checked against the current robot model and pose grid."""
    return load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=pose_grid())


def resolve_args(args: TrainArgs, clustering: Clustering | None = None) -> TrainArgs:
    """A copy of ``args`` with every default filled in and checked (:class:`TrainError` if wrong).

    ``clustering`` is loaded from ``args.clustering`` when the mode needs it and none is given.
    """
    _check_args(args)
    out = dataclasses.replace(args, device=_device(args.device))
    if uses_clustering(args.mode):
        clustering = clustering or load_args_clustering(args)
        out.k = args.k if args.k is not None else clustering.chosen_sizes.get("medium", PAPER_K)
        clustering.result(out.k)  # UnknownClusterError names the accepted values of k
        if args.cluster is not None:
            clustering.poses_of(out.k, args.cluster)  # UnknownClusterError names the accepted ids
    if out.iterations is None:
        out.iterations = CLUSTER_ITERATIONS if args.mode == "cluster" else BASELINE_ITERATIONS
    if out.num_envs is None:
        cpu = out.device == "cpu"
        out.num_envs = CPU_NUM_ENVS if cpu else 4096
        if cpu and args.mini_batch_size is None:
            out.mini_batch_size = CPU_MINI_BATCH
            log(f"no CUDA device: a small CPU run with {CPU_NUM_ENVS} envs and mini-batches of "
                f"{CPU_MINI_BATCH} (the paper: 4096 envs, 16384; pass --num-envs and --mini-batch-size)")
    if out.mini_batch_size is None:
        out.mini_batch_size = default_mini_batch(out.num_envs)
    _check_mini_batch(out)
    if out.run_dir is None:
        out.run_dir = RUNS / method_name(out)
    # never into policies/ unless asked: the committed policies are not replaced by a default run
    if out.policy_out is None and not out.all_clusters:
        out.policy_out = out.run_dir / POLICY_FILE
    return out


def default_mini_batch(num_envs: int) -> int:
    """Table I's 16384 samples where it divides the rollout ``num_envs x 24``, else a quarter of it
    (the CPU's 16 envs: 96), else the whole rollout."""
    batch = PPOConfig().batch_size(num_envs)
    paper = PPOConfig().mini_batch_size
    return paper if batch % paper == 0 else (batch // 4 if batch % 4 == 0 else batch)


def _device(device: str | None) -> str:
    try:
        return resolve_device(device)
    except ValueError as exc:
        raise TrainError(f"--device: {exc}") from None


def _check_mini_batch(args: TrainArgs) -> None:
    try:
        PPOConfig(mini_batch_size=args.mini_batch_size).num_mini_batches(args.num_envs)
    except ValueError as exc:
        batch = PPOConfig().batch_size(args.num_envs)
        example = batch // 4 if batch % 4 == 0 else batch
        raise TrainError(f"{exc}. On the command line: --mini-batch-size {example} (any divisor of "
                         f"{batch}; the paper's 16384 fits --num-envs 4096)") from None


def args_from_cli(given: dict[str, Any]) -> TrainArgs:
    """:class:`TrainArgs` from the flags given on the command line (absent flags are not keys).

    ``resume`` holds the run directory to resume; the stored config is used, see :func:`resume_args`.
    """
    given = dict(given)
    if given.get("cluster") is not None or given.get("all_clusters"):
        given.setdefault("mode", "cluster")
    if given.get("motivating"):
        given.setdefault("mode", "single")
    resume_dir = given.pop("resume", None)
    if resume_dir is None:
        if "mode" not in given:
            raise TrainError("choose a method: --cluster K, --all-clusters or --mode "
                             f"{{{','.join(MODES[1:])}}} (or --resume RUN_DIR)")
        return TrainArgs(**given)
    run_dir = given.pop("run_dir", None)
    if run_dir is not None and Path(run_dir) != Path(resume_dir):
        raise TrainError(f"--run-dir {run_dir} contradicts --resume {resume_dir}; give only --resume")
    return resume_args(Path(resume_dir), given)


def resume_args(run_dir: Path, overrides: dict[str, Any]) -> TrainArgs:
    """The stored :class:`TrainArgs` of ``run_dir`` with the allowed ``overrides`` applied."""
    stored = TrainArgs.from_json(read_config(run_dir)["train_args"])
    wanted = dataclasses.replace(stored, **overrides)
    _refuse_changes(stored, wanted, f"--resume {run_dir}")
    if "policy_out" not in overrides and stored.policy_out is not None and stored.run_dir is not None:
        # a policy file inside the run directory moves with it (a copied run writes into the copy)
        if stored.policy_out.is_relative_to(stored.run_dir):
            wanted.policy_out = run_dir / stored.policy_out.relative_to(stored.run_dir)
    return dataclasses.replace(wanted, run_dir=run_dir, resume=True, overwrite=False)


def _refuse_changes(stored: TrainArgs, wanted: TrainArgs, context: str) -> None:
    """:class:`TrainError` naming every setting of ``wanted`` that a resumed run cannot change."""
    old, new = stored.to_json(), wanted.to_json()
    changed = [name for name in old if name not in RESUMABLE + _NOT_CONFIG and old[name] != new[name]]
    if changed:
        diffs = ", ".join(f"--{n.replace('_', '-')} {new[n]} (stored: {old[n]})" for n in changed)
        allowed = ", ".join("--" + n.replace("_", "-") for n in RESUMABLE)
        raise TrainError(f"{context}: the run's {CONFIG_FILE} has other settings: {diffs}. A resumed run "
                         f"keeps its settings except {allowed}; drop those flags, or start a new run in "
                         "another --run-dir")


# ---------------------------------------------------------------------------- configs and scenario


def scenario_data(args: TrainArgs, clustering: Clustering | None) -> dict[str, Any]:
    """What the scenario takes from the clustering, stored in ``config.json`` (resumes reuse it)."""
    if args.mode == "cluster":
        return {"pose_ids": clustering.poses_of(args.k, args.cluster).tolist()}
    if args.mode == "single-cluster-info":
        return {"cluster_labels": clustering.result(args.k).labels.tolist()}
    return {}


def run_configs(args: TrainArgs) -> tuple[EnvConfig, TrainConfig]:
    """The paper's env and Table I's PPO (the config defaults) with the learning variant's settings:
    ``num_envs`` worlds, one-hot cluster ids if needed, this run's mini-batch, learning-rate cap,
    seed, device and length."""
    num_clusters = args.k if args.mode == "single-cluster-info" else 0
    env_cfg = EnvConfig(world_count=args.num_envs, seed=args.seed, num_clusters=num_clusters)
    train_cfg = TrainConfig(
        ppo=PPOConfig(mini_batch_size=args.mini_batch_size, max_learning_rate=args.max_learning_rate),
        runner=RunnerConfig(max_iterations=args.iterations, save_interval=args.save_interval,
                            log_dir=str(args.run_dir.parent), seed=args.seed, device=args.device),
    )
    return apply_variant(args.variant, env_cfg, train_cfg)


def pose_boxes(args: TrainArgs, scenario: dict[str, Any], curriculum_stage: int = 1
               ) -> tuple[np.ndarray, np.ndarray]:
    """The initial-pose boxes ``lo``/``hi`` ``(P, 14)`` [rad] of ``args.mode``'s scenario."""
    grid = pose_grid()
    if args.mode == "cluster":
        return cluster_pose_boxes(grid, np.asarray(scenario["pose_ids"], np.int64))
    if args.mode == "curriculum":
        return random_pose_box(grid, curriculum_stage)
    return random_pose_box(grid, args.randomized_joints if args.mode == "single" else 4)


def apply_scenario(env: FallEnv, args: TrainArgs, scenario: dict[str, Any],
                   curriculum_stage: int = 1) -> None:
    """Set the initial-pose boxes (and the cluster lookup) of ``env`` for ``args.mode``."""
    if args.mode == "single-cluster-info":
        env.set_cluster_lookup(pose_grid().values, np.asarray(scenario["cluster_labels"], np.int64))
    env.set_pose_boxes(*pose_boxes(args, scenario, curriculum_stage), symmetric=True)


_ENVS: dict[str, FallEnv] = {}


def make_env(args: TrainArgs, cfg: EnvConfig, scenario: dict[str, Any], curriculum_stage: int = 1) -> FallEnv:
    """The run's environment; runs of one process with the same settings but the seed share it.

    Building thousands of worlds and capturing their CUDA graph takes longer than a short training
    run, so ``--all-clusters`` builds one simulation for its members. The runner resets it (with
    this run's seed) before its first iteration, so no state leaks from one member to the next.
    """
    key = f"{args.device}|{dataclasses.replace(cfg, seed=0)!r}"
    env = _ENVS.get(key)
    if env is None:
        env = _ENVS[key] = FallEnv(cfg, device=args.device)
    env.cfg.seed = cfg.seed
    apply_scenario(env, args, scenario, curriculum_stage)
    return env


# ---------------------------------------------------------------------------- curriculum


@dataclass
class Curriculum:
    """Scenario schedule of the curriculum baseline (§IV-D).

    Scenario ``s`` = 1..4 randomises the first ``s`` pose joints (:func:`random_pose_box`). After
    each iteration :meth:`update` moves to ``s + 1`` when the mean ``r_eb`` of the episodes that
    finished in the iteration (the runner's ``Episode/r_eb`` [N^2]) is ``<= threshold``, or when the
    scenario has had ``max_iterations`` iterations (1200, the paper). Scenario 4 is kept to the end.
    The threshold is ignored during the first ``settle_iterations`` iterations of a scenario: the
    episodes finishing then may have started in the previous, easier scenario (an episode lasts at
    most 5 s = 63 control steps, i.e. it spans at most ``ceil(63 / 24) = 3`` iterations).

    **Threshold.** The paper's ``r_eb <= 2200`` is in Isaac Gym's force units, which cannot be
    converted. Ours is relative to free fall: in free fall (zero actions, CPU, 128 worlds per
    scenario with the default EnvConfig) the mean ``r_eb`` was 9.1e6, 1.3e7, 1.2e7 and 1.1e7 N^2
    in scenarios 1..4 (medians 7.7e6..1.3e7, mean Mcf 2.4..3.1 kN): about 1e7 N^2. The paper's
    single-joint policy reduced the peak force by 45 % after 500 iterations (§IV-D,
    ``TΔM = 45 %``); ``r_eb`` is quadratic in the force, so such a policy has ``r_eb`` of about
    ``0.55^2 = 0.3`` times free fall. The default threshold is 0.3 x 1e7 = 3e6 N^2
    (``--curriculum-threshold``): a scenario is left once the policy has learned it about as well
    as the paper's single-joint policy had.

    ``transitions`` lists ``{"iteration": it, "scenario": s, ...}``: from iteration ``it + 1`` on,
    scenario ``s`` is trained; the first entry is ``{"iteration": -1, "scenario": 1}``.
    """

    threshold: float = CURRICULUM_THRESHOLD
    max_iterations: int = CURRICULUM_MAX_ITERATIONS
    settle_iterations: int = 3
    transitions: list[dict[str, Any]] = field(default_factory=lambda: [{"iteration": -1, "scenario": 1}])

    @property
    def scenario(self) -> int:
        return int(self.transitions[-1]["scenario"])

    @property
    def start(self) -> int:
        """First iteration of the current scenario."""
        return int(self.transitions[-1]["iteration"]) + 1

    def update(self, iteration: int, r_eb: float | None) -> str | None:
        """Decide after ``iteration``; returns why the scenario advanced, or ``None``."""
        if self.scenario >= CURRICULUM_SCENARIOS:
            return None
        done = iteration - self.start + 1
        if r_eb is not None and done > self.settle_iterations and r_eb <= self.threshold:
            reason = f"r_eb {r_eb:.4g} N^2 <= threshold {self.threshold:.4g} N^2"
        elif done >= self.max_iterations:
            reason = f"{done} iterations in scenario {self.scenario} (the maximum)"
        else:
            return None
        self.transitions.append({"iteration": iteration, "scenario": self.scenario + 1, "reason": reason,
                                 "r_eb": r_eb})
        return reason

    def rewind(self, last_iteration: int) -> None:
        """Forget transitions after ``last_iteration`` (resuming from its checkpoint)."""
        self.transitions = [t for t in self.transitions if t["iteration"] <= last_iteration]

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Curriculum:
        return cls(**data)


def settle_iterations(cfg: EnvConfig, steps_per_iteration: int) -> int:
    """Iterations after which every finishing episode started after a scenario switch."""
    episode_steps = math.ceil(cfg.max_substeps / cfg.substeps)
    return math.ceil(episode_steps / steps_per_iteration)


def save_curriculum(run_dir: Path, curriculum: Curriculum) -> None:
    atomic_write_text(run_dir / CURRICULUM_FILE, json.dumps(curriculum.to_json(), indent=1) + "\n")


def load_curriculum(run_dir: Path, last_iteration: int, fresh: Curriculum) -> Curriculum:
    """The schedule of a resumed run as it was after ``last_iteration`` (``fresh`` if never saved)."""
    path = run_dir / CURRICULUM_FILE
    if not path.is_file():
        return fresh
    try:
        curriculum = Curriculum.from_json(json.loads(path.read_text(encoding="utf-8")))
    except (ValueError, TypeError) as exc:
        raise TrainError(f"{path} is unreadable ({exc}); delete it to restart the curriculum at "
                         "scenario 1") from None
    curriculum.rewind(last_iteration)
    return curriculum


def curriculum_callback(env: FallEnv, run_dir: Path, curriculum: Curriculum,
                        data_parallel: bool = False) -> Callable:
    """``extra_log`` for the runner: logs the scenario and switches the pose boxes between iterations.

    ``data_parallel``: every rank decides on rank 0's ``r_eb`` (broadcast), so that all ranks switch
    at the same iteration; only rank 0 writes ``curriculum.json``.
    """
    grid = pose_grid()

    def extra_log(runner: OnPolicyRunner, iteration: int,
                  scalars: Mapping[str, float]) -> dict[str, float]:
        trained = curriculum.scenario
        r_eb = scalars.get(R_EB_SCALAR)  # None: no episode finished in the iteration
        if data_parallel:
            r_eb = distributed.broadcast_from_main(r_eb)
        reason = curriculum.update(iteration, r_eb)
        if reason is not None:
            env.set_pose_boxes(*random_pose_box(grid, curriculum.scenario), symmetric=True)
            if not data_parallel or runner.is_main:
                save_curriculum(run_dir, curriculum)
            log(f"curriculum: scenario {curriculum.scenario} from iteration {iteration + 1} ({reason})")
        return {"Curriculum/scenario": float(trained)}

    return extra_log


# ---------------------------------------------------------------------------- run directory


def _is_run_file(name: str) -> bool:
    return (name in (CONFIG_FILE, CURRICULUM_FILE, POLICY_FILE, "policy.pt", "policy.onnx")
            or CHECKPOINT_PATTERN.fullmatch(name) is not None
            or re.fullmatch(r"\.model_\d+\.pt\..*\.tmp", name) is not None
            or name.startswith("events.out.tfevents."))


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Create a fresh run directory; refuse one that holds a run unless ``overwrite`` (then clear it)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise TrainError(f"run directory {run_dir} is a file; choose another --run-dir")
    entries = sorted(run_dir.iterdir()) if run_dir.is_dir() else []
    if not entries:
        try:
            check_writable_dir(run_dir, "--run-dir")
        except ValueError as exc:
            raise TrainError(str(exc)) from None
        return
    if not overwrite:
        raise TrainError(f"run directory {run_dir} already holds a run ({len(entries)} entries); pass "
                         f"--resume {run_dir} to continue it, --overwrite to replace it, or choose another "
                         "--run-dir")
    foreign = [p.name for p in entries if not (p.is_file() and _is_run_file(p.name))]
    if foreign:
        raise TrainError(f"--overwrite: {run_dir} holds files that no run writes ({', '.join(foreign[:5])}); "
                         "not deleting them. Choose another --run-dir or remove them yourself")
    for path in entries:
        path.unlink()
    log(f"--overwrite: cleared {run_dir}")


def last_iteration(run_dir: Path) -> int:
    """Iteration of the latest ``model_<it>.pt`` in ``run_dir``; -1 if there is none."""
    found = [int(m.group(1)) for p in run_dir.iterdir() if (m := CHECKPOINT_PATTERN.fullmatch(p.name))]
    return max(found, default=-1)


def final_checkpoint(args: TrainArgs) -> Path:
    return args.run_dir / f"model_{args.iterations - 1}.pt"


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def config_record(args: TrainArgs, scenario: dict[str, Any], env_cfg: EnvConfig,
                  train_cfg: TrainConfig) -> dict[str, Any]:
    """The content of ``config.json``."""
    return {
        "train_args": args.to_json(),
        "method": method_name(args),
        "scenario": scenario,
        "env": _jsonable(dataclasses.asdict(env_cfg)),
        "train": train_cfg.to_dict(),
        "model_id": robot.model_id(),
        "provenance": provenance(args.device),
        "resumes": [],
    }


def write_config(run_dir: Path, record: dict[str, Any]) -> None:
    atomic_write_text(run_dir / CONFIG_FILE, json.dumps(record, indent=1) + "\n")


def read_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise TrainError(f"{path} not found: {run_dir} is not a run directory of train.py")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        record["train_args"]  # noqa: B018 - presence check
    except (ValueError, KeyError, TypeError) as exc:
        raise TrainError(f"{path} is unreadable ({type(exc).__name__}: {exc})") from None
    return record


def env_config_from(record: dict[str, Any]) -> EnvConfig:
    """The run's EnvConfig; keys its record predates get the values that reproduce it."""
    data = {**LEGACY_ENV_DEFAULTS, **record["env"]}
    data["tilt_deg"] = tuple(data["tilt_deg"])
    data["model_path"] = Path(data["model_path"])
    return EnvConfig(**data)


# ---------------------------------------------------------------------------- after training


def write_policy_file(checkpoint: Path, out: Path, record: dict[str, Any]) -> Path:
    """:func:`warpfall.policies.save_policy_file` (actor + normaliser + TrainConfig, no critic, no
    optimiser) with the run's ``config.json`` record as ``run_config``; read with
    :func:`warpfall.policies.load_actor`."""
    return save_policy_file(checkpoint, out, run_config={k: v for k, v in record.items() if k != "resumes"})


def write_manifest(folder: Path, k: int) -> Path:
    """``manifest.json`` of a multi-policy folder: ``k`` and the policy file of every member."""
    manifest = {"k": k, "members": {str(c): f"cluster_{c}.pt" for c in range(k)}}
    return atomic_write_text(folder / MANIFEST_FILE, json.dumps(manifest, indent=1) + "\n")


def finish(args: TrainArgs, record: dict[str, Any]) -> Path:
    """Export the final actor (TorchScript + ONNX) into the run dir and write the policy file."""
    checkpoint = final_checkpoint(args)
    scripted, onnx = export_checkpoint(checkpoint, args.run_dir)
    policy = write_policy_file(checkpoint, args.policy_out, record)
    log(f"exported {scripted} and {onnx}; policy file {policy}")
    return policy


# ---------------------------------------------------------------------------- training


def train(args: TrainArgs) -> list[Path]:
    """Train what ``args`` asks for; returns the policy file(s) written.

    Under ``torchrun`` with several processes, ``--all-clusters`` splits the members over the ranks
    and every other method trains data-parallel (see the module docstring).
    """
    if args.all_clusters or args.motivating:
        try:
            return train_all_clusters(args) if args.all_clusters else train_motivating(args)
        except TrainingInterrupted:
            raise
        except KeyboardInterrupt as exc:  # a set resumes every unfinished run by itself
            raise TrainingInterrupted("the same command again (it resumes every unfinished run)") from exc
    owns_group = not distributed.active()
    info = distributed.init_distributed(args.device)  # no-op in a single process
    if info.distributed:
        args = dataclasses.replace(args, device=info.device)
    with distributed.owned_group(owns_group):  # on success, every rank done (rank 0 exported) first
        if args.resume:  # the stored arguments are resolved already; only the device may be new
            _check_args(args)
            return [train_run(dataclasses.replace(args, device=_device(args.device)), fresh=False, info=info)]
        return [train_run(resolve_args(args), fresh=True, info=info)]


def train_all_clusters(args: TrainArgs) -> list[Path]:
    """Every member ``K`` of the clustering in turn: ``<run_dir>/cluster_<K>``, seed ``seed + K``.

    A finished member (final checkpoint and policy file there) is skipped unless ``overwrite``; a
    started one is resumed, provided its stored settings are the ones asked for now. The policy
    files go to one folder, ``policy_out`` (default ``policies/multi``, or ``<run_dir>/policies``
    for a given ``run_dir``), as ``cluster_<K>.pt`` with a ``manifest.json`` written at the end.

    Under ``torchrun``, rank ``r`` of ``W`` trains the members ``r, r + W, ...``
    (:func:`warpfall.distributed.split_members`) on ``cuda:LOCAL_RANK`` (or the CPU), each as an
    independent single-process training (no collectives), so every member equals a sequential run's;
    rank 0 writes the manifest after every rank has finished (barrier + gather).
    """
    info = distributed.dist_info(args.device)
    if info.distributed:
        if args.concurrent:
            raise TrainError("--concurrent runs every member in one process; start it without torchrun")
        args = dataclasses.replace(args, device=info.device)
        distributed.select_device(info)
    _check_args(args)
    clustering = load_args_clustering(args)
    root = resolve_args(args, clustering)
    folder = args.policy_out or (args.run_dir or RUNS / method_name(root)) / "policies"
    if args.concurrent:
        policies = train_members_concurrently(args, root, clustering, folder)
        log(f"multi-policy set: {write_manifest(folder, root.k)}")
        return policies
    policies = []
    members = distributed.split_members(root.k, info.world_size, info.rank)
    if info.distributed:
        log(f"members {members} of {root.k} on {root.device}", every_rank=True)
    for member in members:
        resolved, state = member_run(args, root, clustering, folder, member)
        if state == "finished":
            log(f"cluster {member}/{root.k}: finished, skipped ({resolved.run_dir})", every_rank=True)
            policies.append(resolved.policy_out)
            continue
        started = state == "started"
        log(f"cluster {member}/{root.k}: {'resuming' if started else 'training'} in {resolved.run_dir}",
            every_rank=True)
        policies.append(train_run(dataclasses.replace(resolved, resume=started), fresh=not started))
    if not info.distributed:
        log(f"multi-policy set: {write_manifest(folder, root.k)}")
        return policies
    # The process group only now (the normaliser all-reduces under any group): barrier + gather.
    owns_group = not distributed.active()
    distributed.init_distributed(args.device, timeout=distributed.MEMBERS_TIMEOUT)
    with distributed.owned_group(owns_group):  # on success, after rank 0 wrote the manifest
        gathered = distributed.gather_to_main(dict(zip(members, policies, strict=True)))
        if info.is_main:
            done = {m: p for part in gathered for m, p in part.items()}
            if sorted(done) != list(range(root.k)):
                raise TrainError(f"--all-clusters: members {sorted(set(range(root.k)) - set(done))} missing")
            policies = [done[m] for m in range(root.k)]
            log(f"multi-policy set: {write_manifest(folder, root.k)}")
    return policies


def member_run(args: TrainArgs, root: TrainArgs, clustering: Clustering, folder: Path,
               member: int) -> tuple[TrainArgs, str]:
    """Member ``member``'s resolved arguments (seed ``seed + member``, ``<run_dir>/cluster_<member>``,
    ``<folder>/cluster_<member>.pt``) and its state: ``"new"``, ``"started"`` or ``"finished"``."""
    member_args = dataclasses.replace(
        root, all_clusters=False, concurrent=False, cluster=member, seed=args.seed + member,
        run_dir=None if args.run_dir is None else args.run_dir / f"cluster_{member}",
        policy_out=folder / f"cluster_{member}.pt",
    )
    resolved = resolve_args(member_args, clustering)
    return resolved, run_state(resolved, args.overwrite, "--all-clusters")


def run_state(resolved: TrainArgs, overwrite: bool, context: str) -> str:
    """``"new"``, ``"started"`` or ``"finished"``: the state of one run of a set in its run directory
    (a started one must have the settings asked for now, else :class:`TrainError`)."""
    if not (resolved.run_dir / CONFIG_FILE).is_file() or overwrite:
        return "new"
    stored = TrainArgs.from_json(read_config(resolved.run_dir)["train_args"])
    _refuse_changes(stored, resolved, f"{context}: {resolved.run_dir}")
    if final_checkpoint(resolved).is_file() and resolved.policy_out.is_file():
        return "finished"
    return "started"


def train_members_concurrently(args: TrainArgs, root: TrainArgs, clustering: Clustering,
                               folder: Path) -> list[Path]:
    """``--all-clusters --concurrent``: the ``k`` members in one simulation of ``k x num_envs``
    worlds (:func:`train_concurrently`), block ``K`` drawing member ``K``'s poses."""
    runs = [member_run(args, root, clustering, folder, m) for m in range(root.k)]
    return train_concurrently(runs, [f"member {m}" for m in range(root.k)], "members", "--concurrent")


def train_motivating(args: TrainArgs) -> list[Path]:
    """§IV-D's motivating experiment: the single policy with only the first pose joint randomised
    (``single_j1``) and with all four (``single_j4``), 500 iterations each by default, trained
    together in one simulation of ``2 x num_envs`` worlds (:func:`train_concurrently`), both with
    ``seed``, so that they start from the same weights and differ only in their poses.

    Run directories ``<run_dir>/single_j<N>`` (default ``runs/motivating``); policy files
    ``<policy_out>/single_j<N>.pt`` (default ``<run_dir>/policies``; ``--policy-out
    policies/motivating`` replaces the committed ones). Running it again continues both runs from
    their checkpoints.
    ``motivating_joints`` picks some of the two settings. ``variants`` (the learning ablation,
    :mod:`warpfall.variants`) trains every setting in each of these variants, all side by side, in
    ``<run_dir>/<variant>/single_j<N>`` with policy files ``<policy_out>/<variant>/single_j<N>.pt``.
    """
    if distributed.dist_info(args.device).distributed:
        raise TrainError("--motivating runs both settings in one process; start it without torchrun")
    _check_args(args)
    base = args.run_dir or RUNS / "motivating"
    folder = args.policy_out or base / "policies"
    runs, names = [], []
    for variant in args.variants or (args.variant,):
        sub = "" if args.variants is None else f"{variant}/"
        for joints in args.motivating_joints:
            one = dataclasses.replace(args, motivating=False, randomized_joints=joints, variant=variant,
                                      variants=None, iterations=args.iterations or MOTIVATING_ITERATIONS,
                                      run_dir=base / f"{sub}single_j{joints}",
                                      policy_out=folder / f"{sub}single_j{joints}.pt")
            resolved = resolve_args(one)
            runs.append((resolved, run_state(resolved, args.overwrite, "--motivating")))
            names.append(f"{sub}single_j{joints}")
    return train_concurrently(runs, names, "runs", "--motivating")


def train_concurrently(runs: list[tuple[TrainArgs, str]], names: list[str], what: str,
                       flag: str) -> list[Path]:
    """Train the resolved runs ``runs`` (with their :func:`run_state`) together in one simulation of
    ``len(runs) x num_envs`` worlds (:class:`~warpfall.ppo.concurrent.ConcurrentRunner`), block ``b``
    drawing the poses of the ``b``-th unfinished run (:func:`pose_boxes`); returns every run's policy
    file. The runs must share their env settings but the seed (cluster members, or single policies
    of different pose scenarios). Each keeps its own run directory, checkpoints and policy file, as
    when trained alone; its ``config.json`` records ``"concurrent": {"members": n, "block": b,
    "member": m}`` (``m``: its index in ``runs``). Finished runs are skipped; the unfinished ones
    resume together when all have started (they then stand at the same checkpoint).
    """
    todo = [(m, a, state) for m, (a, state) in enumerate(runs) if state != "finished"]
    if not todo:
        log(f"all {len(runs)} {what} have finished")
        return [a.policy_out for a, _ in runs]
    states = {state for _, _, state in todo}
    if len(states) > 1:
        raise TrainError(f"{flag}: some unfinished {what} have started and others not "
                         f"({[names[m] for m, _, s in todo if s == 'started']} started); continue them "
                         "one by one, or pass --overwrite")
    started = states == {"started"}
    root = todo[0][1]
    records = []
    for m, a, _ in todo:
        extra = {"concurrent": {"members": len(todo), "block": len(records), "member": m}}
        records.append(continue_run(a, extra=extra) if started else new_run(a, extra=extra))
    if started and all(last_iteration(a.run_dir) == a.iterations - 1 for _, a, _ in todo):
        log(f"{len(todo)} {what} have run their {root.iterations} iterations")  # e.g. a new, smaller total
    else:
        _learn_concurrently(todo, records, names, what, started)
    for (_, a, _), record in zip(todo, records, strict=True):
        finish(a, record)
    return [a.policy_out for a, _ in runs]


def _learn_concurrently(todo: list[tuple[int, TrainArgs, str]], records: list[dict[str, Any]],
                        names: list[str], what: str, started: bool) -> None:
    """The simulation of ``len(todo)`` blocks and the runners of :func:`train_concurrently`, trained
    (or resumed, ``started``) to the runs' ``iterations``."""
    root = todo[0][1]
    cfgs = [env_config_from(r) for r in records]
    shared = [dataclasses.replace(c, seed=0, **{k: getattr(cfgs[0], k) for k in WORLD_OPTIONS}) for c in cfgs]
    if any(c != shared[0] for c in shared):
        raise TrainError(f"the {what} differ in env settings other than {WORLD_OPTIONS} and the seed; "
                         "they cannot share one simulation")
    env_cfg = dataclasses.replace(cfgs[0], world_count=len(todo) * root.num_envs, seed=root.seed)
    env = FallEnv(env_cfg, device=root.device)
    blocks = [pose_boxes(a, r["scenario"]) for (_, a, _), r in zip(todo, records, strict=True)]
    env.set_block_pose_boxes(blocks, symmetric=True)
    env.set_block_options([{k: getattr(c, k) for k in WORLD_OPTIONS} for c in cfgs])
    runner = ConcurrentRunner(env, [TrainConfig.from_dict(r["train"]) for r in records],
                              [a.run_dir for _, a, _ in todo], device=env.device)
    if started:
        runner.resume()
        env.cfg.seed = root.seed + runner.iteration  # new episodes, not a replay
    log(f"{len(todo)} {what} concurrently ({', '.join(names[m] for m, _, _ in todo)}): iterations "
        f"{runner.iteration}..{root.iterations - 1}, {len(todo)} x {root.num_envs} worlds on {root.device}")
    try:
        runner.learn(root.iterations - runner.iteration)
    finally:
        runner.close()


def train_run(args: TrainArgs, fresh: bool, info: distributed.DistInfo | None = None) -> Path:
    """Train one resolved run (fresh or resumed) to ``args.iterations``; returns its policy file.

    ``info`` with several ranks (and their process group): data-parallel training, rank 0 writing
    the run directory and the policy file, rank ``r`` simulating with ``seed + r * RANK_SEED_STRIDE``.
    """
    info = info or distributed.DistInfo()
    dp = info.distributed  # --- data-parallel (issue 7)
    record = distributed.run_on_main(new_run if fresh else continue_run, args, info.world_size)
    if last_iteration(args.run_dir) == args.iterations - 1:
        log(f"{args.run_dir} has finished its {args.iterations} iterations")
        return distributed.run_on_main(finish, args, record)
    seed_offset = info.rank * distributed.RANK_SEED_STRIDE  # 0 in a single process
    scenario, env_cfg = record["scenario"], env_config_from(record)
    env_cfg = dataclasses.replace(env_cfg, seed=env_cfg.seed + seed_offset)
    train_cfg = TrainConfig.from_dict(record["train"])
    env = make_env(args, env_cfg, scenario)
    curriculum = Curriculum(args.curriculum_threshold, args.curriculum_max_iterations,
                            settle_iterations(env_cfg, train_cfg.ppo.num_steps_per_env))
    extra_log = curriculum_callback(env, args.run_dir, curriculum, dp) if args.mode == "curriculum" else None
    runner = OnPolicyRunner(env, train_cfg, run_dir=args.run_dir, device=env.device, extra_log=extra_log,
                            data_parallel=dp)
    if last_iteration(args.run_dir) >= 0:
        log(f"resuming from {runner.resume(args.run_dir)}")
        env.cfg.seed = args.seed + runner.iteration + seed_offset  # new episodes, not a replay
    if args.mode == "curriculum":
        curriculum.transitions = load_curriculum(args.run_dir, runner.iteration - 1, curriculum).transitions
        apply_scenario(env, args, scenario, curriculum.scenario)
        distributed.run_on_main(save_curriculum, args.run_dir, curriculum)
    log(f"{method_name(args)}: iterations {runner.iteration}..{args.iterations - 1} with {args.num_envs} "
        f"envs on {args.device} -> {args.run_dir}")
    try:
        runner.learn(args.iterations - runner.iteration)
    except KeyboardInterrupt as exc:
        if last_iteration(args.run_dir) < 0:
            raise
        raise TrainingInterrupted(f"`python train.py --resume {args.run_dir}`") from exc
    finally:
        runner.close()
    return distributed.run_on_main(finish, args, record)


def new_run(args: TrainArgs, world_size: int = 1, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Everything checked, then a fresh run directory with its ``config.json``; returns the record.

    ``world_size`` > 1 (data-parallel ranks) is recorded as ``world_size``; ``extra`` entries are
    added to the record (a concurrent run's ``concurrent``).
    """
    clustering = load_args_clustering(args) if uses_clustering(args.mode) else None
    scenario = scenario_data(args, clustering)
    record = config_record(args, scenario, *run_configs(args))
    if world_size > 1:
        record["world_size"] = world_size
    record.update(extra or {})
    prepare_run_dir(args.run_dir, args.overwrite)
    write_config(args.run_dir, record)
    return record


def continue_run(args: TrainArgs, world_size: int = 1, extra: Mapping[str, Any] | None = None
                 ) -> dict[str, Any]:
    """The stored record of a run to resume, updated with the resumable settings of ``args`` and
    the ``extra`` entries (written only when something changed).

    A data-parallel run may be resumed with another number of ranks (``world_size``): a warning only.
    """
    record = read_config(args.run_dir)
    if last_iteration(args.run_dir) >= 0:  # a bad checkpoint is refused before config.json changes
        read_checkpoint(find_latest_checkpoint(args.run_dir))
    stored_ranks = record.get("world_size", 1)
    if stored_ranks != world_size:
        log(f"warning: {args.run_dir} was trained with {stored_ranks} process(es), now {world_size}: each "
            f"update sees {world_size} x {args.num_envs} worlds, not {stored_ranks} x {args.num_envs}")
    if record["model_id"] != robot.model_id():
        raise TrainError(f"{args.run_dir} was trained on robot model {record['model_id']} but "
                         f"models/miroki.usda is now {robot.model_id()}; start a new run")
    last = last_iteration(args.run_dir)
    if last > args.iterations - 1:
        raise TrainError(f"{args.run_dir} has run {last + 1} iterations, more than --iterations "
                         f"{args.iterations}; pass a larger --iterations")
    changed = any(record.get(key) != value for key, value in (extra or {}).items())
    record.update(extra or {})
    if last < args.iterations - 1 or record["train_args"]["iterations"] != args.iterations:
        # a new total (also one that ends the run at its last checkpoint) is recorded
        runner = dict(record["train"]["runner"], max_iterations=args.iterations,
                      save_interval=args.save_interval, device=args.device)
        record["train"] = dict(record["train"], runner=runner)
        record["train_args"].update({k: _jsonable(getattr(args, k)) for k in RESUMABLE})
        record["resumes"].append(provenance(args.device) if world_size == 1
                                 else {**provenance(args.device), "world_size": world_size})
        if world_size > 1 or "world_size" in record:
            record["world_size"] = world_size
        changed = True
    if changed:
        write_config(args.run_dir, record)
    return record
