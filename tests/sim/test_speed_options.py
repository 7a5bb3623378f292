"""The speed options of EnvConfig: off they leave the model as it is; on they remove what they say."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest
import torch

from warpfall.sim.config import EnvConfig
from warpfall.sim.pair_classes import EXCLUDE_NAMES, exclude_pair_classes, pair_class
from warpfall.sim.usd_import import friction_as_damping, load_robot_builder
from warpfall.study.evaluation.census import geom_table


def mj_model(exclude=(), damping=False):
    """The MuJoCo model Newton's solver builds for one world with these options."""
    import newton
    import warp as wp

    from warpfall.sim.worlds import worlds_builder

    rb = load_robot_builder()
    exclude_pair_classes(rb, exclude)
    if damping:
        friction_as_damping(rb)
    b = worlds_builder(rb, 1, 0.0)
    with wp.ScopedDevice("cpu"):
        model = b.finalize(device="cpu")
        return newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True).mj_model


@pytest.fixture(scope="module")
def default_model():
    return mj_model()


def may_collide(m, b1: int, b2: int) -> bool:
    """Whether MuJoCo's filters let any geom of body ``b1`` touch one of ``b2``."""
    excluded = {(int(s) >> 16, int(s) & 0xFFFF) for s in m.exclude_signature}
    if (b1, b2) in excluded or (b2, b1) in excluded:
        return False
    parent_filter = not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_FILTERPARENT
    if parent_filter and (m.body_parentid[b1] == b2 or m.body_parentid[b2] == b1):
        if m.body_weldid[m.body_parentid[b1]] != 0 and m.body_weldid[m.body_parentid[b2]] != 0:
            return False
    g1, g2 = np.flatnonzero(m.geom_bodyid == b1), np.flatnonzero(m.geom_bodyid == b2)
    return any(
        (m.geom_contype[a] & m.geom_conaffinity[b]) or (m.geom_contype[b] & m.geom_conaffinity[a])
        for a, b in itertools.product(g1, g2)
    )


def class_pairs(m, cls: str) -> list[tuple[int, int]]:
    names = geom_table(m)  # only for its link names per geom
    link = {int(m.geom_bodyid[g]): names.body[g] for g in range(m.ngeom)}
    out = []
    for b1, b2 in itertools.combinations(sorted(b for b in link if link[b] != "ground"), 2):
        adjacent = m.body_parentid[b1] == b2 or m.body_parentid[b2] == b1
        if pair_class(link[b1], link[b2], adjacent) == cls:
            out.append((b1, b2))
    return out


def test_bad_options_refused():
    with pytest.raises(ValueError, match=r"'hands'.*within_hand, adjacent, left_right"):
        EnvConfig(exclude_pairs=("hands",))
    with pytest.raises(ValueError, match="repeated"):
        EnvConfig(exclude_pairs=("adjacent", "adjacent"))
    with pytest.raises(ValueError, match="joint_friction='dry'"):
        EnvConfig(joint_friction="dry")
    with pytest.raises(ValueError, match="cone='round'"):
        EnvConfig(cone="round")
    with pytest.raises(ValueError, match="friction_ref_speed"):
        EnvConfig(friction_ref_speed=0.0)
    assert EnvConfig(exclude_pairs=["within_hand"]).exclude_pairs == ("within_hand",)
    assert EnvConfig(exclude_pairs="within_hand").exclude_pairs == ("within_hand",)


def test_off_leaves_the_filters(default_model):
    b = load_robot_builder()
    before = list(b.shape_collision_filter_pairs)
    assert exclude_pair_classes(b, EnvConfig().exclude_pairs) == 0
    assert list(b.shape_collision_filter_pairs) == before
    m = mj_model(EnvConfig().exclude_pairs)
    d = default_model
    assert (m.nexclude, m.npair, m.ngeom) == (d.nexclude, d.npair, d.ngeom)
    for name in ("exclude_signature", "geom_contype", "geom_conaffinity", "dof_frictionloss", "dof_damping"):
        np.testing.assert_array_equal(getattr(m, name), getattr(d, name), err_msg=name)
    assert d.dof_frictionloss.sum() > 0  # the model has friction-loss DOFs to replace


@pytest.mark.parametrize("name", ["within_hand", "adjacent", "left_right"])
def test_excluded_class_has_no_pair(name, default_model):
    m = mj_model((name,))
    pairs = class_pairs(m, EXCLUDE_NAMES[name])
    assert pairs
    assert not [p for p in pairs if may_collide(m, *p)]
    others = [p for c in EXCLUDE_NAMES.values() if c != EXCLUDE_NAMES[name] for p in class_pairs(m, c)]
    d = default_model
    assert [may_collide(m, *p) for p in others] == [may_collide(d, *p) for p in others]
    if name == "left_right":  # within a hand and adjacent links are filtered by the model already
        assert m.nexclude > d.nexclude
        assert any(may_collide(d, *p) for p in pairs)


def test_friction_as_damping(default_model):
    m = mj_model(damping=True)
    d = default_model
    assert m.dof_frictionloss.sum() == 0
    rows = d.dof_frictionloss > 0
    added = m.dof_damping - d.dof_damping
    np.testing.assert_allclose(added[~rows], 0.0)
    assert np.all(added[rows] > 0)


def test_free_fall_runs_finite_with_the_options():
    from warpfall.sim.env import FallEnv

    cfg = EnvConfig(
        world_count=2, exclude_pairs=("within_hand", "left_right"), joint_friction="damping", seed=1
    )
    env = FallEnv(cfg, device="cpu")
    assert env.solver.mjw_model.dof_frictionloss.numpy().sum() == 0
    assert env.solver.mj_model.nexclude > mj_model().nexclude
    obs = env.reset()
    zero = torch.zeros(2, env.num_actions)
    for _ in range(8):
        obs = env.step(zero)[0]
    assert torch.isfinite(obs).all()
    assert int(env.solver.mjw_data.nefc.numpy().max()) < cfg.njmax
