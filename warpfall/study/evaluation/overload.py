"""Joint overload: the damage a robot designer looks at first, beside the paper's contact forces.

For every episode and every joint of :data:`~warpfall.sim.robot.LOADED_JOINTS` (the 14 actuated
joints and the 6 passive fingers) the environment keeps the peak |torque| the joint carried about
its axis (drive + end stop + friction loss + passive, :mod:`kernels.damage`). Over the joint's
rating (:func:`~warpfall.sim.robot.joint_ratings`: an actuated joint's effort limit, a finger's
assumed 1.5 N m) that is its overload ratio. Per joint group (shoulder, elbow, wrist, finger; both
arms) an episode's ratio is the largest of its joints'. A pass (free fall or a method) is summed up
by, per group, the median ratio over episodes and the share of episodes over 1x and over 2x the
rating (the last with a 95 % percentile-bootstrap interval over poses, whose episodes share a
start), and by the mean number of joints over twice their rating per episode. Beside it, which
body lands: the share of episodes whose impact body (the body of the largest contact force, Mcf)
is each body kind, both arms and every finger counted together.

No momentary factor is applied: a ratio of 2 means twice the continuous rating. A drive alone can
exceed its effort limit; at its clamp the joint's friction loss adds up to 1 % (wrist: 6.05 of
6 N m), so a ratio just over 1 is a saturated drive, and over 2 the end stops' work.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from warpfall.io import atomic_write_text
from warpfall.sim import robot
from warpfall.study.protocol.metrics import PoseBootstrap, pose_mean_mcf

GROUPS = tuple(robot.JOINT_GROUPS)
"""The joint groups of the table, in order: shoulder, elbow, wrist, finger."""

OVER = (1.0, 2.0)
"""The rating multiples whose exceedance shares are reported."""


def overload_ratios(joint_peak: np.ndarray) -> np.ndarray:
    """``(episodes, 20)`` peak |torque| [N m] -> the same over each joint's rating [1]."""
    peak = np.asarray(joint_peak, np.float64)
    if peak.ndim != 2 or peak.shape[1] != len(robot.LOADED_JOINTS):
        raise ValueError(f"joint peaks must be (episodes, {len(robot.LOADED_JOINTS)}), got {peak.shape}")
    return peak / np.asarray(robot.joint_ratings())


def group_ratios(joint_peak: np.ndarray) -> dict[str, np.ndarray]:
    """Each group's overload ratio per episode ``(episodes,)``: the largest of its joints'."""
    ratio = overload_ratios(joint_peak)
    return {g: ratio[:, slots].max(axis=1) for g, slots in robot.joint_group_slots().items()}


def pose_share_over(
    episodes: Mapping[str, np.ndarray], pose_ids: np.ndarray, group: str = "wrist", multiple: float = 2.0
) -> np.ndarray:
    """Per pose of ``pose_ids`` (in that order), the share of its episodes without a fault whose
    ``group`` ratio is over ``multiple`` (NaN for a pose with no such episode): the per-pose
    column beside ΔM, so that a table by cluster can say where the joints are overloaded."""
    ok = ~np.asarray(episodes["fault"], bool)
    over = group_ratios(np.asarray(episodes["joint_peak"])[ok])[group] > multiple
    poses, ids = np.asarray(episodes["pose_id"])[ok], np.asarray(pose_ids)
    n = int(max(poses.max(initial=-1), ids.max(initial=-1))) + 1
    return pose_mean_mcf(poses, over.astype(np.float64), n, allow_missing=True)[ids]  # any per-pose mean


def body_kind(name: str) -> str:
    """A robot body's kind without its side or index: ``r_forearm`` -> ``forearm``, ``l_finger_2``
    -> ``finger``, ``r_wrist_1_link`` -> ``wrist``, ``torso`` -> ``torso``."""
    kind = name[2:] if name[:2] in ("l_", "r_") else name
    for prefix in ("finger", "wrist", "shoulder", "omniwheel"):
        if kind.startswith(prefix):
            return prefix
    return kind.removesuffix("_link")


def impact_body_shares(impact_body: np.ndarray, body_names: tuple[str, ...] | list[str]) -> dict[str, float]:
    """Share of episodes per impact body kind (:func:`body_kind`), largest first; an index outside
    ``body_names`` (no contact) counts as ``"none"``."""
    b = np.asarray(impact_body, np.float64)
    if len(b) == 0:
        return {}
    kinds = [
        body_kind(body_names[int(i)]) if np.isfinite(i) and 0 <= i < len(body_names) else "none" for i in b
    ]
    names, counts = np.unique(np.asarray(kinds), return_counts=True)
    order = np.argsort(-counts, kind="stable")
    return {str(names[i]): float(counts[i] / len(kinds)) for i in order}


def summarize_overload(
    episodes: Mapping[str, np.ndarray],
    bootstrap: int = 2000,
    seed: int = 0,
    confidence: float = 0.95,
    body_names: tuple[str, ...] | list[str] | None = None,
) -> dict[str, Any]:
    """The overload summary of one pass from its episodes
    (:func:`~warpfall.study.protocol.episodes.run_fixed_episodes` output: ``joint_peak``, ``pose_id``,
    ``fault``, ``impact_body``); faulted episodes are left out.

    Returns ``{"episodes": n, "joints_over_2x": mean count, "groups": {group: {"median": ratio,
    "over_1x": share, "over_2x": share, "over_2x_ci": [low, high]}}}`` (shares as fractions), and
    with ``body_names`` (the env's ``layout.body_names``) ``"impact_bodies"``:
    :func:`impact_body_shares`.
    """
    ok = ~np.asarray(episodes["fault"], bool)
    peak = np.asarray(episodes["joint_peak"])[ok]
    poses = np.asarray(episodes["pose_id"])[ok]
    if len(peak) == 0:
        raise ValueError("no episode without a fault to sum up")
    ratios = group_ratios(peak)
    resampled = PoseBootstrap(poses, bootstrap, seed, confidence)  # all episodes of each drawn pose
    groups = {}
    for g, r in ratios.items():
        groups[g] = {
            "median": float(np.median(r)),
            "over_1x": float(np.mean(r > 1.0)),
            "over_2x": float(np.mean(r > 2.0)),
            "over_2x_ci": resampled.interval(r > 2.0),
        }
    out = {
        "episodes": int(len(peak)),
        "joints_over_2x": float(np.mean((overload_ratios(peak) > 2.0).sum(axis=1))),
        "groups": groups,
    }
    if body_names is not None:
        out["impact_bodies"] = impact_body_shares(np.asarray(episodes["impact_body"])[ok], body_names)
    return out


def result_overload(result: dict) -> dict[str, dict[str, Any]]:
    """Free fall's and every method's summary from an evaluation result
    (:func:`warpfall.study.evaluation.run.evaluate_methods`), in table order; with the impact bodies
    where the result names its bodies (``result["body_names"]``)."""
    names = result.get("body_names")
    rows = {"Free fall": summarize_overload(result["free_episodes"], body_names=names)}
    for name, r in result["methods"].items():
        rows[name] = summarize_overload(r["episodes"], body_names=names)
    return rows


def ratings_note() -> str:
    """The joint ratings as the tables' captions state them (the fingers' is an assumption)."""
    fingers = robot.joint_ratings()[-1]
    return f"effort limit: shoulder 40/40/25, elbow 25, wrist 6 N m; passive fingers {fingers:g} N m, assumed"


def format_overload_table(rows: Mapping[str, Mapping[str, Any]]) -> str:
    """Markdown: per pass, each group's median peak/rating and its share of episodes over 2x (with
    the interval), and the mean number of the 20 joints over their rating per episode."""
    caption = (
        "Joint overload (beyond the paper): an episode's peak |torque| about each joint's axis (drive + "
        f"end stop + friction + passive) over its rating ({ratings_note()}), the largest of each group's "
        "joints (both arms). Cells: median ratio over episodes; share of episodes over 2x [95% CI, "
        "bootstrap over poses]. Last column: mean number of the 20 joints over 2x per episode."
    )
    header = ["Pass", *(f"{g}: median, > 2x (%)" for g in GROUPS), "joints > 2x"]
    lines = [caption, "", "| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for name, row in rows.items():
        cells = [name]
        for g in GROUPS:
            s = row["groups"][g]
            lo, hi = s["over_2x_ci"]
            cells.append(f"{s['median']:.2f}, {100 * s['over_2x']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]")
        cells.append(f"{row['joints_over_2x']:.2f}")
        lines.append("| " + " | ".join(cells) + " |")
    landing = format_landing_table(rows)
    return "\n".join(lines) + "\n" + (f"\n{landing}" if landing else "")


def format_landing_table(rows: Mapping[str, Mapping[str, Any]], top: int = 4) -> str:
    """Markdown: per pass, the ``top`` body kinds that most often carry the largest contact force,
    with their shares of episodes; empty when no row has its impact bodies."""
    rows = {k: v for k, v in rows.items() if "impact_bodies" in v}
    if not rows:
        return ""
    lines = [
        "Which body lands: the body kind of each episode's largest contact force (Mcf), both arms "
        "together, share of episodes.",
        "",
        "| Pass | impact bodies (share of episodes) |",
        "|---|---|",
    ]
    for name, row in rows.items():
        shares = list(row["impact_bodies"].items())[:top]
        lines.append(f"| {name} | " + ", ".join(f"{b} {100 * s:.0f} %" for b, s in shares) + " |")
    return "\n".join(lines) + "\n"


def write_overload_tables(rows: Mapping[str, Mapping[str, Any]], stem_path: str | os.PathLike[str]) -> dict:
    """``<stem>.md`` (:func:`format_overload_table`), ``.csv`` (one row per pass and group) and
    ``.json`` (the summaries), each atomically; returns their paths by key."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["pass", "group", "episodes", "median", "over_1x", "over_2x", "over_2x_ci_low", "over_2x_ci_high"]
    )
    for name, row in rows.items():
        for g in GROUPS:
            s = row["groups"][g]
            w.writerow(
                [name, g, row["episodes"], *(repr(s[k]) for k in ("median", "over_1x", "over_2x"))]
                + [repr(v) for v in s["over_2x_ci"]]
            )
    doc = {
        "ratings_N_m": dict(zip(robot.LOADED_JOINTS, robot.joint_ratings(), strict=True)),
        "groups": {g: list(robot.JOINT_GROUPS[g]) for g in GROUPS},
        "rows": dict(rows),
    }
    stem = os.fspath(stem_path)
    return {
        "overload_md": atomic_write_text(stem + ".md", format_overload_table(rows)),
        "overload_csv": atomic_write_text(stem + ".csv", buf.getvalue()),
        "overload_json": atomic_write_text(stem + ".json", json.dumps(doc, indent=1) + "\n"),
    }


def read_overload_json(path: Path) -> dict[str, dict[str, Any]]:
    """The summaries written by :func:`write_overload_tables`, by pass."""
    return json.loads(Path(path).read_text())["rows"]
