"""warpfall.study.report.learning: the end-rule and oracle sections, on hand-made files."""

from __future__ import annotations

import json

from warpfall.study.report import learning as rl

PROV = {"command": "cmd", "commit": "0123456789abcdef", "device_name": "GPU X"}


def write_per_pose(path, method, deltas):
    path.parent.mkdir(parents=True)
    rows = [f"pose_id,mcf_free_fall,mcf[{method}],delta[{method}],success[{method}]"]
    rows += [f"{p},1000.0,{1000.0 * (1 - d)},{d},{int(d > 0)}" for p, d in deltas.items()]
    path.write_text("\n".join(rows) + "\n")


def test_oracle_section_puts_each_policy_beside_the_oracle_on_its_poses(tmp_path):
    (tmp_path / "oracle").mkdir()
    cfg = {"candidates": 128, "episodes": 4, "generations": 10, "eval_episodes": 20}
    oracle = {
        "pose_ids": [10, 135, 312],
        "mcf_free": [2000.0, 3000.0, 4000.0],
        "mcf_oracle": [1000.0, 1500.0, 3000.0],
        "delta_m": [0.5, 0.5, 0.25],
        "config": cfg,
        "provenance": PROV,
    }
    (tmp_path / "oracle" / "oracle.json").write_text(json.dumps(oracle))
    write_per_pose(tmp_path / "motivating/j1/table_iv_per_pose.csv", "single_j1", {10: 0.6, 135: 0.4})
    write_per_pose(
        tmp_path / "motivating/j4/table_iv_per_pose.csv", "single_j4", {10: 0.1, 135: 0.2, 312: 0.3}
    )
    text = "\n".join(rl.oracle_section(tmp_path))
    assert "| 10 | 2.000 | 1.000 | +50.0 | +60.0 | +10.0 |" in text
    assert "| 312 | 4.000 | 3.000 | +25.0 |  | +30.0 |" in text  # single_j1 was not evaluated on 312
    # j1 on poses 10, 135: oracle (50 + 50) / 2, policy (60 + 40) / 2; it beats the oracle on pose 10 only
    assert "2 poses that single_j1 was evaluated on: mean ΔM oracle +50.0 %, single_j1 +50.0 %" in text
    assert "beats the open-loop oracle on 1 of them" in text
    # j4 on all three: oracle (50 + 50 + 25) / 3 = 41.7, policy (10 + 20 + 30) / 3 = 20.0, beats on 312
    assert "3 poses that single_j4 was evaluated on: mean ΔM oracle +41.7 %, single_j4 +20.0 %" in text
    assert "128 candidates x 4 paired falls" in text and "commit `0123456789ab`" in text


def test_sections_are_left_out_without_their_files(tmp_path):
    assert rl.oracle_section(tmp_path) == []
    assert rl.end_rule_section(tmp_path) == []


def end_rule_record(episodes_per_pose: int, accepted: bool, rules: dict) -> dict:
    """An ``end_rule.json`` of warpfall.study.evaluation.end_rule over the 625 poses, no faulted episode."""
    return {
        "poses": 625,
        "episodes_per_pose": episodes_per_pose,
        "faulted": 0,
        "accepted": accepted,
        "rules": rules,
        "provenance": PROV,
    }


def test_end_rule_section_prefers_the_gpu_run_and_gives_the_verdict(tmp_path):
    rule = {"exact_fraction": 0.995, "episodes": 12500, "worst_shortfall": 0.004, "off_by_1pct": 0}
    gpu = end_rule_record(20, True, {"ground": {**rule, "mean_length_s": 2.25}})
    cpu = {**gpu, "episodes_per_pose": 1, "accepted": False}
    for name, d in (("end_rule", gpu), ("end_rule_cpu", cpu)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "end_rule.json").write_text(json.dumps(d))
    text = "\n".join(rl.end_rule_section(tmp_path))
    assert "625 poses x 20 paired free falls" in text
    assert "| ground | 99.50 % | 0.40 % | 0 of 12500 | 2.25 |" in text
    assert "the `ground` rule meets the learning issue's criterion" in text and "asks for" not in text
    (tmp_path / "end_rule" / "end_rule.json").unlink()  # the CPU run stands in, and says what it lacks
    text = "\n".join(rl.end_rule_section(tmp_path))
    assert "625 poses x 1 paired" in text and "misses" in text and "asks for 625 poses x 20" in text


def test_end_rule_section_names_the_episodes_a_rule_cut(tmp_path):
    cut = {"pose": 250, "episode": 0, "mcf_full": 1488.4, "mcf_ended": 642.0, "length_s": 1.92}
    rule = {"exact_fraction": 0.9996, "episodes": 2500, "worst_shortfall": 0.57, "off_by_1pct": 1}
    shorts = [{**cut, "impact_time_full_s": 2.57}]
    d = end_rule_record(
        4,
        False,
        {
            "time": {**rule, "exact_fraction": 1.0, "mean_length_s": 5.04, "short_episodes": []},
            "ground": {**rule, "mean_length_s": 2.26, "short_episodes": shorts},
        },
    )
    (tmp_path / "end_rule_cpu").mkdir()
    (tmp_path / "end_rule_cpu" / "end_rule.json").write_text(json.dumps(d))
    lines = rl.end_rule_section(tmp_path)
    assert "| ground | 250 | 0 | 1488 | 642 | 1.92 | 2.57 |" in lines
    assert sum(line.startswith("| ground | 250") for line in lines) == 1


def test_oracle_wrist_section_gives_both_shares_and_the_search(tmp_path):
    (tmp_path / "oracle_wrist").mkdir()
    cfg = {"candidates": 128, "episodes": 4, "generations": 10, "eval_episodes": 20, "wrist_limit": 2.0}
    free = {"mean_mcf": 2600.0, "mean_delta_m": 0.0, "wrist_over_2x": 0.27}
    free["wrist_over_2x_ci"] = [0.15, 0.39]
    oracle = {"mean_mcf": 2045.0, "mean_delta_m": 0.18, "wrist_over_2x": 0.18}
    oracle["wrist_over_2x_ci"] = [0.12, 0.25]
    doc = {
        "pose_ids": [10, 135, 312],
        "search_best_wrist_max": [1.5, 2.0, 2.5],  # within 2x on two of the three poses
        "summary": {"free": {**free, "wrist_median": 1.01}, "oracle": {**oracle, "wrist_median": 0.95}},
        "config": cfg,
        "provenance": PROV,
    }
    (tmp_path / "oracle_wrist" / "oracle.json").write_text(json.dumps(doc))
    text = "\n".join(rl.oracle_wrist_section(tmp_path))
    assert "| free fall | 2.600 | +0.0 | 27 [15, 39] | 1.01 |" in text
    assert "| oracle | 2.045 | +18.0 | 18 [12, 25] | 0.95 |" in text
    assert "within the limit in all its falls on 2 of 3 poses" in text
    assert "a wrist over 2x in 18 % of them, free fall in 27 %" in text
    assert rl.oracle_wrist_section(tmp_path / "absent") == []
