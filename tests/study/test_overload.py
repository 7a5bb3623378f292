"""Joint overload summaries, hand-worked (warpfall.study.evaluation.overload)."""

from __future__ import annotations

import numpy as np
import pytest

from warpfall.sim import robot
from warpfall.study.evaluation.overload import (
    body_kind,
    format_overload_table,
    group_ratios,
    pose_share_over,
    read_overload_json,
    summarize_overload,
    write_overload_tables,
)


def peaks(rows: list[dict[str, float]]) -> np.ndarray:
    """``(episodes, 20)`` joint peaks [N m], zero but for the named joints."""
    out = np.zeros((len(rows), len(robot.LOADED_JOINTS)))
    for e, row in enumerate(rows):
        for name, v in row.items():
            out[e, robot.LOADED_JOINTS.index(name)] = v
    return out


def test_ratings_are_the_effort_limits_and_the_finger_rating():
    r = dict(zip(robot.LOADED_JOINTS, robot.joint_ratings(), strict=True))
    assert r["r_shoulder_sagittal"] == 40.0 and r["l_elbow"] == 25.0 and r["r_wrist_3"] == 6.0
    assert r["l_finger_2_joint"] == robot.FINGER_TORQUE_RATING
    slots = robot.joint_group_slots()
    assert sorted(i for s in slots.values() for i in s) == list(range(20))  # every joint in one group


def test_group_ratio_is_the_largest_of_the_groups_joints():
    # wrists: r_wrist_3 at 18 N m = 3x its 6 N m; l_wrist_1 at 9 = 1.5x -> 3.0
    p = peaks([{"r_wrist_3": 18.0, "l_wrist_1": 9.0, "r_elbow": 20.0, "l_finger_0_joint": 3.0}])
    g = group_ratios(p)
    assert g["wrist"][0] == pytest.approx(3.0)
    assert g["elbow"][0] == pytest.approx(0.8)
    assert g["finger"][0] == pytest.approx(3.0 / robot.FINGER_TORQUE_RATING)
    assert g["shoulder"][0] == 0.0


def test_summary_counts_episodes_over_the_rating_and_leaves_faults_out():
    # 4 episodes of 2 poses; wrist ratios 0.5, 1.5, 2.5, (fault) 9 -> median of 3 = 1.5
    p = peaks(
        [{"r_wrist_2": 3.0}, {"r_wrist_2": 9.0}, {"l_wrist_3": 15.0, "r_elbow": 30.0}, {"r_wrist_1": 54.0}]
    )
    ep = {"joint_peak": p, "pose_id": np.array([1, 1, 2, 2]), "fault": np.array([0, 0, 0, 1], bool)}
    s = summarize_overload(ep, bootstrap=200)
    w = s["groups"]["wrist"]
    assert s["episodes"] == 3
    assert w["median"] == pytest.approx(1.5)
    assert w["over_1x"] == pytest.approx(2 / 3) and w["over_2x"] == pytest.approx(1 / 3)
    lo, hi = w["over_2x_ci"]
    assert 0.0 <= lo <= w["over_2x"] <= hi <= 1.0 and hi > lo  # pose 1 alone: 0, pose 2 alone: 1
    # joints over 2x per episode: 0, 0, 1 (l_wrist_3 at 2.5x; the elbow's 30 of 25 N m is 1.2x)
    assert s["joints_over_2x"] == pytest.approx(1 / 3)
    with pytest.raises(ValueError, match="no episode"):
        summarize_overload({**ep, "fault": np.ones(4, bool)})


def test_tables_are_written_and_read_back(tmp_path):
    ep = {"joint_peak": peaks([{"r_wrist_2": 13.0}]), "pose_id": np.array([0]), "fault": np.array([False])}
    rows = {"Free fall": summarize_overload(ep, bootstrap=10)}
    paths = write_overload_tables(rows, tmp_path / "t_overload")
    assert set(paths) == {"overload_md", "overload_csv", "overload_json"}
    assert read_overload_json(paths["overload_json"]) == rows
    md = format_overload_table(rows)
    assert "| Free fall | 0.00, 0.0 [0.0, 0.0] | 0.00, 0.0 [0.0, 0.0] | 2.17, 100.0 [100.0, 100.0] |" in md
    assert (tmp_path / "t_overload.csv").read_text().count("\n") == 1 + 4  # header + one row per group


def test_body_kind_drops_side_and_index():
    assert [body_kind(n) for n in ("r_forearm", "l_finger_2", "r_wrist_1_link", "torso", "head")] == [
        "forearm",
        "finger",
        "wrist",
        "torso",
        "head",
    ]
    assert body_kind("l_shoulder_frontal_link") == "shoulder" and body_kind("neck_link") == "neck"


def test_impact_bodies_are_counted_by_kind_without_faults():
    names = ("base", "torso", "l_hand", "r_hand", "r_forearm")
    # 5 episodes: both hands count as "hand" (2), forearm 1, torso 1, one without contact (NaN);
    # a sixth, faulted episode on the torso is left out
    ep = {
        "joint_peak": peaks([{}] * 6),
        "pose_id": np.arange(6),
        "fault": np.array([0, 0, 0, 0, 0, 1], bool),
        "impact_body": np.array([2, 3, 4, 1, np.nan, 1]),
    }
    s = summarize_overload(ep, bootstrap=10, body_names=names)
    assert s["impact_bodies"] == {"hand": 0.4, "forearm": 0.2, "none": 0.2, "torso": 0.2}
    assert "impact_bodies" not in summarize_overload(ep, bootstrap=10)
    md = format_overload_table({"Free fall": s})
    assert "| Free fall | hand 40 %, forearm 20 %, none 20 %, torso 20 % |" in md


def test_share_over_per_pose_by_hand():
    """Pose 1: wrist ratios 0.5 and 2.5 -> 0.5; pose 2: 3.0 and a faulted 9 -> 1.0 (the fault left
    out); pose 7: no episode -> NaN; in the order asked for."""
    p = peaks([{"r_wrist_2": 3.0}, {"l_wrist_3": 15.0}, {"r_wrist_1": 18.0}, {"r_wrist_1": 54.0}])
    ep = {"joint_peak": p, "pose_id": np.array([1, 1, 2, 2]), "fault": np.array([0, 0, 0, 1], bool)}
    share = pose_share_over(ep, np.array([2, 7, 1]))
    assert share[0] == 1.0 and np.isnan(share[1]) and share[2] == 0.5
    assert pose_share_over(ep, np.array([1]), multiple=0.4)[0] == 1.0  # both of pose 1 over 0.4x
