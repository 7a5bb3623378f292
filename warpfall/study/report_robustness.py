"""The report's robustness section: ``robustness/robustness.json`` (issue #22, docs/ROBUSTNESS.md).

Kept apart from :mod:`warpfall.study.report`, as the asymmetric section is, so that the report reads
the document without loading the simulator; the tables are :mod:`warpfall.study.robustness`'s own.
The section is empty when ``python -m warpfall.study.robustness`` has not been run.
"""

from __future__ import annotations

import json
from pathlib import Path

from warpfall.study.report_runs import pct
from warpfall.study.robustness import free_fall_table, provenance_line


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
        "Table IV's paired protocol under one perturbation at a time (`python -m warpfall.study.robustness`, "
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
        "| perturbation | " + " | ".join(methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    for r in doc["rows"]:
        cells = [method_cell(r["methods"].get(m)) for m in methods]
        lines.append(f"| {r['name']} | " + " | ".join(cells) + " |")
    return lines
