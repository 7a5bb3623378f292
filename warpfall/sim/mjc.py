"""The fall in MuJoCo's own C simulator (the ``mujoco`` package, CPU): a second simulator for sim-to-sim.

:func:`build_mjcf` writes the MuJoCo model that Newton builds for :class:`~warpfall.sim.env.FallEnv`'s
solver as MJCF (Newton's own exporter), with the joint-limit stiffness Newton sets at run time, so
that both simulators get the same bodies, joints, servos, contacts and collision filters;
:func:`compare_models` lists what differs between the reloaded file and the MuJoCo Warp model.
:class:`MjcFall` runs one episode with FallEnv's semantics: the 52 base observations, the speed
actions reached in 16 target increments, and the damage maxima and touch-down of
:mod:`kernels.damage`, launched on Warp's CPU device with MuJoCo C's contact forces and constraint
rows as inputs, so that the measure is that module's whatever it becomes.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import warp as wp

from warpfall.sim import robot
from warpfall.sim.config import EPISODE_STATS, NUM_BASE_OBS
from warpfall.sim.damage import (
    body_masks,
    damage_maxima,
    joint_slot_tables,
    launch_accumulate_damage,
    launch_joint_torques,
)

PREFIX = "_miroki_"
"""Newton names MuJoCo bodies ``_miroki_<link>`` and joints ``_miroki_joints_<joint>``."""
EFC_ROWS = 1024  # constraint rows MjcFall can pass to the torque kernel (MuJoCo C grows its own)

# Fields of the MuJoCo Warp model that may differ from the reloaded MJCF without a physical effect:
# the axis of free and ball joints (unused), the range and actuator-force range of unlimited joints
# (unused), the plane's size (collision treats it as infinite) and the principal-axes form of the
# inertia (compared as tensors instead).
_UNUSED = {"body_iquat", "body_inertia", "jnt_axis", "jnt_range", "jnt_actfrcrange", "geom_size"}


def build_mjcf(env) -> str:
    """MJCF text of the MuJoCo model that ``env``'s solver simulates (one world).

    Newton's exporter (``SolverMuJoCo(save_to_mjcf=...)``, on ``env.model`` with FallEnv's solver
    options, :func:`~warpfall.sim.worlds.make_solver`) writes the spec it compiled; two run-time values
    are put in: each limited joint's ``solreflimit`` (Newton sets it from its joint-limit gains
    after compiling, and does not export it) and the physics step ``timestep`` (Newton passes it
    at each step).
    """
    import mujoco

    from warpfall.sim.worlds import make_solver

    cfg = env.cfg
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "newton.xml")
        with wp.ScopedDevice(env.wp_device):
            make_solver(env.model, cfg, save_to_mjcf=raw)
        spec = mujoco.MjSpec.from_file(raw)
    runtime = env.solver.mj_model
    solref = env.solver.mjw_model.jnt_solref.numpy().reshape(-1, runtime.njnt, 2)[0]
    for j in range(runtime.njnt):
        if runtime.jnt_limited[j]:
            spec.joint(mujoco.mj_id2name(runtime, mujoco.mjtObj.mjOBJ_JOINT, j)).solref_limit = solref[j]
    spec.option.timestep = cfg.physics_dt
    spec.modelname = "miroki"
    return spec.to_xml()


def _inertia_tensors(quat: np.ndarray, diag: np.ndarray) -> np.ndarray:
    import mujoco

    out = np.zeros((len(diag), 3, 3))
    for b, (q, i) in enumerate(zip(np.asarray(quat, np.float64), np.asarray(diag, np.float64), strict=True)):
        r = np.zeros(9)
        mujoco.mju_quat2Mat(r, q)
        r = r.reshape(3, 3)
        out[b] = r @ np.diag(i) @ r.T
    return out


def compare_models(mjc, mjw, physics_dt: float, rtol: float = 1e-5, atol: float = 1e-6) -> list[str]:
    """What differs between MuJoCo C model ``mjc`` and world 0 of MuJoCo Warp model ``mjw``.

    Every array field the two have in common is compared (masses, inertias, joint ranges, limit
    solref, damping, armature, friction loss, actuator gains and force ranges, contact solref,
    solimp, friction, margins, collision bits, invweights, exclusions...), except the entries that
    have no physical effect (:data:`_UNUSED`); the inertia as a tensor; the solver options that
    Newton sets. ``rtol`` covers MuJoCo's XML writer, which keeps 6 significant digits (a joint
    limit of -1.0471976 rad reloads as -1.0472). The solver tolerance is not compared: MuJoCo Warp
    raises MuJoCo's 1e-8 to 1e-6 for float32. Returns one line per difference (empty: the same model).
    """
    out = []
    limited = np.asarray(mjc.jnt_limited, bool)
    free_or_ball = np.isin(mjc.jnt_type, (0, 1))
    for f in dataclasses.fields(mjw):
        value = getattr(mjw, f.name)
        if not isinstance(value, wp.array) or not hasattr(mjc, f.name):
            continue
        a, b = value.numpy(), np.asarray(getattr(mjc, f.name))
        if b.size and a.size > b.size and a.size % b.size == 0:
            a = a.reshape(-1, b.size)[0]  # world 0 of per-world values
        if a.size != b.size:
            if a.size and b.size:
                out.append(f"{f.name}: shape {a.shape} vs {b.shape}")
            continue
        a = a.reshape(b.shape).astype(np.float64)
        b = b.astype(np.float64)
        if f.name == "jnt_axis":
            a, b = a[~free_or_ball], b[~free_or_ball]
        elif f.name in ("jnt_range", "jnt_solref"):
            a, b = a[limited], b[limited]
        elif f.name == "jnt_actfrcrange":
            keep = np.asarray(mjc.jnt_actfrclimited, bool)
            a, b = a[keep], b[keep]
        elif f.name == "geom_size":
            keep = np.asarray(mjc.geom_type) != 0  # mjGEOM_PLANE
            a, b = a[keep], b[keep]
        elif f.name in _UNUSED:
            continue
        bad = ~np.isclose(a, b, rtol=rtol, atol=atol, equal_nan=True)
        if bad.any():
            i = np.flatnonzero(bad.reshape(-1))[0]
            x, y = a.reshape(-1)[i], b.reshape(-1)[i]
            out.append(f"{f.name}: {int(bad.sum())} entries differ, e.g. {x:g} vs {y:g}")
    t_mjw = _inertia_tensors(
        mjw.body_iquat.numpy().reshape(-1, mjc.nbody, 4)[0],
        mjw.body_inertia.numpy().reshape(-1, mjc.nbody, 3)[0],
    )
    if not np.allclose(t_mjw, _inertia_tensors(mjc.body_iquat, mjc.body_inertia), rtol=rtol, atol=atol):
        out.append("body inertia tensors differ")
    opt = mjw.opt
    for name in (
        "integrator",
        "cone",
        "solver",
        "iterations",
        "ls_iterations",
        "disableflags",
        "enableflags",
    ):
        if int(getattr(opt, name)) != int(getattr(mjc.opt, name)):
            out.append(f"opt.{name}: {int(getattr(opt, name))} vs {int(getattr(mjc.opt, name))}")
    if not math.isclose(mjc.opt.timestep, physics_dt):
        out.append(f"opt.timestep: {mjc.opt.timestep} vs the physics step {physics_dt}")
    for name in ("gravity", "ls_tolerance", "impratio_invsqrt"):
        a = np.asarray(
            getattr(opt, name).numpy() if isinstance(getattr(opt, name), wp.array) else getattr(opt, name)
        )
        b = (
            1.0 / math.sqrt(mjc.opt.impratio)
            if name == "impratio_invsqrt"
            else np.asarray(getattr(mjc.opt, name))
        )
        if not np.allclose(a.reshape(-1)[: np.size(b)], b, rtol=rtol, atol=atol):
            out.append(f"opt.{name}: {a} vs {b}")
    return out


def mujoco_start_state(env) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo ``qpos (W, nq)`` and ``qvel (W, nv)`` of ``env``'s current state, converted the way
    Newton enters every MuJoCo Warp step (free joint at the body origin, ball quaternion in the
    child frame, wxyz order): call it right after a reset."""
    s = env.solver
    s._update_mjc_data(s.mjw_data, env.model, env.state_0)
    return s.mjw_data.qpos.numpy().astype(np.float64), s.mjw_data.qvel.numpy().astype(np.float64)


Actor = Callable[[np.ndarray], np.ndarray]
"""``act(obs (52,) float32) -> (14,)`` normalised target joint speeds."""


class MjcFall:
    """One Miroki in MuJoCo C, stepped and measured with FallEnv's semantics.

    ``model``: the MuJoCo model of :func:`build_mjcf`; ``cfg``: the :class:`EnvConfig` of the Warp
    run (physics step, substeps, clip, end rule, thresholds); ``layout``: its
    :class:`~warpfall.sim.layout.RobotLayout` (Newton body order, joint limits). Joints, actuators and
    bodies are found by name, so MuJoCo's own order never matters.
    """

    def __init__(self, model, cfg, layout) -> None:
        import mujoco

        self.mujoco, self.m, self.cfg = mujoco, model, cfg
        self.d = mujoco.MjData(model)
        if cfg.end_rule != "rest":
            raise ValueError(f"MjcFall measures with the end rule 'rest', got {cfg.end_rule!r}")
        if cfg.perturbed():
            raise ValueError(f"MjcFall runs the nominal model; perturbations set: {cfg.perturbed()}")
        jname = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or "" for j in range(model.njnt)]
        joints = [jname.index(f"{PREFIX}joints_{n}") for n in robot.ACTUATED_JOINTS]
        self.qadr = model.jnt_qposadr[joints]
        self.dadr = model.jnt_dofadr[joints]
        by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
        self.act = np.array([by_joint[j] for j in joints])
        self.body = np.array([model.body(PREFIX + n).id for n in layout.body_names])
        self.base = int(self.body[layout.body_index("base")])
        ground = [g for g in range(model.ngeom) if model.geom_bodyid[g] == 0 and model.geom_type[g] == 0]
        if len(ground) != 1:
            raise ValueError(f"the MuJoCo model has {len(ground)} ground planes, not 1")
        self.ground = ground[0]
        self.nb = nb = len(layout.body_names)
        self.lower = np.asarray(layout.lower, np.float32)
        self.upper = np.asarray(layout.upper, np.float32)
        self.v_max = np.asarray(robot.max_joint_speeds(), np.float32)
        damage, touch = body_masks(layout, cfg.damage_ball)
        dev = "cpu"

        def arr(values, dtype=wp.float32):
            return wp.array(np.asarray(values), dtype=dtype, device=dev)

        nl, n = len(robot.LOADED_JOINTS), len(robot.ACTUATED_JOINTS)
        self._slots = joint_slot_tables(model, dev)
        self._damage, self._touch = arr(damage, wp.int32), arr(touch, wp.int32)
        self._force = wp.zeros((nb, 1), dtype=wp.vec3, device=dev)
        self._nefc = wp.zeros(1, dtype=wp.int32, device=dev)
        self._efc = [wp.zeros((1, EFC_ROWS), dtype=t, device=dev) for t in (wp.int32, wp.int32, wp.float32)]
        self._qfrc = [wp.zeros((1, model.nv), dtype=wp.float32, device=dev) for _ in range(2)]
        self._total, self._drive = wp.zeros((1, nl), device=dev), wp.zeros((1, n), device=dev)
        self._active = arr([1], wp.int32)
        self._acc = damage_maxima(1, nb, dev)  # the damage kernel's running maxima, reset per episode

    # ------------------------------------------------------------------ state and observation

    def start(self, qpos: np.ndarray, qvel: np.ndarray, target_q: np.ndarray) -> np.ndarray:
        """Start an episode at MuJoCo ``qpos``/``qvel`` with the arm targets ``target_q (14,)``
        [rad] (FallEnv's at the reset); returns the first observation."""
        m, d = self.m, self.d
        self.mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        self.target_q = np.asarray(target_q, np.float32).copy()
        d.ctrl[self.act] = self.target_q
        self.mujoco.mj_forward(m, d)
        self.prev_action = np.zeros(len(self.act), np.float32)
        for a in self._acc.values():
            a.zero_()
        self._acc["mcf_body"].fill_(-1)
        self.rest_count = 0
        return self.observation()

    def base_twist(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear velocity of the base's centre of mass and its angular velocity, world frame."""
        res = np.zeros(6)
        self.mujoco.mj_objectVelocity(self.m, self.d, self.mujoco.mjtObj.mjOBJ_BODY, self.base, res, 0)
        return res[3:], res[:3]

    def observation(self) -> np.ndarray:
        """The 52 base observations of :class:`~warpfall.sim.env.FallEnv` ``(52,)`` float32."""
        d = self.d
        w, x, y, z = d.xquat[self.base]
        rot = d.xmat[self.base].reshape(3, 3)
        lin, ang = self.base_twist()
        obs = np.concatenate(
            [d.qpos[self.qadr], d.qvel[self.dadr], [x, y, z, w], rot.T @ lin, rot.T @ ang, self.prev_action]
        ).astype(np.float32)
        assert obs.shape == (NUM_BASE_OBS,)
        return obs

    def ground_forces(self) -> np.ndarray:
        """Force on each body from the ground ``(bodies, 3)`` [N], world frame, Newton body order:
        the sum over the body's contacts with the plane (normal and friction)."""
        m, d = self.m, self.d
        f = np.zeros((m.nbody, 3))
        c6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            if self.ground not in (g1, g2) or c.efc_address < 0:
                continue
            self.mujoco.mj_contactForce(m, d, i, c6)
            world = c.frame.reshape(3, 3).T @ c6[:3]  # on geom2, along the normal from geom1
            if g2 == self.ground:
                f[m.geom_bodyid[g1]] -= world
            else:
                f[m.geom_bodyid[g2]] += world
        return f[self.body]

    # ------------------------------------------------------------------ stepping

    def _measure_substep(self) -> None:
        d, cfg, acc = self.d, self.cfg, self._acc
        self._force.numpy()[:, 0] = self.ground_forces()
        nefc = min(int(d.nefc), EFC_ROWS)
        self._nefc.numpy()[0] = nefc
        for buf, src in zip(self._efc, (d.efc_type, d.efc_id, d.efc_force), strict=True):
            buf.numpy()[0, :nefc] = src[:nefc]
        self._qfrc[0].numpy()[0] = d.qfrc_actuator
        self._qfrc[1].numpy()[0] = d.qfrc_passive
        launch_joint_torques(
            "cpu", 1, self._nefc, self._efc, self._qfrc, self._slots, [self._total, self._drive]
        )
        launch_accumulate_damage(
            cfg,
            "cpu",
            1,
            [self._force, self.nb, self._damage, self._touch],
            [self._total, self._drive, self._active],
            list(acc.values()),
        )

    def control_step(self, action: np.ndarray) -> None:
        """One control step: ``q* = clamp(q_target + clip(a) v_max dt_ctrl, lower, upper)`` in float32
        (kernels/control.py), reached in ``substeps`` increments, one MuJoCo step each."""
        cfg, n = self.cfg, self.cfg.substeps
        a = np.clip(np.asarray(action, np.float32), -cfg.action_clip, cfg.action_clip).astype(np.float32)
        q0 = self.target_q
        q1 = np.clip(q0 + a * self.v_max * np.float32(cfg.control_dt), self.lower, self.upper)
        step = (q1 - q0) / np.float32(n)
        for k in range(n):
            self.target_q = (q1 - np.float32(n - 1 - k) * step).astype(np.float32)
            self.d.ctrl[self.act] = self.target_q
            self.mujoco.mj_step(self.m, self.d)
            self._measure_substep()
        self.prev_action = a

    def episode_over(self) -> tuple[bool, bool]:
        """``(ended, time_limit)`` after a control step: ``rest_steps`` control steps at rest after a
        non-ball touch-down (FallEnv's ``rest`` rule), or the time limit."""
        cfg = self.cfg
        lin, ang = self.base_twist()
        rest = np.linalg.norm(lin) < cfg.rest_lin_speed and np.linalg.norm(ang) < cfg.rest_ang_speed
        self.rest_count = self.rest_count + 1 if (self._acc["touched"].numpy()[0] and rest) else 0
        if self.rest_count >= cfg.rest_steps:
            return True, False
        limit = int(self._acc["substeps"].numpy()[0]) >= cfg.max_substeps
        return limit, limit

    def run(self, qpos, qvel, target_q, act: Actor | None = None) -> dict:
        """One episode from a start state (:meth:`start`) with ``act(obs)`` (None: zero actions, free
        fall); returns FallEnv's episode statistics (``r_eb``, ``r_ej``, ``mcf`` [N],
        ``impact_body`` (Newton index), ``impact_time`` [s], ``length`` [s]), the peak |torque|
        of each :data:`~warpfall.sim.robot.LOADED_JOINTS` joint ``joint_peak (20,)`` [N m]
        (FallEnv's ``episode_joint_peak``), ``time_limit`` and ``fault`` (a non-finite state)."""
        obs = self.start(qpos, qvel, target_q)
        zero = np.zeros(len(self.act), np.float32)
        while True:
            self.control_step(zero if act is None else act(obs))
            if not (np.isfinite(self.d.qpos).all() and np.isfinite(self.d.qvel).all()):
                return {
                    "fault": True,
                    "time_limit": False,
                    **dict.fromkeys(EPISODE_STATS, math.nan),
                    "joint_peak": np.full(len(robot.LOADED_JOINTS), math.nan),
                }
            obs = self.observation()
            ended, limit = self.episode_over()
            if ended:
                break
        acc = {k: float(v.numpy().reshape(-1)[0]) for k, v in self._acc.items() if k in _SCALARS}
        return {
            "r_eb": acc["r_eb"],
            "r_ej": acc["r_ej"],
            "mcf": acc["mcf"],
            "impact_body": acc["mcf_body"],
            "impact_time": acc["mcf_time"],
            "length": acc["substeps"] * self.cfg.physics_dt,
            "joint_peak": self._acc["joint_peak"].numpy()[0].astype(np.float64),
            "time_limit": limit,
            "fault": False,
        }


_SCALARS = ("r_eb", "r_ej", "mcf", "mcf_body", "mcf_time", "substeps")


def load_model(path: str | Path):
    """The MuJoCo C model of an MJCF file."""
    import mujoco

    return mujoco.MjModel.from_xml_path(str(path))
