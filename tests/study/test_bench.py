"""The benchmark (warpfall.study.bench): the study's GPU-hours formula by hand, and a tiny CPU run
that writes every key of results/bench.json plus issue 18's."""

from __future__ import annotations

import json

import pytest

from warpfall import paths
from warpfall.study import bench

NEW_KEYS = (
    "ppo_iteration_s",
    "moving_physics_world_steps_per_s",
    "members_iteration_s",
    "baselines_iteration_s",
    "study_gpu_hours",
)


def test_study_gpu_hours_by_hand():
    # issue 18's figures: 12 members in one simulation 9.0 s, the baselines one by one at 1.08 s:
    # (300 x 9.0 + 5200 x 3 x 1.08) / 3600 = (2700 + 16848) / 3600 = 5.43 h
    assert bench.study_gpu_hours(1.08, 9.0) == pytest.approx(19548 / 3600)
    # nothing concurrent: 12 x 0.5 s per member iteration, 3 x 0.5 s per baseline iteration
    # (300 x 6 + 5200 x 1.5) / 3600 = 9600 / 3600
    assert bench.study_gpu_hours(0.5) == pytest.approx(9600 / 3600)
    # the targets (4 s, 1.5 s): (1200 + 7800) / 3600 = 2.5 h, above its 2 h
    assert bench.study_gpu_hours(0.5, 4.0, 1.5) == pytest.approx(2.5)
    # 2 members timed at 2.0 s count as 12 / 2 x 2.0 = 12 s: (3600 + 7800) / 3600
    assert bench.study_gpu_hours(1.0, 2.0, 1.5, members=2) == pytest.approx(11400 / 3600)


def test_tiny_cpu_bench_writes_every_key(tmp_path, clustering_file, monkeypatch):
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    argv = ["--worlds", "2", "--device", "cpu", "--steps", "2", "--ppo-iterations", "1", "--members", "2"]
    argv += [
        "--baselines",
        "--clustering",
        str(clustering_file),
        "--rollout-steps",
        "2",
        "--out",
        str(tmp_path),
    ]
    assert bench.main(argv) == 0
    (row,) = json.loads((tmp_path / "bench.json").read_text())
    committed = json.loads((paths.RESULTS / "bench.json").read_text())[0]
    assert set(committed) | set(NEW_KEYS) <= set(row)
    for key in NEW_KEYS:
        assert row[key] is not None and row[key] > 0, key
    expected = bench.study_gpu_hours(
        row["ppo_iteration_s"], row["members_iteration_s"], row["baselines_iteration_s"], members=2
    )
    assert row["study_gpu_hours"] == pytest.approx(expected)
    assert row["members"] == 2 and "study [GPU-h]" in (tmp_path / "bench.md").read_text()
    with pytest.raises(SystemExit):
        bench.main(["--device", "cpu", "--baselines", "--clustering", str(tmp_path / "none.json")])
