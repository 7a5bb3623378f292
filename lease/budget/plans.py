"""Named plans of the budget tools: ``study`` (the nominal study, :func:`~.plan.study_plan`) and the
extra plans that need the same survival across leases but are not part of it.

* ``regime:<NAME>``: the clustering study in a regime (warpfall/study/regimes.py, docs/REGIMES.md):
  its 12 members (k = its clustering's medium size) and the single policy without cluster id, with
  ``--regime NAME`` and the regime's clustering ``results/regimes/NAME/clusters.json``.
* ``seed:<N>``: the same two methods of the nominal study with ``--seed N``, for the spread over
  seeds next to the interval over poses (N is not the study's own seed, which the study trains).
* ``student``: the deployable student (docs/DEPLOY.md): the study's committed multi-policy
  ``policies/multi`` distilled into one student (``train.py --distill``), its PPO fine-tune
  (``--finetune``, after the student), the student distilled with ``--randomize robust``, and, to
  compare, the single policy without cluster id trained with ``--randomize robust``
  (:func:`student_plan`).

An extra plan's runs carry a prefix (``regimes/<NAME>/``, ``seeds/seed<N>/``, ``student/``) under
``runs/``, ``checkpoints/``, ``policies/`` and ``results/training_runs/``, so they never collide
with the study's; its budgets are the study's at the same fraction (members ``MEMBER_ITERATIONS``,
the single policy ``BASELINE_ITERATIONS``, a student and its fine-tune train.py's
``DISTILL_ITERATIONS`` and ``FINETUNE_ITERATIONS``, all scaled).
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
from warpfall.study.clustering.file import ClusteringFileError, chosen_clusters
from warpfall.study.regimes import NOMINAL, REGIMES, clustering_file, make_clustering_hint
from warpfall.study.training.args import DISTILL_ITERATIONS, FINETUNE_ITERATIONS, TrainArgs
from warpfall.study.training.snapshots import scaled

STUDY = "study"
STUDENT = "student"
TEACHER = "policies/multi"  # the student's teachers: the study's committed multi-policy (retrained)
STUDENT_RANDOMIZE = "robust"  # the preset of the robust student and of the single policy beside it
EXTRA_ROOTS = ("regimes", "seeds", "student")  # the first folder of every extra plan's run names
STUDY_SEED = TrainArgs.seed  # the seed the study's runs are trained with (train.py's default)
SINGLE = paper.method_of_run("single")  # the single policy without cluster id


def accepted_plans() -> str:
    """The plan names :func:`parse_plan` takes, for an error message."""
    regimes = ", ".join(f"regime:{r}" for r in REGIMES if r != NOMINAL)
    return f"{STUDY}, {regimes}, seed:<N> (an integer other than {STUDY_SEED}), {STUDENT}"


@dataclass(frozen=True)
class Plan:
    """A named plan: ``prefix`` of its run names (``""`` for the study), its ``clustering`` file
    (relative, as the commands name it), the ``flags`` every ``train.py`` command of it adds and
    ``reads``, the committed paths beyond its clustering and store that its calls read on the device
    (the student's teachers: ``lease/device_tree.py`` carries them)."""

    name: str
    prefix: str = ""
    clustering: str = CLUSTERING
    flags: tuple[str, ...] = ()
    regime: str | None = None
    seed: int | None = None
    reads: tuple[str, ...] = ()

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
        if self.name == STUDENT:
            return student_plan(self, fraction, clusters)
        return extra_plan(self, fraction, clusters)


def parse_plan(name: str) -> Plan:
    """The plan called ``name``, or :class:`BudgetError` naming it and the accepted names."""
    kind, _, value = str(name).partition(":")
    if name == STUDY:
        return Plan(STUDY)
    if name == STUDENT:
        return Plan(STUDENT, f"{STUDENT}/", CLUSTERING, reads=(TEACHER,))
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


def student_plan(plan: Plan, fraction: float, clusters_json: Path) -> list[PlannedRun]:
    """The runs of the ``student`` plan, in training order, each a unit of its own:

    1. ``student/student``: ``policies/multi`` distilled with the study's clustering (DAgger,
       ``DISTILL_ITERATIONS`` scaled; no snapshots: a student keeps none);
    2. ``student/student_ft``: its PPO fine-tune (``FINETUNE_ITERATIONS`` scaled), which starts from
       the student's last checkpoint and so comes after it (``after``); its scenario, env,
       clustering and seed are the student's (``--finetune`` refuses them as flags);
    3. ``student/student_robust``: the student distilled with ``--randomize robust``;
    4. ``student/single_robust``: the single policy without cluster id with ``--randomize robust``,
       at the single policy's budget (``BASELINE_ITERATIONS`` scaled), the paper's comparison of
       the members' 12 x 300 iterations with a baseline's 5200: a shorter one would compare the
       robust student with an undertrained policy. It is the longest run and comes last, so the
       students' rows come first.
    """
    s = check_fraction(fraction)
    try:  # the clustering that routes the teachers: only its members' size (medium) is read
        sizes, _ = chosen_clusters(clusters_json)
    except ClusteringFileError as exc:
        raise BudgetError(str(exc)) from None
    if "medium" not in sizes:
        raise BudgetError(f"{clusters_json}: no chosen size medium, the members' (found {sorted(sizes)})")
    student_its, ft_its = scaled(DISTILL_ITERATIONS, s), scaled(FINETUNE_ITERATIONS, s)
    single_its = scaled(paper.BASELINE_ITERATIONS, s)
    p = plan.prefix
    save = ("--save-interval", str(SAVE_INTERVAL))
    clustering = ("--clustering", plan.clustering)

    def out(name: str, its: int) -> tuple[str, ...]:
        return (
            "--iterations",
            str(its),
            "--run-dir",
            f"runs/{p}{name}",
            "--policy-out",
            f"{DEVICE_POLICIES}/{p}{name}.pt",
            *save,
        )

    def run(name: str, its: int, label: str, flags: tuple[str, ...], **kw) -> PlannedRun:
        return PlannedRun(f"{p}{name}", f"{p}{name}", its, f"{p}{name}.pt", flags, label, flags, **kw)

    robust = ("--randomize", STUDENT_RANDOMIZE)
    return [
        run(
            "student",
            student_its,
            f"student of {TEACHER} (DAgger)",
            ("--distill", TEACHER, *out("student", student_its), *clustering),
            ppo=False,
        ),
        run(
            "student_ft",
            ft_its,
            "the student, PPO fine-tune",
            ("--finetune", f"runs/{p}student", *out("student_ft", ft_its), *SNAPSHOT_FLAGS),
            after=f"{p}student",
        ),
        run(
            "student_robust",
            student_its,
            f"student, --randomize {STUDENT_RANDOMIZE}",
            ("--distill", TEACHER, *robust, *out("student_robust", student_its), *clustering),
            ppo=False,
        ),
        run(
            "single_robust",
            single_its,
            f"{SINGLE.label}, --randomize {STUDENT_RANDOMIZE}",
            ("--mode", "single", *robust, *out("single_robust", single_its), *clustering, *SNAPSHOT_FLAGS),
        ),
    ]


STUDENT_METHODS = (
    ("Student (DAgger of the multi-policy)", "student.pt"),
    ("Student, PPO fine-tuned", "student_ft.pt"),
    (f"Student, randomised ({STUDENT_RANDOMIZE})", "student_robust.pt"),
    (f"{SINGLE.name}, randomised ({STUDENT_RANDOMIZE})", "single_robust.pt"),
)
"""Table IV of the ``student`` plan: each method's name and its policy file under ``student/``."""


def table_iv_methods(plan: Plan) -> list[tuple[str, str]]:
    """``(name, path under the policies folder)`` of each method of an extra plan's Table IV: a
    regime's or seed's multi-policy (a folder) and single policy, or the student plan's four."""
    if plan.is_study:
        raise BudgetError("--plan study: its tables are the `evaluate` stage's (docs/BUDGET.md)")
    if plan.name == STUDENT:
        return [(name, plan.prefix + file) for name, file in STUDENT_METHODS]
    multi = paper.method_of_run("multi").name
    return [(multi, f"{plan.prefix}multi"), (SINGLE.name, f"{plan.prefix}single.pt")]


def table_iv_files(plan: Plan) -> list[str]:
    """The files under the policies folder that the plan's Table IV needs (a multi-policy folder:
    its ``manifest.json``), for the ``study`` stage to check before it evaluates."""
    return [p if p.endswith(".pt") else f"{p}/manifest.json" for _, p in table_iv_methods(plan)]


def evaluate_command(
    plan: Plan, episodes: int = paper.EPISODES_PER_POSE, policies: str = "policies", out: str | None = None
) -> str:
    """Table IV of a finished extra plan (its methods: :func:`table_iv_methods`; ``policies`` the
    folder that holds the plan's files under its prefix), ``episodes`` per pose; a regime's under its
    EnvConfig (by default into ``results/regimes/NAME/``), another's into ``out`` (default
    ``results/<prefix>``: ``results/seeds/seed<N>/``, ``results/student/``)."""
    methods = table_iv_methods(plan)
    where = f"--regime {plan.regime}" if plan.regime else ""
    if out or not plan.regime:
        where += f" --out {out or 'results/' + plan.prefix.rstrip('/')}"
    listed = " ".join(f'--method "{name}={policies}/{path}"' for name, path in methods)
    return f"python evaluate.py --all-poses {where.strip()} --episodes {episodes} {listed} --no-progress"
