"""The report's sim-to-sim section: every committed ``sim2sim.json`` (``python -m
warpfall.study.sim2sim``, docs/DEPLOY.md), a policy in MuJoCo's C simulator beside MuJoCo Warp on
the same start states, one row per run.

A run names the policy file it exported and that file's SHA-256; a row whose file has been replaced
under ``policies/`` since says so, as the replaced tables at the report's top do. The section is
empty when no sim-to-sim run is committed.
"""

from __future__ import annotations

import json
from pathlib import Path

from warpfall.io import file_sha256
from warpfall.study.evaluation.tables import pct
from warpfall.study.report.sources import committed_path, shown

RESULT = "sim2sim.json"


def sim2sim_runs(res: Path) -> list[Path]:
    """The folders under ``res`` (one or two levels down: archived sets too) that hold a sim-to-sim
    run with its meta file, in path order."""
    found = [*Path(res).glob(f"sim2sim*/{RESULT}"), *Path(res).glob(f"*/sim2sim*/{RESULT}")]
    return sorted(p.parent for p in found if (p.parent / "sim2sim.meta.json").is_file())


def policy_cell(meta: dict, policies: Path) -> str:
    """The exported policy's name, and ``(replaced since)`` where the committed file differs from the
    one the run recorded."""
    name = meta.get("policy", "?")
    path = committed_path(name, policies)
    replaced = path is not None and path.is_file() and file_sha256(path) != meta.get("policy_sha256")
    return f"`{name}`" + (" (replaced since)" if replaced else "")


def _tdm(s: dict) -> str:
    return f"{pct(s['TdM'], '+.1f')} [{pct(s['TdM_ci_low'], '+.1f')}, {pct(s['TdM_ci_high'], '+.1f')}]"


def _pair(overall: dict, key) -> str:
    """``Warp / MuJoCo C`` of ``key(side)`` for the policy."""
    return " / ".join(key(overall["overload"]["policy"][side]) for side in ("warp", "mjc"))


def sim2sim_row(folder: Path, res: Path, policies: Path) -> str:
    """One run as a markdown table row."""
    meta = json.loads((folder / "sim2sim.meta.json").read_text())
    o = json.loads((folder / RESULT).read_text())["overall"]
    lo, hi = o["TdM_gap_ci"]
    gap = f"{pct(o['TdM_gap'], '+.1f')} [{pct(lo, '+.1f')}, {pct(hi, '+.1f')}]"
    wrist = _pair(o, lambda s: pct(s["groups"]["wrist"]["over_2x"], ".0f"))
    joints = _pair(o, lambda s: f"{s['joints_over_2x']:.2f}")
    faults = f", {o['faulted_episodes']} faulted" if o.get("faulted_episodes") else ""
    return (
        f"| `{shown(res, folder)}/` | {policy_cell(meta, policies)} | {o['poses']} x "
        f"{o['episodes'] // max(o['poses'], 1)}{faults} | {_tdm(o['warp'])} | {_tdm(o['mjc'])} | {gap} | "
        f"{pct(o['warp']['TS'], '.0f')} / {pct(o['mjc']['TS'], '.0f')} | "
        f"{pct(o['same_impact_body_policy'], '.0f')} | {wrist} | {joints} |"
    )


def sim2sim_section(res: Path, policies: Path) -> list[str]:
    """Markdown lines: one row per committed sim-to-sim run; ``[]`` without any."""
    folders = sim2sim_runs(res)
    if not folders:
        return []
    return [
        "",
        "## Beyond the paper: the policy in a second simulator (MuJoCo C)",
        "",
        "The exported ONNX policy acts in MuJoCo's own C simulator (float64, dense constraint "
        "Jacobian) on the MJCF that Newton writes from the same model, from the same start states as "
        "in MuJoCo Warp (a seeded orthogonal array of the grid poses, keyed `pose * 20 + episode`), "
        "with free fall in both; each simulator's TΔM is against its own free fall and the gap is "
        "paired by episode (`python -m warpfall.study.sim2sim`, docs/DEPLOY.md; each folder's README "
        "reads its run). Percent; intervals are 95 % bootstrap over poses.",
        "",
        "| run | policy | poses x episodes | TΔM, Warp | TΔM, MuJoCo C | MuJoCo C − Warp | TS, Warp / C | "
        "same impact body, policy | wrist > 2x, Warp / C | joints > 2x per episode, Warp / C |",
        "|---|---|---|---|---|---|---|---:|---|---|",
        *(sim2sim_row(f, res, policies) for f in folders),
    ]
