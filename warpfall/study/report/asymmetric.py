"""The report's asymmetric-pose section: ``table_asym.json`` beside Table IV (docs/ASYMMETRIC.md).

Kept apart from :mod:`warpfall.study.report.build` so that the report reads the table without loading
the simulator; the section is empty when ``evaluate.py --asymmetric`` has not been run.
"""

from __future__ import annotations

import json
from pathlib import Path

from warpfall.study.evaluation.tables import pct


def _ci(r: dict, key: str, spec: str) -> str:
    return f"[{pct(r.get(f'{key}_ci_low'), spec)}, {pct(r.get(f'{key}_ci_high'), spec)}]"


def asymmetric_section(res: Path, iv: dict) -> list[str]:
    """Markdown lines: every method's TΔM and TS on the asymmetric set, with their 95 % intervals,
    beside its Table IV row ``iv`` (``table_iv.json``'s rows); ``[]`` without ``res/table_asym.json``."""
    table = res / "table_asym.json"
    if not table.is_file():
        return []
    rows = json.loads(table.read_text())["rows"]
    meta_path = table.with_name("table_asym.meta.json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    asym = meta.get("asymmetric", {})
    lines = [
        "",
        "## Beside Table IV: asymmetric poses (beyond the paper)",
        "",
        f"Each arm at its own grid pose: {meta.get('poses', '?')} of the {asym.get('samples', '?')} "
        f"samples of the seeded set (seed {asym.get('seed', '?')}) x {meta.get('episodes', '?')} "
        f"episodes, the multi-policy routed by the two-arm gate (k = {asym.get('gate_k', '?')}; "
        "docs/ASYMMETRIC.md). "
        f"`{meta.get('command', '?')}` at commit `{meta.get('commit', '?')}` on "
        f"{meta.get('device_name', '?')}"
        + (f" (the CPU default: {meta['cpu_default']})" if meta.get("cpu_default") else "")
        + ".",
        "",
        "| Method | TΔM (%) asymmetric | TΔM 95% CI | TS (%) asymmetric | TS 95% CI | "
        "TΔM (%) Table IV | TS (%) Table IV |",
        "|---|---:|---|---:|---|---:|---:|",
    ]
    for name, r in rows.items():
        t = iv.get(name, {})
        lines.append(
            f"| {name} | {pct(r['TdM'], '+.2f')} | {_ci(r, 'TdM', '+.2f')} | {pct(r['TS'], '.2f')} | "
            f"{_ci(r, 'TS', '.2f')} | {pct(t.get('TdM'), '+.2f')} | {pct(t.get('TS'), '.2f')} |"
        )
    return lines
