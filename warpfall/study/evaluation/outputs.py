"""The evaluation's files: the per-pose CSV, the ΔM heatmaps, the tables with the joint-overload
table below them, and the ``.meta.json`` that records them all (:func:`write_outputs`), read back
by :func:`read_per_pose_csv`, :func:`replot_delta_heatmap` and :func:`outputs_complete`."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from warpfall.io import atomic_save_figure, atomic_write_text, file_sha256
from warpfall.sim.poses import PoseGrid
from warpfall.sim.start_poses import start_poses
from warpfall.study.evaluation.overload import (
    format_overload_table,
    pose_share_over,
    result_overload,
    write_overload_tables,
)
from warpfall.study.evaluation.run import fault_note
from warpfall.study.evaluation.tables import write_tables
from warpfall.study.protocol.metrics import FallComparison


def write_per_pose_csv(path: Path, grid: PoseGrid, result: dict) -> Path:
    """One row per pose: grid indices, start values [rad], free-fall and per-method mean Mcf [N], ΔM,
    and, where the result kept its episodes' joint peaks, each pass's share of episodes with a wrist
    over twice its rating (:func:`wrist_columns`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(result["methods"])
    wrist = wrist_columns(result)
    w.writerow(
        [
            "pose_id",
            "i1",
            "i2",
            "i3",
            "i4",
            *(f"q_{n}" for n in grid.joint_names),
            "mcf_free_fall",
            *method_columns(names),
            *wrist,
        ]
    )
    starts = start_poses(grid)
    for row, p in enumerate(result["pose_ids"]):
        cells = [
            int(p),
            *grid.indices[p].tolist(),
            *(repr(float(q)) for q in starts[p]),
            repr(float(result["free_fall"][row])),
            *method_cells(result, row),
            *(repr(float(v[row])) for v in wrist.values()),
        ]
        w.writerow(cells)
    return atomic_write_text(path, buf.getvalue())


def wrist_columns(result: dict) -> dict[str, np.ndarray]:
    """``wrist_over_2x_free_fall`` and ``wrist_over_2x[<method>]``: per pose, the share of its
    episodes with a wrist over 2x its rating (:func:`~warpfall.study.evaluation.overload.pose_share_over`);
    ``{}`` for a result without every pass's episodes (the columns are then left out)."""
    passes = {"wrist_over_2x_free_fall": result.get("free_episodes")}
    passes |= {f"wrist_over_2x[{n}]": r.get("episodes") for n, r in result["methods"].items()}
    if any(e is None or "joint_peak" not in e for e in passes.values()):
        return {}
    ids = np.asarray(result["pose_ids"])
    return {col: pose_share_over(e, ids) for col, e in passes.items()}


def method_columns(names: list[str]) -> list[str]:
    """The per-method columns of a per-pose (or per-sample) CSV: Mcf [N], ΔM and success of each."""
    return [c for n in names for c in (f"mcf[{n}]", f"delta[{n}]", f"success[{n}]")]


def method_cells(result: dict, row: int) -> list:
    """Row ``row``'s cells of :func:`method_columns`, in the order of ``result["methods"]``."""
    cells = []
    for r in result["methods"].values():
        c: FallComparison = r["comparison"]
        cells += [repr(float(r["pose_mcf"][row])), repr(float(c.delta[row])), int(c.success[row])]
    return cells


DELTA_SCALE_PCT = 100.0
"""The heatmaps' colour scale, ±100 %: ΔM is at most +100 % (a policy Mcf of 0), so the scale holds
every gain and saturates only losses beyond −100 % (the colour bar's arrow below). It was ±60 %
while no policy beat free fall by much; at the s = 0.25 study's +70-82 % that hid every gain."""

NOT_EVALUATED = {"facecolor": "0.8", "edgecolor": "0.45", "hatch": "////", "linewidth": 0.0}
"""Style of a heatmap cell whose pose was not evaluated: grey and hatched, never read as ΔM = 0."""


def plot_delta_heatmaps(path: Path, grid: PoseGrid, result: dict) -> Path:
    """Save :func:`delta_heatmap_figure` of an evaluation ``result`` as PNG at ``path``."""
    methods = {
        name: (r["comparison"].delta, r["comparison"].success) for name, r in result["methods"].items()
    }
    return atomic_save_figure(delta_heatmap_figure(grid, result["pose_ids"], methods), path, dpi=110)


def heatmap_summary(delta: np.ndarray, success: np.ndarray, num_poses: int) -> str:
    """A panel's TΔM and TS as its table prints them, then the count of poses below free fall.

    TS keeps two decimals: rounded to an integer, 622 of 625 successes would read "TS 100 %".
    """
    success = np.asarray(success, dtype=bool)
    n = len(success)
    text = f"TΔM {100 * np.mean(delta):+.2f} %, TS {100 * np.mean(success):.2f} %\n"
    text += f"{int(success.sum())} of {n} poses below free fall"
    return text + ("" if n == num_poses else f", {n} of {num_poses} evaluated")


def delta_heatmap_figure(
    grid: PoseGrid, pose_ids: np.ndarray, methods: Mapping[str, tuple[np.ndarray, np.ndarray]]
) -> Figure:
    """ΔM over the 5^4 grid, one panel per method: 5x5 blocks (joints 1, 2) of 5x5 cells (joints 3, 4).

    ``methods``: name -> (ΔM, success) per pose of ``pose_ids``. Poses not in ``pose_ids`` are
    drawn :data:`NOT_EVALUATED` (a CPU evaluation runs a subset). The block values are on the
    bottom/left axes, the cell values of a block on the top/right ones, in degrees.
    """
    from matplotlib.patches import Patch, Rectangle

    pose_ids = np.asarray(pose_ids, dtype=np.int64)
    n = grid.num_values
    deg = np.degrees(grid.values)
    names = grid.joint_names
    cells = grid.indices[pose_ids]
    rows, cols = cells[:, 0] * n + cells[:, 2], cells[:, 1] * n + cells[:, 3]
    missing = np.ones((n * n, n * n), dtype=bool)
    missing[rows, cols] = False
    fig = Figure(figsize=(5.2 * len(methods) + 1.2, 5.8), layout="constrained")
    axes = fig.subplots(1, len(methods), squeeze=False)[0]
    im = None
    for ax, (name, (delta, success)) in zip(axes, methods.items(), strict=True):
        delta = np.asarray(delta, dtype=np.float64)
        img = np.full((n * n, n * n), np.nan)
        img[rows, cols] = 100.0 * delta
        lim = DELTA_SCALE_PCT
        im = ax.imshow(img, cmap="RdBu", vmin=-lim, vmax=lim, origin="upper", interpolation="nearest")
        for r, c in zip(*np.nonzero(missing), strict=True):
            ax.add_patch(Rectangle((c - 0.5, r - 0.5), 1.0, 1.0, gid="not evaluated", **NOT_EVALUATED))
        for k in range(1, n):
            ax.axhline(k * n - 0.5, color="k", linewidth=1.2)
            ax.axvline(k * n - 0.5, color="k", linewidth=1.2)
        blocks = [k * n + (n - 1) / 2 for k in range(n)]
        ax.set_xticks(blocks, [f"{v:.0f}" for v in deg[1]])
        ax.set_yticks(blocks, [f"{v:.0f}" for v in deg[0]])
        ax.set_xlabel(f"joint 2, {names[1]} [deg]: block column")
        ax.set_ylabel(f"joint 1, {names[0]} [deg]: block row")
        top, right = ax.secondary_xaxis("top"), ax.secondary_yaxis("right")
        top.set_xticks(range(n), [f"{v:.0f}" for v in deg[3]], fontsize=6.5, rotation=90)
        right.set_yticks(range(n), [f"{v:.0f}" for v in deg[2]], fontsize=6.5)
        top.set_xlabel(f"joint 4, {names[3]} [deg]: column within a block", fontsize=8)
        right.set_ylabel(f"joint 3, {names[2]} [deg]: row within a block", fontsize=8)
        ax.set_title(f"{name}\n{heatmap_summary(delta, success, grid.num_poses)}", fontsize=9)
    fig.colorbar(
        im, ax=list(axes), shrink=0.8, extend="min", label="ΔM = (Mcf_free − Mcf_policy) / Mcf_free [%]"
    )
    if missing.any():
        fig.legend(
            handles=[Patch(**NOT_EVALUATED, label=f"not evaluated ({int(missing.sum())} poses)")],
            loc="outside lower center",
            fontsize=8,
        )
    return fig


def read_per_pose_csv(path: Path, grid: PoseGrid) -> tuple[np.ndarray, dict[str, tuple[np.ndarray, ...]]]:
    """Pose ids and per method (ΔM, success) of a :func:`write_per_pose_csv` file of ``grid``'s poses
    (their start values, or their grid values in a file from before the colliding poses moved)."""
    with Path(path).open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} lists no pose")
    head = list(rows[0])
    expected = [f"q_{n}" for n in grid.joint_names]
    if head[:1] != ["pose_id"] or head[5:9] != expected:
        raise ValueError(f"{path}: joint columns {head[5:9]}, expected {expected} (another pose grid?)")
    ids = np.array([int(r["pose_id"]) for r in rows], dtype=np.int64)
    q = np.array([[float(r[c]) for c in expected] for r in rows])
    if (
        ids.min() < 0
        or ids.max() >= grid.num_poses
        or not any(np.allclose(q, values[ids], atol=1e-9) for values in (start_poses(grid), grid.poses))
    ):
        raise ValueError(f"{path}: its poses are not those of the pose grid ({grid.describe()})")
    names = [c[len("delta[") : -1] for c in head if c.startswith("delta[")]
    return ids, {
        n: (
            np.array([float(r[f"delta[{n}]"]) for r in rows]),
            np.array([int(r[f"success[{n}]"]) for r in rows], dtype=bool),
        )
        for n in names
    }


def replot_delta_heatmap(per_pose_csv: Path, grid: PoseGrid, commit: str | None = None) -> Path:
    """Redraw ``<stem>_delta_heatmap.png`` from ``<stem>_per_pose.csv``, without simulating.

    When ``<stem>.meta.json`` exists, the CSV must be the one it lists (its sha256), and the
    heatmap's hash is updated there, so that :func:`outputs_complete` still holds; the replot's
    command and ``commit`` (default: the checkout's) are recorded under ``heatmap_replotted``. A
    figure equal to the one the meta lists leaves the meta as it is: nothing changed to record.
    """
    from warpfall.provenance import command_line, git_commit

    per_pose_csv = Path(per_pose_csv)
    if not per_pose_csv.name.endswith("_per_pose.csv"):
        raise ValueError(f"{per_pose_csv} is not a <stem>_per_pose.csv file of evaluate.py")
    stem = per_pose_csv.name[: -len("_per_pose.csv")]
    meta_path = per_pose_csv.with_name(f"{stem}.meta.json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else None
    if (
        meta is not None
        and "per_pose" in meta.get("sha256", {})
        and file_sha256(per_pose_csv) != meta["sha256"]["per_pose"]
    ):
        raise ValueError(f"{per_pose_csv} is not the per-pose CSV that {meta_path} lists (sha256 differs)")
    pose_ids, methods = read_per_pose_csv(per_pose_csv, grid)
    out = per_pose_csv.with_name(f"{stem}_delta_heatmap.png")
    atomic_save_figure(delta_heatmap_figure(grid, pose_ids, methods), out, dpi=110)
    if meta is not None and meta.get("sha256", {}).get("heatmap") != file_sha256(out):
        meta.setdefault("outputs", {}).setdefault("heatmap", str(out))
        meta.setdefault("sha256", {})["heatmap"] = file_sha256(out)
        meta["heatmap_replotted"] = {
            "command": command_line(),
            "commit": commit or git_commit(),
        }
        atomic_write_text(meta_path, json.dumps(meta, indent=2) + "\n")
    return out


def write_outputs(out_dir: Path, stem: str, grid: PoseGrid, result: dict, kind: str, extra: dict) -> dict:
    """Tables (md/csv/json), the joint-overload table below them (and in ``<stem>_overload.*``), the
    per-pose CSV and the heatmap; returns the written paths."""
    rows = {name: r["comparison"] for name, r in result["methods"].items()}
    overload = result_overload(result)
    faults = fault_note(result)
    note = format_overload_table(overload) + (f"\nSimulation faults:\n{faults}" if faults else "")
    paths = {k: str(v) for k, v in write_tables(rows, out_dir / stem, kind=kind, note=note).items()}
    paths.update(
        {k: str(v) for k, v in write_overload_tables(overload, out_dir / f"{stem}_overload").items()}
    )
    paths["per_pose"] = str(write_per_pose_csv(out_dir / f"{stem}_per_pose.csv", grid, result))
    if kind == "iv":
        paths["heatmap"] = str(plot_delta_heatmaps(out_dir / f"{stem}_delta_heatmap.png", grid, result))
    write_meta(out_dir / f"{stem}.meta.json", paths, result, extra)
    return paths


def write_meta(path: Path, paths: dict, result: dict, extra: dict) -> Path:
    """The meta file of a set of tables, written last, with the hash of every output (``paths``): a
    set is complete when they match. ``extra`` holds the provenance and the evaluation's settings;
    ``sources_sha256`` the hashes of the evaluated policy files."""
    meta = {
        **extra,
        "outputs": paths,
        "sha256": {k: file_sha256(Path(v)) for k, v in paths.items()},
        "sources": {n: r["sources"] for n, r in result["methods"].items()},
        # the evaluated policy files' hashes, aligned with "sources": the report checks them against
        # the committed files (warpfall.study.report.sources)
        "sources_sha256": {
            n: [file_sha256(Path(f)) if Path(f).is_file() else None for f in r["sources"]]
            for n, r in result["methods"].items()
        },
        "faults": {n: {"count": len(f), "pose_episode": f} for n, f in result["faults"].items()},
    }
    return atomic_write_text(path, json.dumps(meta, indent=2) + "\n")


def outputs_complete(meta_path: Path) -> bool:
    """Whether the outputs listed in an evaluation's ``.meta.json`` are the ones it wrote.

    Each output is written atomically and the meta file last, so an evaluation interrupted
    midway leaves either the previous complete set or outputs that do not match their meta.
    """
    meta = json.loads(Path(meta_path).read_text())
    base = Path(meta_path).parent
    for key, digest in meta.get("sha256", {}).items():
        p = base / Path(meta["outputs"][key]).name
        if not p.is_file() or file_sha256(p) != digest:
            return False
    return bool(meta.get("sha256"))
