"""The study at the paper's budget, or a fraction ``s`` of it: which runs, how long, and
the ``train.py`` command that starts or continues each.

Budget at ``s = 1`` (§III-C, §IV): 12 members x 300 iterations (trained together), 5200 iterations
for each of the three baselines, the curriculum's 1200 per scenario at most (its ``r_eb``
threshold is not scaled), the Table III members of k = 4 and k = 52 at 300 and §IV-D's two single
policies (1 and 4 randomised joints) at 500, 4096 worlds each.
A fraction ``0.25 <= s <= 1`` scales every budget alike (``round(n s)``), so that the members'
3600 : 5200 ratio to a baseline is kept. Every run keeps its policy at 25, 50 and 75 % of its
iterations too (``--snapshots``, :data:`SNAPSHOT_FLAGS`), for the budget curves.

Runs are named by their folder under ``runs/`` (``multi/cluster_3``, ``single``, ``t3_large``...);
the *units* are what one ``train.py`` process trains: ``members`` (all 12 in one simulation),
``motivating`` (§IV-D's two in one simulation, ``train.py --motivating``),
``baselines`` (the three baselines in one simulation of 3 x 4096 worlds, ``train.py --baselines``,
each bit for bit as alone and faster than one by one: docs/BUDGET.md) or one run. The order of
:func:`study_plan` is the order in which the ``study`` stage trains them; :func:`processes` says
which ``train.py`` processes that takes from where the runs stand (the baselines fall back to one
process per run where ``--baselines`` cannot continue the three together, :func:`baselines_apart`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from warpfall import paper
from warpfall.study.clustering.file import ClusteringFileError, chosen_clusters
from warpfall.study.training.args import CURRICULUM_THRESHOLD
from warpfall.study.training.snapshots import STUDY_FRACTIONS, scaled

MIN_FRACTION = 0.25  # the floor: below it the study would not test the paper's claims
SAVE_INTERVAL = 10
CLUSTERING = "results/clusters.json"  # relative: a run stored on one machine resumes on another
DEVICE_POLICIES = "runs/policies"  # where the device writes policy files (never policies/)
MEMBERS = "members"
BASELINES = "baselines"
MOTIVATING = "motivating"
SNAPSHOT_FLAGS = ("--snapshots", ",".join(f"{q:g}" for q in STUDY_FRACTIONS))
"""Given to every command of the study, a resumed run's too (a run started without it makes them
from then on): the policy at 25, 50 and 75 % of its iterations, ``runs/<run>/policy_<it>.pt``."""


class BudgetError(ValueError):
    """A fraction, store or file the budget tools cannot use; the message says how to fix it."""


@dataclass(frozen=True)
class PlannedRun:
    """One run of the study: ``name`` (its folder under ``runs/`` and ``checkpoints/``), the unit that
    trains it, its ``iterations``, its policy file under ``policies/``, the ``train.py`` flags of
    a fresh start of the run alone (the unit's, for a member) and those of its unit (the same for a
    unit of one run).

    ``ppo`` False: a DAgger student (``train.py --distill``), which has no PPO update and keeps no
    snapshots, so that neither ``--snapshots`` nor ``--graph-update`` goes into its commands.
    ``after``: the run whose final checkpoint this one starts from (a ``--finetune`` of that
    student); it comes after that run in the plan, and the store keeps that run's last checkpoint
    until this one has a checkpoint of its own (:func:`~lease.budget.store.save`)."""

    name: str
    unit: str
    iterations: int
    policy: str
    flags: tuple[str, ...]
    label: str
    unit_flags: tuple[str, ...] = ()
    ppo: bool = True
    after: str = ""

    @property
    def curriculum_max_iterations(self) -> int | None:
        """The ``--curriculum-max-iterations`` of its flags (None without)."""
        flag = "--curriculum-max-iterations"
        return int(self.flags[self.flags.index(flag) + 1]) if flag in self.flags else None


@dataclass(frozen=True)
class Progress:
    """Where one run stands, as :func:`processes` needs it: ``state`` ``"new"``, ``"started"`` (its
    latest checkpoint ``last``, -1 for none) or ``"done"``, and the ``curriculum_max_iterations``
    of its stored ``config.json`` (None where unknown)."""

    state: str
    last: int = -1
    curriculum_max_iterations: int | None = None


def check_fraction(fraction: float) -> float:
    """``fraction`` if it is a number in [0.25, 1], else :class:`BudgetError`."""
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction)):
        raise BudgetError(f"--fraction must be a number in [{MIN_FRACTION}, 1], got {fraction!r}")
    if not MIN_FRACTION <= fraction <= 1.0:
        raise BudgetError(
            f"--fraction {fraction:g} is outside [{MIN_FRACTION}, 1]: the study takes a fraction "
            f"s >= {MIN_FRACTION} of every budget alike (1 is the paper's); pass e.g. --fraction 0.5"
        )
    return float(fraction)


def clustering_sizes(clusters_json: Path) -> tuple[int, dict[str, int], dict[str, int]]:
    """``(k of the members, {size: k}, {size: highest-force cluster})`` from ``results/clusters.json``
    (:func:`~warpfall.study.clustering.file.chosen_clusters`: plain JSON, so that the budget tools
    need neither the simulator nor torch)."""
    try:
        sizes, highest = chosen_clusters(clusters_json)
    except ClusteringFileError as exc:
        raise BudgetError(str(exc)) from None
    missing = [s for s in ("large", "medium", "small") if s not in sizes]
    if missing:
        raise BudgetError(f"{clusters_json}: no chosen size {missing} (found {sorted(sizes)})")
    return sizes["medium"], sizes, highest


def members_flags(iterations: int, folder: str, common: tuple[str, ...]) -> tuple[str, ...]:
    """The ``train.py`` flags of the members unit: all members in one simulation, in
    ``runs/<folder>/cluster_<K>``, their policy files in ``runs/policies/<folder>/``."""
    return (
        "--all-clusters",
        "--concurrent",
        "--iterations",
        str(iterations),
        "--run-dir",
        f"runs/{folder}",
        "--policy-out",
        f"{DEVICE_POLICIES}/{folder}",
        *common,
    )


def study_plan(fraction: float, clusters_json: Path) -> list[PlannedRun]:
    """Every run of the study at ``fraction`` of the paper's budget, in training order."""
    s = check_fraction(fraction)
    k, sizes, highest = clustering_sizes(clusters_json)
    members_its, baseline_its = scaled(paper.MEMBER_ITERATIONS, s), scaled(paper.BASELINE_ITERATIONS, s)
    motivating_its = scaled(paper.MOTIVATING_ITERATIONS, s)
    table_iii_its = scaled(paper.TABLE_III_ITERATIONS, s)
    cmax = scaled(paper.CURRICULUM_MAX_ITERATIONS, s)
    common = ("--save-interval", str(SAVE_INTERVAL), "--clustering", CLUSTERING, *SNAPSHOT_FLAGS)
    members = members_flags(members_its, "multi", common)
    runs = [
        PlannedRun(
            f"multi/cluster_{m}",
            MEMBERS,
            members_its,
            f"multi/cluster_{m}.pt",
            members,
            f"member {m}",
            members,
        )
        for m in range(k)
    ]

    # The three baselines in one simulation (train.py --baselines: runs/<name>, runs/policies/<name>.pt).
    # Its single-cluster-info run is runs/single_cluster_info only with the paper's k = 12 (else
    # ``_k<k>`` is appended), so with another k they are three units. Every baseline carries the
    # curriculum's cap, which --baselines gives all three: a run started alone can join the others.
    together = BASELINES if k == paper.K else ""
    cap = ("--curriculum-max-iterations", str(cmax))
    baselines = (
        "--baselines",
        "--iterations",
        str(baseline_its),
        *cap,
        "--run-dir",
        "runs",
        "--policy-out",
        DEVICE_POLICIES,
        *common,
    )

    def one(name: str, its: int, policy: str, label: str, *flags: str, unit: str = "") -> PlannedRun:
        out = (
            "--iterations",
            str(its),
            "--run-dir",
            f"runs/{name}",
            "--policy-out",
            f"{DEVICE_POLICIES}/{policy}",
        )
        own = (*flags, *out, *common)
        return PlannedRun(name, unit or name, its, policy, own, label, baselines if unit else own)

    for size in ("large", "small"):
        runs.append(
            one(
                f"t3_{size}",
                table_iii_its,
                f"table_iii/{size}.pt",
                f"Table III {size}: k = {sizes[size]}, cluster {highest[size]}",
                "--cluster",
                str(highest[size]),
                "--k",
                str(sizes[size]),
            )
        )
    # §IV-D's motivating experiment: the single policy with only the first pose joint randomised and
    # with all four, in one simulation; `train.py --motivating` starts and continues both alike.
    motivating = (
        "--motivating",
        "--iterations",
        str(motivating_its),
        "--run-dir",
        "runs/motivating",
        "--policy-out",
        f"{DEVICE_POLICIES}/motivating",
        *common,
    )
    runs += [
        PlannedRun(
            f"motivating/single_j{j}",
            MOTIVATING,
            motivating_its,
            f"motivating/single_j{j}.pt",
            motivating,
            f"§IV-D: {j} randomised pose joint{'s' if j > 1 else ''}",
            motivating,
        )
        for j in paper.MOTIVATING_JOINTS
    ]
    # The baselines last: 80 % of the study's GPU time, so the shorter units' tables come first.
    runs += [
        one(
            "single_cluster_info",
            baseline_its,
            "single_cluster_info.pt",
            "single, cluster information",
            "--mode",
            "single-cluster-info",
            *cap,
            unit=together,
        ),
        one(
            "single",
            baseline_its,
            "single.pt",
            "single, no cluster information",
            "--mode",
            "single",
            *cap,
            unit=together,
        ),
        one(
            "curriculum",
            baseline_its,
            "curriculum.pt",
            f"curriculum (<= {cmax} per scenario, r_eb <= {CURRICULUM_THRESHOLD:.3g} N^2)",
            "--mode",
            "curriculum",
            *cap,
            unit=together,
        ),
    ]
    return runs


def units(plan: list[PlannedRun]) -> list[tuple[str, list[PlannedRun]]]:
    """The plan grouped by unit, in order: ``[("members", [12 runs]), ("baselines", [3 runs]),
    ("t3_large", [run]), ...]``."""
    out: dict[str, list[PlannedRun]] = {}
    for run in plan:
        out.setdefault(run.unit, []).append(run)
    return list(out.items())


def baselines_apart(runs: list[PlannedRun], progress: list[Progress]) -> str:
    """Why ``train.py --baselines`` cannot train the unfinished baselines together from where they
    stand (``""`` when it can, or when all three are done); then each is trained alone.

    ``--baselines`` starts the three anew, or resumes them when all three have started at the same
    checkpoint (``ConcurrentRunner.resume``), each with the settings it was started with
    (``refuse_changes``: of the plan's flags only ``--curriculum-max-iterations`` can differ, in a
    run started alone before every baseline carried it). A run finished in an earlier lease is not
    in ``runs/`` (only its policy file is kept, in ``policies/``), so ``--baselines`` would train it
    again: the others go on alone.
    """
    if all(p.state == "done" for p in progress):
        return ""
    done = [r.name for r, p in zip(runs, progress, strict=True) if p.state == "done"]
    if done:
        return f"{', '.join(done)} finished"
    started = {r.name: p for r, p in zip(runs, progress, strict=True) if p.state == "started"}
    if not started:
        return ""
    if len(started) < len(runs):
        return f"only {', '.join(started)} started"
    if any(p.last < 0 for p in started.values()):
        return "a started run has no checkpoint"
    if len({p.last for p in started.values()}) > 1:
        return "at different checkpoints (" + ", ".join(f"{n} {p.last}" for n, p in started.items()) + ")"
    cap = runs[0].curriculum_max_iterations
    other = [
        f"{n} {p.curriculum_max_iterations}"
        for n, p in started.items()
        if p.curriculum_max_iterations is not None and p.curriculum_max_iterations != cap
    ]
    if other:
        return f"stored --curriculum-max-iterations {', '.join(other)}, not {cap}"
    return ""


def processes(
    plan: list[PlannedRun], progress: dict[str, Progress]
) -> list[tuple[str, list[PlannedRun], bool]]:
    """The ``train.py`` processes that train what is left of the plan, in order: ``(name, runs,
    started)``; ``name`` is the unit's, or a baseline's own where the three go apart
    (:func:`baselines_apart`); units whose runs are all done are left out."""
    out = []
    for unit, runs in units(plan):
        states = [progress[r.name] for r in runs]
        if all(p.state == "done" for p in states):
            continue
        if unit == BASELINES and baselines_apart(runs, states):
            out += [
                (r.name, [r], p.state == "started")
                for r, p in zip(runs, states, strict=True)
                if p.state != "done"
            ]
            continue
        out.append((unit, runs, any(p.state == "started" for p in states)))
    return out


def train_command(runs: list[PlannedRun], started: bool) -> list[str]:
    """The ``train.py`` argv that trains ``runs``: a unit of several runs (its command starts and
    continues them alike), or one run: a fresh start, or (``started``) ``--resume`` with the plan's
    total (and the snapshots, for a PPO run)."""
    run = runs[0]
    if run.unit == MEMBERS or len(runs) > 1:
        return ["python", "train.py", *run.unit_flags]
    if started:
        return [
            "python",
            "train.py",
            "--resume",
            f"runs/{run.name}",
            "--iterations",
            str(run.iterations),
            "--save-interval",
            str(SAVE_INTERVAL),
            "--policy-out",
            f"{DEVICE_POLICIES}/{run.policy}",
            *(SNAPSHOT_FLAGS if run.ppo else ()),
        ]
    return ["python", "train.py", *run.flags]


PPO_ONLY_FLAGS = ("--graph-update", "--no-graph-update")
"""Speed flags of PPO's update (gpu_train.sh's ``TRAIN_FLAGS``), which ``--distill`` refuses."""


def with_train_flags(runs: list[PlannedRun], argv: list[str], flags: list[str]) -> list[str]:
    """``argv`` (:func:`train_command`) with ``flags`` added; a DAgger student's without the
    :data:`PPO_ONLY_FLAGS`."""
    if not all(r.ppo for r in runs):
        flags = [f for f in flags if f not in PPO_ONLY_FLAGS]
    return [*argv, *flags]
