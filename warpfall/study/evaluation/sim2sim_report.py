"""The sim-to-sim table: per pose and overall, Warp (Newton + MuJoCo Warp) beside MuJoCo C.

Per pose: the mean Mcf of free fall and of the policy in each simulator, ΔM in each, and the share
of episodes whose impact body is the same in both. Overall: TΔM, TS and the Mcf ratio in each
simulator on the same poses (:func:`warpfall.study.protocol.metrics.compare_to_free_fall`), the paired
bootstrap interval of the TΔM gap, and per-episode gaps of Mcf and impact time. An episode that
faulted in either simulator is left out of both, so that every comparison stays paired.

The joint overload, the second damage measure (:mod:`~warpfall.study.evaluation.overload`): per
simulator and pass, each joint group's share of episodes over twice its rating (bootstrap over
poses) and the mean number of joints over 2x (:func:`~warpfall.study.evaluation.overload.summarize_overload`);
per episode, how the two simulators' group ratios and over-2x flags agree (:func:`overload_agreement`).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np

from warpfall.io import atomic_write_text
from warpfall.sim import robot
from warpfall.study.evaluation.overload import (
    GROUPS,
    group_ratios,
    overload_ratios,
    ratings_note,
    summarize_overload,
)
from warpfall.study.protocol.metrics import (
    PoseBootstrap,
    bootstrap_resamples,
    compare_to_free_fall,
    interval_percentiles,
)

OUTPUTS = (
    "sim2sim.md",
    "sim2sim.json",
    "sim2sim_episodes.csv",
    "sim2sim.meta.json",
    "miroki.xml",
    "policy.onnx",
)
SIMS = ("warp", "mjc")
SIM_NAMES = {"warp": "Warp (MuJoCo Warp)", "mjc": "MuJoCo C"}
BOOTSTRAP = 2000


def _pose_means(values: np.ndarray, pose_of: np.ndarray, pose_ids: np.ndarray, ok: np.ndarray) -> np.ndarray:
    return np.array(
        [values[(pose_of == p) & ok].mean() if ((pose_of == p) & ok).any() else np.nan for p in pose_ids]
    )


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> list[float]:
    """The Wilson score interval of a share ``successes / n`` (SciPy's; ``[nan, nan]`` for ``n = 0``)."""
    if n <= 0:
        return [math.nan, math.nan]
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence, method="wilson")
    return [float(ci.low), float(ci.high)]


def _rel_gap(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """``(b - a) / a`` per episode: median, mean abs and max abs (episodes with ``a = 0`` left out)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    keep = a > 0
    if not keep.any():
        return dict.fromkeys(("median", "mean_abs", "max_abs"), math.nan)
    rel = (b[keep] - a[keep]) / a[keep]
    return {
        "median": float(np.median(rel)),
        "mean_abs": float(np.abs(rel).mean()),
        "max_abs": float(np.abs(rel).max()),
    }


def overload_agreement(
    peak_a: np.ndarray,
    peak_b: np.ndarray,
    pose_of: np.ndarray,
    bootstrap: int = BOOTSTRAP,
    seed: int = 0,
    confidence: float = 0.95,
) -> dict:
    """Per-episode agreement of two simulators' joint overload on the same episodes: joint peaks
    ``peak_a`` and ``peak_b`` ``(episodes, 20)`` [N m] (``a`` the reference, Warp), ``pose_of`` each
    episode's pose. Faulted episodes are the caller's to leave out.

    Per group of :data:`~warpfall.study.evaluation.overload.GROUPS` (its ratio: the largest of its
    joints', :func:`~warpfall.study.evaluation.overload.group_ratios`): ``rel_gap``, the median, mean
    abs and max abs of ``(b - a) / a``; ``same_over_2x``, the share of episodes over 2x in both or in
    neither, with its Wilson interval over episodes ``same_over_2x_ci``; ``over_2x_gap``, the share
    over 2x in ``b`` minus that in ``a``, with a paired bootstrap interval over poses (all episodes
    of each drawn pose, as the TΔM gap's) ``over_2x_gap_ci``. And ``joints_over_2x_gap``: the mean
    number of the 20 joints over 2x per episode, ``b`` minus ``a``, with the same kind of interval.
    """
    pa, pb = np.asarray(peak_a, np.float64), np.asarray(peak_b, np.float64)
    if pa.shape != pb.shape or len(pa) != len(pose_of) or len(pa) == 0:
        raise ValueError(
            f"paired peaks of the same episodes needed, got {pa.shape}, {pb.shape}, {len(pose_of)}"
        )
    ra, rb = group_ratios(pa), group_ratios(pb)
    mean_ci = PoseBootstrap(pose_of, bootstrap, seed, confidence).interval

    groups = {}
    for g in GROUPS:
        fa, fb = ra[g] > 2.0, rb[g] > 2.0
        same = int((fa == fb).sum())
        gap = fb.astype(np.float64) - fa.astype(np.float64)
        groups[g] = {
            "rel_gap": _rel_gap(ra[g], rb[g]),
            "same_over_2x": same / len(fa),
            "same_over_2x_ci": wilson_interval(same, len(fa), confidence),
            "over_2x_gap": float(gap.mean()),
            "over_2x_gap_ci": mean_ci(gap),
        }
    joints = (overload_ratios(pb) > 2.0).sum(axis=1) - (overload_ratios(pa) > 2.0).sum(axis=1)
    return {
        "episodes": len(pa),
        "groups": groups,
        "joints_over_2x_gap": float(joints.mean()),
        "joints_over_2x_gap_ci": mean_ci(joints),
    }


def _overload(result: dict, ok: np.ndarray) -> tuple[dict, dict]:
    """Each simulator's overload summary per pass (and of the open-loop replay), and the per-episode
    agreement of MuJoCo C with Warp, on the episodes ``ok`` (and not faulted in the replay)."""
    pose_of = result["pairs"][0]
    runs = {k: dict(p) for k, p in result["passes"].items()}
    if "replay" in result:
        runs["replay"] = {"warp": result["passes"]["policy"]["warp"], "mjc": result["replay"]}
    summary, agreement = {}, {}
    for k, p in runs.items():
        keep = ok & ~p["mjc"]["fault"]
        sims = ("mjc",) if k == "replay" else SIMS
        summary[k] = {
            s: summarize_overload(
                {"joint_peak": p[s]["joint_peak"], "pose_id": pose_of, "fault": ~keep}, bootstrap=BOOTSTRAP
            )
            for s in sims
        }
        agreement[k] = overload_agreement(
            p["warp"]["joint_peak"][keep], p["mjc"]["joint_peak"][keep], pose_of[keep]
        )
    return summary, agreement


def summarise(result: dict) -> dict:
    """Per-pose rows and overall quantities of :func:`warpfall.study.evaluation.sim2sim.run`'s result."""
    pose_ids, (pose_of, _) = result["pose_ids"], result["pairs"]
    passes, names = result["passes"], result["body_names"]
    ok = np.ones(len(pose_of), bool)
    for p in passes.values():
        for s in SIMS:
            ok &= ~p[s]["fault"]
    mean = {(k, s): _pose_means(passes[k][s]["mcf"], pose_of, pose_ids, ok) for k in passes for s in SIMS}
    has = np.isfinite(mean[("free", "warp")])
    delta = {s: (mean[("free", s)] - mean[("policy", s)]) / mean[("free", s)] for s in SIMS}
    same_body = {k: passes[k]["warp"]["impact_body"] == passes[k]["mjc"]["impact_body"] for k in passes}
    rows = []
    for i, p in enumerate(pose_ids):
        sel = (pose_of == p) & ok
        rows.append(
            {
                "pose_id": int(p),
                "episodes": int(sel.sum()),
                **{f"mcf_{k}_{s}": float(mean[(k, s)][i]) for k in passes for s in SIMS},
                **{f"dM_{s}": float(delta[s][i]) for s in SIMS},
                **{
                    f"same_body_{k}": float(same_body[k][sel].mean()) if sel.any() else float("nan")
                    for k in passes
                },
                **{
                    f"body_{k}_{s}": _mode_name(passes[k][s]["impact_body"][sel], names)
                    for k in passes
                    for s in SIMS
                },
            }
        )
    cmp = {s: compare_to_free_fall(mean[("free", s)][has], mean[("policy", s)][has], BOOTSTRAP) for s in SIMS}
    resample = bootstrap_resamples(int(has.sum()), BOOTSTRAP, 0)
    gap = delta["mjc"][has] - delta["warp"][has]
    gap_ci = np.percentile(gap[resample].mean(axis=1), interval_percentiles(0.95))
    overall = {"poses": int(has.sum()), "episodes": int(ok.sum()), "faulted_episodes": int((~ok).sum())}
    for s in SIMS:
        overall[s] = {**{k: v for k, v in cmp[s].summary().items() if k != "num_poses"}}
        for k in passes:
            e = passes[k][s]
            overall[s][f"mean_mcf_{k}"] = float(e["mcf"][ok].mean())
            overall[s][f"mean_impact_time_{k}"] = float(e["impact_time"][ok].mean())
            overall[s][f"mean_length_{k}"] = float(e["length"][ok].mean())
            overall[s][f"time_limit_{k}"] = int(np.asarray(e["time_limit"], bool)[ok].sum())
    overall["TdM_gap"] = float(gap.mean())
    overall["TdM_gap_ci"] = [float(gap_ci[0]), float(gap_ci[1])]
    for k in passes:
        w, m = passes[k]["warp"], passes[k]["mjc"]
        rel = (m["mcf"][ok] - w["mcf"][ok]) / w["mcf"][ok]
        overall[f"mcf_rel_gap_{k}"] = {
            "median": float(np.median(rel)),
            "mean_abs": float(np.abs(rel).mean()),
            "max_abs": float(np.abs(rel).max()),
        }
        overall[f"same_impact_body_{k}"] = float(same_body[k][ok].mean())
        overall[f"impact_time_gap_{k}"] = float(np.abs(m["impact_time"][ok] - w["impact_time"][ok]).mean())
        overall[f"pose_mcf_corr_{k}"] = _corr(mean[(k, "warp")][has], mean[(k, "mjc")][has])
    if "replay" in result:
        w, r = passes["policy"]["warp"], result["replay"]
        keep = ok & ~r["fault"]
        rel = (r["mcf"][keep] - w["mcf"][keep]) / w["mcf"][keep]
        overall["mcf_rel_gap_replay"] = {
            "median": float(np.median(rel)),
            "mean_abs": float(np.abs(rel).mean()),
            "max_abs": float(np.abs(rel).max()),
        }
        overall["same_impact_body_replay"] = float((r["impact_body"] == w["impact_body"])[keep].mean())
        overall["impact_time_gap_replay"] = float(np.abs(r["impact_time"] - w["impact_time"])[keep].mean())
    overall["overload"], overall["overload_agreement"] = _overload(result, ok)
    return {"rows": rows, "overall": overall}


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1]) if len(a) > 1 and a.std() > 0 and b.std() > 0 else float("nan")


def _mode_name(bodies: np.ndarray, names: tuple[str, ...]) -> str:
    if bodies.size == 0:
        return "-"
    vals, counts = np.unique(bodies.astype(int), return_counts=True)
    b = int(vals[np.argmax(counts)])
    return names[b] if 0 <= b < len(names) else "none"


def _replay_lines(o: dict) -> list[str]:
    """The open-loop row: the policy's Warp actions replayed in MuJoCo C, against Warp's policy run."""
    if "mcf_rel_gap_replay" not in o:
        return []
    g = o["mcf_rel_gap_replay"]
    return [
        "",
        "Policy's Warp actions replayed open loop in MuJoCo C, against Warp's policy episodes: Mcf gap "
        f"median {g['median']:+.1%}, mean abs {g['mean_abs']:.1%}, max abs {g['max_abs']:.1%}; "
        f"same impact body {o['same_impact_body_replay']:.0%}; mean abs impact-time gap "
        f"{o['impact_time_gap_replay']:.3f} s.",
    ]


def _share(x: float, ci: list[float]) -> str:
    return f"{100 * x:.0f} % [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def _gap(x: float, ci: list[float], scale: float = 100.0, fmt: str = "{:+.0f}") -> str:
    return f"{fmt.format(scale * x)} [{fmt.format(scale * ci[0])}, {fmt.format(scale * ci[1])}]"


def _overload_lines(o: dict) -> list[str]:
    """The joint-overload section: each simulator's shares over 2x, then their per-episode agreement."""
    if "overload" not in o:
        return []
    summ, agr = o["overload"], o["overload_agreement"]
    cols = [(k, s) for k in ("free", "policy") for s in SIMS] + (
        [("replay", "mjc")] if "replay" in summ else []
    )
    label = {"free": "free fall", "policy": "policy", "replay": "policy replayed open loop"}
    sim = {"warp": "Warp", "mjc": "MuJoCo C"}
    lines = [
        "",
        "Joint overload: an episode's peak |torque| about each joint's axis (drive + end stop + friction "
        f"loss + passive) over its rating ({ratings_note()}), the largest of each group's joints, both "
        "arms. Cells: share of "
        "episodes over 2x the rating [95 % CI, bootstrap over poses] (median ratio).",
        "",
        "| joint overload | " + " | ".join(f"{label[k]}, {sim[s]}" for k, s in cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for g in GROUPS:
        cells = []
        for k, s in cols:
            r = summ[k][s]["groups"][g]
            cells.append(f"{_share(r['over_2x'], r['over_2x_ci'])} ({r['median']:.2f})")
        lines.append(f"| {g} > 2x | " + " | ".join(cells) + " |")
    lines.append(
        "| mean joints > 2x per episode | "
        + " | ".join(f"{summ[k][s]['joints_over_2x']:.2f}" for k, s in cols)
        + " |"
    )
    keys = [k for k in ("free", "policy", "replay") if k in agr]
    lines += [
        "",
        "Per episode, MuJoCo C against Warp (the replay: against Warp's policy episodes). Ratio gap: "
        "(MuJoCo C - Warp) / Warp of the group's ratio, median and max abs; same flag: share of episodes "
        "over 2x in both or in neither [95 % Wilson interval over episodes]; share gap: MuJoCo C's share "
        "over 2x minus Warp's, points [95 % CI, paired bootstrap over poses].",
        "",
        "| per episode, MuJoCo C vs Warp | " + " | ".join(label[k] for k in keys) + " |",
        "|---|" + "---|" * len(keys),
    ]
    for g in GROUPS:
        a = {k: agr[k]["groups"][g] for k in keys}
        lines += [
            f"| {g} ratio gap: median, max abs | "
            + " | ".join(f"{a[k]['rel_gap']['median']:+.1%}, {a[k]['rel_gap']['max_abs']:.1%}" for k in keys)
            + " |",
            f"| {g} > 2x: same flag | "
            + " | ".join(_share(a[k]["same_over_2x"], a[k]["same_over_2x_ci"]) for k in keys)
            + " |",
            f"| {g} > 2x: share gap [points] | "
            + " | ".join(_gap(a[k]["over_2x_gap"], a[k]["over_2x_gap_ci"]) for k in keys)
            + " |",
        ]
    lines.append(
        "| joints > 2x per episode: gap | "
        + " | ".join(
            _gap(agr[k]["joints_over_2x_gap"], agr[k]["joints_over_2x_gap_ci"], 1.0, "{:+.2f}") for k in keys
        )
        + " |"
    )
    return lines


def _pair_row(o: dict, label: str, key: str, fmt: str) -> str:
    return f"| {label} | {fmt.format(o[key + '_free'])} | {fmt.format(o[key + '_policy'])} |"


def _pct(x: float) -> str:
    return f"{100 * x:+.1f} %"


def markdown(summary: dict, meta: dict) -> str:
    """The report's table: overall quantities, then one row per pose."""
    o, rows = summary["overall"], summary["rows"]
    w, m = o["warp"], o["mjc"]
    lines = [
        "# Sim-to-sim: MuJoCo C beside Newton / MuJoCo Warp",
        "",
        f"`{meta.get('command', '')}` (commit `{meta.get('commit', '?')}`, {meta.get('device_name', '')}); "
        f"{o['poses']} poses x {meta['episodes']} episodes, the same start states in both "
        f"({meta['start_key']}), {o['faulted_episodes']} episode(s) left out for a fault.",
        "",
        f"| quantity | {SIM_NAMES['warp']} | {SIM_NAMES['mjc']} | MuJoCo C - Warp |",
        "|---|---|---|---|",
    ]
    for label, key, fmt in (
        ("mean Mcf, free fall [N]", "mean_mcf_free", "{:.0f}"),
        ("mean Mcf, policy [N]", "mean_mcf_policy", "{:.0f}"),
        ("mean impact time, free fall [s]", "mean_impact_time_free", "{:.3f}"),
        ("mean impact time, policy [s]", "mean_impact_time_policy", "{:.3f}"),
        ("mean episode length, free fall [s]", "mean_length_free", "{:.2f}"),
        ("mean episode length, policy [s]", "mean_length_policy", "{:.2f}"),
    ):
        lines.append(
            f"| {label} | {fmt.format(w[key])} | {fmt.format(m[key])} | {fmt.format(m[key] - w[key])} |"
        )
    lines += [
        f"| TΔM | {_pct(w['TdM'])} [{_pct(w['TdM_ci_low'])}, {_pct(w['TdM_ci_high'])}] | {_pct(m['TdM'])} "
        f"[{_pct(m['TdM_ci_low'])}, {_pct(m['TdM_ci_high'])}] | {_pct(o['TdM_gap'])} "
        f"[{_pct(o['TdM_gap_ci'][0])}, {_pct(o['TdM_gap_ci'][1])}] (paired) |",
        f"| TS (policy beats free fall) | {100 * w['TS']:.0f} % | {100 * m['TS']:.0f} % | |",
        f"| Mcf ratio policy / free fall | {w['mcf_ratio']:.3f} | {m['mcf_ratio']:.3f} | |",
        "",
        "| per episode, MuJoCo C vs Warp | free fall | policy |",
        "|---|---|---|",
        "| Mcf gap (MuJoCo C - Warp) / Warp: median, mean abs, max abs | "
        + " | ".join(
            "{median:+.1%}, {mean_abs:.1%}, {max_abs:.1%}".format(**o[f"mcf_rel_gap_{k}"])
            for k in ("free", "policy")
        )
        + " |",
        _pair_row(o, "same impact body", "same_impact_body", "{:.0%}"),
        _pair_row(o, "mean abs impact-time gap [s]", "impact_time_gap", "{:.3f}"),
        _pair_row(o, "correlation of per-pose mean Mcf", "pose_mcf_corr", "{:.3f}"),
        *_replay_lines(o),
        *_overload_lines(o),
        "",
        "Solver differences beyond the model: " + "; ".join(meta["solver_differences"]) + ".",
        "",
        "| pose | free Warp [N] | free MuJoCo C [N] | policy Warp [N] | policy MuJoCo C [N] | ΔM Warp "
        "| ΔM MuJoCo C | same body free / policy | impact body free (Warp / C) "
        "| impact body policy (Warp / C) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['pose_id']} | {r['mcf_free_warp']:.0f} | {r['mcf_free_mjc']:.0f} | "
            f"{r['mcf_policy_warp']:.0f} | {r['mcf_policy_mjc']:.0f} | {_pct(r['dM_warp'])} | "
            f"{_pct(r['dM_mjc'])} | {r['same_body_free']:.0%} / {r['same_body_policy']:.0%} | "
            f"{r['body_free_warp']} / {r['body_free_mjc']} | "
            f"{r['body_policy_warp']} / {r['body_policy_mjc']} |"
        )
    return "\n".join(lines) + "\n"


def episodes_csv(result: dict) -> str:
    """One row per (pose, episode, pass, simulator): the episode statistics, each joint group's
    overload ratio (``ratio_<group>``), the number of joints over 2x their rating, and each loaded
    joint's peak |torque| [N m] (``peak_<joint>``); the open-loop replay as pass ``replay``, sim
    ``mjc``."""
    buf = io.StringIO()
    keys = ("r_eb", "r_ej", "mcf", "impact_body", "impact_time", "length", "time_limit", "fault")
    wr = csv.writer(buf)
    wr.writerow(
        [
            "pose_id",
            "episode",
            "pass",
            "sim",
            *keys,
            "impact_body_name",
            *(f"ratio_{g}" for g in GROUPS),
            "joints_over_2x",
            *(f"peak_{j}" for j in robot.LOADED_JOINTS),
        ]
    )
    pose_of, episode = result["pairs"]
    runs = [(k, s, p[s]) for k, p in result["passes"].items() for s in SIMS]
    if "replay" in result:
        runs.append(("replay", "mjc", result["replay"]))
    for k, s, e in runs:
        ratios = group_ratios(e["joint_peak"])
        over = (overload_ratios(e["joint_peak"]) > 2.0).sum(axis=1)
        for i in range(len(pose_of)):
            b = e["impact_body"][i]
            name = (
                result["body_names"][int(b)] if np.isfinite(b) and 0 <= b < len(result["body_names"]) else ""
            )
            wr.writerow(
                [
                    int(pose_of[i]),
                    int(episode[i]),
                    k,
                    s,
                    *(_num(e[c][i]) for c in keys),
                    name,
                    *(_num(ratios[g][i]) for g in GROUPS),
                    int(over[i]),
                    *(_num(v) for v in e["joint_peak"][i]),
                ]
            )
    return buf.getvalue()


def _num(x):
    x = float(x)
    return int(x) if x.is_integer() else f"{x:.6g}"


def write_outputs(out: Path, result: dict, summary: dict, meta: dict) -> list[Path]:
    """``sim2sim.md``, ``sim2sim.json`` (summary), ``sim2sim_episodes.csv`` and ``sim2sim.meta.json``
    (provenance) in ``out``."""
    from warpfall.provenance import provenance

    meta = {**provenance(result["device"]), **meta}
    return [
        atomic_write_text(out / "sim2sim.md", markdown(summary, meta)),
        atomic_write_text(out / "sim2sim.json", json.dumps(summary, indent=1, allow_nan=True) + "\n"),
        atomic_write_text(out / "sim2sim_episodes.csv", episodes_csv(result)),
        atomic_write_text(out / "sim2sim.meta.json", json.dumps(meta, indent=1) + "\n"),
    ]
