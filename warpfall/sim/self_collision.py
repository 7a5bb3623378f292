"""Self-collision of the robot at a pose: the deepest overlap of two robot geoms, on the CPU.

The robot is imported from ``models/miroki.usda`` exactly as :class:`~warpfall.sim.env.FallEnv`
imports it, and Newton's MuJoCo solver builds the MuJoCo model the simulation steps
(``solver.mj_model``): the same geoms, the same collision filters (the USD filtered pairs, the
parent-child pairs, the collision groups as ``contype``/``conaffinity``, the exclude list). A pose
is set on the untilted robot standing on its ball, ``mujoco.mj_forward`` runs MuJoCo's collision
detection on the CPU, and the contacts between two robot bodies are read: ``contact.dist`` is
their signed distance [m], negative when the geoms overlap. Ground contacts do not count (the
ball stands on the ground), nor do the pairs the model filters out (they are never detected).

Every geom gets a detection margin of :data:`REACH`, so that pairs closer than that are reported
with their (positive) gap as well: a pose's *clearance* is its smallest distance, capped at
:data:`REACH`. The margin is the census model's own; the simulation's model is not touched.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from warpfall import paths
from warpfall.sim import robot

REACH = 0.05
"""[m] Distances are resolved up to this gap; a pose whose pairs are all farther apart reports it."""

NUM_ACT = len(robot.ACTUATED_JOINTS)
MJ_PREFIX = "_miroki_"
"""Newton names the MuJoCo bodies ``_miroki_<link>`` and the joints ``_miroki_joints_<joint>``."""


@dataclass(frozen=True)
class Collision:
    """Per pose ``(N,)``: ``dist`` [m] the smallest signed distance of two robot geoms that may
    collide (< 0: overlap; :data:`REACH` when no pair is that close) and the bodies of that pair."""

    dist: np.ndarray
    body_a: np.ndarray
    body_b: np.ndarray

    def pair(self, i: int) -> str:
        """``"a-b"`` of pose ``i``'s closest pair, or ``"-"`` when none is within :data:`REACH`."""
        return "-" if not self.body_a[i] else f"{self.body_a[i]}-{self.body_b[i]}"


class SelfCollision:
    """The simulation's MuJoCo model of one robot, for self-collision queries at given poses.

    Args:
        path: the USD model (``models/miroki.usda``).
        reach: the detection margin [m] (:data:`REACH`).
    """

    def __init__(self, path: Path = paths.USD_PATH, reach: float = REACH):
        import mujoco

        self._mujoco = mujoco
        self.model = copy.deepcopy(_mujoco_model(Path(path)))
        m = self.model
        self.reach = float(reach)
        m.geom_margin[:] = self.reach
        m.geom_gap[:] = 0.0
        self.data = mujoco.MjData(m)
        self.act_qpos = np.array(
            [m.joint(f"{MJ_PREFIX}joints_{n}").qposadr[0] for n in robot.ACTUATED_JOINTS]
        )
        self.body_names = tuple(m.body(i).name.removeprefix(MJ_PREFIX) for i in range(m.nbody))
        self.world_geoms = np.flatnonzero(m.geom_bodyid == 0)  # the ground plane
        m.geom_contype[self.world_geoms] = 0  # ground contacts do not count: never detect them
        m.geom_conaffinity[self.world_geoms] = 0
        d = self.data
        d.qpos[:] = m.qpos0

    def qpos(self, q14: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos`` of the upright robot (the model's rest coordinates) with arm pose ``q14``."""
        qpos = self.model.qpos0.copy()
        qpos[self.act_qpos] = q14
        return qpos

    def closest(self, q14: np.ndarray) -> Collision:
        """The closest pair of robot geoms that may collide, at each arm pose ``q14`` ``(N, 14)`` [rad]
        (:data:`warpfall.sim.robot.ACTUATED_JOINTS` order, wrists included)."""
        q = np.atleast_2d(np.asarray(q14, np.float64))
        if q.shape[1] != NUM_ACT or not np.all(np.isfinite(q)):
            raise ValueError(f"arm poses must be finite (N, {NUM_ACT}) [rad], got shape {q.shape}")
        m, d, mj = self.model, self.data, self._mujoco
        dist = np.full(len(q), self.reach)
        geoms = np.full((len(q), 2), -1, np.int64)
        qpos, act = d.qpos, self.act_qpos
        for i in range(len(q)):
            qpos[act] = q[i]
            mj.mj_kinematics(m, d)
            mj.mj_collision(m, d)
            if d.ncon:
                con = d.contact
                cd = con.dist
                k = int(cd.argmin())
                if cd[k] < dist[i]:
                    dist[i] = cd[k]
                    geoms[i] = con.geom1[k], con.geom2[k]
        d.qpos[:] = m.qpos0
        names = np.array(("", *self.body_names), dtype=object)  # index 0: no pair
        bodies = np.where(geoms >= 0, m.geom_bodyid[np.maximum(geoms, 0)] + 1, 0)
        pair = np.sort(names[bodies].astype(str), axis=1).astype(object)
        body_a, body_b = pair[:, 0], pair[:, 1]
        return Collision(dist, body_a, body_b)

    def pair_distances(self, q14: np.ndarray) -> dict[tuple[str, str], float]:
        """Every pair of robot bodies within :data:`REACH` at one arm pose ``q14`` ``(14,)`` [rad]:
        ``(body a, body b)`` (sorted names) -> their smallest signed distance [m]."""
        m, d, mj = self.model, self.data, self._mujoco
        d.qpos[:] = self.qpos(np.asarray(q14, np.float64))
        mj.mj_kinematics(m, d)
        mj.mj_collision(m, d)
        out: dict[tuple[str, str], float] = {}
        for k in range(d.ncon):
            g1, g2 = int(d.contact.geom1[k]), int(d.contact.geom2[k])
            a, b = sorted((self.body_names[m.geom_bodyid[g1]], self.body_names[m.geom_bodyid[g2]]))
            out[(a, b)] = min(out.get((a, b), np.inf), float(d.contact.dist[k]))
        d.qpos[:] = m.qpos0
        return out


@lru_cache(maxsize=2)
def _mujoco_model(path: Path):
    """The MuJoCo model Newton's solver builds for one imported robot beside a ground plane."""
    import newton
    import warp as wp

    from warpfall.sim.usd_import import load_robot_builder
    from warpfall.sim.worlds import worlds_builder

    b = worlds_builder(load_robot_builder(path), 1)
    with wp.ScopedDevice("cpu"):
        model = b.finalize(device="cpu")
        solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True)
    return solver.mj_model


def symmetric_arms(q4: np.ndarray) -> np.ndarray:
    """``(N, 14)`` arm poses of symmetric 4-joint poses ``(N, 4)`` [rad]: both arms alike, wrists at 0."""
    q4 = np.atleast_2d(np.asarray(q4, np.float64))
    q = np.zeros((len(q4), NUM_ACT))
    q[:, 0:4] = q4
    q[:, 7:11] = q4
    return q
