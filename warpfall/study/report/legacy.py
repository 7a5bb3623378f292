"""The report's legacy comparison beside Table IV: the s = 0.25 study trained before the total
joint torque and the collision-free start poses, against the study trained again with them.

Three Table IVs of the same protocol (625 poses x 20 episodes):

* today's (``results/table_iv.json``): the retrained policies, today's measure and poses;
* the legacy policies under today's measure and poses (``results/<LEGACY>/remeasured/``, from
  ``EVAL_POLICIES=policies/<LEGACY> bash scripts/gpu_train.sh C evaluate 20``): the fair "before";
* the legacy table as it was published (``results/<LEGACY>/table_iv.json``): the old poses, and a
  policy reward that counted the drive torque alone.

A missing table is said to be missing, not left out.
"""

from __future__ import annotations

import json
from pathlib import Path

from warpfall import paper
from warpfall.study.evaluation.tables import pct, tdm_ci
from warpfall.study.report.sources import shown

LEGACY = "study_s025_legacy"
"""The folder, under results/ and policies/, of the s = 0.25 study trained before the total joint
torque and the collision-free start poses (its tables, policies and training records)."""
REMEASURED = "remeasured"
"""Its policies' Table IV under today's measure and poses, in ``results/<LEGACY>/<REMEASURED>/``."""


def _rows(path: Path) -> tuple[dict, dict] | None:
    """``(rows, meta)`` of a Table IV JSON and its meta file beside it; None where it is absent."""
    if not path.is_file():
        return None
    meta_path = path.with_name(path.name.replace(".json", ".meta.json"))
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    return json.loads(path.read_text())["rows"], meta


def _cell(table: tuple[dict, dict] | None, method: str) -> str:
    if table is None:
        return "not evaluated yet"
    r = table[0].get(method)
    return "not run" if r is None else f"{pct(r['TdM'])} {tdm_ci(r)}"


def _source(label: str, table: tuple[dict, dict] | None, where: str) -> str:
    if table is None:
        return f"- {label}: `{where}` not evaluated yet."
    meta = table[1]
    return (
        f"- {label}: `{where}`, commit `{meta.get('commit', '?')}` on {meta.get('device_name', '?')}, "
        f"{meta.get('poses', '?')} poses x {meta.get('episodes', '?')} episodes."
    )


def legacy_section(res: Path) -> list[str]:
    """Markdown lines: TΔM [95 % CI] of each Table IV method in the three tables; ``[]`` when no
    legacy table exists at all."""
    now_path = res / "table_iv.json"
    re_path = res / LEGACY / REMEASURED / "table_iv.json"
    old_path = res / LEGACY / "table_iv.json"
    now, remeasured, old = _rows(now_path), _rows(re_path), _rows(old_path)
    if remeasured is None and old is None:
        return []
    lines = [
        "",
        "## Beside Table IV: the study before the total joint torque and the collision-free starts",
        "",
        "TΔM (%) [95 % CI over poses] of each method. The retrained policies and the legacy policies "
        "under today's measure and start poses are the like-for-like comparison; the legacy table as "
        "published used the old poses (60 of them starting inside the body) and policies whose reward "
        "counted the drive torque alone. TΔM compares ground-contact forces only, so the joint overload "
        "table above says what the retraining changed at the joints.",
        "",
        "| Method | retrained (today) | legacy policies, today's measure and poses | legacy, as published |",
        "|---|---|---|---|",
    ]
    for method in paper.TABLE_IV:
        cells = " | ".join(_cell(t, method) for t in (now, remeasured, old))
        lines.append(f"| {method} | {cells} |")
    lines += [
        "",
        _source("retrained", now, shown(res, now_path)),
        _source("legacy policies, today's measure", remeasured, shown(res, re_path)),
        _source("legacy, as published", old, shown(res, old_path)),
    ]
    return lines
