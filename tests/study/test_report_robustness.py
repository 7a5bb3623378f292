"""The report's robustness section (warpfall.study.report.robustness), on hand-made documents."""

from __future__ import annotations

import json

from warpfall.study.report.robustness import change_cell, change_table, method_cell, robustness_section


def method(tdm, lo, hi, ts, faults=0) -> dict:
    return {"TdM": tdm, "TdM_ci_low": lo, "TdM_ci_high": hi, "TS": ts, "faults": faults}


def free(mcf, ratio, impact) -> dict:
    return {"mcf_mean_N": mcf, "mcf_ratio_to_nominal": ratio, "impact_time_mean_s": impact}


def document(**over) -> dict:
    """Two poses x 3 episodes, two rows of two methods. Nominal free fall 2000 and 3000 N per pose
    (mean 2.50 kN); under the stiffer contact 4000 and 6300 N: mean 5.15 kN, paired ratio
    (4000 / 2000 + 6300 / 3000) / 2 = (2 + 2.1) / 2 = 2.050."""
    call = {
        "command": "python -m warpfall.study.evaluation.robustness",
        "commit": "abc1234",
        "device": "cuda:0",
    }
    call |= {"device_name": "NVIDIA H100 80GB HBM3", "rows": ["nominal", "contact 0.01 s"], "wall_s": 500.0}
    doc = {
        "provenance": {
            **{k: call[k] for k in ("command", "commit", "device", "device_name")},
            "calls": [call],
        },
        "poses": 2,
        "pose_ids": [10, 135],
        "episodes": 3,
        "seed": 0,
        "methods": ["Multi", "Single"],
        "planned_rows": ["nominal", "contact 0.01 s"],
        "complete": True,
        "rows": [
            {
                "name": "nominal",
                "free_fall": free(2500.0, 1.0, 0.84),
                "methods": {
                    "Multi": method(0.1379, 0.101, 0.172, 0.72),
                    "Single": method(-0.05, None, None, 0.4),
                },
            },
            {
                "name": "contact 0.01 s",
                "free_fall": free(5150.0, 2.05, 0.851),
                "methods": {
                    "Multi": method(0.074, -0.276, 0.362, 0.8),
                    "Single": method(-0.778, -2.743, 0.348, 0.4, 2),
                },
            },
        ],
    }
    doc["provenance"]["wall_s"] = 500.0
    return doc | over


def write(tmp_path, doc) -> None:
    (tmp_path / "robustness").mkdir(exist_ok=True)
    (tmp_path / "robustness" / "robustness.json").write_text(json.dumps(doc))


def test_no_document_no_section(tmp_path):
    assert robustness_section(tmp_path) == []


def test_a_cell_is_tdm_with_its_interval_then_ts_in_percent():
    # 0.1379 -> +13.8 %, [0.101, 0.172] -> [+10.1, +17.2], TS 0.72 -> 72.0 (unsigned)
    assert method_cell(method(0.1379, 0.101, 0.172, 0.72)) == "+13.8 [+10.1, +17.2] / 72.0"
    assert method_cell(method(-0.05, None, float("nan"), 0.4, 3)) == "-5.0 [n/a, n/a] / 40.0 (3 faults)"
    assert method_cell(None) == "n/a"


def test_a_change_cell_is_points_from_nominal_marked_outside_its_interval():
    nominal = method(0.70, 0.68, 0.72, 0.99)
    assert change_cell(method(0.69, 0, 0, 0), nominal) == "-1.0"  # inside [+68, +72]: no mark
    assert change_cell(method(0.26, 0, 0, 0), nominal) == "-44.0*"
    assert change_cell(method(0.73, 0, 0, 0), nominal) == "+3.0*"
    assert change_cell(None, nominal) == change_cell(method(0.5, 0, 0, 0), None) == "n/a"
    assert change_table({"methods": ["Multi"], "rows": [{"name": "tilt 5°", "methods": {}}]}) == []


def test_section_has_provenance_free_fall_and_one_column_per_method(tmp_path):
    write(tmp_path, document())
    lines = robustness_section(tmp_path)
    assert lines[:2] == ["", "## Beyond the paper: robustness"]
    text = "\n".join(lines)
    assert (
        "Device NVIDIA H100 80GB HBM3 (cuda:0), 2 poses x 3 episodes, seed 0, commit abc1234; "
        "command `python -m warpfall.study.evaluation.robustness`." in text
    )
    assert "Incomplete" not in text and "Continued" not in text
    i = lines.index("| perturbation | mean Mcf (kN) | Mcf / nominal | impact time (s) |")
    assert lines[i + 2 : i + 4] == [
        "| nominal | 2.50 | 1.000 | 0.84 |",
        "| contact 0.01 s | 5.15 | 2.050 | 0.85 |",
    ]
    j = lines.index("| perturbation | Multi | Single |")
    assert lines[j + 1 : j + 4] == [
        "|---|---|---|",
        "| nominal | +13.8 [+10.1, +17.2] / 72.0 | -5.0 [n/a, n/a] / 40.0 |",
        "| contact 0.01 s | +7.4 [-27.6, +36.2] / 80.0 | -77.8 [-274.3, +34.8] / 40.0 (2 faults) |",
    ]
    # then the change from the nominal row: Multi 0.074 - 0.1379 = -6.4 points, below its nominal
    # interval [0.101, 0.172], so marked; Single -0.778 + 0.05 = -72.8, a nominal without an interval
    k = lines.index("| perturbation | Multi | Single |", j + 1)
    assert lines[k + 1 :] == ["|---|---:|---:|", "| contact 0.01 s | -6.4* | -72.8 |"]
    assert lines[k - 2].startswith("TΔM under each perturbation minus the same method's nominal TΔM")


def test_an_incomplete_table_of_two_calls_says_so(tmp_path):
    doc = document(complete=False, planned_rows=["nominal", "contact 0.01 s", "latency 1 step"])
    second = {
        **doc["provenance"]["calls"][0],
        "command": "python -m warpfall.study.evaluation.robustness --continue",
    }
    second |= {"commit": "def5678", "device_name": "NVIDIA H200", "rows": ["contact 0.01 s"], "wall_s": 120.5}
    doc["provenance"]["calls"][0]["rows"] = ["nominal"]
    doc["provenance"]["calls"].append(second)
    doc["provenance"]["wall_s"] = 620.5
    write(tmp_path, doc)
    text = "\n".join(robustness_section(tmp_path))
    assert (
        "Continued by `python -m warpfall.study.evaluation.robustness --continue` (commit def5678, "
        "NVIDIA H200, 1 row, 120.5 s); 620.5 s in all." in text
    )
    assert "**Incomplete (2 of 3 rows): the run stopped before its last row" in text
