"""The report's robustness section: ``robustness/robustness.json`` (docs/ROBUSTNESS.md).

Kept apart from :mod:`warpfall.study.report.build`, as the asymmetric section is, so that the report reads
the document without loading the simulator; the tables are :mod:`warpfall.study.evaluation.robustness`'s own.
The section is empty when ``python -m warpfall.study.evaluation.robustness`` has not been run.
"""

from __future__ import annotations

import json
from pathlib import Path

from warpfall.study.evaluation.robustness import free_fall_table, overload_table, provenance_line
from warpfall.study.evaluation.tables import pct


def method_cell(m: dict | None) -> str:
    """One method under one perturbation: ``TΔM [95 % CI] / TS`` in percent, and its faults if any."""
    if m is None:
        return "n/a"
    tdm = f"{pct(m['TdM'], '+.1f')} [{pct(m['TdM_ci_low'], '+.1f')}, {pct(m['TdM_ci_high'], '+.1f')}]"
    cell = f"{tdm} / {pct(m['TS'], '.1f')}"
    return cell + (f" ({m['faults']} faults)" if m.get("faults") else "")


def robustness_section(res: Path) -> list[str]:
    """Markdown lines: where the robustness table came from, free fall under each perturbation, and
    every method under each (one column per method); ``[]`` without ``res/robustness/robustness.json``."""
    path = res / "robustness" / "robustness.json"
    if not path.is_file():
        return []
    doc = json.loads(path.read_text())
    methods = doc["methods"]
    lines = [
        "",
        "## Beyond the paper: robustness",
        "",
        "Table IV's paired protocol under one perturbation at a time "
        "(`python -m warpfall.study.evaluation.robustness`, "
        "docs/ROBUSTNESS.md; the settings of each row in `robustness/robustness.json`): free fall and "
        "every method on the same poses and seeds, so that ΔM compares a method with free fall *under "
        "the same perturbation*. " + provenance_line(doc),
        "",
        "Free fall under each perturbation (Mcf / nominal: the paired ratio to the nominal free fall on "
        "the same poses):",
        "",
        *free_fall_table(doc),
        "",
        "Each method under each perturbation: TΔM [95 % CI] / TS, in percent (percentile bootstrap over "
        "poses).",
        "",
        *row_table(methods, doc["rows"], lambda r, m: method_cell(r["methods"].get(m)), "---|"),
        "",
        *overload_table(doc),
    ]
    return lines + change_table(doc)


def row_table(methods: list[str], rows: list[dict], cell, align: str) -> list[str]:
    """A markdown table: one line per row (its ``name`` first), one column per method, each cell
    ``cell(row, method)``; ``align`` is each method column's separator (``---|`` or ``---:|``)."""
    return [
        "| perturbation | " + " | ".join(methods) + " |",
        "|---|" + align * len(methods),
        *(f"| {r['name']} | " + " | ".join(cell(r, m) for m in methods) + " |" for r in rows),
    ]


def change_cell(m: dict | None, nominal: dict | None) -> str:
    """A row's TΔM minus the nominal row's, in points, ``*`` when it lies outside the nominal 95 %
    interval (no mark without one); ``n/a`` where either TΔM is missing."""
    if m is None or nominal is None or m.get("TdM") is None or nominal.get("TdM") is None:
        return "n/a"
    lo, hi = nominal.get("TdM_ci_low"), nominal.get("TdM_ci_high")
    outside = lo is not None and hi is not None and not lo <= m["TdM"] <= hi
    return pct(m["TdM"] - nominal["TdM"], "+.1f") + ("*" if outside else "")


def change_table(doc: dict) -> list[str]:
    """Markdown lines: each perturbed row's TΔM change from the method's nominal row (points);
    ``[]`` when the document has no nominal row."""
    nominal = next((r for r in doc["rows"] if r["name"] == "nominal"), None)
    if nominal is None:
        return []
    perturbed = [r for r in doc["rows"] if r is not nominal]
    return [
        "",
        "TΔM under each perturbation minus the same method's nominal TΔM, in points (`*`: outside the "
        "nominal row's 95 % interval):",
        "",
        *row_table(
            doc["methods"],
            perturbed,
            lambda r, m: change_cell(r["methods"].get(m), nominal["methods"].get(m)),
            "---:|",
        ),
    ]
