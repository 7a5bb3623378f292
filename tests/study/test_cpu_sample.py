"""The CPU default of evaluate.py: a stratified pose sample that holds no joint at one value, a
comparison with the committed GPU table on the same poses, and messages that say what runs where.
The simulation itself is replaced by a stub: only what reaches it is checked."""

from __future__ import annotations

import importlib.util
import itertools

import numpy as np
import pytest

from warpfall import paths
from warpfall.sim.scenarios import pose_grid
from warpfall.study.evaluation import cli as tables
from warpfall.study.evaluation import cpu_sample
from warpfall.study.evaluation.outputs import read_per_pose_csv
from warpfall.study.protocol.progress import BatchProgress

_spec = importlib.util.spec_from_file_location("evaluate", paths.ROOT / "evaluate.py")
evaluate = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(evaluate)

GRID = pose_grid()


def test_the_sample_covers_every_value_of_every_joint():
    ids = cpu_sample.stratified_pose_ids(GRID)
    assert ids.size == 125 and np.unique(ids).size == 125
    idx = GRID.indices[ids]
    for j in range(4):
        assert np.bincount(idx[:, j], minlength=5).tolist() == [25] * 5  # the elbow too
    for a, b in itertools.combinations(range(4), 2):  # every pair of two joints' values 5 times
        assert np.bincount(idx[:, a] * 5 + idx[:, b], minlength=25).tolist() == [5] * 25
    assert np.array_equal(ids, cpu_sample.stratified_pose_ids(GRID))  # seeded: the same every run
    assert not np.array_equal(ids, cpu_sample.stratified_pose_ids(GRID, seed=1))


def test_the_comparison_uses_the_gpu_table_on_the_same_poses():
    ids = cpu_sample.stratified_pose_ids(GRID)
    gpu_ids, methods = read_per_pose_csv(cpu_sample.GPU_PER_POSE, GRID)
    name = "Curriculum learning"
    delta = methods[name][0]
    same = 100 * delta[np.searchsorted(gpu_ids, ids)].mean()
    text = cpu_sample.gpu_comparison({name: 12.34, "mine": 1.0}, ids, GRID)
    assert f"| {name} | +12.3 | {same:+.1f} | {100 * delta.mean():+.1f} |" in text
    assert "| mine | +1.0 | (not in the GPU table) |" in text
    assert "results/table_iv_per_pose.csv" in text


class Reached(RuntimeError):
    pass


@pytest.fixture
def stub_simulation(monkeypatch):
    """``evaluate_methods`` records the poses it is given and stops there."""
    seen = {}

    def stop(methods, grid, ids, *args, **kwargs):
        seen.setdefault("ids", []).append(np.asarray(ids))
        raise Reached

    monkeypatch.setattr(tables, "evaluate_methods", stop)
    return seen


def test_the_cpu_default_of_table_iv_runs_the_sample(tmp_path, capsys, stub_simulation):
    with pytest.raises(Reached):
        evaluate.main(["--all-poses", "--device", "cpu", "--out", str(tmp_path), "--no-progress"])
    err = capsys.readouterr().err
    assert "a stratified sample of 125 poses" in err and f"into {tmp_path}" in err
    assert np.array_equal(stub_simulation["ids"][0], cpu_sample.stratified_pose_ids(GRID))


def test_the_cpu_default_of_table_iii_says_what_it_runs(tmp_path, capsys, stub_simulation):
    with pytest.raises(Reached):
        evaluate.main(["--cluster-groups", "--device", "cpu", "--out", str(tmp_path), "--no-progress"])
    err = capsys.readouterr().err
    assert "the poses of each size's highest-force cluster x 1 episode" in err
    assert f"into {tmp_path}" in err and "every 5th" not in err and "625" not in err


def test_the_first_batch_is_a_step_of_its_own(capsys):
    """Kernel compilation happens in the first batch: the ETA's bar starts after it, which tqdm
    leaves out of its rate (its initial count)."""
    bar = BatchProgress(10, "free fall")
    bar.update(3)
    assert bar.bar is None
    bar.batch_done()
    assert bar.bar is not None and bar.bar.initial == 3 and bar.bar.n == 3
    bar.update(7)
    bar.batch_done()
    bar.close()
    err = capsys.readouterr().err
    assert "free fall: first batch, with the kernel compilation" in err
    assert "free fall: first batch (3 of 10 ep) in" in err
