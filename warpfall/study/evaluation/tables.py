"""The paper's Tables III and IV as text and files: a :class:`~warpfall.study.protocol.metrics.FallComparison`
per row, formatted as Markdown (:func:`format_table`) and written as ``.md``, ``.csv`` and ``.json``
(:func:`write_tables`); and the number formats the other tables share (:func:`fmt`, :func:`pct`,
:func:`tdm_ci`).

The metrics themselves (ΔM, TΔM, TS, the bootstrap intervals) are computed in
:mod:`warpfall.study.protocol.metrics`.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from warpfall.io import atomic_write_text
from warpfall.study.protocol.metrics import FallComparison

TABLE_KINDS = {"iii": "Cluster size", "iv": "Method"}
"""Table layout -> name of the first column (Table III rows are cluster sizes, Table IV methods)."""

_CSV_FIELDS = (
    "num_poses",
    "TdM",
    "TdM_ci_low",
    "TdM_ci_high",
    "TS",
    "TS_ci_low",
    "TS_ci_high",
    "s_mean",
    "s_std",
    "f_mean",
    "f_std",
    "count_success",
    "count_fail",
    "mcf_ratio",
    "mcf_ratio_ci_low",
    "mcf_ratio_ci_high",
    "median_dM",
    "median_dM_ci_low",
    "median_dM_ci_high",
    "bootstrap",
    "confidence",
    "seed",
)


def fmt(v: float | None, spec: str = "+.2f") -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def pct(v: float | None, spec: str = "+.2f") -> str:
    """A fraction ``v`` in percent, as :func:`fmt` writes it ("n/a" when absent: no failed pose)."""
    return fmt(None if v is None else 100 * v, spec)


def tdm_ci(r: dict) -> str:
    """A table row's 95 % bootstrap interval of TΔM, in %: ``[lo, hi]``."""
    return f"[{pct(r['TdM_ci_low'])}, {pct(r['TdM_ci_high'])}]"


def _first_column(kind: str) -> str:
    if kind not in TABLE_KINDS:
        raise ValueError(f"unknown table kind {kind!r}; accepted kinds are {list(TABLE_KINDS)}")
    return TABLE_KINDS[kind]


def _fraction_pm(mean: float, std: float) -> str:
    """``0.34 ± 0.1804`` like the paper; ``n/a`` for an empty set."""
    return "n/a" if math.isnan(mean) else f"{mean:.2f} ± {std:.4f}"


def _percent_interval(interval: tuple[float, float], signed: bool) -> str:
    if math.isnan(interval[0]):
        return "n/a"
    sign = "+" if signed else ""
    return f"[{100.0 * interval[0]:{sign}.2f}, {100.0 * interval[1]:{sign}.2f}]"


def format_table(rows: Mapping[str, FallComparison], kind: str = "iv") -> str:
    """Markdown table in the layout of the paper's Table IV (``kind="iv"``) or III (``kind="iii"``).

    Columns: name (method or cluster size) | TΔM (%) | TS (%) | Success (sΔM ± Std) |
    Failure (fΔM ± Std), then ours: the 95% bootstrap intervals of TΔM and TS (%), the
    success/failure pose counts, the ratio of mean Mcf with its interval and the median ΔM (%)
    with its interval. TΔM and TS are in percent; sΔM and fΔM are fractions of the
    free-fall Mcf with the population standard deviation, as in Table IV. A caption line above
    the table states these units.
    """
    first = _first_column(kind)
    if not rows:
        raise ValueError("no rows to format")
    levels = sorted({round(100 * r.confidence, 6) for r in rows.values()})
    resamples = sorted({r.bootstrap for r in rows.values()})
    level = "/".join(f"{c:g}" for c in levels)
    caption = (
        "TΔM and TS in percent; sΔM and fΔM as fractions of the free-fall Mcf (mean ± population std, "
        "ddof=0, over successful / failed poses; n/a = no such pose). "
        f"{level}% CIs: percentile bootstrap over poses ({'/'.join(map(str, resamples))} resamples); "
        "the CI, count, Mcf-ratio (mean policy Mcf / mean free-fall Mcf) and median-ΔM columns are "
        "not in the paper."
    )
    header = [
        first,
        "TΔM (%)",
        "TS (%)",
        "Success (sΔM ± Std)",
        "Failure (fΔM ± Std)",
        f"TΔM {level}% CI (%)",
        f"TS {level}% CI (%)",
        "Successes / Failures",
        f"Mcf ratio [{level}% CI]",
        f"median ΔM (%) [{level}% CI]",
    ]
    lines = [caption, "", "| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for name, r in rows.items():
        cells = [
            name,
            f"{100.0 * r.TdM:+.2f}",
            f"{100.0 * r.TS:.2f}",
            _fraction_pm(r.s_mean, r.s_std),
            _fraction_pm(r.f_mean, r.f_std),
            _percent_interval(r.TdM_ci, signed=True),
            _percent_interval(r.TS_ci, signed=False),
            f"{r.count_success} / {r.count_fail}",
            _ratio_interval(r.mcf_ratio, r.mcf_ratio_ci),
            f"{100.0 * r.median_dM:+.2f} {_percent_interval(r.median_dM_ci, signed=True)}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _ratio_interval(value: float, interval: tuple[float, float]) -> str:
    """``0.79 [0.70, 0.85]``; without an interval ``0.79 n/a``."""
    ci = "n/a" if math.isnan(interval[0]) else f"[{interval[0]:.2f}, {interval[1]:.2f}]"
    return f"{value:.2f} {ci}"


def _json_number(value: float | int) -> float | int | None:
    return None if isinstance(value, float) and math.isnan(value) else value


def write_tables(
    rows: Mapping[str, FallComparison], stem_path: str | os.PathLike[str], kind: str = "iv", note: str = ""
) -> dict[str, Path]:
    """Write the table as ``<stem>.md``, ``<stem>.csv`` and ``<stem>.json``, each atomically.

    * ``.md``: :func:`format_table`, then ``note`` (if any) as a paragraph below it.
    * ``.csv``: one row per entry, first column ``method`` (``cluster_size`` for kind ``"iii"``),
      then ``num_poses, TdM, TdM_ci_low, TdM_ci_high, TS, TS_ci_low, TS_ci_high, s_mean, s_std,
      f_mean, f_std, count_success, count_fail, mcf_ratio, mcf_ratio_ci_low, mcf_ratio_ci_high,
      median_dM, median_dM_ci_low, median_dM_ci_high, bootstrap, confidence, seed``; all metrics as
      fractions with full precision, ``nan`` for empty sets.
    * ``.json``: ``{"kind", "units", "rows": {name: {the CSV fields, "delta": [P floats],
      "success": [P bools]}}}``, NaN written as ``null``.

    Returns:
        ``{"md": path, "csv": path, "json": path}``.
    """
    markdown = format_table(rows, kind)
    if note:
        markdown = markdown.rstrip("\n") + "\n\n" + note.rstrip("\n") + "\n"
    key = _first_column(kind).lower().replace(" ", "_")
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([key, *_CSV_FIELDS])
    for name, r in rows.items():
        writer.writerow([name, *(repr(v) for v in r.summary().values())])
    document: dict[str, Any] = {
        "kind": kind,
        "units": {
            "TdM": "fraction (table: percent)",
            "TS": "fraction (table: percent)",
            "s_mean/s_std/f_mean/f_std": "fraction of free-fall Mcf; std with ddof=0",
            "delta": "fraction of free-fall Mcf, per pose",
        },
        "rows": {
            name: {
                **{k: _json_number(v) for k, v in r.summary().items()},
                "delta": r.delta.tolist(),
                "success": r.success.tolist(),
            }
            for name, r in rows.items()
        },
    }
    stem = os.fspath(stem_path)
    return {
        "md": atomic_write_text(stem + ".md", markdown),
        "csv": atomic_write_text(stem + ".csv", buffer.getvalue()),
        "json": atomic_write_text(stem + ".json", json.dumps(document, indent=1, allow_nan=False) + "\n"),
    }
