"""The one-screen summary that opens ``results/REPORT.md``: what the study reproduced of the paper,
what it did not, the headline Table IV and where each detail lives.

Every number is read from the result files that the report's sections read (``table_iv.json``,
``table_iii.json``, ``motivating/j<N>/table_iv.json``, the training budget) or is the paper's
(:mod:`warpfall.paper`); each finding's verdict is computed from them, so the summary cannot
say what the tables below it do not.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

from warpfall.paper import MOTIVATING_TDM as PAPER_MOTIVATING
from warpfall.paper import TABLE_III as PAPER_III
from warpfall.paper import TABLE_IV as PAPER_IV
from warpfall.study.evaluation.tables import pct, tdm_ci

TITLE = "## Summary"
DETAILS = (  # (heading of a report section, what it holds, the docs that go further)
    ("Table IV: every method", "Table IV with the paper's columns (sΔM, fΔM)", ()),
    ("Table IV by cluster", "Table IV by cluster", ()),
    ("Damage beyond the paper", "what the damage measure counts, joint overload", ()),
    ("Beside Table IV: asymmetric poses", "asymmetric poses", ("docs/ASYMMETRIC.md",)),
    ("Beyond the paper: robustness", "robustness to perturbations", ("docs/ROBUSTNESS.md",)),
    ("Table III", "Table III by cluster size", ()),
    ("Training budget", "the budget and GPU time", ("docs/BUDGET.md",)),
    ("Convergence", "whether training had converged", ()),
    ("§IV-D", "§IV-D: one random joint against four", ()),
    ("The learning ablation", "the learning fixes, one by one", ("docs/LEARNING.md",)),
    ("When an episode ends", "the end rules", ()),
    ("What the arms can do at all", "the open-loop oracle", ()),
    ("How these numbers were made", "how the numbers were made", ()),
    ("What agrees with the paper", "what agrees with the paper and why we think so", ()),
)
MORE_DOCS = (
    ("the contact model's effect", "docs/SENSITIVITY.md"),
    ("speed", "docs/SPEED.md"),
    ("the robot", "docs/ROBOT.md"),
    ("the start poses", "docs/POSES.md"),
)


def anchor(heading: str) -> str:
    """GitHub's link target of a Markdown heading: lower case, without punctuation, spaces as ``-``."""
    text = heading.lstrip("#").strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def headline_cells(row: Mapping, paper: Sequence[float]) -> list[str]:
    """A Table IV row as the summary and the README quote it: TΔM % [95 % CI], TS %, Mcf ratio,
    median ΔM %, the paper's TΔM / TS."""
    return [
        f"{pct(row['TdM'])} {tdm_ci(row)}",
        pct(row["TS"], ".2f"),
        f"{row['mcf_ratio']:.2f}",
        pct(row["median_dM"]),
        f"{paper[0]:+.2f} / {paper[1]:.2f}",
    ]


def _overlap(a: Mapping, b: Mapping) -> bool:
    return a["TdM_ci_low"] <= b["TdM_ci_high"] and b["TdM_ci_low"] <= a["TdM_ci_high"]


def _order(a: Mapping, b: Mapping) -> str:
    """``yes`` when ``a``'s TΔM is above ``b``'s, else ``no``; noting 95 % intervals that overlap."""
    verdict = "yes" if a["TdM"] > b["TdM"] else "no"
    return f"{verdict} (their 95 % intervals overlap)" if _overlap(a, b) else verdict


def _span(values: Sequence[float], spec: str = "+.2f") -> str:
    return f"{format(min(values), spec)} to {format(max(values), spec)}"


def findings(iv: Mapping, iii: Mapping, motivating: Mapping[int, Mapping]) -> list[tuple[str, ...]]:
    """(the paper's finding, the paper's numbers, ours, reproduced?) for each finding whose table is
    there; ``iv``/``iii`` are table rows by method / size, ``motivating`` §IV-D's rows by joints."""
    names = [n for n in PAPER_IV if n in iv]
    out = []
    if names:
        paper = [PAPER_IV[n][0] for n in names]
        ours = [100 * iv[n]["TdM"] for n in names]
        wins = [n for n in names if PAPER_IV[n][0] > 0]
        out.append(
            (
                "the policies beat free fall (TΔM > 0)",
                f"{len(wins)} of {len(names)}, TΔM {_span(paper)} %",
                f"{sum(v > 0 for v in ours)} of {len(names)}, TΔM {_span(ours)} %",
                "yes" if all(iv[n]["TdM"] > 0 for n in wins) else "no",
            )
        )
        gains = [100 * iv[n]["TdM"] / PAPER_IV[n][0] for n in wins]
        if gains:
            out.append(
                (
                    "the size of the gain",
                    f"TΔM {_span([PAPER_IV[n][0] for n in wins])} %",
                    f"{min(gains):.1f} to {max(gains):.1f} times the paper's",
                    "yes" if 0.5 <= min(gains) and max(gains) <= 2 else "no: " + _scale(gains),
                )
            )
    losers = [n for n in names if PAPER_IV[n][0] < 0]
    for n in losers:
        out.append(
            (
                f"{n.lower()} loses to free fall",
                f"TΔM {PAPER_IV[n][0]:+.2f} %",
                f"TΔM {pct(iv[n]['TdM'])} %",
                "yes" if iv[n]["TdM"] < 0 else "no",
            )
        )
    multi = "Multi-policy with clustering"
    if multi in iv and len(names) > 1:
        ranked = sorted(names, key=lambda n: -iv[n]["TdM"])
        best = ranked[0] if ranked[0] != multi else ranked[1]
        out.append(
            (
                "the multi-policy is the best method",
                f"{PAPER_IV[multi][0]:+.2f} %, first of {len(names)}",
                f"{pct(iv[multi]['TdM'])} %, {_ordinal(ranked.index(multi) + 1)} of {len(names)} "
                f"({100 * (iv[best]['TdM'] - iv[multi]['TdM']):+.2f} points to {best.lower()})",
                _order(iv[multi], iv[best]),
            )
        )
    info, plain = "Single-policy with cluster information", "Single-policy w/o clustering information"
    if info in iv and plain in iv:
        out.append(
            (
                "the cluster id helps the single policy",
                f"{PAPER_IV[info][0]:+.2f} against {PAPER_IV[plain][0]:+.2f} %",
                f"{pct(iv[info]['TdM'])} against {pct(iv[plain]['TdM'])} %",
                _order(iv[info], iv[plain]),
            )
        )
    if iii:
        sizes = [s for s in PAPER_III if s in iii]
        weakest = min(sizes, key=lambda s: iii[s]["TdM"])
        paper_weakest = min(sizes, key=lambda s: PAPER_III[s][0])
        out.append(
            (
                f"Table III: the {paper_weakest.lower()} group's policy is the weakest",
                ", ".join(f"{s.lower()} {PAPER_III[s][0]:+.2f}" for s in sizes) + " %",
                ", ".join(f"{s.lower()} {pct(iii[s]['TdM'])}" for s in sizes) + " %",
                "yes" if weakest == paper_weakest else "no",
            )
        )
    if set(motivating) >= {1, 4}:
        one, four = motivating[1], motivating[4]
        out.append(
            (
                "§IV-D: one random joint is learnt better than four",
                f"{PAPER_MOTIVATING[1]:+.0f} against {PAPER_MOTIVATING[4]:+.0f} %",
                f"{pct(one['TdM'])} against {pct(four['TdM'])} %",
                _order(one, four),
            )
        )
    return out


def _scale(gains: Sequence[float]) -> str:
    """Which way ours differ from the paper's gains (ratios ours / paper), when not within a factor 2."""
    if min(gains) > 1:
        return "larger"
    return "smaller" if max(gains) < 1 else "larger for some, smaller for others"


def _ordinal(n: int) -> str:
    return {1: "first", 2: "second", 3: "third", 4: "fourth"}.get(n, f"{n}th")


def _read_rows(path: Path) -> dict:
    return json.loads(path.read_text())["rows"] if path.is_file() else {}


def summary_section(
    res: Path, headings: Sequence[str], budget: Mapping[str, Mapping] | None = None
) -> list[str]:
    """The summary's lines, from the evaluation tables under ``res``; ``headings`` are the report's
    section headings (linked from "where each detail lives"), ``budget`` the iterations each method
    trained (:func:`warpfall.study.report.build.budget_rows`)."""
    iv = _read_rows(res / "table_iv.json")
    meta = json.loads((res / "table_iv.meta.json").read_text())
    iii = _read_rows(res / "table_iii.json")
    motivating = {}
    for joints in PAPER_MOTIVATING:
        rows = _read_rows(res / "motivating" / f"j{joints}" / "table_iv.json")
        if f"single_j{joints}" in rows:
            motivating[joints] = rows[f"single_j{joints}"]
    lines = [
        TITLE,
        "",
        f"Every method of the paper, evaluated as the paper does: {meta['poses']} poses x "
        f"{meta['episodes']} episodes against free fall on the same falls ({meta['device_name']}, "
        f"commit `{meta['commit']}`)" + (f"; trained for {trained(budget)}" if budget else "") + ".",
        "",
        "| the paper's finding | paper | ours | reproduced |",
        "|---|---|---|---|",
        *(f"| {' | '.join(cells)} |" for cells in findings(iv, iii, motivating)),
        "",
        f"| Table IV ({meta['poses']} x {meta['episodes']}) | TΔM (%) [95 % CI] | TS (%) | Mcf ratio | "
        "median ΔM (%) | paper TΔM / TS |",
        "|---|---|---:|---:|---:|---:|",
        *(f"| {n} | {' | '.join(headline_cells(iv[n], PAPER_IV[n]))} |" for n in PAPER_IV if n in iv),
        "",
        "Where each detail lives: " + where(headings) + ".",
    ]
    return lines


def trained(budget: Mapping[str, Mapping]) -> str:
    """``900 of the paper's 3600 iterations (the multi-policy ...) and 1300 of its 5200 (...)``, with the
    share of the paper's budget when every method had the same."""
    groups: dict[tuple[int, int], list[str]] = {}
    for name, b in budget.items():
        groups.setdefault((b["iterations"], b["paper_iterations"]), []).append(name)
    parts = []
    for i, ((its, paper), names) in enumerate(groups.items()):
        whose = "the paper's" if i == 0 else "its"
        parts.append(f"{its} of {whose} {paper} iterations ({', '.join(n.lower() for n in names)})")
    text = parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]
    shares = {its / paper for its, paper in groups}
    return text + (f": {100 * shares.pop():.0f} % of the paper's iterations" if len(shares) == 1 else "")


def where(headings: Sequence[str]) -> str:
    """Links to the report's sections that are there, with the docs that go further, then the docs
    of the rest."""
    parts = []
    for start, what, docs in DETAILS:
        found = [h for h in headings if h.lstrip("#").strip().startswith(start)]
        if found:
            more = "".join(f" ([{d.split('/')[-1]}](../{d}))" for d in docs)
            parts.append(f"[{what}](#{anchor(found[0])}){more}")
    parts += [f"{what}: [{doc.split('/')[-1]}](../{doc})" for what, doc in MORE_DOCS]
    return "; ".join(parts)
