"""The report's seed section: the spread of TΔM over training seeds beside the interval over poses.

The study trains each method once, with seed 1; the plans ``seed:<N>`` (``lease.budget``,
docs/BUDGET.md) train the multi-policy and the single policy without cluster id again with seed
N, and ``evaluate.py`` writes their Table IV to ``seeds/seed<N>/table_iv.json``. The interval over
poses says how sure one run's TΔM is; the spread over seeds says how much another run of the same
method would differ, which the paper's single runs cannot show. The section is empty until a
seed's table exists.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from warpfall import paper
from warpfall.study.evaluation.tables import pct
from warpfall.study.training.args import TrainArgs

STUDY_SEED = TrainArgs.seed  # train.py's default: the study's runs
SEED_DIR = re.compile(r"seed(\d+)")
METHODS = (paper.method_of_run("multi").name, paper.method_of_run("single").name)
"""The methods the seed plans train: the multi-policy and the single policy without cluster id."""


def seed_tables(res: Path) -> dict[int, dict]:
    """``{seed: Table IV rows}``: the study's ``table_iv.json`` as seed 1 and every
    ``seeds/seed<N>/table_iv.json``."""
    tables = {}
    if (res / "table_iv.json").is_file():
        tables[STUDY_SEED] = json.loads((res / "table_iv.json").read_text())["rows"]
    for path in sorted((res / "seeds").glob("seed*/table_iv.json")):
        m = SEED_DIR.fullmatch(path.parent.name)
        if m:
            tables[int(m.group(1))] = json.loads(path.read_text())["rows"]
    return tables


def seeds_section(res: Path) -> list[str]:
    """Markdown lines: per method, TΔM [95 % CI over poses] of each seed, then the mean and the
    sample standard deviation over seeds beside the mean half-width of the intervals over poses;
    ``[]`` while only the study's seed has a table."""
    tables = seed_tables(res)
    if len(tables) < 2:
        return []
    seeds = sorted(tables)
    lines = [
        "",
        "## Beside Table IV: the spread over training seeds",
        "",
        f"Each method trained with seeds {', '.join(map(str, seeds))} (seed {STUDY_SEED}: the study's "
        "runs; the others: `PLAN=seed:<N>`, docs/BUDGET.md), each evaluated on Table IV's protocol. "
        "The spread over seeds is the sample standard deviation of their TΔM; the interval over "
        "poses is each run's 95 % bootstrap interval, its mean half-width here.",
        "",
        "| method | "
        + " | ".join(f"TΔM seed {s} (%) [95 % CI]" for s in seeds)
        + " | mean over seeds (%) | std over seeds (points) | mean CI half-width (points) |",
        "|---|" + "---|" * len(seeds) + "---:|---:|---:|",
    ]
    for method in METHODS:
        rows = {s: tables[s].get(method) for s in seeds}
        cells = [
            "not run" if r is None else f"{pct(r['TdM'])} [{pct(r['TdM_ci_low'])}, {pct(r['TdM_ci_high'])}]"
            for r in rows.values()
        ]
        have = [r for r in rows.values() if r is not None]
        tdm = np.array([r["TdM"] for r in have])
        half = np.array([(r["TdM_ci_high"] - r["TdM_ci_low"]) / 2 for r in have])
        # s = sqrt(Σ (x_i − x̄)² / (n − 1)) over the seeds that have a table
        std = f"{100 * tdm.std(ddof=1):.2f}" if len(have) > 1 else "n/a"
        mean = f"{pct(float(tdm.mean()))}" if have else "n/a"
        width = f"{100 * half.mean():.2f}" if have else "n/a"
        lines.append(f"| {method} | " + " | ".join(cells) + f" | {mean} | {std} | {width} |")
    return lines
