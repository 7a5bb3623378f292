"""The study at the paper's budget (issue 19), or a fraction ``s`` of it: which runs, how long, and
the ``train.py`` command that starts or continues each.

Budget at ``s = 1`` (§III-C, §IV): 12 members x 300 iterations (trained together), 5200 iterations
for each of the three baselines, the curriculum's 1200 per scenario at most (its ``r_eb``
threshold is not scaled), and the Table III members of k = 4 and k = 52 at 300, 4096 worlds each.
A fraction ``0.25 <= s <= 1`` scales every budget alike (``round(n s)``), so that the members'
3600 : 5200 ratio to a baseline is kept.

Runs are named by their folder under ``runs/`` (``multi/cluster_3``, ``single``, ``t3_large``...);
the *units* are what one ``train.py`` process trains: ``members`` (all 12 in one simulation) or
one run. The order of :func:`study_plan` is the order in which the ``study`` stage trains them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

from warpfall.study.training.args import (
    BASELINE_ITERATIONS,
    CLUSTER_ITERATIONS,
    CURRICULUM_MAX_ITERATIONS,
    CURRICULUM_THRESHOLD,
)

MIN_FRACTION = 0.25  # the floor: below it the study would not test the paper's claims
NUM_ENVS = 4096
SAVE_INTERVAL = 10
CLUSTERING = "results/clusters.json"  # relative: a run stored on one machine resumes on another
DEVICE_POLICIES = "runs/policies"  # where the device writes policy files (never policies/)
MEMBERS = "members"


class BudgetError(ValueError):
    """A fraction, store or file the budget tools cannot use; the message says how to fix it."""


@dataclass(frozen=True)
class PlannedRun:
    """One run of the study: ``name`` (its folder under ``runs/`` and ``checkpoints/``), the unit that
    trains it, its ``iterations``, its policy file under ``policies/``, and the ``train.py`` flags of
    a fresh start (the unit's, for a member)."""

    name: str
    unit: str
    iterations: int
    policy: str
    flags: tuple[str, ...]
    label: str


def check_fraction(fraction: float) -> float:
    """``fraction`` if it is a number in [0.25, 1], else :class:`BudgetError`."""
    if not (isinstance(fraction, (int, float)) and math.isfinite(fraction)):
        raise BudgetError(f"--fraction must be a number in [{MIN_FRACTION}, 1], got {fraction!r}")
    if not MIN_FRACTION <= fraction <= 1.0:
        raise BudgetError(
            f"--fraction {fraction:g} is outside [{MIN_FRACTION}, 1]: the issue allows a fraction "
            f"s >= {MIN_FRACTION} of every budget alike (1 is the paper's); pass e.g. --fraction 0.5"
        )
    return float(fraction)


def scaled(n: int, fraction: float) -> int:
    """``round(n * fraction)``, halves rounded up, at least 1."""
    return max(1, int(math.floor(n * fraction + 0.5)))


def clustering_sizes(clusters_json: Path) -> tuple[int, dict[str, int], dict[str, int]]:
    """``(k of the members, {size: k}, {size: highest-force cluster})`` from ``results/clusters.json``
    (plain JSON, so that the budget tools need neither the simulator nor torch)."""
    try:
        data = json.loads(Path(clusters_json).read_text())
        sizes = {name: int(k) for name, k in data["metadata"]["chosen_sizes"].items()}
        highest = {
            name: int(data["clusterings"][str(k)]["highest_force_cluster"]) for name, k in sizes.items()
        }
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise BudgetError(
            f"{clusters_json}: cannot read the chosen cluster sizes ({type(exc).__name__}: {exc}); "
            "make it with `python -m warpfall.study.freefall --cluster`"
        ) from None
    missing = [s for s in ("large", "medium", "small") if s not in sizes]
    if missing:
        raise BudgetError(f"{clusters_json}: no chosen size {missing} (found {sorted(sizes)})")
    return sizes["medium"], sizes, highest


def study_plan(fraction: float, clusters_json: Path) -> list[PlannedRun]:
    """Every run of the study at ``fraction`` of the paper's budget, in training order."""
    s = check_fraction(fraction)
    k, sizes, highest = clustering_sizes(clusters_json)
    members_its, baseline_its = scaled(CLUSTER_ITERATIONS, s), scaled(BASELINE_ITERATIONS, s)
    cmax = scaled(CURRICULUM_MAX_ITERATIONS, s)
    common = ("--save-interval", str(SAVE_INTERVAL), "--clustering", CLUSTERING)
    members = (
        "--all-clusters",
        "--concurrent",
        "--iterations",
        str(members_its),
        "--run-dir",
        "runs/multi",
        "--policy-out",
        f"{DEVICE_POLICIES}/multi",
        *common,
    )
    runs = [
        PlannedRun(
            f"multi/cluster_{m}", MEMBERS, members_its, f"multi/cluster_{m}.pt", members, f"member {m}"
        )
        for m in range(k)
    ]

    def one(name: str, its: int, policy: str, label: str, *flags: str) -> PlannedRun:
        out = (
            "--iterations",
            str(its),
            "--run-dir",
            f"runs/{name}",
            "--policy-out",
            f"{DEVICE_POLICIES}/{policy}",
        )
        return PlannedRun(name, name, its, policy, (*flags, *out, *common), label)

    runs += [
        one(
            "single_cluster_info",
            baseline_its,
            "single_cluster_info.pt",
            "single, cluster information",
            "--mode",
            "single-cluster-info",
        ),
        one("single", baseline_its, "single.pt", "single, no cluster information", "--mode", "single"),
        one(
            "curriculum",
            baseline_its,
            "curriculum.pt",
            f"curriculum (<= {cmax} per scenario, r_eb <= {CURRICULUM_THRESHOLD:.3g} N^2)",
            "--mode",
            "curriculum",
            "--curriculum-max-iterations",
            str(cmax),
        ),
    ]
    for size in ("large", "small"):
        runs.append(
            one(
                f"t3_{size}",
                scaled(CLUSTER_ITERATIONS, s),
                f"table_iii/{size}.pt",
                f"Table III {size}: k = {sizes[size]}, cluster {highest[size]}",
                "--cluster",
                str(highest[size]),
                "--k",
                str(sizes[size]),
            )
        )
    return runs


def units(plan: list[PlannedRun]) -> list[tuple[str, list[PlannedRun]]]:
    """The plan grouped by unit, in order: ``[("members", [12 runs]), ("single_cluster_info", [run]),
    ...]``."""
    out: dict[str, list[PlannedRun]] = {}
    for run in plan:
        out.setdefault(run.unit, []).append(run)
    return list(out.items())


def train_command(runs: list[PlannedRun], started: bool) -> list[str]:
    """The ``train.py`` argv that trains a unit: a fresh start, or (``started``, one run) ``--resume``
    with the plan's total. The members' command resumes by itself."""
    run = runs[0]
    if started and run.unit != MEMBERS:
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
        ]
    return ["python", "train.py", *run.flags]
