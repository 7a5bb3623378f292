import numpy as np
import pytest

from warpfall.sim.poses import DEFAULT_JOINT_NAMES, PoseError, PoseGrid, from_full_pose

LOWER = np.array([-1.0, -0.5, -1.5, 0.0])
UPPER = np.array([1.0, 1.5, 1.5, 2.0])


@pytest.fixture
def grid() -> PoseGrid:
    return PoseGrid(LOWER, UPPER)


def test_grid_values_and_poses(grid):
    assert grid.values.shape == (4, 5)
    np.testing.assert_allclose(grid.values[0], [-1.0, -0.5, 0.0, 0.5, 1.0])
    np.testing.assert_allclose(grid.values[3], [0.0, 0.5, 1.0, 1.5, 2.0])
    assert grid.num_poses == 625
    assert grid.poses.shape == (625, 4)
    assert grid.indices.shape == (625, 4)
    np.testing.assert_array_equal(grid.indices[0], [0, 0, 0, 0])
    np.testing.assert_array_equal(grid.indices[1], [0, 0, 0, 1])
    np.testing.assert_array_equal(grid.indices[125], [1, 0, 0, 0])
    np.testing.assert_array_equal(grid.indices[624], [4, 4, 4, 4])
    np.testing.assert_allclose(grid.poses[624], UPPER)
    np.testing.assert_allclose(grid.poses[0], LOWER)
    assert grid.joint_names == DEFAULT_JOINT_NAMES


def test_interval_bounds(grid):
    bounds = grid.interval_bounds
    assert bounds.shape == (4, 5, 2)
    np.testing.assert_allclose(
        bounds[0], [[-1.0, -0.75], [-0.75, -0.25], [-0.25, 0.25], [0.25, 0.75], [0.75, 1.0]]
    )
    np.testing.assert_allclose(bounds[:, 0, 0], LOWER)
    np.testing.assert_allclose(bounds[:, -1, 1], UPPER)
    np.testing.assert_allclose(bounds[:, 1:, 0], bounds[:, :-1, 1])


def test_pose_id_round_trip(grid):
    ids = np.arange(625)
    indices = grid.grid_indices(ids)
    np.testing.assert_array_equal(grid.pose_id(indices), ids)
    np.testing.assert_array_equal(indices, grid.indices)
    assert grid.pose_id([1, 2, 3, 4]) == 1 * 125 + 2 * 25 + 3 * 5 + 4
    np.testing.assert_array_equal(grid.grid_indices(194), [1, 2, 3, 4])


def test_pose_id_rejects_bad_indices(grid):
    with pytest.raises(PoseError, match=r"\[0, 4\]"):
        grid.pose_id([0, 0, 5, 0])
    with pytest.raises(PoseError, match="shape"):
        grid.pose_id([0, 0, 0])
    with pytest.raises(PoseError, match=r"\[0, 624\]"):
        grid.grid_indices(625)


def test_discretize_grid_values(grid):
    np.testing.assert_array_equal(grid.discretize(grid.poses), grid.indices)
    assert grid.discretize(grid.poses[7]).shape == (4,)


def test_discretize_around_midpoint(grid):
    eps = 1e-9
    midpoint = -0.25  # between values -0.5 (index 1) and 0.0 (index 2) of joint 1
    base = grid.poses[0].copy()
    below, at, above = base.copy(), base.copy(), base.copy()
    below[0], at[0], above[0] = midpoint - eps, midpoint, midpoint + eps
    result = grid.discretize(np.stack([below, at, above]))
    np.testing.assert_array_equal(result[:, 0], [1, 2, 2])  # a tie goes to the upper neighbour
    np.testing.assert_array_equal(result[:, 1:], 0)


def test_discretize_between_values(grid):
    q = np.array([0.1, 0.3, -0.3, 1.74])
    np.testing.assert_array_equal(grid.discretize(q), [2, 2, 2, 3])


def test_discretize_ends_and_tolerance(grid):
    np.testing.assert_array_equal(grid.discretize(LOWER - 5e-7), [0, 0, 0, 0])
    np.testing.assert_array_equal(grid.discretize(UPPER + 5e-7), [4, 4, 4, 4])
    np.testing.assert_array_equal(grid.discretize(UPPER - 0.2), [4, 4, 4, 4])


def test_discretize_out_of_range_message(grid):
    q = grid.poses[0].copy()
    q[2] = 1.6
    with pytest.raises(PoseError) as error:
        grid.discretize(q)
    message = str(error.value)
    assert "shoulder_transversal" in message
    assert "1.6" in message
    assert "[-1.5, 1.5]" in message


def test_discretize_wrong_shape(grid):
    with pytest.raises(PoseError, match=r"shape \(3,\).*\(4,\) and \(N, 4\)"):
        grid.discretize([0.0, 0.0, 0.0])


def test_constructor_validation():
    with pytest.raises(PoseError, match="elbow"):
        PoseGrid(LOWER, np.array([1.0, 1.5, 1.5, -1.0]))
    with pytest.raises(PoseError, match="shape"):
        PoseGrid(LOWER[:3], UPPER[:3])
    with pytest.raises(PoseError, match="num_values"):
        PoseGrid(LOWER, UPPER, num_values=1)
    with pytest.raises(PoseError, match="joint_names"):
        PoseGrid(LOWER, UPPER, joint_names=("a", "a", "b", "c"))


def test_grid_equality_and_same_as(grid):
    assert grid == PoseGrid(LOWER.tolist(), UPPER.tolist())
    assert grid.same_as(PoseGrid(LOWER + 1e-12, UPPER))
    assert not grid.same_as(PoseGrid(LOWER, UPPER, num_values=3))


def _full_pose(q4, left=None, wrist=(0.1, 0.2, 0.3)):
    left = q4 if left is None else left
    return np.concatenate([q4, wrist, left, wrist])


def test_full_pose_symmetric_accepted(grid):
    q4 = np.array([0.1, 0.3, -0.3, 1.74])
    np.testing.assert_array_equal(from_full_pose(_full_pose(q4)), q4)
    batch = np.stack([_full_pose(q4), _full_pose(grid.poses[5])])
    np.testing.assert_array_equal(from_full_pose(batch), np.stack([q4, grid.poses[5]]))
    np.testing.assert_array_equal(from_full_pose(q4), q4)


def test_full_pose_asymmetric_refused():
    q4 = np.array([0.1, 0.3, -0.3, 1.74])
    with pytest.raises(PoseError, match="symmetric poses only"):
        from_full_pose(_full_pose(q4, left=q4 + [0.0, 0.0, 0.01, 0.0]))


@pytest.mark.parametrize("length", [3, 7, 13, 15])
def test_full_pose_wrong_length(length):
    with pytest.raises(PoseError, match=rf"shape \({length},\)"):
        from_full_pose(np.zeros(length))
