"""Start poses and training pools: where each grid pose starts, and what training draws from."""

from __future__ import annotations

import re

import numpy as np
import pytest

from warpfall import paths
from warpfall.sim.pose_search import CLEARANCE, nearest_free_pose
from warpfall.sim.poses import PoseGrid
from warpfall.sim.scenarios import cluster_pose_boxes, grid_pose_boxes, pose_grid
from warpfall.sim.start_pools import pose_pool, range_pool, self_collision
from warpfall.sim.start_poses import MOVED_POSES_DEG, start_boxes, start_poses

GRID = pose_grid()


def test_start_poses_of_other_grids_are_their_grid_values():
    other = PoseGrid(np.array(GRID.lower), np.array(GRID.upper) - 0.1)
    np.testing.assert_array_equal(start_poses(other), other.poses)
    lo, hi = grid_pose_boxes(GRID, noise=False)
    np.testing.assert_array_equal(lo, hi)
    np.testing.assert_array_equal(lo[:, :4], start_poses(GRID).astype(np.float32))
    np.testing.assert_array_equal(lo[:, 7:11], lo[:, :4])


def test_moved_poses_stay_in_their_interval_unless_it_is_all_in_collision():
    """A moved start that left its interval box draws its training starts from the box translated
    with it; one in its box keeps the box."""
    starts, boxes = start_poses(GRID), start_boxes(GRID)
    left = [p for p in MOVED_POSES_DEG if not np.array_equal(GRID.discretize(starts[p]), GRID.indices[p])]
    assert 0 < len(left) < len(MOVED_POSES_DEG) / 4
    for p in range(GRID.num_poses):
        inside = (boxes[p, :, 0] - 1e-12 <= starts[p]) & (starts[p] <= boxes[p, :, 1] + 1e-12)
        assert inside.all(), p
    stay = sorted(set(MOVED_POSES_DEG) - set(left))[0]
    idx = GRID.indices[stay]
    np.testing.assert_array_equal(boxes[stay], GRID.interval_bounds[np.arange(4), idx])


def test_search_reproduces_a_one_joint_move_and_a_move_out_of_the_box():
    sc = self_collision()
    one = nearest_free_pose(sc, GRID, 251)  # fingers of the two hands meet; 1 deg of frontal parts them
    assert one.joints == (1,) and one.in_box and one.clearance_before < 0 <= CLEARANCE <= one.clearance_after
    assert one.new_deg == pytest.approx(MOVED_POSES_DEG[251])
    out = nearest_free_pose(sc, GRID, 128)  # the forearm in the torso: its whole box collides
    assert not out.in_box and out.new_deg == pytest.approx(MOVED_POSES_DEG[128])


def test_pose_pools_are_collision_free_draws_in_each_box():
    ids = np.array([8, 128, 300])
    pool = pose_pool(GRID, ids, per_pose=24)
    assert pool.shape == (72, 4)
    boxes = start_boxes(GRID)
    for i, p in enumerate(ids):
        q = pool[24 * i : 24 * (i + 1)]
        assert np.all((q >= boxes[p, :, 0]) & (q <= boxes[p, :, 1])), p
        assert len(np.unique(q, axis=0)) == 24
    dist = self_collision().closest(np.c_[pool, np.zeros((72, 3)), pool, np.zeros((72, 3))]).dist
    assert dist.min() >= CLEARANCE
    np.testing.assert_array_equal(pose_pool(GRID, ids[::-1], per_pose=24)[:24], pool[48:])  # per pose


def test_cluster_boxes_are_exact_pooled_starts():
    lo, hi = cluster_pose_boxes(GRID, np.array([3, 4]))
    np.testing.assert_array_equal(lo, hi)
    assert lo.shape[1] == 14 and len(lo) % 2 == 0
    np.testing.assert_array_equal(lo[:, 7:11], lo[:, :4])


def test_range_pool_rejects_the_collisions_of_a_uniform_box():
    """Uniform draws over the four joints' ranges collide a few percent of the time; the pool keeps
    none of those, and a joint whose range is one value stays there."""
    lo, hi = np.array(GRID.lower), np.array(GRID.upper)
    q = range_pool(lo, hi, key=9999, size=400)
    assert q.shape == (400, 4) and np.all((q >= lo) & (q <= hi))
    both = np.c_[q, np.zeros((400, 3)), q, np.zeros((400, 3))]
    assert self_collision().closest(both).dist.min() >= CLEARANCE
    lo[2:], hi[2:] = 0.0, 0.0
    np.testing.assert_array_equal(range_pool(lo, hi, key=9998, size=50)[:, 2:], 0.0)


def test_docs_list_every_moved_pose():
    """docs/POSES.md's table of moves has one row per moved pose with the code's start values."""
    text = (paths.DOCS / "POSES.md").read_text()
    rows = re.findall(r"^\| (\d+) \| ([-\d., ]+) \| ([-\d., ]+) \|", text, flags=re.M)
    table = {int(p): tuple(float(v) for v in new.split(",")) for p, _, new in rows}
    assert table == {p: tuple(float(v) for v in q) for p, q in MOVED_POSES_DEG.items()}
    for p, old, _ in rows:
        np.testing.assert_allclose(
            [float(v) for v in old.split(",")], np.degrees(GRID.poses[int(p)]), atol=0.01
        )


def test_a_free_fall_study_of_the_colliding_grid_values_is_refused(tmp_path):
    """The study's CSV records each pose's start values; one that lists the old grid values for the
    moved poses cannot feed the clustering."""
    from warpfall.study.clustering import STAT_NAMES, FreefallFileError, read_freefall_csv, write_freefall_csv

    stats = {"episodes": np.ones(625, np.int64), **{k: np.full(625, 1.0) for k in STAT_NAMES}}
    path = write_freefall_csv(tmp_path / "ff.csv", GRID, stats)
    assert read_freefall_csv(path, grid=GRID)["episodes"].sum() == 625
    p = min(MOVED_POSES_DEG)
    lines = path.read_text().splitlines()
    cells = lines[1 + p].split(",")
    cells[5:9] = [repr(float(v)) for v in GRID.poses[p]]
    lines[1 + p] = ",".join(cells)
    old = tmp_path / "old.csv"
    old.write_text("\n".join(lines) + "\n")
    with pytest.raises(FreefallFileError, match="start poses"):
        read_freefall_csv(old, grid=GRID)
