"""warpfall.study.evaluation.census: per-world counts of MuJoCo Warp's rows and contacts, checked by hand and
against a direct count of the same arrays, and physical facts of the first control steps (CPU)."""

from __future__ import annotations

import json
from collections import Counter

import mujoco
import numpy as np
import pytest

from warpfall import paths
from warpfall.sim import robot
from warpfall.sim.config import NUM_BASE_OBS
from warpfall.study.evaluation import census as cs

STEPS = 2


def test_constraint_names_are_mujocos():
    """The written-out ``efc.type`` names (the module loads without MuJoCo) are mjtConstraint's."""
    expected = {
        int(v): k.removeprefix("mjCNSTR_").lower() for k, v in mujoco.mjtConstraint.__members__.items()
    }
    assert cs.CONSTRAINTS == expected


def test_count_sample_hand_worked():
    """Two worlds, five geoms (ground, ball, l_hand, l_finger_0, torso). World 0: two friction
    rows, a limit row, the ball's 4 pyramid rows, then two stale rows past nefc (ignored). World 1:
    a friction row, a limit row, the ball's 4 rows, a finger-hand contact's 4 rows, and a hand-torso
    record outside the solve (no rows)."""
    C = cs.CLASSES.index
    cls = np.zeros((5, 5), np.int32)
    cls[2, 3] = cls[3, 2] = C("within a hand")
    cls[2, 4] = cls[4, 2] = C("arm-trunk")
    cls[1, 4] = cls[4, 1] = C("trunk")
    table = cs.GeomTable(("ground", "ball", "l_hand", "l_finger_0", "torso"), cls)
    K = mujoco.mjtConstraint
    F, L, P = (int(c) for c in (K.mjCNSTR_FRICTION_DOF, K.mjCNSTR_LIMIT_JOINT, K.mjCNSTR_CONTACT_PYRAMIDAL))
    efc_type = np.array([[F, F, L, P, P, P, P, P, L, 0], [F, L, P, P, P, P, P, P, P, P]])
    efc_id = np.array([[12, 13, 5, 0, 0, 0, 0, 9, 9, 9], [12, 7, 1, 1, 1, 1, 2, 2, 2, 2]])
    s = cs.Sample(
        nefc=np.array([7, 10]),
        efc_type=efc_type,
        efc_id=efc_id,
        contact_geom=np.array([[0, 1], [0, 1], [3, 2], [4, 2]]),
        contact_world=np.array([0, 1, 1, 1]),
        contact_dist=np.array([-1e-3, -2e-3, -1e-4, 1e-3]),
        contact_efc=np.array([3, 2, 6, -1]),
        niter=np.array([2, 5]),
    )
    counts, pairs = cs.count_sample(s, table)
    expect = {
        "rows": [7, 10],
        "rows_friction_dof": [2, 1],
        "rows_limit_joint": [1, 1],
        "rows_contact_pyramidal": [4, 8],
        "rows_equality": [0, 0],
        "rows_contact_ground": [4, 4],
        "rows_contact_self": [0, 4],
        "contacts": [1, 3],
        "contacts_solved": [1, 2],
        "contacts_apart": [0, 1],
        "contacts_ground": [1, 1],
        "contacts_self": [0, 2],
        "contacts_within a hand": [0, 1],
        "contacts_arm-trunk": [0, 1],
        "contacts_trunk": [0, 0],
        "iterations": [2, 5],
    }
    for k, v in expect.items():
        assert counts[k].tolist() == v, k
    assert {n: (c, w.tolist()) for n, (c, w) in pairs.items()} == {
        "ground / ball": ("ground", [1, 1]),
        "l_finger_0 / l_hand": ("within a hand", [0, 1]),
        "l_hand / torso": ("arm-trunk", [0, 1]),
    }
    d = cs.distribution(np.array([[0, 1], [2, 3], [4, 4]]))
    assert (d["mean"], d["p50"], d["max"]) == (pytest.approx(14 / 6), 2.5, 4.0)


def test_pair_classes_of_the_robot():
    """The class of a few body pairs, by name and kinematic tree."""
    assert cs.pair_class("l_hand", "l_finger_1", adjacent=True) == "within a hand"
    assert cs.pair_class("r_hand", "l_finger_1", adjacent=False) == "left-right"
    assert cs.pair_class("l_forearm", "l_upper_arm", adjacent=True) == "adjacent links"
    assert cs.pair_class("l_hand", "l_upper_arm", adjacent=False) == "same arm"
    assert cs.pair_class("r_hand", "torso", adjacent=False) == "arm-trunk"
    assert cs.pair_class("omniwheel_0", "omniwheel_1", adjacent=False) == "trunk"


def test_parse_actions():
    assert cs.parse_actions(None) == cs.KINDS
    assert cs.parse_actions(["policy", "still"]) == ("still", "policy")
    assert cs.parse_actions(["random,still"]) == ("still", "random")
    assert cs.parse_actions(["all"]) == cs.KINDS
    with pytest.raises(ValueError, match="--actions takes"):
        cs.parse_actions(["moving"])


def test_main_refuses_bad_options(tmp_path, capsys):
    assert cs.main(["--actions", "moving", "--out", str(tmp_path)]) == 2
    assert "--actions takes" in capsys.readouterr().err
    assert cs.main(["--device", "cpu", "--policy", str(tmp_path / "none.pt"), "--out", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err


@pytest.fixture(scope="module")
def run():
    """3 worlds (poses 0, 312, 624), every kind for 2 sampled control steps, nothing in between."""
    from warpfall.study.protocol.methods import load_actor

    env = cs.census_env(3, "cpu")
    actor = load_actor(paths.POLICIES / "single.pt", "cpu", num_obs=NUM_BASE_OBS)[0]
    return env, cs.run_census(env, cs.KINDS, steps=STEPS, every=1, actor=actor)


def direct_count(env, w: int) -> tuple[Counter, Counter]:
    """World ``w``'s rows by constraint name and contact records (ground / self) by a plain loop."""
    d, m = env.solver.mjw_data, env.solver.mj_model
    nefc, ty = d.nefc.numpy(), d.efc.type.numpy()
    rows = Counter(mujoco.mjtConstraint(int(ty[w, r])).name for r in range(nefc[w]))
    geom, world = d.contact.geom.numpy(), d.contact.worldid.numpy()
    contacts = Counter()
    for i in range(int(d.nacon.numpy()[0])):
        if world[i] == w:
            ground = 0 in (m.geom_bodyid[geom[i][0]], m.geom_bodyid[geom[i][1]])
            contacts["ground" if ground else "self"] += 1
    return rows, contacts


def test_counts_agree_with_a_direct_count(run):
    """The last sample (the policy's last step) counted by the census equals a loop over the arrays."""
    env, result = run
    counts, _ = cs.count_sample(cs.read_sample(env), cs.geom_table(env.solver.mj_model))
    for w in range(env.world_count):
        rows, contacts = direct_count(env, w)
        assert counts["rows"][w] == sum(rows.values())
        assert counts["rows_friction_dof"][w] == rows["mjCNSTR_FRICTION_DOF"]
        assert counts["rows_limit_joint"][w] == rows["mjCNSTR_LIMIT_JOINT"]
        assert counts["rows_contact_pyramidal"][w] == rows["mjCNSTR_CONTACT_PYRAMIDAL"]
        assert counts["contacts_ground"][w] == contacts["ground"]
        assert counts["contacts_self"][w] == contacts["self"]
    last = result["kinds"]["policy"]["series"][-1]
    assert last["rows_max"] == counts["rows"].max() and last["nacon"] == counts["contacts"].sum()
    assert last["t"] == pytest.approx((STEPS * env.cfg.substeps) * env.cfg.physics_dt)


def test_physical_facts_of_the_first_steps(run):
    """Every arm DOF has friction loss (docs/ROBOT.md), so every world has one friction row per arm
    DOF at every sample; with the pyramidal cone and condim 3 each solved contact makes 4 rows; in
    the first 0.16 s every robot stands on its ball: one ground contact, the ball's."""
    env, result = run
    m = env.solver.mj_model
    arm_dofs = len(robot.ACTUATED_JOINTS)
    assert int((m.dof_frictionloss > 0).sum()) == arm_dofs == 14
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and set(m.geom_condim) == {3}
    for kind, k in result["kinds"].items():
        assert k["samples"] == STEPS, kind
        assert k["rows"]["friction_dof"]["mean"] == k["rows"]["friction_dof"]["max"] == arm_dofs, kind
        rows, solved = k["rows"]["contact_pyramidal"], k["contacts"]["solved"]
        assert rows["mean"] == pytest.approx(4 * solved["mean"]) and rows["max"] == 4 * solved["max"], kind
        ground = k["contacts"]["ground"]
        assert ground["mean"] == ground["max"] == 1.0, kind
        assert k["pairs"][0]["pair"] == "ground / ball" and k["pairs"][0]["per_world"] == 1.0, kind
        assert k["largest_world"]["rows"] <= env.cfg.njmax
        assert k["profile"] is None  # the CPU is not profiled


def test_pose_at_its_lower_limits_has_more_limit_rows(run):
    """Grid pose 0 holds all four arm joints at their lower end stops, pose 312 mid-range: with the
    arms still, world 0 has more joint-limit rows than world 1."""
    env, _ = run
    still = cs.actions_of("still", env, 1)
    cs.run_kind(env, still, steps=1, every=1, substeps=False, profile=False)
    counts, _ = cs.count_sample(cs.read_sample(env), cs.geom_table(env.solver.mj_model))
    assert counts["rows_limit_joint"][0] > counts["rows_limit_joint"][1]


def test_cli_writes_the_documented_keys(tmp_path):
    """Two worlds, one sampled step after one timed step, per substep: both files, every key."""
    out = tmp_path / "census"
    argv = ["--device", "cpu", "--worlds", "2", "--steps", "1", "--every", "2", "--substeps"]
    assert cs.main([*argv, "--actions", "still", "--actions", "random", "--out", str(out)]) == 0
    r = json.loads((out / "census.json").read_text())
    assert set(r) >= {"provenance", "config", "kinds", "added", "profile_note"}
    assert set(r["config"]) >= {
        "worlds",
        "steps",
        "every",
        "substeps",
        "actions",
        "policy",
        "policy_sha256",
        "njmax",
        "naconmax",
    }
    assert r["config"]["policy"] is None and r["config"]["policy_sha256"] is None  # no policy kind
    assert list(r["kinds"]) == ["still", "random"] and list(r["added"]) == ["random"]
    k = r["kinds"]["random"]
    keys = {"samples", "rows", "contacts", "solver_iterations", "largest_world", "pairs", "series"}
    assert set(k) >= keys | {"step_s", "step_mode", "world_steps_per_s", "profile"}
    assert k["samples"] == 16 and len(k["series"]) == 16  # --substeps: all 16 of the sampled step
    assert set(k["rows"]["total"]) == set(cs.STATS) and k["step_s"] > 0
    # the one timed step before the sample is its window: every substep's entry carries its time
    assert {e["step_ms"] for e in k["series"]} == {1000 * k["step_s"]}
    md = (out / "census.md").read_text()
    assert "# Census: what moving arms add" in md and "no per-kernel profile on the CPU" in md
    assert "## Step time by phase" in md and f"| 0.16 | {1000 * r['kinds']['still']['step_s']:.2f} (" in md
