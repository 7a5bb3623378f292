"""Named plans of the budget tools: ``study`` (the nominal study, :func:`~.plan.study_plan`) and the
extra plans that need the same survival across leases but are not part of it.

* ``regime:<NAME>``: the clustering study in a regime (warpfall/study/regimes.py, docs/REGIMES.md):
  its 12 members (k = its clustering's medium size) and the single policy without cluster id, with
  ``--regime NAME`` and the regime's clustering ``results/regimes/NAME/clusters.json``.
* ``seed:<N>``: the same two methods of the nominal study with ``--seed N``, for the spread over
  seeds next to the interval over poses (N is not the study's own seed, which the study trains).

An extra plan's runs carry a prefix (``regimes/<NAME>/``, ``seeds/seed<N>/``) under ``runs/``,
``checkpoints/``, ``policies/`` and ``results/training_runs/``, so they never collide with the
study's; its budgets are the study's at the same fraction (members ``MEMBER_ITERATIONS``, the single
policy ``BASELINE_ITERATIONS``, both scaled).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lease.budget.plan import (
    CLUSTERING,
    DEVICE_POLICIES,
    MEMBERS,
    SAVE_INTERVAL,
    SNAPSHOT_FLAGS,
    BudgetError,
    PlannedRun,
    check_fraction,
    clustering_sizes,
    members_flags,
    study_plan,
)
from warpfall import paper, paths
from warpfall.study.regimes import NOMINAL, REGIMES, clustering_file, make_clustering_hint
from warpfall.study.training.args import TrainArgs
from warpfall.study.training.snapshots import scaled

STUDY = "study"
EXTRA_ROOTS = ("regimes", "seeds")  # the first folder of every extra plan's run names
STUDY_SEED = TrainArgs.seed  # the seed the study's runs are trained with (train.py's default)
SINGLE = paper.method_of_run("single")  # the single policy without cluster id


def accepted_plans() -> str:
    """The plan names :func:`parse_plan` takes, for an error message."""
    regimes = ", ".join(f"regime:{r}" for r in REGIMES if r != NOMINAL)
    return f"{STUDY}, {regimes}, seed:<N> (an integer other than {STUDY_SEED})"


@dataclass(frozen=True)
class Plan:
    """A named plan: ``prefix`` of its run names (``""`` for the study), its ``clustering`` file
    (relative, as the commands name it) and the ``flags`` every ``train.py`` command of it adds."""

    name: str
    prefix: str = ""
    clustering: str = CLUSTERING
    flags: tuple[str, ...] = ()
    regime: str | None = None
    seed: int | None = None

    @property
    def is_study(self) -> bool:
        return self.name == STUDY

    def owns(self, run: str) -> bool:
        """Whether the run called ``run`` (a folder under ``runs/`` or ``checkpoints/``) is this plan's:
        the study owns every run outside the extra plans' folders."""
        if self.is_study:
            return run.split("/", 1)[0] not in EXTRA_ROOTS
        return run.startswith(self.prefix)

    @property
    def log_prefix(self) -> str:
        """How the ``commands`` names of its processes (and so their logs) begin."""
        return self.prefix.replace("/", "_")

    def runs(self, fraction: float, clusters_json: Path | None = None) -> list[PlannedRun]:
        """Every run of the plan at ``fraction`` of the paper's budget, in training order;
        ``clusters_json`` (default: the plan's own) gives k."""
        clusters = Path(clusters_json if clusters_json is not None else self.clustering)
        if self.is_study:
            return study_plan(fraction, clusters)
        return extra_plan(self, fraction, clusters)


def parse_plan(name: str) -> Plan:
    """The plan called ``name``, or :class:`BudgetError` naming it and the accepted names."""
    kind, _, value = str(name).partition(":")
    if name == STUDY:
        return Plan(STUDY)
    if kind == "regime" and value in REGIMES and value != NOMINAL:
        return Plan(
            name,
            f"regimes/{value}/",
            clustering_file(value).relative_to(paths.ROOT).as_posix(),
            ("--regime", value),
            regime=value,
        )
    if kind == "seed":
        try:
            seed = int(value)
        except ValueError:
            seed = None
        if seed is not None and seed != STUDY_SEED and str(seed) == value:
            return Plan(name, f"seeds/seed{seed}/", CLUSTERING, ("--seed", str(seed)), seed=seed)
    why = ""
    if kind == "regime" and value == NOMINAL:
        why = " (the nominal regime is the study itself: --plan study)"
    elif kind == "seed" and value.strip() == str(STUDY_SEED):
        why = f" (seed {STUDY_SEED} is the study's own: --plan study trains it)"
    raise BudgetError(f"--plan {name!r} is not a plan{why}; accepted: {accepted_plans()}")


def extra_plan(plan: Plan, fraction: float, clusters_json: Path) -> list[PlannedRun]:
    """The runs of an extra plan: the members unit (all k together, as the study's) and the single
    policy without cluster id alone, each with the plan's flags and its prefixed folders."""
    s = check_fraction(fraction)
    if plan.regime and not Path(clusters_json).is_file():
        raise BudgetError(
            f"{clusters_json}: no clustering of regime {plan.regime} here yet; the first "
            f"`PLAN={plan.name} ... gpu_train.sh COMMIT study` call makes it on the GPU "
            f"($OUT/regime_{plan.regime}_freefall.tgz), or {make_clustering_hint(plan.regime)}"
        )
    k, _, _ = clustering_sizes(clusters_json)
    members_its, single_its = scaled(paper.MEMBER_ITERATIONS, s), scaled(paper.BASELINE_ITERATIONS, s)
    common = (
        "--save-interval",
        str(SAVE_INTERVAL),
        "--clustering",
        plan.clustering,
        *SNAPSHOT_FLAGS,
        *plan.flags,
    )
    p = plan.prefix
    members = members_flags(members_its, f"{p}multi", common)
    runs = [
        PlannedRun(
            f"{p}multi/cluster_{m}",
            MEMBERS,
            members_its,
            f"{p}multi/cluster_{m}.pt",
            members,
            f"member {m}",
            members,
        )
        for m in range(k)
    ]
    single = (
        "--mode",
        "single",
        "--iterations",
        str(single_its),
        "--run-dir",
        f"runs/{p}single",
        "--policy-out",
        f"{DEVICE_POLICIES}/{p}single.pt",
        *common,
    )
    runs.append(
        PlannedRun(f"{p}single", f"{p}single", single_its, f"{p}single.pt", single, SINGLE.label, single)
    )
    return runs


def evaluate_command(
    plan: Plan, episodes: int = paper.EPISODES_PER_POSE, policies: str = "policies", out: str | None = None
) -> str:
    """Table IV of a finished extra plan: its multi-policy and single policy (``policies`` the folder
    that holds the plan's files under its prefix), ``episodes`` per pose; a regime's under its
    EnvConfig (by default into ``results/regimes/NAME/``), a seed's into ``out`` (default
    ``results/seeds/seed<N>/``)."""
    if plan.is_study:
        raise BudgetError("--plan study: its tables are the `evaluate` stage's (docs/BUDGET.md)")
    multi, single = paper.method_of_run("multi").name, SINGLE.name
    where = f"--regime {plan.regime}" if plan.regime else ""
    if out or not plan.regime:
        where += f" --out {out or 'results/' + plan.prefix.rstrip('/')}"
    return (
        f"python evaluate.py --all-poses {where.strip()} --episodes {episodes} "
        f'--method "{multi}={policies}/{plan.prefix}multi" '
        f'--method "{single}={policies}/{plan.prefix}single.pt" --no-progress'
    )
