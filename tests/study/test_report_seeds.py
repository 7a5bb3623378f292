"""warpfall.study.report.seeds: the spread over training seeds, on hand-made Table IV files."""

from __future__ import annotations

import json

from warpfall.study.report import seeds as rs

MULTI, SINGLE = rs.METHODS


def row(tdm, lo, hi):
    return {"TdM": tdm, "TdM_ci_low": lo, "TdM_ci_high": hi}


def write(path, rows):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"kind": "iv", "rows": rows}))


def test_spread_over_seeds_beside_the_interval_over_poses(tmp_path):
    write(tmp_path / "table_iv.json", {MULTI: row(0.70, 0.68, 0.72), SINGLE: row(0.80, 0.79, 0.81)})
    write(
        tmp_path / "seeds/seed2/table_iv.json", {MULTI: row(0.74, 0.72, 0.76), SINGLE: row(0.82, 0.81, 0.83)}
    )
    write(tmp_path / "seeds/seed3/table_iv.json", {MULTI: row(0.72, 0.70, 0.74)})  # single not run
    write(tmp_path / "seeds/other/table_iv.json", {MULTI: row(0.0, 0.0, 0.0)})  # not a seed folder
    text = "\n".join(rs.seeds_section(tmp_path))
    assert "seeds 1, 2, 3" in text
    # multi: mean (70 + 74 + 72) / 3 = 72, std sqrt((4 + 4 + 0) / 2) = 2 points, half-widths all 2
    assert (
        f"| {MULTI} | +70.00 [+68.00, +72.00] | +74.00 [+72.00, +76.00] | +72.00 [+70.00, +74.00] |" in text
    )
    assert "| +72.00 | 2.00 | 2.00 |" in text
    # single: seeds 1 and 2 only: mean 81, std |80 - 82| / sqrt(2) = 1.41, half-widths 1
    assert (
        f"| {SINGLE} | +80.00 [+79.00, +81.00] | +82.00 [+81.00, +83.00] | not run | +81.00 | 1.41 | 1.00 |"
        in text
    )


def test_no_section_with_the_study_seed_alone(tmp_path):
    assert rs.seeds_section(tmp_path) == []
    write(tmp_path / "table_iv.json", {MULTI: row(0.7, 0.6, 0.8)})
    assert rs.seeds_section(tmp_path) == []
