"""The report's legacy comparison: three Table IVs side by side, a missing one said to be missing."""

from __future__ import annotations

import json
from pathlib import Path

from warpfall import paper
from warpfall.study.report.legacy import LEGACY, REMEASURED, legacy_section

MULTI, SINGLE = list(paper.TABLE_IV)[0], list(paper.TABLE_IV)[2]


def write_table(folder: Path, rows: dict[str, float], commit: str) -> None:
    """A Table IV JSON with ``TdM`` per method (interval ±2 points) and its meta beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    table = {name: {"TdM": t, "TdM_ci_low": t - 0.02, "TdM_ci_high": t + 0.02} for name, t in rows.items()}
    (folder / "table_iv.json").write_text(json.dumps({"rows": table}))
    meta = {"commit": commit, "device_name": "NVIDIA H200", "poses": 625, "episodes": 20}
    (folder / "table_iv.meta.json").write_text(json.dumps(meta))


def test_nothing_until_a_legacy_table_exists(tmp_path: Path) -> None:
    write_table(tmp_path, {MULTI: 0.5}, "now")
    assert legacy_section(tmp_path) == []


def test_three_tables_side_by_side(tmp_path: Path) -> None:
    write_table(tmp_path, {MULTI: 0.55, SINGLE: 0.80}, "now1234")
    write_table(tmp_path / LEGACY, {MULTI: 0.70, SINGLE: 0.815}, "old5678")
    text = "\n".join(legacy_section(tmp_path))
    assert f"| {MULTI} | +55.00 [+53.00, +57.00] | not evaluated yet | +70.00 [+68.00, +72.00] |" in text
    assert f"| {SINGLE} | +80.00 [+78.00, +82.00] | not evaluated yet | +81.50 [+79.50, +83.50] |" in text
    # named under the results folder's own name, wherever the script was pointed
    assert f"`{tmp_path.name}/{LEGACY}/{REMEASURED}/table_iv.json` not evaluated yet" in text
    assert str(tmp_path.parent) not in text
    assert "commit `old5678` on NVIDIA H200, 625 poses x 20 episodes" in text

    write_table(tmp_path / LEGACY / REMEASURED, {MULTI: 0.60}, "re9999")  # no single row: not run
    text = "\n".join(legacy_section(tmp_path))
    assert f"| {MULTI} | +55.00 [+53.00, +57.00] | +60.00 [+58.00, +62.00] | +70.00" in text
    assert f"| {SINGLE} | +80.00 [+78.00, +82.00] | not run | +81.50" in text
