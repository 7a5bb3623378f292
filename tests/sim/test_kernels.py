"""Every Warp kernel of ``kernels/`` against a NumPy (float64) reference, on random inputs.

Kernels are launched directly with ``wp.launch`` on small arrays. Outputs are poisoned with a
sentinel (NaN, -7, the negation of the expected boolean) before each launch, so that every
element a kernel must write is checked to be written, and every element it must not write
(inactive or masked-out worlds, coordinates it does not own) to keep its previous value.
"""

from __future__ import annotations

import numpy as np
import pytest
import warp as wp
from conftest import kernel_devices

from kernels.control import advance_joint_targets, compute_joint_targets
from kernels.damage import (
    FRICTION_DOF,
    LIMIT_JOINT,
    accumulate_damage,
    compute_joint_torques,
    record_episode_peaks,
)
from kernels.episode import (
    compute_com_heights,
    compute_observations,
    evaluate_episodes,
    nearest_grid_index,
    reset_episode_buffers,
    sample_initial_states,
    select_resets,
)

DEVICES = kernel_devices()
RTOL = 1e-5
N_ACT = 14
W = 7  # worlds
NB = 5  # bodies per world
NL = 20  # loaded joints: 14 actuated, 6 fingers

pytestmark = pytest.mark.parametrize("device", DEVICES)


def wpa(x, dtype, device) -> wp.array:
    return wp.array(np.ascontiguousarray(x), dtype=dtype, device=device)


def close(actual, expected, rtol=RTOL, atol=1e-6):
    np.testing.assert_allclose(np.asarray(actual, np.float64), expected, rtol=rtol, atol=atol)


# ---------------------------------------------------------------------------------------- quaternions


def random_quats(rng, n) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def quat_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``(x, y, z, w)``, float64."""
    x, y, z, w = np.asarray(q, np.float64)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_quat_matrix_reference(device):
    """The reference rotation itself: 90 deg about z maps x to y."""
    s = np.sqrt(0.5)
    np.testing.assert_allclose(quat_matrix([0, 0, s, s]) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


# ---------------------------------------------------------------------------------------- control


def random_limits(rng):
    lower = rng.uniform(-2.0, -0.2, N_ACT)
    upper = rng.uniform(0.2, 2.0, N_ACT)
    return lower.astype(np.float32), upper.astype(np.float32)


def launch_compute_targets(device, actions, scale, clip, lower, upper, dt, substeps, q_in):
    nw = actions.shape[0]
    outs = [wp.full((nw, N_ACT), np.nan, dtype=wp.float32, device=device) for _ in range(3)]
    wp.launch(
        compute_joint_targets,
        dim=(nw, N_ACT),
        device=device,
        inputs=[
            wpa(actions, wp.float32, device),
            wpa(scale, wp.float32, device),
            clip,
            wpa(lower, wp.float32, device),
            wpa(upper, wp.float32, device),
            dt,
            substeps,
            wpa(q_in, wp.float32, device),
        ],
        outputs=outs,
    )
    return [o.numpy() for o in outs]


def test_compute_joint_targets(device):
    rng = np.random.default_rng(101)
    lower, upper = random_limits(rng)
    scale = rng.uniform(2.0, 5.0, N_ACT).astype(np.float32)
    clip = float(rng.uniform(0.6, 0.9))
    dt, substeps = 0.08, 16
    actions = rng.uniform(-2.0, 2.0, (W, N_ACT)).astype(np.float32)
    q_in = rng.uniform(lower, upper, (W, N_ACT)).astype(np.float32)
    # some targets right at the limits, pushed outwards: the clamp must act
    q_in[0], actions[0] = lower, -1.5
    q_in[1], actions[1] = upper, 1.5
    final, step, prev = launch_compute_targets(device, actions, scale, clip, lower, upper, dt, substeps, q_in)

    a = np.clip(actions.astype(np.float64), -clip, clip)
    raw = q_in + a * scale * dt
    ref_final = np.clip(raw, lower, upper)
    assert np.sum(raw < lower) >= N_ACT and np.sum(raw > upper) >= N_ACT  # both clamps exercised
    assert np.sum((raw > lower) & (raw < upper)) > 40  # and the free case
    close(prev, a)
    np.testing.assert_array_equal(prev, np.clip(actions, np.float32(-clip), np.float32(clip)))
    close(final, ref_final)
    close(step, (ref_final - q_in) / substeps, atol=1e-7)
    assert np.all((final >= lower) & (final <= upper))  # exact, in float32
    np.testing.assert_array_equal(final[0], lower)
    np.testing.assert_array_equal(final[1], upper)


def advance(device, step, final, k, substeps, act_coord, coords, jtq, tq):
    wp.launch(
        advance_joint_targets,
        dim=step.shape,
        device=device,
        inputs=[
            wpa(step, wp.float32, device),
            wpa(final, wp.float32, device),
            k,
            substeps,
            wpa(act_coord, wp.int32, device),
            coords,
        ],
        outputs=[jtq, tq],
    )


def test_advance_joint_targets(device):
    """16 increments: q_k = q* - (15 - k) step, written at the actuated coordinates only."""
    rng = np.random.default_rng(102)
    substeps, coords = 16, 23
    act_coord = rng.choice(np.arange(3, coords), N_ACT, replace=False).astype(np.int32)
    final = rng.uniform(-2.0, 2.0, (W, N_ACT)).astype(np.float32)
    step = rng.uniform(-0.03, 0.03, (W, N_ACT)).astype(np.float32)
    jtq = wp.full(W * coords, -7.0, dtype=wp.float32, device=device)
    tq = wp.full((W, N_ACT), np.nan, dtype=wp.float32, device=device)
    flat = (np.arange(W)[:, None] * coords + act_coord[None, :]).ravel()
    others = np.setdiff1d(np.arange(W * coords), flat)
    prev = None
    for k in range(substeps):
        advance(device, step, final, k, substeps, act_coord, coords, jtq, tq)
        j, t = jtq.numpy().copy(), tq.numpy().copy()  # on the CPU .numpy() aliases the array
        ref = final.astype(np.float64) - (substeps - 1 - k) * step.astype(np.float64)
        close(t, ref)
        np.testing.assert_array_equal(j[flat].reshape(W, N_ACT), t)
        np.testing.assert_array_equal(j[others], -7.0)
        if prev is not None:  # equal increments
            close(t - prev, step, rtol=0, atol=2e-6)
        prev = t
    np.testing.assert_array_equal(prev, final)  # the last substep lands exactly on q*


def test_targets_control_step_round_trip(device):
    """compute then 16 advances: the stored target is exactly q*, inside the limits; repeated steps."""
    rng = np.random.default_rng(103)
    lower, upper = random_limits(rng)
    scale = rng.uniform(2.0, 5.0, N_ACT).astype(np.float32)
    coords = 30
    act_coord = rng.choice(np.arange(11, coords), N_ACT, replace=False).astype(np.int32)
    q = rng.uniform(lower, upper, (W, N_ACT)).astype(np.float32)
    ref = q.astype(np.float64)
    jtq = wp.full(W * coords, -7.0, dtype=wp.float32, device=device)
    tq = wp.array(q, dtype=wp.float32, device=device)
    for _ in range(6):
        actions = rng.uniform(-1.3, 1.3, (W, N_ACT)).astype(np.float32)
        final, step, _ = launch_compute_targets(
            device, actions, scale, 1.0, lower, upper, 0.08, 16, tq.numpy()
        )
        for k in range(16):
            advance(device, step, final, k, 16, act_coord, coords, jtq, tq)
        np.testing.assert_array_equal(tq.numpy(), final)
        ref = np.clip(ref + np.clip(actions, -1, 1) * scale * 0.08, lower, upper)
        close(tq.numpy(), ref, atol=1e-5)
        assert np.all((tq.numpy() >= lower) & (tq.numpy() <= upper))
    j = jtq.numpy().reshape(W, coords)
    np.testing.assert_array_equal(j[:, act_coord], tq.numpy())
    np.testing.assert_array_equal(np.delete(j, act_coord, axis=1), -7.0)


# ---------------------------------------------------------------------------------------- damage


class DamageRef:
    """NumPy float64 reference of the per-substep damage maxima."""

    def __init__(self, st: dict):
        self.s = {k: np.array(v, np.float64 if v.dtype.kind == "f" else np.int64) for k, v in st.items()}

    def step(self, cf, damage, touch, thr, total, drive, yank_total, active, dt):
        s = self.s
        for w in np.flatnonzero(active):
            t = (s["substep_count"][w] + 1) * dt
            f = cf[w * NB : (w + 1) * NB, 0].astype(np.float64)
            fz = np.abs(f[:, 2])
            s["body_max_fz"][w] = np.maximum(s["body_max_fz"][w], fz)
            if np.any((touch != 0) & (fz > thr)):
                s["touched"][w] = 1
            s["r_eb"][w] = max(s["r_eb"][w], float(np.sum((f * f).sum(1)[damage != 0])))
            for b in range(NB):
                if damage[b] and fz[b] > s["mcf"][w]:
                    s["mcf"][w], s["mcf_body"][w], s["mcf_time"][w] = fz[b], b, t
            df = (total[w, :N_ACT] if yank_total else drive[w]).astype(np.float64)
            s["joint_peak"][w] = np.maximum(s["joint_peak"][w], np.abs(total[w]))
            yank = float(np.sum((df - s["joint_force_prev"][w]) ** 2))
            if s["substep_count"][w] == 0:
                yank = 0.0
            s["r_ej"][w] = max(s["r_ej"][w], yank)
            s["joint_force_prev"][w] = df
            s["substep_count"][w] += 1


DAMAGE_OUT = (
    ("r_eb", wp.float32),
    ("r_ej", wp.float32),
    ("mcf", wp.float32),
    ("mcf_body", wp.int32),
    ("mcf_time", wp.float32),
    ("body_max_fz", wp.float32),
    ("touched", wp.int32),
    ("joint_force_prev", wp.float32),
    ("joint_peak", wp.float32),
    ("substep_count", wp.int32),
)


def launch_damage(device, cf, damage, touch, thr, total, drive, yank_total, active, dt, out) -> None:
    """One substep of ``accumulate_damage`` on host arrays, into the output arrays ``out`` (by name)."""
    wp.launch(
        accumulate_damage,
        dim=W,
        device=device,
        inputs=[
            wp.array(cf, dtype=wp.vec3, device=device),
            NB,
            wpa(damage, wp.int32, device),
            wpa(touch, wp.int32, device),
            thr,
            wpa(total, wp.float32, device),
            wpa(drive, wp.float32, device),
            yank_total,
            wpa(active, wp.int32, device),
            dt,
        ],
        outputs=[out[k] for k, _ in DAMAGE_OUT],
    )


@pytest.mark.parametrize("yank_total", [1, 0])
def test_accumulate_damage_episode(device, yank_total):
    rng = np.random.default_rng(201)
    dt, thr = 0.005, 1.0
    damage = np.array([0, 1, 1, 0, 1], np.int32)
    touch = np.array([0, 1, 0, 1, 1], np.int32)
    active = np.array([1, 1, 0, 1, 1, 0, 1], np.int32)
    # worlds 0, 1, 2, 4 start an episode (reset buffers); 3, 5, 6 are mid-episode with running maxima
    sc0 = np.array([0, 0, 0, 41, 0, 17, 9], np.int32)
    fresh = sc0 == 0
    st = {
        "r_eb": np.where(fresh, 0.0, rng.uniform(50, 500, W)).astype(np.float32),
        "r_ej": np.where(fresh, 0.0, rng.uniform(10, 100, W)).astype(np.float32),
        "mcf": np.where(fresh, 0.0, rng.uniform(5, 20, W)).astype(np.float32),
        "mcf_body": np.where(fresh, -1, rng.integers(0, NB, W)).astype(np.int32),
        "mcf_time": np.where(fresh, 0.0, sc0 * dt).astype(np.float32),
        "body_max_fz": np.where(fresh[:, None], 0.0, rng.uniform(0, 15, (W, NB))).astype(np.float32),
        "touched": np.where(fresh, 0, rng.integers(0, 2, W)).astype(np.int32),
        # a previous joint force also where the episode starts: it must be ignored there (no yank)
        "joint_force_prev": rng.normal(0, 5, (W, N_ACT)).astype(np.float32),
        "joint_peak": np.where(fresh[:, None], 0.0, rng.uniform(0, 9, (W, NL))).astype(np.float32),
        "substep_count": sc0,
    }
    ref = DamageRef(st)
    arrs = {k: wpa(st[k], dt_, device) for k, dt_ in DAMAGE_OUT}
    frozen = {k: v[active == 0].copy() for k, v in st.items()}
    touched_seen = set()
    for sub in range(12):
        # forces: most bodies lightly touching or not at all, occasional impacts, growing in time
        scale = rng.choice([0.0, 0.3, 3.0, 10.0 + 3 * sub], size=(W * NB, 1), p=[0.15, 0.35, 0.3, 0.2])
        cf = (rng.normal(0, 1, (W * NB, 1, 3)) * scale[..., None]).astype(np.float32)
        total = rng.normal(0, 8, (W, NL)).astype(np.float32)
        drive = rng.normal(0, 3, (W, N_ACT)).astype(np.float32)
        launch_damage(device, cf, damage, touch, thr, total, drive, yank_total, active, dt, arrs)
        ref.step(cf, damage, touch, thr, total, drive, yank_total, active, dt)
        got = {k: a.numpy() for k, a in arrs.items()}
        for k in ("r_eb", "r_ej", "mcf", "mcf_time", "body_max_fz", "joint_force_prev", "joint_peak"):
            np.testing.assert_allclose(got[k], ref.s[k], rtol=RTOL, atol=1e-6, err_msg=f"{k} substep {sub}")
        for k in ("mcf_body", "touched", "substep_count"):
            np.testing.assert_array_equal(got[k], ref.s[k], err_msg=f"{k} substep {sub}")
        for k, v in frozen.items():  # inactive worlds: bit-identical
            np.testing.assert_array_equal(got[k][active == 0], v, err_msg=k)
        if sub == 0:  # the first substep of an episode has no yank, whatever joint_force_prev held
            np.testing.assert_array_equal(got["r_ej"][fresh & (active != 0)], 0.0)
            assert np.all(got["r_ej"][~fresh & (active != 0)] > st["r_ej"][~fresh & (active != 0)] - 1e-3)
        touched_seen |= set(np.flatnonzero(got["touched"]))
    # the checks were not vacuous: maxima moved several times, bodies and flags differ
    assert len(set(ref.s["mcf_body"][active != 0])) >= 2
    assert np.all(damage[ref.s["mcf_body"][active != 0]] == 1)  # the impact body is a damage body
    assert np.all(ref.s["r_ej"][active != 0] > 0)
    assert touched_seen


def test_accumulate_damage_touch_only_for_touch_bodies(device):
    """Forces above the threshold on a non-touch body (the ball) leave ``touched`` at 0; just
    below the threshold on a touch body too; just above it sets the flag."""
    rng = np.random.default_rng(202)
    thr = 2.5
    touch = np.array([0, 1, 1, 1, 1], np.int32)
    cf = np.zeros((W * NB, 1, 3), np.float32)
    cf[:, 0, :2] = rng.normal(0, 50, (W * NB, 2))  # tangential forces never count
    fz = np.full((W, NB), 0.5 * thr)
    fz[:, 0] = rng.uniform(10, 1000, W)  # ball: large force
    fz[1, 3] = thr  # exactly at the threshold: not above
    fz[2, 2] = thr * 1.001
    fz[3, 4] = -thr * 1.5  # |f_z| counts, either sign
    cf[:, 0, 2] = fz.ravel()
    shapes = {"body_max_fz": (W, NB), "joint_force_prev": (W, N_ACT), "joint_peak": (W, NL)}
    out = {k: wp.zeros(shapes.get(k, W), dtype=d, device=device) for k, d in DAMAGE_OUT}
    ones = np.ones(max(NB, W), np.int32)
    total, drive = np.zeros((W, NL), np.float32), np.zeros((W, N_ACT), np.float32)
    launch_damage(device, cf, ones[:NB], touch, thr, total, drive, 1, ones[:W], 0.005, out)
    np.testing.assert_array_equal(out["touched"].numpy(), [0, 0, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(out["body_max_fz"].numpy(), np.abs(fz).astype(np.float32))
    np.testing.assert_array_equal(out["mcf_body"].numpy(), np.zeros(W))  # the ball, a damage body here


def joint_torques_ref(nefc, etype, eid, force, qfrc_act, qfrc_pas, joint_slot, dof_slot, slot_dof):
    """NumPy float64 reference of ``compute_joint_torques``: (total (W, slots), drive (W, 14))."""
    total = (qfrc_act[:, slot_dof] + qfrc_pas[:, slot_dof]).astype(np.float64)
    drive = qfrc_act[:, slot_dof[:N_ACT]].astype(np.float64)
    for w in range(len(nefc)):
        for r in range(nefc[w]):
            s = {LIMIT_JOINT: joint_slot, FRICTION_DOF: dof_slot}.get(int(etype[w, r]))
            if s is not None and s[eid[w, r]] >= 0:
                total[w, s[eid[w, r]]] += force[w, r]
    return total, drive


def test_compute_joint_torques(device):
    """Drive + passive + the end-stop and friction-loss rows of each loaded joint, and nothing else:
    contact and other rows, rows past ``nefc`` and rows of unloaded joints leave it alone."""
    rng = np.random.default_rng(211)
    njnt, nv, njmax = 31, 36, 40
    slot_joint = rng.choice(np.arange(3, njnt), NL, replace=False)
    jnt_dof = np.sort(rng.choice(nv, njnt, replace=False))  # one hinge DOF per joint
    joint_slot = np.full(njnt, -1, np.int32)
    joint_slot[slot_joint] = np.arange(NL)
    dof_slot = np.full(nv, -1, np.int32)
    dof_slot[jnt_dof[slot_joint]] = np.arange(NL)
    slot_dof = jnt_dof[slot_joint].astype(np.int32)
    nefc = np.array([0, 40, 17, 3, 25, 40, 9], np.int32)
    types = [0, FRICTION_DOF, LIMIT_JOINT, 6, 7]  # equality, friction, limit, contacts
    etype = rng.choice(types, (W, njmax)).astype(np.int32)
    eid = np.where(etype == LIMIT_JOINT, rng.integers(0, njnt, (W, njmax)), rng.integers(0, nv, (W, njmax)))
    eid = eid.astype(np.int32)
    force = rng.normal(0, 20, (W, njmax)).astype(np.float32)
    force[np.arange(njmax)[None, :] >= nefc[:, None]] = 1e6  # unused rows: never read
    qa = rng.normal(0, 5, (W, nv)).astype(np.float32)
    qp = rng.normal(0, 1, (W, nv)).astype(np.float32)
    total = wp.full((W, NL), wp.nan, dtype=wp.float32, device=device)
    drive = wp.full((W, N_ACT), wp.nan, dtype=wp.float32, device=device)
    wp.launch(
        compute_joint_torques,
        dim=W,
        device=device,
        inputs=[
            wpa(nefc, wp.int32, device),
            wpa(etype, wp.int32, device),
            wpa(eid, wp.int32, device),
            wpa(force, wp.float32, device),
            wpa(qa, wp.float32, device),
            wpa(qp, wp.float32, device),
            wpa(joint_slot, wp.int32, device),
            wpa(dof_slot, wp.int32, device),
            wpa(slot_dof, wp.int32, device),
        ],
        outputs=[total, drive],
    )
    want_total, want_drive = joint_torques_ref(
        nefc, etype, eid, force, qa, qp, joint_slot, dof_slot, slot_dof
    )
    close(total.numpy(), want_total, atol=1e-4)
    close(drive.numpy(), want_drive)
    # not vacuous: constraint rows moved some slots away from drive + passive
    moved = np.abs(want_total - (qa + qp)[:, slot_dof]) > 1e-3
    assert moved.sum() >= 10 and not moved[0].any()  # world 0 has no rows


def test_record_episode_peaks(device):
    rng = np.random.default_rng(212)
    done = np.array([1, 0, 1, 1, 0, 0, 1], bool)
    fault = np.array([0, 0, 1, 0, 1, 0, 0], bool)
    peak = rng.uniform(0, 50, (W, NL)).astype(np.float32)
    before = rng.uniform(0, 50, (W, NL)).astype(np.float32)
    out = wpa(before, wp.float32, device)
    wp.launch(
        record_episode_peaks,
        dim=W,
        device=device,
        inputs=[wpa(done, wp.bool, device), wpa(fault, wp.bool, device), wpa(peak, wp.float32, device)],
        outputs=[out],
    )
    got = out.numpy()
    np.testing.assert_array_equal(got[done & ~fault], peak[done & ~fault])
    assert np.isnan(got[done & fault]).all()
    np.testing.assert_array_equal(got[~done], before[~done])  # running episodes keep the last one's


# ---------------------------------------------------------------------------------------- episodes


def test_evaluate_episodes(device):
    for auto_reset in (0, 1):
        for dense in (0, 1):
            rng = np.random.default_rng(301 + auto_reset + 2 * dense)
            _check_evaluate_episodes(device, auto_reset, dense, rng)


def _check_evaluate_episodes(device, auto_reset, dense, rng):
    nw, nb, dofs, root = 20, NB, 20, 2
    max_sub, rest_steps, lin_thr, ang_thr, dt = 1000, 3, 0.05, 0.3, 0.005
    g_lin, g_ang, quiet, g_com = 0.3, 1.0, 1.25, 0.23
    w_m, w_eb, w_ej = -rng.uniform(0.001, 0.01), -rng.uniform(1e-5, 1e-4), -rng.uniform(0.01, 0.1)
    act_dof = rng.choice(dofs, N_ACT, replace=False).astype(np.int32)
    # per world: active, touched, lin slow, ang slow, previous rest count, substep count, end rule,
    # Mcf age [s] (substep count * dt - mcf_time), bootstrap at the time limit, centre of mass low
    # "slow" means below the rule's thresholds (rest: 0.05 m/s, 0.3 rad/s; ground: 0.3, 1.0)
    cases = np.array(
        [
            [0, 1, 1, 1, 2, 400, 0, 2.0, 1, 1],  # 0 inactive (would terminate)
            [1, 0, 0, 0, 0, 100, 0, 0.1, 1, 1],  # 1 falling
            [1, 1, 1, 1, 0, 200, 0, 0.5, 1, 1],  # 2 first step at rest
            [1, 1, 1, 1, 2, 300, 0, 0.2, 1, 1],  # 3 terminated (rest: the Mcf age does not matter)
            [1, 1, 0, 1, 2, 300, 0, 2.0, 1, 1],  # 4 touched, base still moving
            [1, 1, 1, 0, 2, 300, 0, 2.0, 1, 1],  # 5 touched, base still turning
            [1, 0, 1, 1, 2, 300, 0, 2.0, 1, 1],  # 6 at rest, never touched
            [1, 0, 0, 0, 0, 1000, 0, 0.1, 1, 1],  # 7 time limit, bootstrapped
            [1, 1, 1, 1, 2, 1016, 0, 3.0, 1, 1],  # 8 terminated at the time limit: not a time limit
            [0, 0, 0, 0, 1, 1200, 0, 0.1, 1, 1],  # 9 inactive (would time out)
            [1, 1, 1, 1, 7, 500, 1, 1.5, 0, 1],  # 10 ground: terminated, rest count above rest_steps
            [1, 1, 0, 0, 0, 999, 1, 0.1, 0, 1],  # 11 one substep before the limit
            [1, 1, 1, 1, 2, 300, 1, 1.0, 0, 1],  # 12 ground: slow but the peak is too recent
            [1, 1, 1, 1, 2, 300, 1, 1.3, 0, 1],  # 13 ground: slow and quiet: terminated
            [1, 0, 0, 0, 0, 1000, 1, 0.5, 0, 1],  # 14 time limit, not bootstrapped
            [1, 1, 0, 1, 2, 300, 1, 2.0, 0, 1],  # 15 ground: quiet but the base still moving
            [1, 1, 1, 1, 2, 300, 2, 2.0, 0, 1],  # 16 time: slow, quiet, at rest: it goes on
            [1, 1, 1, 1, 2, 1000, 2, 2.0, 1, 1],  # 17 time: ends at the time limit only
            [1, 1, 1, 1, 2, 300, 1, 2.0, 0, 0],  # 18 ground: slow and quiet but propped (COM high)
            [1, 1, 1, 1, 2, 300, 0, 2.0, 0, 0],  # 19 rest: the COM does not matter
        ]
    )
    active, touched, lin_slow, ang_slow, rc0, sc, rule, age, boot, low = (cases[:, i] for i in range(10))
    active, touched, lin_slow, ang_slow, rc0, sc, rule, boot = (
        x.astype(np.int32) for x in (active, touched, lin_slow, ang_slow, rc0, sc, rule, boot)
    )
    com = np.where(low != 0, rng.uniform(0.1, 0.22, nw), rng.uniform(0.24, 0.6, nw)).astype(np.float32)
    lin_lim = np.where(rule == 1, g_lin, lin_thr)
    ang_lim = np.where(rule == 1, g_ang, ang_thr)
    qd = rng.normal(0, 2, nw * dofs).astype(np.float32)
    twist = rng.normal(0, 3, (nw * nb, 6))
    r = root + nb * np.arange(nw)
    for w in range(nw):
        u, v = rng.normal(size=3), rng.normal(size=3)
        lin_f = rng.uniform(0, 0.9) if lin_slow[w] else rng.uniform(1.2, 5)
        ang_f = rng.uniform(0, 0.9) if ang_slow[w] else rng.uniform(1.2, 5)
        twist[r[w], :3] = u / np.linalg.norm(u) * lin_f * lin_lim[w]
        twist[r[w], 3:] = v / np.linalg.norm(v) * ang_f * ang_lim[w]
    twist = twist.astype(np.float32)
    r_eb, r_ej = rng.uniform(1e3, 1e6, nw).astype(np.float32), rng.uniform(1, 100, nw).astype(np.float32)
    paid_eb = (r_eb * rng.uniform(0, 1, nw)).astype(np.float32)  # what earlier steps paid (dense)
    paid_ej = (r_ej * rng.uniform(0, 1, nw)).astype(np.float32)
    mcf = rng.uniform(10, 3000, nw).astype(np.float32)
    mcf_time = (sc * dt - age).astype(np.float32)
    mcf_body = rng.integers(0, nb, nw).astype(np.int32)

    # reference
    qa = qd.reshape(nw, dofs)[:, act_dof].astype(np.float64)
    r_m = np.linalg.norm(qa, axis=1)
    slow = (np.linalg.norm(twist[r, :3].astype(np.float64), axis=1) < lin_lim) & (
        np.linalg.norm(twist[r, 3:].astype(np.float64), axis=1) < ang_lim
    )
    quiet_low = (sc * dt - mcf_time.astype(np.float64) >= quiet) & (com < g_com)
    passes = slow & ((rule == 0) | ((rule == 1) & quiet_low))
    rc = np.where((touched != 0) & passes, rc0 + 1, 0)
    term = rc >= rest_steps
    tlim = ~term & (sc >= max_sub) & (active != 0)
    fin = (term | tlim) & (active != 0)
    if dense:
        d_eb, d_ej = w_eb * (r_eb - paid_eb.astype(np.float64)), w_ej * (r_ej - paid_ej.astype(np.float64))
    else:
        d_eb, d_ej = np.where(fin, w_eb * r_eb, 0.0), np.where(fin, w_ej * r_ej, 0.0)
    terms = np.stack([w_m * r_m, d_eb, d_ej], 1)
    terms[active == 0] = 0.0
    np.testing.assert_array_equal(fin, [0, 0, 0, 1, 0, 0, 0, 1, 1, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, 1])
    np.testing.assert_array_equal(tlim, [0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 1, 0, 0])

    stats0 = np.full((nw, 6), -7.0, np.float32)
    o = {
        "rest_count": wpa(rc0, wp.int32, device),
        "r_eb_paid": wpa(paid_eb, wp.float32, device),
        "r_ej_paid": wpa(paid_ej, wp.float32, device),
        "active": wpa(active, wp.int32, device),
        "reward": wp.full(nw, np.nan, dtype=wp.float32, device=device),
        "reward_terms": wp.full((nw, 3), np.nan, dtype=wp.float32, device=device),
        "done": wpa(~fin, wp.bool, device),  # poisoned with the opposite of the expected value
        "timeout": wpa(~(tlim & (boot != 0)), wp.bool, device),
        "time_limit": wpa(~tlim, wp.bool, device),
        "ep_stats": wpa(stats0, wp.float32, device),
    }
    wp.launch(
        evaluate_episodes,
        dim=nw,
        device=device,
        inputs=[
            wpa(qd, wp.float32, device),
            wpa(act_dof, wp.int32, device),
            dofs,
            wp.array(twist, dtype=wp.spatial_vector, device=device),
            nb,
            root,
            wpa(touched, wp.int32, device),
            wpa(com, wp.float32, device),
            wpa(sc, wp.int32, device),
            max_sub,
            wpa(rule, wp.int32, device),
            lin_thr,
            ang_thr,
            g_lin,
            g_ang,
            g_com,
            quiet,
            rest_steps,
            dt,
            wpa(np.full(nw, dense, np.int32), wp.int32, device),
            wpa(boot, wp.int32, device),
            w_m,
            w_eb,
            w_ej,
            wpa(r_eb, wp.float32, device),
            wpa(r_ej, wp.float32, device),
            wpa(mcf, wp.float32, device),
            wpa(mcf_body, wp.int32, device),
            wpa(mcf_time, wp.float32, device),
            auto_reset,
        ],
        outputs=list(o.values()),
    )
    g = {k: v.numpy() for k, v in o.items()}
    close(g["reward_terms"], terms, rtol=1e-4, atol=1e-4)
    close(g["reward"], terms.sum(1), rtol=1e-4, atol=1e-4)
    np.testing.assert_array_equal(g["reward"][active == 0], 0.0)
    np.testing.assert_array_equal(g["done"], fin)
    np.testing.assert_array_equal(g["timeout"], tlim & (boot != 0))
    np.testing.assert_array_equal(g["time_limit"], tlim)
    np.testing.assert_array_equal(g["rest_count"], np.where(active != 0, rc, rc0))
    np.testing.assert_array_equal(g["active"], np.where(fin & (auto_reset == 0), 0, active))
    on = active != 0
    if dense:  # what is paid is remembered, so the episode's terms sum to the lump
        np.testing.assert_array_equal(g["r_eb_paid"][on], r_eb[on])
        np.testing.assert_array_equal(g["r_ej_paid"][on], r_ej[on])
    else:
        np.testing.assert_array_equal(g["r_eb_paid"], paid_eb)
        np.testing.assert_array_equal(g["r_ej_paid"], paid_ej)
    np.testing.assert_array_equal(g["r_eb_paid"][~on], paid_eb[~on])
    ref_stats = np.stack([r_eb, r_ej, mcf, mcf_body, mcf_time, sc * dt], 1)
    close(g["ep_stats"][fin], ref_stats[fin])
    np.testing.assert_array_equal(g["ep_stats"][~fin], stats0[~fin])


def test_compute_com_heights(device):
    """Against NumPy: the mass-weighted mean height of every body's centre of mass (body frame
    offset rotated by the body's orientation), per world."""
    rng = np.random.default_rng(311)
    nw, nb = 5, NB
    pos = rng.normal(0, 0.5, (nw * nb, 3))
    quat = rng.normal(size=(nw * nb, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)  # x, y, z, w
    com = rng.normal(0, 0.1, (nw * nb, 3))
    mass = rng.uniform(0.1, 5.0, nw * nb)
    x, y, z, w = quat.T
    # the third row of the rotation matrix of (x, y, z, w): world z of a body-frame vector
    row_z = np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], 1)
    zb = pos[:, 2] + (row_z * com).sum(1)
    ref = (mass * zb).reshape(nw, nb).sum(1) / mass.reshape(nw, nb).sum(1)
    out = wp.zeros(nw, dtype=wp.float32, device=device)
    wp.launch(
        compute_com_heights,
        dim=nw,
        device=device,
        inputs=[
            wp.array(np.concatenate([pos, quat], 1).astype(np.float32), dtype=wp.transform, device=device),
            wp.array(com.astype(np.float32), dtype=wp.vec3, device=device),
            wpa(mass, wp.float32, device),
            nb,
        ],
        outputs=[out],
    )
    close(out.numpy(), ref, rtol=1e-5, atol=1e-6)


def test_dense_reward_sums_to_the_lump(device):
    """Hand-worked: running maxima r_eb = 100, 400, 400, 900 [daN^2] over four control steps, weight
    w_eb = -0.005: dense pays -0.5, -1.5, 0, -2.5, the end mode 0, 0, 0, -4.5; both sum to -4.5."""
    dofs = 14
    paid = {mode: [] for mode in (0, 1)}
    for dense in (0, 1):
        bufs = {
            k: wp.zeros(1, dtype=t, device=device)
            for k, t in (("rest_count", wp.int32), ("r_eb_paid", wp.float32), ("r_ej_paid", wp.float32))
        }
        active = wpa(np.ones(1, np.int32), wp.int32, device)
        for step, reb in enumerate((100.0, 400.0, 400.0, 900.0)):
            out = {
                "reward": wp.zeros(1, dtype=wp.float32, device=device),
                "reward_terms": wp.zeros((1, 3), dtype=wp.float32, device=device),
                "done": wp.zeros(1, dtype=wp.bool, device=device),
                "timeout": wp.zeros(1, dtype=wp.bool, device=device),
                "time_limit": wp.zeros(1, dtype=wp.bool, device=device),
                "ep_stats": wp.zeros((1, 6), dtype=wp.float32, device=device),
            }
            sub = 16 * (step + 1)
            wp.launch(
                evaluate_episodes,
                dim=1,
                device=device,
                inputs=[
                    wp.zeros(dofs, dtype=wp.float32, device=device),
                    wpa(np.arange(N_ACT, dtype=np.int32), wp.int32, device),
                    dofs,
                    wp.zeros(1, dtype=wp.spatial_vector, device=device),
                    1,
                    0,
                    wpa(np.zeros(1, np.int32), wp.int32, device),
                    wp.zeros(1, dtype=wp.float32, device=device),
                    wpa(np.array([sub], np.int32), wp.int32, device),
                    64,
                    wpa(np.zeros(1, np.int32), wp.int32, device),
                    0.05,
                    0.3,
                    0.3,
                    1.0,
                    0.23,
                    1.25,
                    2,
                    0.005,
                    wpa(np.array([dense], np.int32), wp.int32, device),
                    wpa(np.zeros(1, np.int32), wp.int32, device),
                    -0.005,
                    -0.005,
                    -0.05,
                    wpa(np.array([reb], np.float32), wp.float32, device),
                    *(
                        wp.zeros(1, dtype=t, device=device)
                        for t in (wp.float32, wp.float32, wp.int32, wp.float32)
                    ),
                    1,
                ],
                outputs=[bufs["rest_count"], bufs["r_eb_paid"], bufs["r_ej_paid"], active, *out.values()],
            )
            paid[dense].append(float(out["reward"].numpy()[0]))
            assert bool(out["done"].numpy()[0]) == (step == 3)  # the time limit (64 substeps) ends it
            assert not bool(out["timeout"].numpy()[0])  # the lump is paid: nothing to bootstrap
            assert bool(out["time_limit"].numpy()[0]) == (step == 3)
    np.testing.assert_allclose(paid[1], [-0.5, -1.5, 0.0, -2.5], rtol=1e-6)
    np.testing.assert_allclose(paid[0], [0.0, 0.0, 0.0, -4.5], rtol=1e-6)


def test_select_resets(device):
    rng = np.random.default_rng(302)
    done = rng.integers(0, 2, W).astype(bool)
    done[:2] = (True, False)
    for auto_reset in (0, 1, 5):
        expected = done & (auto_reset != 0)
        last = bool(rng.integers(0, 2))
        reset_mask = wpa(~expected, wp.bool, device)
        world_mask = wpa(np.append(~expected, last), wp.bool, device)
        wp.launch(
            select_resets,
            dim=W,
            device=device,
            inputs=[wpa(done, wp.bool, device), auto_reset],
            outputs=[reset_mask, world_mask],
        )
        np.testing.assert_array_equal(reset_mask.numpy(), expected)
        np.testing.assert_array_equal(world_mask.numpy(), np.append(expected, last))  # global slot kept


RESET_OUT = (
    ("r_eb", wp.float32, ()),
    ("r_ej", wp.float32, ()),
    ("r_eb_paid", wp.float32, ()),
    ("r_ej_paid", wp.float32, ()),
    ("mcf", wp.float32, ()),
    ("mcf_body", wp.int32, ()),
    ("mcf_time", wp.float32, ()),
    ("body_max_fz", wp.float32, (NB,)),
    ("touched", wp.int32, ()),
    ("joint_force_prev", wp.float32, (N_ACT,)),
    ("joint_peak", wp.float32, (NL,)),
    ("substep_count", wp.int32, ()),
    ("rest_count", wp.int32, ()),
    ("prev_action", wp.float32, (N_ACT,)),
    ("active", wp.int32, ()),
    ("episode_index", wp.int32, ()),
)


def test_reset_episode_buffers(device):
    rng = np.random.default_rng(303)
    mask = np.array([1, 0, 1, 1, 0, 0, 1], bool)
    init = {
        k: (rng.uniform(1, 100, (W, *s)) if d == wp.float32 else rng.integers(1, 100, (W, *s)))
        for k, d, s in RESET_OUT
    }
    init["active"][:] = rng.integers(0, 2, W)
    arrs = {k: wpa(init[k], d, device) for k, d, _ in RESET_OUT}
    wp.launch(
        reset_episode_buffers,
        dim=W,
        device=device,
        inputs=[wpa(mask, wp.bool, device)],
        outputs=[arrs[k] for k, _, _ in RESET_OUT],
    )
    expected_reset = {"mcf_body": -1, "active": 1}
    for k, d, _ in RESET_OUT:
        got = arrs[k].numpy()
        want = np.asarray(init[k], np.float32 if d == wp.float32 else np.int32)
        np.testing.assert_array_equal(got[~mask], want[~mask], err_msg=k)  # untouched
        if k == "episode_index":
            np.testing.assert_array_equal(got[mask], want[mask] + 1)
        else:
            want_reset = np.full_like(got[mask], expected_reset.get(k, 0))
            np.testing.assert_array_equal(got[mask], want_reset, err_msg=k)


# ---------------------------------------------------------------------------------------- initial states


@wp.kernel
def _nearest_kernel(
    grid: wp.array2d[wp.float32], joint: wp.array[wp.int32], q: wp.array[wp.float32], out: wp.array[wp.int32]
):
    i = wp.tid()
    out[i] = nearest_grid_index(grid, joint[i], q[i])


def nearest_ref(grid: np.ndarray, j: int, q) -> int:
    """Nearest grid value of joint ``j`` (float32 distances, as on the device); ties go to the larger."""
    d = np.abs(np.float32(q) - grid[j].astype(np.float32))
    cand = np.flatnonzero(d == d.min())
    return int(cand[np.argmax(grid[j, cand])])


def random_grid(rng, n) -> np.ndarray:
    return np.sort(rng.uniform(-2.0, 2.0, (4, n)), axis=1).astype(np.float32)


def test_nearest_grid_index(device):
    rng = np.random.default_rng(401)
    grid = random_grid(rng, 6)
    grid[2] = [-1.0, -0.5, 0.0, 0.5, 1.0, 1.5]  # exact midpoints representable
    nq = 300
    joint = rng.integers(0, 4, nq).astype(np.int32)
    q = rng.uniform(-2.5, 2.5, nq).astype(np.float32)
    joint[:9] = 2
    q[:9] = [-0.75, -0.25, 0.25, 0.75, 1.25, -1.0, 1.5, -3.0, 9.0]  # midpoints, grid values, outside
    out = wp.full(nq, -7, dtype=wp.int32, device=device)
    wp.launch(
        _nearest_kernel,
        dim=nq,
        device=device,
        inputs=[wpa(grid, wp.float32, device), wpa(joint, wp.int32, device), wpa(q, wp.float32, device)],
        outputs=[out],
    )
    got = out.numpy()
    np.testing.assert_array_equal(got, [nearest_ref(grid, j, v) for j, v in zip(joint, q, strict=True)])
    np.testing.assert_array_equal(got[:9], [1, 2, 3, 4, 5, 0, 5, 0, 5])  # midpoints go up
    # and the float64 nearest agrees away from midpoints
    d = np.abs(q[9:, None].astype(np.float64) - grid[joint[9:]].astype(np.float64))
    np.testing.assert_array_equal(got[9:], d.argmin(1))


class Sampler:
    """One launch of ``sample_initial_states`` with a fake layout (36 coordinates, 30 DOFs per world)."""

    coords, dofs, ball_z, root_z = 36, 30, 0.12, 0.31

    def __init__(self, rng, nw=W, n_box=3, n_grid=5):
        self.nw = nw
        self.act_coord = rng.choice(np.arange(11, self.coords), N_ACT, replace=False).astype(np.int32)
        # disjoint boxes in joint 0 (the box a draw came from is readable from it)
        edges = np.linspace(-1.5, 1.5, n_box + 1)
        lo = rng.uniform(-1.5, 0.0, (n_box, N_ACT))
        hi = lo + rng.uniform(0.05, 1.5, (n_box, N_ACT))
        lo[:, 0], hi[:, 0] = edges[:-1] + 0.01, edges[1:] - 0.01
        self.lo, self.hi = lo.astype(np.float32), hi.astype(np.float32)
        self.grid = random_grid(rng, n_grid)
        self.table = rng.integers(0, 50, n_grid**4).astype(np.int32)
        self.args = dict(
            mask=np.ones(nw, bool),
            seed=12345,
            key=np.arange(nw),
            episode=rng.integers(0, 9, nw),
            choice=np.full(nw, -1),
            symmetric=0,
            tilt=(0.01, 0.05),
        )

    def run(self, device, table=None, poison=None, box_range=None, box_ids=None, **kw):
        """``choice`` -1 (a random box of all) or a box; ``box_range = (start, count)`` overrides it;
        ``box_ids``: the table entry of each box (default: none, the nearest grid pose's)."""
        a = {**self.args, **kw}
        nw = self.nw
        if box_range is None:
            ch = np.asarray(a["choice"])
            box_range = (np.where(ch < 0, 0, ch), np.where(ch < 0, len(self.lo), 0))
        table = self.table if table is None else table
        p = poison or {}
        out = {
            "joint_q": p.get("joint_q", np.full(nw * self.coords, np.nan, np.float32)),
            "joint_qd": p.get("joint_qd", np.full(nw * self.dofs, np.nan, np.float32)),
            "joint_target_q": p.get("joint_target_q", np.full(nw * self.coords, -7.0, np.float32)),
            "target_q": p.get("target_q", np.full((nw, N_ACT), np.nan, np.float32)),
            "cluster_id": p.get("cluster_id", np.full(nw, -7, np.int32)),
        }
        arrs = {k: wpa(v, wp.int32 if k == "cluster_id" else wp.float32, device) for k, v in out.items()}
        wp.launch(
            sample_initial_states,
            dim=nw,
            device=device,
            inputs=[
                wpa(a["mask"], wp.bool, device),
                a["seed"],
                wpa(a["key"], wp.int32, device),
                wpa(a["episode"], wp.int32, device),
                wpa(self.lo, wp.float32, device),
                wpa(self.hi, wp.float32, device),
                wpa(box_range[0], wp.int32, device),
                wpa(box_range[1], wp.int32, device),
                a["symmetric"],
                a["tilt"][0],
                a["tilt"][1],
                self.ball_z,
                self.root_z,
                wpa(self.act_coord, wp.int32, device),
                self.coords,
                self.dofs,
                wpa(self.grid, wp.float32, device),
                wpa(table, wp.int32, device),
                wpa(np.zeros(0, np.int32) if box_ids is None else box_ids, wp.int32, device),
            ],
            outputs=list(arrs.values()),
        )
        got = {k: v.numpy() for k, v in arrs.items()}
        got["joint_q"] = got["joint_q"].reshape(nw, self.coords)
        got["joint_qd"] = got["joint_qd"].reshape(nw, self.dofs)
        got["joint_target_q"] = got["joint_target_q"].reshape(nw, self.coords)
        return got

    def box_of(self, q0) -> np.ndarray:
        k = np.searchsorted(self.lo[:, 0], q0, side="right") - 1
        assert np.all((q0 >= self.lo[k, 0]) & (q0 <= self.hi[k, 0]))
        return k


def test_sample_initial_states_pose_and_tilt(device):
    rng = np.random.default_rng(402)
    s = Sampler(rng, nw=40)
    choice = np.where(np.arange(40) % 4 == 0, -1, rng.integers(0, 3, 40)).astype(np.int32)
    tmin, tmax = 0.02, 0.3
    g = s.run(device, choice=choice, tilt=(tmin, tmax))
    q, tq = g["joint_q"], g["target_q"]
    k = s.box_of(tq[:, 0])
    np.testing.assert_array_equal(k[choice >= 0], choice[choice >= 0])  # the chosen box
    assert len(set(k[choice < 0])) >= 2  # -1: a random box
    assert np.all((tq >= s.lo[k]) & (tq <= s.hi[k]))  # every joint inside its box
    assert len(np.unique(tq)) == tq.size  # fresh draws, no copies (not symmetric)
    # written to the coordinates and targets of the actuated joints; everything else at rest
    np.testing.assert_array_equal(q[:, s.act_coord], tq)
    np.testing.assert_array_equal(g["joint_target_q"][:, s.act_coord], tq)
    np.testing.assert_array_equal(np.delete(g["joint_target_q"], s.act_coord, axis=1), -7.0)
    rest = np.setdiff1d(np.arange(7, s.coords), s.act_coord)
    np.testing.assert_array_equal(q[:, rest], np.where(rest == 10, 1.0, 0.0)[None].repeat(40, 0))
    np.testing.assert_array_equal(g["joint_qd"], 0.0)
    # tilt: unit quaternion, horizontal axis, angle in range; base = ball centre + R (root - ball)
    quat = q[:, 3:7].astype(np.float64)
    close(np.linalg.norm(quat, axis=1), 1.0)
    np.testing.assert_allclose(quat[:, 2], 0.0, atol=1e-7)
    angle = 2 * np.arctan2(np.linalg.norm(quat[:, :3], axis=1), quat[:, 3])
    assert np.all((angle >= tmin - 1e-5) & (angle <= tmax + 1e-5)), angle
    assert angle.max() - angle.min() > 0.5 * (tmax - tmin)
    c = np.array([0.0, 0.0, s.ball_z])
    p = np.stack([c + quat_matrix(qq) @ [0.0, 0.0, s.root_z - s.ball_z] for qq in quat])
    close(q[:, :3], p, atol=1e-6)
    azimuth = np.arctan2(-quat[:, 0], quat[:, 1])  # axis = (-sin a, cos a, 0)
    assert np.ptp(azimuth) > 3.0  # random directions
    # a degenerate range gives exactly that angle
    one = s.run(device, choice=choice, tilt=(0.123, 0.123))["joint_q"][:, 3:7].astype(np.float64)
    close(2 * np.arctan2(np.linalg.norm(one[:, :3], axis=1), one[:, 3]), np.full(40, 0.123), atol=1e-6)


def test_sample_initial_states_box_ranges(device):
    """Blocks of worlds draw among their own boxes only: world w from start[w] + [0, count[w])."""
    rng = np.random.default_rng(409)
    s = Sampler(rng, nw=60, n_box=5)
    start = np.repeat([0, 2, 4], 20)
    count = np.repeat([2, 2, 1], 20)
    k = s.box_of(s.run(device, box_range=(start, count), episode=np.arange(60))["target_q"][:, 0])
    for b, (lo_box, hi_box) in enumerate([(0, 1), (2, 3), (4, 4)]):
        kb = k[20 * b : 20 * (b + 1)]
        assert set(kb) == set(range(lo_box, hi_box + 1)), (b, kb)  # all of its boxes, none other
    # a range of all P boxes is the same draw as choice -1 (the RNG stream is consumed alike)
    a = s.run(device, box_range=(np.zeros(60), np.full(60, 5)))["target_q"]
    np.testing.assert_array_equal(a, s.run(device, choice=np.full(60, -1))["target_q"])


def test_sample_initial_states_symmetric(device):
    rng = np.random.default_rng(403)
    s = Sampler(rng)
    g = s.run(device, symmetric=1, choice=np.array([0, 1, 2, 0, 1, 2, -1]))
    tq = g["target_q"]
    np.testing.assert_array_equal(tq[:, 7:], tq[:, :7])  # left arm copies the right arm
    k = s.box_of(tq[:, 0])
    assert np.all((tq[:, :7] >= s.lo[k, :7]) & (tq[:, :7] <= s.hi[k, :7]))
    np.testing.assert_array_equal(g["joint_q"][:, s.act_coord], tq)
    np.testing.assert_array_equal(g["joint_target_q"][:, s.act_coord], tq)
    # the zero-tilt case: exactly upright, identity quaternion, base straight above the ball
    g0 = s.run(device, tilt=(0.0, 0.0))
    np.testing.assert_array_equal(g0["joint_q"][:, 3:7], np.tile([0, 0, 0, 1], (W, 1)))
    close(g0["joint_q"][:, :3], np.tile([0, 0, s.root_z], (W, 1)))


def test_sample_initial_states_random_streams(device):
    """The draw is a function of (seed, key, episode) only: bitwise replayable in any world."""
    rng = np.random.default_rng(404)
    s = Sampler(rng)
    key = rng.integers(0, 1000, W).astype(np.int32)
    episode = rng.integers(0, 50, W).astype(np.int32)
    choice = np.zeros(W, np.int32)
    a = s.run(device, key=key, episode=episode, choice=choice)
    b = s.run(device, key=key, episode=episode, choice=choice)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # same (key, episode) in another world index: the same pose and tilt
    perm = rng.permutation(W)
    c = s.run(device, key=key[perm], episode=episode[perm], choice=choice)
    np.testing.assert_array_equal(c["target_q"], a["target_q"][perm])
    np.testing.assert_array_equal(c["joint_q"][:, 3:7], a["joint_q"][perm, 3:7])
    # different keys, episode indices or seeds: different draws in every world
    for kw in (
        {"key": key + 1, "episode": episode},
        {"key": key, "episode": episode + 1},
        {"key": key, "episode": episode, "seed": 12346},
    ):
        d = s.run(device, choice=choice, **kw)
        assert np.all(np.any(d["target_q"] != a["target_q"], axis=1)), kw
        assert np.all(np.any(d["joint_q"][:, 3:7] != a["joint_q"][:, 3:7], axis=1)), kw


def test_sample_initial_states_mask(device):
    rng = np.random.default_rng(405)
    s = Sampler(rng)
    mask = np.array([0, 1, 0, 0, 1, 1, 0], bool)
    poison = {
        "joint_q": rng.uniform(-1, 1, W * s.coords).astype(np.float32),
        "joint_qd": rng.uniform(-1, 1, W * s.dofs).astype(np.float32),
        "joint_target_q": rng.uniform(-1, 1, W * s.coords).astype(np.float32),
        "target_q": rng.uniform(-1, 1, (W, N_ACT)).astype(np.float32),
        "cluster_id": rng.integers(0, 9, W).astype(np.int32),
    }
    g = s.run(device, mask=mask, poison={k: v.copy() for k, v in poison.items()})
    full = s.run(device)  # the same draw for the masked worlds as with every world reset
    for k, v in g.items():
        before = poison[k].reshape(v.shape)
        np.testing.assert_array_equal(v[~mask], before[~mask], err_msg=k)
        if k == "joint_target_q":
            np.testing.assert_array_equal(v[mask][:, s.act_coord], full[k][mask][:, s.act_coord])
            np.testing.assert_array_equal(
                np.delete(v[mask], s.act_coord, 1), np.delete(before[mask], s.act_coord, 1)
            )
        else:
            np.testing.assert_array_equal(v[mask], full[k][mask], err_msg=k)


def test_sample_initial_states_cluster_id(device):
    rng = np.random.default_rng(406)
    for n_grid in (4, 5):
        s = Sampler(rng, nw=30, n_grid=n_grid)
        # random, unevenly spaced grids spanning the boxes of the first 4 joints
        s.grid = np.sort(rng.uniform(s.lo[:, :4].min(0), s.hi[:, :4].max(0), (n_grid, 4)).T, axis=1)
        s.grid = s.grid.astype(np.float32)
        g = s.run(device, choice=rng.integers(0, 3, 30))
        tq = g["target_q"]
        pose_id = np.zeros(30, np.int64)
        for j in range(4):
            pose_id = pose_id * n_grid + [nearest_ref(s.grid, j, v) for v in tq[:, j]]
        np.testing.assert_array_equal(g["cluster_id"], s.table[pose_id])
        assert len(set(pose_id)) > 10
        # an empty table: -1
        e = s.run(device, table=np.zeros(0, np.int32), choice=rng.integers(0, 3, 30))
        np.testing.assert_array_equal(e["cluster_id"], -1)


def test_sample_initial_states_cluster_id_of_the_box(device):
    """With box ids, a box's draws take its id's table entry wherever they lie; -1 keeps the
    nearest grid pose's."""
    rng = np.random.default_rng(408)
    s = Sampler(rng, nw=30, n_grid=5)
    box_ids = np.array([7, -1, 600], np.int32)
    choice = rng.integers(0, 3, 30)
    g = s.run(device, choice=choice, box_ids=box_ids)
    nearest = s.run(device, choice=choice)["cluster_id"]
    want = np.where(box_ids[choice] >= 0, s.table[np.maximum(box_ids[choice], 0)], nearest)
    np.testing.assert_array_equal(g["cluster_id"], want)
    assert {0, 1, 2} <= set(choice.tolist())


def test_sample_initial_states_cluster_id_midpoints(device):
    """A pose exactly on grid midpoints (boxes of zero width) goes to the upper grid value."""
    rng = np.random.default_rng(407)
    s = Sampler(rng, n_grid=5)
    s.grid = np.tile(np.float32([-1.0, -0.5, 0.0, 0.5, 1.0]), (4, 1))
    mids = np.float32([[-0.75, -0.25, 0.25, 0.75], [0.25, 0.75, -0.75, -0.25], [-1.0, 0.0, 0.5, 1.0]])
    s.lo = np.zeros((3, N_ACT), np.float32)
    s.lo[:, :4] = mids
    s.hi = s.lo.copy()
    g = s.run(device, choice=np.array([0, 1, 2, 0, 1, 2, 0]))
    np.testing.assert_array_equal(g["target_q"][:, :4], mids[[0, 1, 2, 0, 1, 2, 0]])
    idx = np.array([[1, 2, 3, 4], [3, 4, 1, 2], [0, 2, 3, 4]])[[0, 1, 2, 0, 1, 2, 0]]
    pose_id = ((idx[:, 0] * 5 + idx[:, 1]) * 5 + idx[:, 2]) * 5 + idx[:, 3]
    np.testing.assert_array_equal(g["cluster_id"], s.table[pose_id])


# ---------------------------------------------------------------------------------------- observations


def test_compute_observations(device):
    rng = np.random.default_rng(501)
    nw, nb, coords, dofs, root = 9, NB, 33, 31, 3
    act_coord = rng.choice(np.arange(7, coords), N_ACT, replace=False).astype(np.int32)
    act_dof = rng.choice(np.arange(6, dofs), N_ACT, replace=False).astype(np.int32)
    jq = rng.uniform(-3, 3, nw * coords).astype(np.float32)
    jqd = rng.uniform(-5, 5, nw * dofs).astype(np.float32)
    body_q = np.concatenate([rng.uniform(-2, 2, (nw * nb, 3)), random_quats(rng, nw * nb)], 1)
    body_q = body_q.astype(np.float32)
    body_qd = rng.normal(0, 2, (nw * nb, 6)).astype(np.float32)
    prev = rng.uniform(-1, 1, (nw, N_ACT)).astype(np.float32)
    for K in (0, 4):
        cid = np.array([0, 3, 1, -1, 4, 2, 7, 3, 0])[:nw].astype(np.int32)  # -1, K, 7: no one-hot
        obs = wp.full((nw, 52 + K), np.nan, dtype=wp.float32, device=device)
        wp.launch(
            compute_observations,
            dim=nw,
            device=device,
            inputs=[
                wpa(jq, wp.float32, device),
                wpa(jqd, wp.float32, device),
                wpa(act_coord, wp.int32, device),
                wpa(act_dof, wp.int32, device),
                coords,
                dofs,
                wp.array(body_q, dtype=wp.transform, device=device),
                wp.array(body_qd, dtype=wp.spatial_vector, device=device),
                nb,
                root,
                wpa(prev, wp.float32, device),
                wpa(cid, wp.int32, device),
                K,
            ],
            outputs=[obs],
        )
        o = obs.numpy()
        r = root + nb * np.arange(nw)
        ref = np.zeros((nw, 52 + K))
        ref[:, :14] = jq.reshape(nw, coords)[:, act_coord]
        ref[:, 14:28] = jqd.reshape(nw, dofs)[:, act_dof]
        ref[:, 28:32] = body_q[r, 3:]
        for w in range(nw):
            rot = quat_matrix(body_q[r[w], 3:])
            ref[w, 32:35] = rot.T @ body_qd[r[w], :3].astype(np.float64)
            ref[w, 35:38] = rot.T @ body_qd[r[w], 3:].astype(np.float64)
            if 0 <= cid[w] < K:
                ref[w, 52 + cid[w]] = 1.0
        ref[:, 38:52] = prev
        assert np.all(np.isfinite(o))
        close(o, ref, atol=2e-6)
        np.testing.assert_array_equal(o[:, :28], ref[:, :28].astype(np.float32))  # copies are exact
        np.testing.assert_array_equal(o[:, 52:].sum(1), [(0 <= c < K) for c in cid])


def test_sample_initial_states_left_arm_is_drawn_after_the_tilt(device):
    """symmetric=0 draws the right arm, the tilt, then the left arm: with left boxes equal to the
    right ones, the right arm and the tilt are those of symmetric=1, and exact boxes give the same
    state bit for bit (an asymmetric pose whose left arm mirrors its right is the grid pose)."""
    rng = np.random.default_rng(410)
    s = Sampler(rng)
    s.lo[:, 7:], s.hi[:, 7:] = s.lo[:, :7], s.hi[:, :7]
    choice = np.array([0, 1, 2, 0, 1, 2, -1])
    sym, asym = (s.run(device, symmetric=v, choice=choice) for v in (1, 0))
    np.testing.assert_array_equal(asym["target_q"][:, :7], sym["target_q"][:, :7])
    np.testing.assert_array_equal(asym["joint_q"][:, :7], sym["joint_q"][:, :7])  # base pose: the tilt
    assert np.all(asym["target_q"][:, 7:] != asym["target_q"][:, :7])  # a fresh draw for the left arm
    k = s.box_of(asym["target_q"][:, 0])
    assert np.all((asym["target_q"][:, 7:] >= s.lo[k, 7:]) & (asym["target_q"][:, 7:] <= s.hi[k, 7:]))
    s.hi = s.lo.copy()  # exact boxes
    sym, asym = (s.run(device, symmetric=v, choice=choice) for v in (1, 0))
    for name in sym:
        np.testing.assert_array_equal(asym[name], sym[name], err_msg=name)


def test_sample_initial_states_cluster_id_of_arm_pairs(device):
    """A table of n^8 entries is read at (right arm's grid pose) * n^4 + (left arm's grid pose)."""
    rng = np.random.default_rng(411)
    n_grid = 4
    s = Sampler(rng, nw=40, n_grid=n_grid)
    s.grid = np.sort(rng.uniform(s.lo[:, :4].min(0), s.hi[:, :4].max(0), (n_grid, 4)).T, axis=1)
    s.grid = s.grid.astype(np.float32)
    table = rng.integers(0, 50, n_grid**8).astype(np.int32)
    g = s.run(device, table=table, choice=rng.integers(0, 3, 40))
    tq = g["target_q"]
    right, left = np.zeros(40, np.int64), np.zeros(40, np.int64)
    for j in range(4):
        right = right * n_grid + [nearest_ref(s.grid, j, v) for v in tq[:, j]]
        left = left * n_grid + [nearest_ref(s.grid, j, v) for v in tq[:, 7 + j]]
    assert np.any(right != left)
    np.testing.assert_array_equal(g["cluster_id"], table[right * n_grid**4 + left])
