"""The learning issue's checks in the report: the end rule on free falls, and the open-loop oracle
per pose beside the trained policies' ΔM on the same poses.

Both read what their scripts wrote (``scripts/check_end_rule.py``: ``end_rule/end_rule.json``;
``python -m warpfall.study.oracle``: ``oracle/oracle.json``) and the per-pose CSVs of ``evaluate.py``
(``motivating/j<N>/table_iv_per_pose.csv``); a section is left out when its file is missing.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

END_RULE_DIRS = ("end_rule", "end_rule_cpu")  # the GPU run first; the CPU one stands in without it
ISSUE_EPISODES = 625 * 20  # the learning issue's free-fall study for the end rule
POLICY_COLUMNS = (("single_j1", "motivating/j1"), ("single_j4", "motivating/j4"))  # method, evaluation


def end_rule_section(res: Path) -> list[str]:
    """How often each end rule's Mcf equals the Mcf of the full 5 s free fall."""
    path = next(
        (res / d / "end_rule.json" for d in END_RULE_DIRS if (res / d / "end_rule.json").is_file()), None
    )
    if path is None:
        return []
    d = json.loads(path.read_text())
    prov = d["provenance"]
    lines = [
        "",
        "## When an episode ends: the end rules on free falls",
        "",
        f"`{prov['command']}` at commit `{prov['commit'][:12]}` on {prov['device_name']}: "
        f"{d['poses']} poses x {d['episodes_per_pose']} paired free falls, each run to the 5 s limit "
        "(`time`), with training's `ground` rule and with the evaluation's `rest` rule.",
        "",
        "| end rule | Mcf = full-5 s Mcf | worst shortfall | episodes short by > 1 % | mean length [s] |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, r in d["rules"].items():
        lines.append(
            f"| {name} | {100 * r['exact_fraction']:.2f} % | {100 * r['worst_shortfall']:.2f} % | "
            f"{r['off_by_1pct']} of {r['episodes']} | {r['mean_length_s']:.2f} |"
        )
    verdict = "meets" if d["accepted"] else "misses"
    short = d["poses"] * d["episodes_per_pose"] < ISSUE_EPISODES
    lines += [
        "",
        f"On these episodes the `ground` rule {verdict} the learning issue's criterion (its Mcf equals "
        f"the full one on at least 99 % of the episodes, the others within 1 %)"
        + (", which asks for 625 poses x 20 episodes (GPU)" if short else "")
        + f"; {d['faulted']} faulted episodes left out.",
    ]
    return lines


def per_pose_delta(csv_path: Path, method: str) -> dict[int, float]:
    """``{pose id: ΔM}`` of ``method`` in an ``evaluate.py`` per-pose CSV (empty if the file is missing)."""
    if not csv_path.is_file():
        return {}
    with csv_path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    col = f"delta[{method}]"
    if not rows or col not in rows[0]:
        return {}
    return {int(r["pose_id"]): float(r[col]) for r in rows}


def oracle_section(res: Path) -> list[str]:
    """The oracle's ΔM per pose beside the §IV-D policies' ΔM on the same poses, and what it implies."""
    path = res / "oracle" / "oracle.json"
    if not path.is_file():
        return []
    d = json.loads(path.read_text())
    prov, cfg = d["provenance"], d["config"]
    ids = [int(p) for p in d["pose_ids"]]
    oracle = dict(zip(ids, d["delta_m"], strict=True))
    policies = {m: per_pose_delta(res / e / "table_iv_per_pose.csv", m) for m, e in POLICY_COLUMNS}
    policies = {m: v for m, v in policies.items() if v}
    cell = lambda v: "" if v is None else f"{100 * v:+.1f}"  # noqa: E731
    lines = [
        "",
        "## What the arms can do at all: the open-loop oracle",
        "",
        f"`{prov['command']}` at commit `{prov['commit'][:12]}` on {prov['device_name']}: the "
        f"cross-entropy method over open-loop arm plans, {cfg['candidates']} candidates x "
        f"{cfg['episodes']} paired falls per pose and generation, {cfg['generations']} generations; "
        f"the best plan measured against free fall on {cfg['eval_episodes']} fresh paired falls. "
        "Beside it, the ΔM of §IV-D's policies on the same pose (their own evaluation's episodes).",
        "",
        "| pose | Mcf free fall [kN] | Mcf oracle [kN] | ΔM oracle (%) | "
        + " | ".join(f"ΔM {m} (%)" for m in policies)
        + " |",
        "|---:|---:|---:|---:|" + "---:|" * len(policies),
    ]
    for p, free, orc in zip(ids, d["mcf_free"], d["mcf_oracle"], strict=True):
        lines.append(
            f"| {p} | {free / 1e3:.3f} | {orc / 1e3:.3f} | {cell(oracle[p])} | "
            + " | ".join(cell(v.get(p)) for v in policies.values())
            + " |"
        )
    lines.append("")
    for m, v in policies.items():
        common = [p for p in ids if p in v]
        if not common:
            continue
        o = np.array([oracle[p] for p in common])
        q = np.array([v[p] for p in common])
        lines.append(
            f"- On the {len(common)} poses that {m} was evaluated on: mean ΔM oracle "
            f"{100 * o.mean():+.1f} %, "
            f"{m} {100 * q.mean():+.1f} %; the policy beats the open-loop oracle on "
            f"{int((q > o).sum())} of them."
        )
    return lines
