"""Where the study stands: per run done / iterations reached / not started, what the next device call
trains, and the GPU time left, from the store, the committed policies and the measured rates.

Reads JSON, the pickled header of the policy files and the stored runs' TensorBoard events (no
torch, no Warp), so that it answers in a few seconds on any machine.
"""

from __future__ import annotations

import json
import pickle
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lease.budget.plan import (
    BASELINES,
    MEMBERS,
    MOTIVATING,
    BudgetError,
    PlannedRun,
    Progress,
    baselines_apart,
    processes,
    train_command,
    units,
)
from lease.budget.plans import Plan, evaluate_command
from lease.budget.store import PACKED_SUFFIX, checkpoint_iterations, decompress_events, read_progress
from lease.kcache import parts_in
from warpfall import paper
from warpfall.sim.config import LEGACY_ENV_DEFAULTS, EnvConfig
from warpfall.study.report.convergence import MCF_TAG, Trend, trend
from warpfall.study.report.sources import PAPER_TABLES, committed_path, replaced_sources

CONCURRENT_SPEEDUP = 1.47  # 12 members in one simulation against one by one, measured (docs/SPEED.md)
CALL_TRAINING_S = 540  # the training of one 10-minute device call (DEADLINE = start + 540 s)


class _Stub:
    """Stands for a torch object in a policy file's pickle: it is never built."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __setstate__(self, state: Any) -> None:
        pass


class _HeaderUnpickler(pickle.Unpickler):
    """Reads the plain-Python part of a ``torch.save`` file; tensors become :class:`_Stub` and no
    class outside a short list is ever looked up (a file cannot run code)."""

    ALLOWED = {("collections", "OrderedDict")}
    STUBBED = {("torch._utils", "_rebuild_tensor_v2"), ("torch._utils", "_rebuild_parameter")}

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self.ALLOWED:
            import collections

            return collections.OrderedDict
        if (module, name) in self.STUBBED or (module == "torch" and name.endswith("Storage")):
            return _Stub
        raise pickle.UnpicklingError(f"unexpected global {module}.{name}")

    def persistent_load(self, pid: Any) -> None:
        return None


def policy_header(path: Path) -> dict[str, Any] | None:
    """The non-tensor entries of a policy file (``iteration``, ``run_config``...), None without it."""
    if not path.is_file():
        return None
    try:
        with zipfile.ZipFile(path) as archive:
            name = next(n for n in archive.namelist() if n.endswith("/data.pkl"))
            data = _HeaderUnpickler(archive.open(name)).load()
    except (zipfile.BadZipFile, StopIteration, pickle.UnpicklingError, EOFError) as exc:
        raise BudgetError(f"{path}: not a readable policy file ({type(exc).__name__}: {exc})") from None
    return data if isinstance(data, dict) else None


LEGACY_TORQUE = LEGACY_ENV_DEFAULTS["joint_torque"]
"""The joint term of a policy trained before ``EnvConfig.joint_torque`` existed."""


@dataclass
class RunStatus:
    """One planned run: ``state`` is ``done``, ``stored`` (unfinished, in the store) or ``new``."""

    run: PlannedRun
    state: str
    reached: int  # iterations trained (0 for a new run)
    seconds_per_iteration: float | None  # measured on the device, from the store's progress.json
    note: str = ""
    curriculum_max_iterations: int | None = None  # of the stored config.json
    together: int | None = None  # the stored config.json's "concurrent" members: its rate is a share

    @property
    def progress(self) -> Progress:
        state = {"done": "done", "stored": "started", "new": "new"}[self.state]
        return Progress(state, self.reached - 1, self.curriculum_max_iterations)


def run_status(run: PlannedRun, store: Path, policies: Path) -> RunStatus:
    """The state of ``run`` from the store (first) and its committed policy file."""
    folder = store / run.name
    its = checkpoint_iterations(folder, PACKED_SUFFIX)
    if its:
        progress = read_progress(folder)
        config = json.loads((folder / "config.json").read_text())
        stored = config["train_args"]
        note = ""
        if its[-1] + 1 > run.iterations:
            note = (
                f"has run {its[-1] + 1} iterations, more than the plan's {run.iterations}: raise --fraction"
            )
        elif stored.get("iterations") != run.iterations:
            note = f"stored total {stored.get('iterations')}: continues to {run.iterations}"
        cmax = stored.get("curriculum_max_iterations")
        if run.name == "curriculum" and cmax != run.curriculum_max_iterations:
            note = f"its per-scenario cap is {cmax}, the plan's {run.curriculum_max_iterations}"
        return RunStatus(
            run,
            "stored",
            its[-1] + 1,
            progress.get("seconds_per_iteration"),
            note,
            cmax,
            (config.get("concurrent") or {}).get("members"),
        )
    header = policy_header(policies / run.policy)
    if header is not None:
        reached = int(header.get("iteration", -1)) + 1
        args = header.get("run_config", {}).get("train_args", {})
        torque = header.get("run_config", {}).get("env", {}).get("joint_torque", LEGACY_TORQUE)
        if torque != EnvConfig.joint_torque:
            return RunStatus(
                run,
                "new",
                0,
                None,
                f"policies/{run.policy} was trained with the {torque!r} joint term of r_ej, not today's "
                f"{EnvConfig.joint_torque!r}: trained anew",
            )
        if reached >= run.iterations and args.get("num_envs") == paper.WORLD_COUNT:
            return RunStatus(run, "done", reached, None)
        return RunStatus(
            run, "new", 0, None, f"policies/{run.policy} is from a run of {reached} iterations: trained anew"
        )
    return RunStatus(run, "new", 0, None)


@dataclass(frozen=True)
class BenchRates:
    """From ``results/bench.json`` at 4096 worlds: ``one_s``, one run's PPO iteration, and
    ``baselines_s``, an iteration of the three baselines in one simulation (``baselines_iteration_s``,
    measured by ``bench --baselines``; ``3 x one_s`` where the file has none: ``baselines_measured``
    False), and ``members_s``, an iteration of the 12 members in one simulation
    (``members_iteration_s`` of ``bench --members 12``; None where the file has none)."""

    one_s: float
    baselines_s: float
    baselines_measured: bool
    members_s: float | None = None


def bench_rates(bench_json: Path, worlds: int = paper.WORLD_COUNT) -> BenchRates:
    """:class:`BenchRates` of the first row of ``results/bench.json`` at ``worlds`` worlds with a PPO
    iteration time."""
    try:
        rows = json.loads(Path(bench_json).read_text())
        row = next(r for r in rows if r["worlds"] == worlds and r["ppo_iteration_s"])
        one = float(row["ppo_iteration_s"])
        together = row.get("baselines_iteration_s")
        members = row.get("members_iteration_s") if row.get("members") == paper.K else None
    except (OSError, ValueError, KeyError, TypeError, StopIteration, AttributeError):
        raise BudgetError(
            f"{bench_json}: no PPO iteration time at {worlds} worlds; run "
            f"`python -m warpfall.study.evaluation.bench --worlds {worlds} --out results` on the GPU"
        ) from None
    members = float(members) if members else None
    if together:
        return BenchRates(one, float(together), True, members)
    return BenchRates(one, 3 * one, False, members)


def unit_estimate(statuses: list[RunStatus], bench: BenchRates) -> tuple[int, float, str]:
    """``(iterations left, seconds per iteration, source)`` of one ``train.py`` process (a unit, or a
    baseline alone): the rate measured on the device where the store has it (a unit: the sum of its
    runs' shares, when that unit stored them), else from the bench."""
    left = max(0, *(s.run.iterations - s.reached for s in statuses))
    measured = [s.seconds_per_iteration for s in statuses]
    stored = all(m is not None for m in measured) and statuses[0].state == "stored"
    unit = statuses[0].run.unit
    if unit in (MEMBERS, MOTIVATING):  # runs of one simulation: the sum of their shares
        if stored:
            return left, float(sum(measured)), "measured"
        if unit == MEMBERS and bench.members_s is not None and len(statuses) == paper.K:
            return left, bench.members_s, "bench"
        return left, len(statuses) * bench.one_s / CONCURRENT_SPEEDUP, "bench"
    if len(statuses) > 1:  # the baselines together: their shares, if stored by --baselines
        if stored and all(s.together == len(statuses) for s in statuses):
            return left, float(sum(measured)), "measured"
        return left, bench.baselines_s, "bench" if bench.baselines_measured else "3 x bench"
    if stored and not (unit == BASELINES and statuses[0].together):  # not a share of --baselines
        return left, float(measured[0]), "measured"
    return left, bench.one_s, "bench"


def format_status(
    plan: list[PlannedRun],
    store: Path,
    policies: Path,
    bench_json: Path,
    fraction: float,
    commit: str,
    kcache: Path | None = None,
    results: Path | None = None,
    named: Plan | None = None,
) -> str:
    """The status report: a table per run, then the next call and the GPU time left; with
    ``kcache`` (the carried kernel-cache folder), whether it holds a cache to carry; once every
    run is done, whether ``results`` holds their evaluation (:func:`unevaluated_tables`).
    ``named``: an extra plan (its name in the header and the next call's ``PLAN=``; once done, its
    Table IV command), default the study."""
    extra = named is not None and not named.is_study
    statuses = {r.name: run_status(r, store, policies) for r in plan}
    bench = bench_rates(bench_json)
    progress = {name: s.progress for name, s in statuses.items()}
    what = f"plan {named.name}" if extra else "study"
    lines = [
        f"{what} at {fraction:g} of the paper's budget (store {store}, policies {policies})",
        "",
        "| run | what | state | iterations | s/iteration | GPU time left |",
        "|---|---|---|---:|---:|---:|",
    ]
    total_s, notes = 0.0, []
    for unit, runs in units(plan):
        st = [statuses[r.name] for r in runs]
        apart = baselines_apart(runs, [s.progress for s in st]) if unit == BASELINES else ""
        if apart:
            notes.append(f"- baselines: trained one by one ({apart}): `train.py --baselines` cannot go on")
        for group in [[s] for s in st] if apart or len(st) == 1 else [st]:
            left, rate, source = unit_estimate(group, bench)
            total_s += left * rate
            for s in group:
                state = {"done": "done", "stored": "stored, unfinished", "new": "not started"}[s.state]
                if len(group) > 1:  # a run's share of the unit's time; the unit's row follows
                    rate_txt = f"{s.seconds_per_iteration:.2f}" if s.seconds_per_iteration else ""
                    left_txt = ""
                else:
                    rate_txt, left_txt = f"{rate:.2f} ({source})", _hm(left * rate)
                lines.append(
                    f"| {s.run.name} | {s.run.label} | {state} | {s.reached} / {s.run.iterations} | "
                    f"{rate_txt} | {left_txt} |"
                )
            if len(group) > 1:
                lines.append(
                    f"| {unit} together | {len(group)} x {paper.WORLD_COUNT} worlds, one simulation | | | "
                    f"{rate:.2f} ({source}) | {_hm(left * rate)} |"
                )
    todo = []
    for name, runs, started in processes(plan, progress):
        st = [statuses[r.name] for r in runs]
        left, rate, _ = unit_estimate(st, bench)
        if left > 0:
            todo.append((name, st, started))
    lines.append("")
    for run in plan:  # a finished student kept in the store for the fine-tune that starts from it
        source = statuses.get(run.after)
        if source is not None and source.state == "stored" and source.reached >= source.run.iterations:
            notes.append(
                f"- {source.run.name}: finished, kept in the store at its last checkpoint until {run.name} "
                "has one (it starts from it); the next call's `--resume` only writes its policy file"
            )
    for s in statuses.values():  # the members' notes once, with <K> for the member
        name, note = s.run.name, s.note
        if s.run.unit == MEMBERS:
            member = name.rsplit("_", 1)[1]
            name, note = name.replace(member, "<K>"), note.replace(f"cluster_{member}.", "cluster_<K>.")
        if note and f"- {name}: {note}" not in notes:
            notes.append(f"- {name}: {note}")
    if notes:
        lines += ["Notes:", *notes, ""]
    stored = [s.run.name for s in statuses.values() if s.state == "stored"]
    trends = [(name, stored_mcf_trend(store / name)) for name in stored]
    if any(t is not None for _, t in trends):
        lines += [
            "Training Mcf of the stored runs, last 50 logged iterations (slope with its 95 % interval, "
            "warpfall/study/report/convergence.py):",
            *(f"- {name}: {describe_trend(t)}" for name, t in trends if t is not None),
            "",
        ]
    size = sum(p.stat().st_size for p in store.glob("**/*") if p.is_file()) if store.is_dir() else 0
    lines.append(
        f"store: {size / 1e6:.1f} MB in {store}/ (a device call carries 64 MiB of working tree in all)"
    )
    cache_lines = [kernel_cache_line(kcache)] if kcache is not None else []
    env = f"PLAN={named.name} " if extra else ""
    if not todo and extra:
        lines += [
            f"every run of plan {named.name} is done: its Table IV (after the boot, on a GPU; "
            f"`EVALUATE=20 {env}... study` does it in the call that ends the plan):",
            f"  {evaluate_command(named)}",
            *cache_lines,
        ]
        return "\n".join(lines) + "\n"
    if not todo:
        stale = unevaluated_tables(results, policies) if results is not None else []
        if results is not None and not stale:
            meta = json.loads((results / PAPER_TABLES[0][1]).read_text())
            lines += [
                f"every run is done and evaluated: Tables IV and III and §IV-D of the committed policies at "
                f"{paper.EPISODES_PER_POSE} episodes per pose in {results}/ ({meta.get('command', '?')} at "
                f"{meta.get('commit', '?')} on {meta.get('device_name', '?')}, {meta.get('date_utc', '?')})",
                f"  here: python scripts/make_report.py --runs {results}/training_runs --results {results} "
                f"--policies {policies}",
            ]
            return "\n".join(lines) + "\n"
        lines += [
            "every run is done: the next call evaluates them (after the boot; docs/BUDGET.md)"
            + (f"; not yet evaluated: {', '.join(stale)}" if stale else ""),
            "  here: python -m lease.device_tree slim evaluate",
            f"  call: source .devpkg/boot.sh; bash scripts/gpu_train.sh {commit} evaluate 20",
            *cache_lines,
        ]
        return "\n".join(lines) + "\n"
    name, st, started = todo[0]
    first = "; ".join(f"{n}: iterations {s[0].reached}..{s[0].run.iterations - 1}" for n, s, _ in todo[:3])
    together = (
        f"{bench.baselines_s:.3f} s (its baselines_iteration_s)"
        if bench.baselines_measured
        else f"3 x {bench.one_s:.3f} s (it has no baselines_iteration_s)"
    )
    lines += [
        f"next: {first}{' ...' if len(todo) > 3 else ''}",
        f"  its train.py command: {' '.join(train_command([s.run for s in st], started))}",
        *(
            [
                f"  here: python -m lease.device_tree slim study:{named.name} (the call that ends it, "
                f"with EVALUATE=20: slim study-evaluate:{named.name})"
            ]
            if extra
            else []
        ),
        "next call (trains in this order until DEADLINE, then saves the store to $OUT):",
        f"  S=$(date +%s); DEADLINE=$((S + {CALL_TRAINING_S})) FRACTION={fraction:g} "
        f"{env}bash scripts/gpu_train.sh {commit} study",
        *cache_lines,
        *(
            []
            if extra
            else [
                "  the last unit: after the boot, `python -m lease.device_tree slim study-evaluate` and "
                "EVALUATE=20 before `bash`, and the call that ends the study evaluates it as well "
                "(`evaluate 20`) if 240 s are left before DEADLINE"
            ]
            if len(todo) == 1
            else []
        ),
        f"GPU time left: {_hm(total_s)} ({total_s / CALL_TRAINING_S:.1f} calls of {CALL_TRAINING_S} s "
        "of training; "
        f"rates: measured on the device where stored, else {bench_json}'s {bench.one_s:.3f} s per "
        f"{paper.WORLD_COUNT}-world iteration, members together "
        + (
            f"{bench.members_s:.3f} s (its members_iteration_s), "
            if bench.members_s is not None
            else f"{CONCURRENT_SPEEDUP}x faster than one by one, "
        )
        + f"the three baselines together {together} per iteration; "
        "the starts of the processes not counted)",
    ]
    return "\n".join(lines) + "\n"


def unevaluated_tables(results: Path, policies: Path) -> list[str]:
    """The `evaluate` stage's tables under ``results`` that are missing, have fewer than
    :data:`paper.EPISODES_PER_POSE` episodes per pose, or were made with policy files that ``policies`` no
    longer holds as they were (report_sources: the recorded SHA-256 differs, or the file is gone)."""
    stale = []
    for label, rel in PAPER_TABLES:
        path = results / rel
        if not path.is_file():
            stale.append(f"{label} (no {rel})")
            continue
        meta = json.loads(path.read_text())
        sources = [src for files in meta.get("sources", {}).values() for src in files]
        gone = [src for src in sources if (c := committed_path(src, policies)) is None or not c.is_file()]
        if meta.get("episodes", 0) < paper.EPISODES_PER_POSE:
            stale.append(f"{label} ({meta.get('episodes')} episodes per pose)")
        elif gone or replaced_sources(meta, policies):
            stale.append(f"{label} (of other policy files)")
    return stale


def kernel_cache_line(folder: Path) -> str:
    """Whether ``folder`` holds kernel-cache parts for the study call to carry (docs/BUDGET.md)."""
    parts = parts_in(folder)
    if not parts:
        return (
            f"  kernel cache: none in {folder}/; build it here while the device is asked for "
            f"(`python -m lease.kernel_cache build {folder}`, ~10 min), or the call compiles ~200 s"
        )
    size = sum(p.stat().st_size for p in parts) / 2**20
    return f"  kernel cache: {len(parts)} part(s), {size:.1f} MiB in {folder}/: carry it in the call"


def stored_mcf_trend(folder: Path) -> Trend | None:
    """The last-50-iteration trend of a stored run's training Mcf, read from its xz-compressed
    events (every lease's file: a resumed run's steps go on where its checkpoint was); None
    without events or with fewer than 3 logged iterations."""
    from warpfall.study.report.runs import scalars

    with tempfile.TemporaryDirectory() as tmp:
        if not decompress_events(folder, Path(tmp)):
            return None
        x, y = scalars(Path(tmp), MCF_TAG)
    order = np.argsort(x, kind="stable")
    return trend(x[order], y[order])


def describe_trend(t: Trend) -> str:
    """``0.414 kN over 751..800, -0.12 [-0.35, +0.11] N / iteration (flat)``."""
    return (
        f"{t.mean / 1e3:.3f} kN over {t.first}..{t.last}, {t.slope:+.2f} [{t.low:+.2f}, {t.high:+.2f}] "
        f"N / iteration ({t.verdict})"
    )


def _hm(seconds: float) -> str:
    minutes = round(seconds / 60)
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"
