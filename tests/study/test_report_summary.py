"""The summary that opens results/REPORT.md, and the README's quotes of the results: both are what
the committed result files say, so that neither can drift from the tables."""

from __future__ import annotations

import json
import re

import pytest

from warpfall import paths
from warpfall.paper import TABLE_IV as PAPER_IV
from warpfall.study.evaluation.tables import pct, tdm_ci
from warpfall.study.report import build as report
from warpfall.study.report import summary as report_summary

R = paths.RESULTS
REPORT = (R / "REPORT.md").read_text().splitlines()
README = (paths.ROOT / "README.md").read_text()


def iv_rows(path=R / "table_iv.json"):
    return json.loads(path.read_text())["rows"]


@pytest.fixture(scope="module")
def summary():
    headings = [h for h in REPORT if h.startswith("## ") and h != report_summary.TITLE]
    budget = report.budget_rows(R / "training_runs", paths.POLICIES)
    return report_summary.summary_section(R, headings, budget)


def test_the_report_opens_with_the_summary_of_the_committed_files(summary):
    """Regenerated from the committed files, the summary is the one REPORT.md opens with (after its
    title), line for line; `python scripts/make_report.py --runs results/training_runs` remakes it."""
    assert REPORT[2 : 2 + len(summary)] == summary
    assert REPORT[2 + len(summary)] == "" and REPORT[2 + len(summary) + 1].startswith("Evaluation:")
    assert len(summary) <= 40  # one screen


def test_every_link_of_the_summary_leads_somewhere(summary):
    text = "\n".join(summary)
    anchors = {report_summary.anchor(h) for h in REPORT if h.startswith("## ")}
    linked = re.findall(r"\]\(#([^)]+)\)", text)
    assert linked and set(linked) <= anchors
    for doc in re.findall(r"\]\(\.\./([^)#]+)\)", text):
        assert (paths.ROOT / doc).is_file(), doc


def test_the_summary_says_what_the_tables_say(summary):
    rows = iv_rows()
    text = "\n".join(summary)
    for name, paper in PAPER_IV.items():
        assert f"| {name} | {' | '.join(report_summary.headline_cells(rows[name], paper))} |" in text
    findings = {cells[0]: cells[-1] for cells in report_summary.findings(rows, {}, {})}
    assert findings["the policies beat free fall (TΔM > 0)"] == "yes"  # all four are above 0
    assert findings["curriculum learning loses to free fall"] == "no"
    assert findings["the multi-policy is the best method"] == "no"


def test_verdicts_by_hand():
    """The verdicts follow the numbers: a table where the paper's order holds reproduces it."""

    def row(tdm, lo, hi):
        return {"TdM": tdm, "TdM_ci_low": lo, "TdM_ci_high": hi}

    iv = {  # 1.45, 1.33 and 1.57 times the paper's TΔM
        "Multi-policy with clustering": row(0.20, 0.18, 0.22),
        "Single-policy with cluster information": row(0.15, 0.13, 0.17),
        "Single-policy w/o clustering information": row(0.08, 0.05, 0.14),
        "Curriculum learning": row(-0.20, -0.25, -0.15),
    }
    one, four = row(0.45, 0.40, 0.50), row(0.21, 0.20, 0.22)
    got = {c[0]: c[-1] for c in report_summary.findings(iv, {}, {1: one, 4: four})}
    assert got["the policies beat free fall (TΔM > 0)"] == "yes"
    assert got["the size of the gain"] == "yes"  # within a factor of 2
    assert got["curriculum learning loses to free fall"] == "yes"
    assert got["the multi-policy is the best method"] == "yes"
    assert got["the cluster id helps the single policy"] == "yes (their 95 % intervals overlap)"
    assert got["§IV-D: one random joint is learnt better than four"] == "yes"


def test_anchors_as_github_makes_them():
    assert report_summary.anchor("## §IV-D: one randomised joint against four") == (
        "iv-d-one-randomised-joint-against-four"
    )
    assert report_summary.anchor("## Table IV by cluster (k = 12, the multi-policy's clustering)") == (
        "table-iv-by-cluster-k--12-the-multi-policys-clustering"
    )


def test_the_readme_quotes_table_iv_as_committed():
    """The README's Table IV (its own method names, in the paper's order) holds the committed numbers."""
    lines = README.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("| Table IV ("))
    quoted = lines[start + 2 : start + 2 + len(PAPER_IV)]
    rows = iv_rows()
    for line, (name, paper) in zip(quoted, PAPER_IV.items(), strict=True):
        cells = [c.strip().replace("−", "-") for c in line.strip("|").split("|")]
        assert cells[0].replace("-", " ").split()[0] == name.replace("-", " ").split()[0], (cells[0], name)
        assert cells[1:] == report_summary.headline_cells(rows[name], paper), name


def test_the_readme_quotes_table_iii_and_iv_d_as_committed():
    iii = json.loads((R / "table_iii.json").read_text())["rows"]
    large, medium, small = iii["Large"], iii["Medium"], iii["Small"]
    assert (
        f"large ({large['num_poses']} poses) {pct(large['TdM'])} % {tdm_ci(large)}, medium "
        f"({medium['num_poses']}) {pct(medium['TdM'])} %, small ({small['num_poses']}) {pct(small['TdM'])} %"
    ) in " ".join(README.split())
    one = iv_rows(R / "motivating" / "j1" / "table_iv.json")["single_j1"]
    four = iv_rows(R / "motivating" / "j4" / "table_iv.json")["single_j4"]
    meta = {j: json.loads((R / "motivating" / f"j{j}" / "table_iv.meta.json").read_text()) for j in (1, 4)}
    assert (
        f"one random joint {pct(one['TdM'])} % {tdm_ci(one)} ({meta[1]['poses']} x {meta[1]['episodes']}), "
        f"four {pct(four['TdM'])} % {tdm_ci(four)} ({meta[4]['poses']} x {meta[4]['episodes']})"
    ) in " ".join(README.split())
    wins = sorted(r["count_success"] for r in iv_rows().values())
    assert f"on {wins[0]}-{wins[-1]} of the 625 poses" in README
