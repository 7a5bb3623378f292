"""The free-fall study command on the CPU: a few poses, one episode, a well-formed CSV."""

from __future__ import annotations

import csv
import json

import numpy as np

from warpfall.sim.scenarios import pose_grid
from warpfall.sim.start_poses import start_poses
from warpfall.study.clustering import freefall


def test_freefall_command_writes_a_well_formed_csv(tmp_path, monkeypatch):
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    out = tmp_path / "ff.csv"
    argv = ["--poses", "3", "400", "--episodes", "1", "--device", "cpu", "--csv", str(out)]
    assert freefall.main(argv) == 0
    rows = list(csv.DictReader(out.open()))
    assert [int(r["pose_id"]) for r in rows] == [3, 400]
    grid = pose_grid()
    for r in rows:
        p = int(r["pose_id"])
        assert [int(r[f"i{j + 1}"]) for j in range(4)] == grid.indices[p].tolist()
        q = [float(r[f"q_{n}"]) for n in grid.joint_names]
        np.testing.assert_allclose(q, start_poses(grid)[p])  # pose 3's start is moved off its grid values
        assert int(r["episodes"]) == 1
        assert 0.3 < float(r["impact_time_median"]) < 3.0
        assert 100.0 < float(r["mcf_mean"]) == float(r["mcf_p95"]) < 10000.0  # one episode: equal
        assert float(r["impact_body_mean"]) == float(r["impact_body_median"])
    meta = json.loads((tmp_path / "ff.meta.json").read_text())
    assert meta["episodes"] == 1 and meta["poses"] == 2 and meta["device"] == "cpu"
