"""The benchmark (warpfall.study.evaluation.bench): the study's GPU-hours formula by hand, and a tiny CPU run
that writes every key of results/bench.json plus issue 18's."""

from __future__ import annotations

import json

import pytest

from warpfall import paths
from warpfall.study.evaluation import bench, bench_tables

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
        "--profile",
        "--step-series",  # the committed bench ran with it: its keys are in results/bench.json
    ]
    assert bench.main(argv) == 0
    (row,) = json.loads((tmp_path / "bench.json").read_text())
    committed = json.loads((paths.RESULTS / "bench.json").read_text())[0]
    assert set(committed) | set(NEW_KEYS) <= set(row)
    for key in set(NEW_KEYS) - {"study_gpu_hours"}:
        assert row[key] is not None and row[key] > 0, key
    assert row["study_gpu_hours"] is None  # no GPU-hours from CPU timings
    md = (tmp_path / "bench.md").read_text()
    assert row["members"] == 2 and "study [GPU-h]" in md
    for part in ("iteration_s", *bench.SPLIT):
        for name in bench.SETS:
            assert row[f"{name}_{part}"] > 0, (name, part)
    assert row["members_iteration_s"] == pytest.approx(
        row["members_collection_s"] + row["members_learning_s"]
    )
    profile = (tmp_path / "members_profile_2.txt").read_text()
    assert "sorted by self CPU time" in profile and "aten::addmm" in profile
    assert row["ppo_physics_s"] > 0 and "| 2 members | 4 |" in md and "| 3 baselines | 6 |" in md
    with pytest.raises(SystemExit):
        bench.main(["--device", "cpu", "--baselines", "--clustering", str(tmp_path / "none.json")])
    with pytest.raises(SystemExit):  # nothing to profile into
        bench.main(["--device", "cpu", "--members", "2", "--profile"])


def test_split_table_by_hand():
    # the 4096-world row: PPO 1.0 s = 0.8 collection (0.7 of it physics) + 0.2 learning; 12 members
    # 9.0 s = 6.0 collection (3.5 physics) + 3.0 learning over 12 x 4096 = 49152 worlds
    row = {"worlds": 4096, "mode": "graph", "members": 12, "ppo_iteration_s": 1.0, "collection_s": 0.8}
    row |= {"learning_s": 0.2, "ppo_physics_s": 0.7, "members_iteration_s": 9.0}
    row |= {"members_collection_s": 6.0, "members_learning_s": 3.0, "members_physics_s": 3.5}
    row |= {f"baselines_{k}": None for k in ("iteration_s", *bench.SPLIT)}
    lines = bench_tables.split_table([row])
    assert lines[-2] == "| 4096 | graph | PPO iteration | 4096 | 1.000 | 0.700 | 0.100 | 0.200 |"
    assert lines[-1] == "| 4096 | graph | 12 members | 49152 | 9.000 | 3.500 | 2.500 | 3.000 |"
    assert bench_tables.split_table([{**row, "ppo_iteration_s": None, "members_iteration_s": None}]) == []


def test_cpu_rates_and_estimates_are_labelled():
    """A CPU's few thousand world-steps/s print as such, not as 0.000 M, and no GPU-hours."""
    row = {"worlds": 2, "mode": "graph", "physics_world_steps_per_s": 1234.0, "control_steps_per_s": 3.0}
    row |= {"ppo_iteration_s": 1.0, "collection_s": 0.5, "learning_s": 0.5, "study_gpu_hours": 7.0}
    row |= {"members": None, "gpu_memory_gb": 1.0}
    line = bench_tables.summary_line(row, 0.01, "cpu")
    assert "1,234 world-steps/s" in line and "0.000 M" not in line
    assert "GPU-hours" in line and "7.00" not in line and "no GPU-hours estimate" in line
    assert "3.200 M world-steps/s" in bench_tables.summary_line(
        {**row, "physics_world_steps_per_s": 3.2e6}, 0.01, "cuda:0"
    )


def test_step_series_records_each_timed_step(tmp_path, monkeypatch):
    monkeypatch.setattr("warpfall.provenance.git_commit", lambda: "test")
    argv = ["--worlds", "2", "--device", "cpu", "--steps", "3", "--ppo-iterations", "0"]
    assert bench.main([*argv, "--step-series", "--out", str(tmp_path)]) == 0
    (row,) = json.loads((tmp_path / "bench.json").read_text())
    assert len(row["step_ms_zero"]) == len(row["step_ms_moving"]) == 3
    assert min(row["step_ms_zero"] + row["step_ms_moving"]) > 0
    md = (tmp_path / "bench.md").read_text()
    assert "| t (s) | 2 baseline graph |" in md and "| 0.32 |" in md  # steps 2..4 at 0.08 s each


def test_step_series_table_by_hand():
    rows = [
        {"worlds": 4096, "variant": "baseline", "mode": "graph", "step_ms_zero": [20.0, 21.5]},
        {"worlds": 4096, "variant": "baseline", "mode": "eager"},  # no series: no column
    ]
    rows[0]["step_ms_moving"] = [29.0, 30.25]
    lines = bench_tables.step_series_table(rows, 0.08)
    assert lines[-3:] == ["|---:|---:|", "| 0.16 | 20.00 / 29.00 |", "| 0.24 | 21.50 / 30.25 |"]
    assert bench_tables.step_series_table(rows[1:], 0.08) == []


def test_checked_sampler_draws_torch_normals_numbers_and_is_undone():
    """The before of the host-sync change: ``torch.normal`` in place of ``sample_gaussian``, the
    same numbers from the same generator state, and the PPO's own sampler back after the block."""
    import torch

    from warpfall.ppo import algorithm, model

    original = model.sample_gaussian
    mean, std = torch.randn(5, 14), torch.rand(14) + 0.1
    torch.manual_seed(3)
    fused = original(mean, std)
    with bench.checked_sampler():
        assert algorithm.sample_gaussian is model.sample_gaussian is not original
        torch.manual_seed(3)
        checked = algorithm.sample_gaussian(mean, std)
    assert torch.equal(fused, checked)
    assert algorithm.sample_gaussian is model.sample_gaussian is original
