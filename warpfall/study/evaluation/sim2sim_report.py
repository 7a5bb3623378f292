"""The sim-to-sim table: per pose and overall, Warp (Newton + MuJoCo Warp) beside MuJoCo C.

Per pose: the mean Mcf of free fall and of the policy in each simulator, ΔM in each, and the share
of episodes whose impact body is the same in both. Overall: TΔM, TS and the Mcf ratio in each
simulator on the same poses (:func:`warpfall.study.protocol.metrics.compare_to_free_fall`), the paired
bootstrap interval of the TΔM gap, and per-episode gaps of Mcf and impact time. An episode that
faulted in either simulator is left out of both, so that every comparison stays paired.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from warpfall.io import atomic_write_text
from warpfall.study.protocol.metrics import bootstrap_resamples, compare_to_free_fall, interval_percentiles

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
    """One row per (pose, episode, pass, simulator): the episode statistics."""
    buf = io.StringIO()
    keys = ("r_eb", "r_ej", "mcf", "impact_body", "impact_time", "length", "time_limit", "fault")
    wr = csv.writer(buf)
    wr.writerow(["pose_id", "episode", "pass", "sim", *keys, "impact_body_name"])
    pose_of, episode = result["pairs"]
    for k, p in result["passes"].items():
        for s in SIMS:
            e = p[s]
            for i in range(len(pose_of)):
                b = e["impact_body"][i]
                name = (
                    result["body_names"][int(b)]
                    if np.isfinite(b) and 0 <= b < len(result["body_names"])
                    else ""
                )
                wr.writerow([int(pose_of[i]), int(episode[i]), k, s, *(_num(e[c][i]) for c in keys), name])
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
