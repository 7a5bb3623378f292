"""How far the policies carry: every committed method against free fall under each perturbation.

    python -m warpfall.study.evaluation.robustness                # GPU: 625 poses x 10 episodes, every row
    python -m warpfall.study.evaluation.robustness --list         # the rows and their EnvConfig settings
    python -m warpfall.study.evaluation.robustness --rows nominal "latency 1 step" --poses 10 135 --episodes 2
    python -m warpfall.study.evaluation.robustness --continue     # the rows an earlier call left undone

Each row changes one thing of the simulated robot or its start (:data:`ROWS`, the EnvConfig
perturbations) and runs Table IV's paired protocol under it
(:func:`warpfall.study.evaluation.run.evaluate_methods`): free fall and every method on the same poses,
with the same seeds, so that under a perturbation drawn per episode free fall and the policy meet
the same perturbed robot. Free fall and the methods of a row run side by side in one simulation
(:mod:`warpfall.study.protocol.passes`), which keeps a GPU busier than their small passes one by one
(``--separate-passes``: one by one, as before, to time the difference; on the CPU the same
numbers when a pass has 4 worlds or more). TΔM and TS (with 95 % bootstrap intervals over poses)
compare each method with free fall *under the same perturbation*; the free-fall columns compare
that free fall with the nominal one. On a machine without CUDA the default is small and says so:
5 poses x 1 episode, 3 rows, into ``results/cpu/robustness/``. Writes ``robustness.md`` and
``robustness.json`` (with provenance) atomically, again after every row (``"complete": false``
until the last).

A GPU call is limited in time, so the full table may take two: ``--continue`` keeps the finished
rows of ``OUT/robustness.json`` (made with the same poses, episodes, seed, methods and policy files,
else it refuses and says which differs) and runs only the rows it lacks, in the same order; each
call's command, commit, device and rows are recorded under ``provenance.calls`` and ``wall_s`` sums
them. Without ``--continue`` an existing document is replaced, as ``evaluate.py`` replaces its
tables (a note says so first); the CPU default writes under ``results/cpu/``, so that a default run
never replaces the committed GPU table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from warpfall import paper, paths
from warpfall.study.evaluation.tables import pct
from warpfall.study.training.randomize import PRESETS

ROWS: dict[str, dict] = {
    "nominal": {},
    "mass +10 %": {"mass_scale": 1.1},
    "mass -10 %": {"mass_scale": 0.9},
    "mass ±10 % per body": {"mass_scale": (0.9, 1.1)},
    "contact 0.01 s": {"contact_timeconst": 0.01},
    "contact 0.04 s": {"contact_timeconst": 0.04},
    "contact damping ratio 0.5": {"contact_dampratio": 0.5},
    "friction 0.5x": {"friction": 0.5},
    "friction 1.5x": {"friction": 1.5},
    "ball damping 5": {"ball_damping": 5.0},
    "latency 1 step": {"action_latency": 1},
    "obs noise 0.05": {"obs_noise_std": 0.05},
    "tilt 5°": {"tilt_deg": (5.0, 5.0)},
    "push 0.3 m/s": {"push_speed": 0.3},
    # the hardware preset that --randomize robust trains with, but for the two settings whose own
    # rows (damping ratio, ball damping) measure them apart
    "all random": {
        k: v for k, v in PRESETS["robust"].items() if k not in ("contact_dampratio", "ball_damping")
    },
}
"""Row name -> the EnvConfig settings of its perturbation (model units: 1, s, N m s/rad, deg, m/s)."""
CPU_ROWS = ("nominal", "contact 0.01 s", "latency 1 step")
CPU_POSES = (10, 135, 260, 385, 510)
GPU_EPISODES = 10
OUT_GPU = paths.RESULTS / "robustness"
OUT_CPU = paths.RESULTS / "cpu" / "robustness"


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rows", nargs="+", default=None, help="row names (--list); default every row")
    ap.add_argument("--list", action="store_true", help="print the rows and their settings, then stop")
    ap.add_argument(
        "--method",
        action="append",
        default=[],
        metavar="NAME=PATH",
        help="as evaluate.py (default policies/)",
    )
    ap.add_argument("--policies", type=Path, default=paths.POLICIES)
    ap.add_argument("--clustering", type=Path, default=paths.RESULTS / "clusters.json")
    ap.add_argument("--episodes", type=int, default=None, help=f"per pose ({GPU_EPISODES}; 1 on the CPU)")
    ap.add_argument(
        "--poses", type=int, nargs="*", default=None, help=f"pose ids (all {paper.GRID_POSES}; 5 on the CPU)"
    )
    ap.add_argument("--device", default=None, help="cuda:N or cpu (default: cuda:0 if present)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch-worlds", type=int, default=None, help="worlds per batch (12500 GPU, 64 CPU)")
    ap.add_argument(
        "--out", type=Path, default=None, help="folder (results/robustness, CPU: results/cpu/...)"
    )
    ap.add_argument(
        "--overwrite", action="store_true", help="replace committed results in OUT (results/robustness)"
    )
    ap.add_argument(
        "--continue",
        dest="resume",
        action="store_true",
        help="keep the finished rows of OUT/robustness.json (same poses, episodes, seed and methods) "
        "and run only the rows it lacks",
    )
    ap.add_argument(
        "--separate-passes",
        action="store_true",
        help="free fall and each method in a simulation pass of its own, as before joint passes "
        "(default: side by side in one, evaluate_methods' joint; the same numbers, for timing)",
    )
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def check_rows(names: list[str]) -> list[str]:
    """The named rows, or a ValueError naming the unknown ones and the accepted names."""
    unknown = [n for n in names if n not in ROWS]
    if unknown:
        raise ValueError(f"unknown robustness rows {unknown}; accepted: {list(ROWS)} (see --list)")
    return sorted(dict.fromkeys(names), key=lambda n: n != "nominal")  # nominal first: the reference


def check_values(args: argparse.Namespace) -> None:
    """A ValueError for a given ``--episodes``, ``--batch-worlds``, ``--poses`` or ``--rows`` that no
    device makes right, before torch and the simulator load (:func:`run` checks them again)."""
    from warpfall.sim.scenarios import pose_grid

    if args.episodes is not None and args.episodes <= 0:
        raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
    if args.rows is not None:
        check_rows(args.rows)
    n = pose_grid().num_poses
    if args.poses is not None and (not args.poses or min(args.poses) < 0 or max(args.poses) >= n):
        raise ValueError(f"--poses must be pose ids in [0, {n - 1}], got {args.poses}")
    if args.batch_worlds is not None and args.batch_worlds <= 0:
        raise ValueError(f"--batch-worlds must be a positive integer, got {args.batch_worlds}")


def paired_ratio(free: np.ndarray, nominal: np.ndarray) -> float:
    """Mean over poses of a free fall's pose-mean Mcf over the nominal free fall's on the same poses."""
    return float(np.mean(np.asarray(free) / nominal))


def free_fall_summary(free: np.ndarray, nominal: np.ndarray | None, episodes: dict) -> dict:
    """Free fall under a perturbation: mean over poses of the pose-mean Mcf [N], its ratio to the
    nominal free fall on the same poses (paired), and the mean impact time [s]."""
    ok = ~episodes["fault"]
    return {
        "mcf_mean_N": float(np.mean(free)),
        "mcf_ratio_to_nominal": None if nominal is None else paired_ratio(free, nominal),
        "impact_time_mean_s": float(np.mean(episodes["impact_time"][ok])),
    }


def _short(value) -> str:
    """A setting for an error message: a long id list as its count, ends and a few ids."""
    if isinstance(value, list) and len(value) > 8:
        return f"{len(value)} ids [{', '.join(map(str, value[:3]))}, ..., {', '.join(map(str, value[-2:]))}]"
    return repr(value)


def calls_of(doc: dict) -> list[dict]:
    """The calls that made ``doc``: ``provenance.calls``, or (a document of one call, written before
    ``--continue``) one call read off its provenance."""
    p = doc["provenance"]
    if "calls" in p:
        return p["calls"]
    keys = ("command", "commit", "device", "device_name", "date_utc")
    return [
        {**{k: p.get(k) for k in keys}, "rows": [r["name"] for r in doc["rows"]], "wall_s": p.get("wall_s")}
    ]


def provenance_line(doc: dict) -> str:
    """Device, poses x episodes, seed, commit and command of a robustness document, and whether it
    is incomplete; with the calls after the first when ``--continue`` made it in several."""
    p = doc["provenance"]
    line = (
        f"Device {p['device_name']} ({p['device']}), {doc['poses']} poses x {doc['episodes']} episodes, "
        f"seed {doc['seed']}, commit {p['commit']}; command `{p['command']}`."
    )
    calls = calls_of(doc)
    if len(calls) > 1:
        line += (
            " Continued by "
            + "; ".join(
                f"`{c['command']}` (commit {c['commit']}, {c['device_name']}, "
                f"{len(c['rows'])} row{'s' * (len(c['rows']) != 1)}, {c['wall_s']} s)"
                for c in calls[1:]
            )
            + f"; {p['wall_s']} s in all."
        )
    if not doc["complete"]:
        planned = doc.get("planned_rows")
        done = f" ({len(doc['rows'])} of {len(planned)} rows)" if planned else ""
        line += f" **Incomplete{done}: the run stopped before its last row; `--continue` runs the rest.**"
    return line


def free_fall_table(doc: dict) -> list[str]:
    """Free fall per row: mean Mcf, its paired ratio to the nominal free fall, impact time."""
    lines = [
        "| perturbation | mean Mcf (kN) | Mcf / nominal | impact time (s) |",
        "|---|---|---|---|",
    ]
    for r in doc["rows"]:
        f = r["free_fall"]
        ratio = "n/a" if f["mcf_ratio_to_nominal"] is None else f"{f['mcf_ratio_to_nominal']:.3f}"
        lines.append(
            f"| {r['name']} | {f['mcf_mean_N'] / 1e3:.2f} | {ratio} | {f['impact_time_mean_s']:.2f} |"
        )
    return lines


def format_markdown(doc: dict) -> str:
    """The two tables of a robustness document: free fall per row, then each method per row."""
    lines = [
        f"# Robustness: {len(doc['rows'])} perturbations x {len(doc['methods'])} methods",
        "",
        provenance_line(doc),
        "",
        "Each row runs Table IV's paired protocol under one perturbation (EnvConfig settings in "
        "`robustness.json`); ΔM compares a method with free fall *under the same perturbation*.",
        "",
        "## Free fall",
        "",
        *free_fall_table(doc),
        "",
        "## Methods against free fall",
        "",
        "TΔM and TS in percent, 95 % percentile-bootstrap intervals over poses.",
        "",
        "| perturbation | method | TΔM (%) | TΔM CI (%) | TS (%) | TS CI (%) | faults |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in doc["rows"]:
        for name, m in r["methods"].items():
            lines.append(
                f"| {r['name']} | {name} | {pct(m['TdM'], '+.1f')} | [{pct(m['TdM_ci_low'], '+.1f')}, "
                f"{pct(m['TdM_ci_high'], '+.1f')}] | {pct(m['TS'], '.1f')} | [{pct(m['TS_ci_low'], '.1f')}, "
                f"{pct(m['TS_ci_high'], '.1f')}] | {m['faults']} |"
            )
    lines += ["", "## Joint overload", "", *overload_table(doc)]
    return "\n".join(lines) + "\n"


def overload_cell(summary: dict | None, group: str = "wrist") -> str:
    """One pass's ``group`` overload under one row: its share of episodes over 2x the rating [95 %
    CI] and the median ratio; ``n/a`` for a row run before the overload was recorded."""
    if summary is None:
        return "n/a"
    g = summary["groups"][group]
    lo, hi = g["over_2x_ci"]
    return f"{100 * g['over_2x']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}], {g['median']:.2f}x"


def overload_table(doc: dict, group: str = "wrist") -> list[str]:
    """Markdown lines: per row, free fall's and each method's ``group`` overload (:func:`overload_cell`)."""
    passes = ["Free fall", *doc["methods"]]

    def cell(r: dict, name: str) -> str:
        src = r["free_fall"] if name == "Free fall" else r["methods"].get(name, {})
        return overload_cell(src.get("overload"), group)

    return [
        f"{group.capitalize()} overload (warpfall.study.overload): share of episodes whose {group} joints "
        "peak over 2x their rating, in percent [95 % CI, bootstrap over poses], and the median peak over "
        "the rating.",
        "",
        "| perturbation | " + " | ".join(passes) + " |",
        "|---|" + "---|" * len(passes),
        *(f"| {r['name']} | " + " | ".join(cell(r, n) for n in passes) + " |" for r in doc["rows"]),
    ]


def write_document(out: Path, doc: dict) -> dict[str, Path]:
    """``robustness.json`` and ``robustness.md`` in ``out``, each atomically."""
    from warpfall.io import atomic_write_text

    return {
        "json": atomic_write_text(out / "robustness.json", json.dumps(doc, indent=1, allow_nan=False) + "\n"),
        "md": atomic_write_text(out / "robustness.md", format_markdown(doc)),
    }


def _jsonable(value):
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, tuple):
        return list(value)
    return value


CONTINUE_KEYS = {
    "pose_ids": "--poses",
    "episodes": "--episodes",
    "seed": "--seed",
    "methods": "--method / --policies",
    "sources_sha256": "the policy files of --method / --policies",
    "model_id": "the robot model of this checkout",
}
"""What a document kept by ``--continue`` must share with the call, and the flag that sets each."""


def _identity(doc: dict, key: str):
    return doc["provenance"].get("model_id") if key == "model_id" else doc.get(key)


def read_document(path: Path) -> dict:
    """A robustness document written by :func:`write_document`, or a ValueError saying why not."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(
            f"--continue: cannot read {path} ({exc}); pass another --out or drop --continue"
        ) from None
    keys = ("provenance", "pose_ids", "episodes", "seed", "methods", "rows")
    missing = [k for k in keys if k not in doc] if isinstance(doc, dict) else list(keys)
    if missing:
        raise ValueError(
            f"--continue: {path} is not a robustness document (no {', '.join(missing)}); "
            "pass another --out or drop --continue"
        )
    return doc


def kept_rows(prev: dict, new: dict, rows: list[str], path: Path) -> dict[str, dict]:
    """The finished rows of ``prev`` (read from ``path``) that a call making ``new`` (its identity:
    :data:`CONTINUE_KEYS`) and asking for ``rows`` keeps, by name; a ValueError naming the first
    difference and the way out otherwise."""
    fix = "pass another --out for a new table, or drop --continue to replace this one"
    for key, flag in CONTINUE_KEYS.items():
        old, now = _identity(prev, key), _identity(new, key)
        if key == "sources_sha256" and old is None:
            continue  # a document written before the policy files were hashed
        if old != now:
            raise ValueError(
                f"--continue: {path} was made with {key} {_short(old)}, this call has {_short(now)} "
                f"(set by {flag}); {fix}"
            )
    done = {r["name"]: r for r in prev["rows"]}
    extra = [n for n in done if n not in rows]
    if extra:
        raise ValueError(
            f"--continue: {path} holds rows this call does not ask for, {extra}; add them to --rows, or {fix}"
        )
    for name, r in done.items():
        want = {k: _jsonable(v) for k, v in ROWS[name].items()}
        if r["settings"] != want:
            raise ValueError(
                f"--continue: {path}'s row {name!r} ran with settings {r['settings']}, "
                f"ROWS now says {want}; {fix}"
            )
    return done


def run(args: argparse.Namespace) -> int:
    if args.list:
        for name, settings in ROWS.items():
            print(f"{name!r}: {settings or 'the model as it is'}")
        return 0
    try:
        check_values(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from warpfall.committed import refuse_to_replace
    from warpfall.io import check_writable_dir, file_sha256
    from warpfall.ppo import CheckpointError
    from warpfall.provenance import provenance
    from warpfall.sim import robot
    from warpfall.sim.config import EnvConfig
    from warpfall.sim.device import resolve_device
    from warpfall.sim.poses import PoseError
    from warpfall.sim.scenarios import pose_grid
    from warpfall.study.clustering import ClusteringFileError, load_clustering
    from warpfall.study.evaluation.cli import table_iv_methods
    from warpfall.study.evaluation.overload import result_overload
    from warpfall.study.evaluation.run import evaluate_methods

    try:
        device = resolve_device(args.device)
        cpu = device == "cpu"
        small = cpu and args.episodes is None and args.poses is None and args.rows is None
        episodes = args.episodes if args.episodes is not None else (1 if cpu else GPU_EPISODES)
        if episodes <= 0:
            raise ValueError(f"--episodes must be a positive integer, got {episodes}")
        rows = check_rows(args.rows if args.rows is not None else list(CPU_ROWS if small else ROWS))
        grid = pose_grid()
        if args.poses is not None:
            ids = np.asarray(args.poses, np.int64)
        else:
            ids = np.asarray(CPU_POSES if cpu else np.arange(grid.num_poses), np.int64)
        if ids.size == 0 or ids.min() < 0 or ids.max() >= grid.num_poses:
            raise PoseError(f"--poses must be pose ids in [0, {grid.num_poses - 1}], got {ids.tolist()}")
        if args.batch_worlds is not None and args.batch_worlds <= 0:
            raise ValueError(f"--batch-worlds must be a positive integer, got {args.batch_worlds}")
        cfgs = {n: EnvConfig(seed=args.seed, **ROWS[n]) for n in rows}  # every setting checked first
        out = args.out or (OUT_CPU if cpu else OUT_GPU)
        check_writable_dir(out, "--out")
        refuse_to_replace([out / "robustness.json", out / "robustness.md"], args.overwrite)
        if small:
            print(
                f"no CUDA device: a small CPU robustness run, {len(ids)} poses x 1 episode, "
                f"{len(rows)} rows, into {out} (the full table: {paper.GRID_POSES} poses x {GPU_EPISODES} "
                f"episodes x {len(ROWS)} rows on a GPU; pass --poses/--episodes/--rows to insist)",
                file=sys.stderr,
            )
        clustering = load_clustering(args.clustering, expected_model_id=robot.model_id(), expected_grid=grid)
        methods = table_iv_methods(args.method, args.policies, device, clustering)
        batch = args.batch_worlds or (64 if cpu else 12500)
        prov = provenance(device, model_id=robot.model_id())
        call = {k: prov[k] for k in ("command", "commit", "device", "device_name", "date_utc")}
        call |= {"batch_worlds": batch, "joint_passes": not args.separate_passes, "rows": [], "wall_s": 0.0}
        doc = {
            "provenance": {**prov, "calls": [call]},
            "poses": int(ids.size),
            "pose_ids": ids.tolist(),
            "episodes": episodes,
            "seed": args.seed,
            "methods": [m.name for m in methods],
            "sources": {m.name: list(m.sources) for m in methods},
            "sources_sha256": {m.name: [file_sha256(f) for f in m.sources] for m in methods},
            "planned_rows": rows,
            "complete": False,
            "rows": [],
        }
        path = out / "robustness.json"
        done: dict[str, dict] = {}
        continued = args.resume and path.is_file()
        if continued:
            prev = read_document(path)
            done = kept_rows(prev, doc, rows, path)
            doc = {**prev, "planned_rows": rows}
            print(
                f"robustness: --continue keeps {len(done)} rows of {path}, runs "
                f"{len([n for n in rows if n not in done])}",
                file=sys.stderr,
            )
        elif args.resume:
            print(f"robustness: --continue: no {path} yet, a new table", file=sys.stderr)
        elif path.is_file():
            print(
                f"note: {path} exists and is replaced after this run's first row "
                "(--continue keeps its finished rows)",
                file=sys.stderr,
            )
    except (ValueError, FileNotFoundError, ClusteringFileError, CheckpointError, PoseError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    todo = [n for n in rows if n not in done]
    if not todo:
        print(format_markdown(doc))
        print(f"robustness: every row asked for is in {path} already; nothing to run", file=sys.stderr)
        return 0
    if continued:  # a call that runs rows is recorded beside the calls that ran the kept ones
        doc["provenance"]["calls"] = [*calls_of(doc), call]
    nominal = np.asarray(done["nominal"]["free_fall"]["pose_mcf_N"]) if "nominal" in done else None
    wall_before = doc["provenance"].get("wall_s") or 0.0
    t0 = time.perf_counter()
    for name in todo:
        cfg = cfgs[name]
        res = evaluate_methods(
            methods,
            grid,
            ids,
            episodes,
            cfg,
            device,
            clustering,
            batch,
            progress=not args.no_progress,
            joint=not args.separate_passes,
        )
        overload = result_overload(res)
        if name == "nominal":
            nominal = res["free_fall"]
            for r in done.values():  # kept rows run before their reference: the same paired ratio
                f = r["free_fall"]
                if f["mcf_ratio_to_nominal"] is None:
                    f["mcf_ratio_to_nominal"] = paired_ratio(f["pose_mcf_N"], nominal)
        done[name] = {
            "name": name,
            "settings": {k: _jsonable(v) for k, v in ROWS[name].items()},
            "free_fall": {
                **free_fall_summary(res["free_fall"], nominal, res["free_episodes"]),
                "faults": len(res["faults"]["free fall"]),
                "pose_mcf_N": res["free_fall"].tolist(),
                "overload": overload["Free fall"],
            },
            "methods": {
                m: {
                    **{k: _jsonable(v) for k, v in r["comparison"].summary().items()},
                    "faults": len(res["faults"][m]),
                    "delta": r["comparison"].delta.tolist(),
                    "overload": overload[m],
                }
                for m, r in res["methods"].items()
            },
        }
        doc["rows"] = [done[n] for n in rows if n in done]  # the order asked for, whichever call ran it
        doc["complete"] = len(doc["rows"]) == len(rows)
        call["rows"].append(name)
        call["wall_s"] = round(time.perf_counter() - t0, 1)
        doc["provenance"]["wall_s"] = round(wall_before + time.perf_counter() - t0, 1)
        written = write_document(out, doc)
        print(f"robustness: row {name!r} done ({call['wall_s']} s)", file=sys.stderr)
    print(format_markdown(doc))
    print(f"robustness: wrote {written['md']} and {written['json']}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
