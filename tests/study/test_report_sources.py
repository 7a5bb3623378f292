"""warpfall.study.report.sources: the report names the tables whose policy files were replaced."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from warpfall.study.report import sources as report_sources
from warpfall.study.report.sources import committed_path, replaced_policies_section, replaced_sources


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def test_committed_path_is_the_part_after_the_last_policies_folder():
    pol = Path("/repo/policies")
    assert committed_path("runs/policies/multi/cluster_0.pt", pol) == pol / "multi" / "cluster_0.pt"
    assert committed_path("policies/single.pt", pol) == pol / "single.pt"
    # a run's checkpoint is not a committed policy; nor is a file merely named "policies"
    assert committed_path("results/ablation/runs/default/single_j1/model_110.pt", pol) is None
    assert committed_path("runs/policies", pol) is None


def test_replaced_sources_compares_the_recorded_hashes(tmp_path):
    pol = tmp_path / "policies"
    (pol / "multi").mkdir(parents=True)
    (pol / "multi" / "cluster_0.pt").write_bytes(b"member 0, retrained")
    (pol / "multi" / "cluster_1.pt").write_bytes(b"member 1")
    (pol / "single.pt").write_bytes(b"single")
    meta = {
        "sources": {
            "multi": ["runs/policies/multi/cluster_0.pt", "runs/policies/multi/cluster_1.pt"],
            "single": ["policies/single.pt"],
            "gone": ["runs/policies/b_single.pt"],  # never committed under policies/: not compared
            "ckpt": ["runs/single/model_9.pt"],  # outside any policies folder: not compared
            "unhashed": ["policies/single.pt"],  # the file was missing when evaluated: None
        },
        "sources_sha256": {
            "multi": [sha(b"member 0"), sha(b"member 1")],
            "single": [sha(b"single")],
            "gone": [sha(b"x")],
            "ckpt": [sha(b"y")],
            "unhashed": [None],
        },
    }
    assert replaced_sources(meta, pol) == {"multi": ["policies/multi/cluster_0.pt"]}
    # a meta written before the hashes were recorded is not checked
    assert replaced_sources({"sources": meta["sources"]}, pol) == {}


def test_section_lists_each_replaced_table_and_is_empty_otherwise(tmp_path):
    pol, res = tmp_path / "policies", tmp_path / "results"
    (pol / "multi").mkdir(parents=True)
    res.mkdir()
    files = [pol / "multi" / f"cluster_{k}.pt" for k in range(3)]
    for f in files:
        f.write_bytes(f.name.encode())
    meta = {
        "sources": {"Multi": [f"runs/policies/multi/{f.name}" for f in files]},
        "sources_sha256": {"Multi": [sha(f.name.encode()) for f in files]},
    }
    (res / "table_iv.meta.json").write_text(json.dumps(meta))
    assert replaced_policies_section(res, pol) == []  # the committed files are the evaluated ones
    for f in files:
        f.write_bytes(b"retrained")
    lines = replaced_policies_section(res, pol)
    assert "## Tables of replaced policies" in lines
    row = "| Table IV | Multi | `policies/multi/cluster_0.pt` ... `cluster_2.pt` (3 files) |"
    assert lines[-1] == row
    # §IV-D's tables, once evaluated from policies/motivating/, are checked the same way
    (pol / "motivating").mkdir()
    (pol / "motivating" / "single_j4.pt").write_bytes(b"retrained j4")
    (res / "motivating" / "j4").mkdir(parents=True)
    j4 = {
        "sources": {"single_j4": ["runs/policies/motivating/single_j4.pt"]},
        "sources_sha256": {"single_j4": [sha(b"j4")]},
    }
    (res / "motivating" / "j4" / "table_iv.meta.json").write_text(json.dumps(j4))
    lines = replaced_policies_section(res, pol)
    assert lines[-2:] == [row, "| §IV-D, four joints | single_j4 | `policies/motivating/single_j4.pt` |"]
    assert report_sources.short_list(["a.pt", "b.pt"]) == "`a.pt`, `b.pt`"
