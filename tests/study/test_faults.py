"""Faults survived and bad input refused: NaN worlds, killed trainings, interrupted evaluations."""

from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import short_sim
import torch

from warpfall import paths
from warpfall.ppo.runner import EpisodeStats
from warpfall.sim.config import EnvConfig
from warpfall.sim.env import FallEnv

ROOT = paths.ROOT
CPU = ["--num-envs", "8", "--mini-batch-size", "48", "--device", "cpu"]


def world_rows(env: FallEnv, worlds) -> dict[str, np.ndarray]:
    nb = env.body_count
    q = env.state_0.body_q.numpy().reshape(env.world_count, nb, 7)
    return {"obs": env.obs.numpy()[worlds], "body_q": q[worlds], "stats": env.episode_stats.numpy()[worlds]}


def test_nan_world_is_reset_counted_and_isolated():
    """A NaN injected into one world's state: that world is reset, flagged, the others bit-identical."""
    cfg = EnvConfig(world_count=4, seed=4)
    ref, env = FallEnv(cfg, device="cpu"), FallEnv(cfg, device="cpu")
    ref.reset(), env.reset()
    zero = torch.zeros(4, 14)
    for _ in range(3):
        ref.step(zero), env.step(zero)
    qd = env.state_0.joint_qd.numpy()
    qd[1 * env.layout.dofs_per_world + 14] = np.nan  # one arm joint of world 1
    env.state_0.joint_qd.assign(qd)
    others = [0, 2, 3]
    for step in range(6):
        _, rew_r, done_r, _, _ = ref.step(zero)
        _, rew, done, timeout, info = env.step(zero)
        if step == 0:
            assert info["fault"].tolist() == [False, True, False, False]
            assert bool(done[1]) and bool(timeout[1]) and float(rew[1]) == 0.0
            assert torch.isnan(env.episode_stats[1]).all()
            assert int(env.episode_index[1]) == 1 and int(ref.episode_index[1]) == 0
        else:
            assert not info["fault"].any()
        assert torch.isfinite(env.obs).all()
        a, b = world_rows(ref, others), world_rows(env, others)
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{k} of an untouched world changed")
        np.testing.assert_array_equal(rew_r.numpy()[others], rew.numpy()[others])
        np.testing.assert_array_equal(done_r.numpy()[others], done.numpy()[others])


def test_runner_counts_faults_and_keeps_them_out_of_episode_means():
    stats = EpisodeStats(3, torch.device("cpu"))
    done = torch.tensor([True, True, False])
    fault = torch.tensor([False, True, False])
    stats.add(
        torch.ones(3), done, {"episode": {"mcf": torch.tensor([100.0, float("nan"), 7.0])}, "fault": fault}
    )
    out = stats.summary()
    assert out["Faults/worlds_reset"] == 1.0
    assert out["Episode/mcf"] == 100.0  # the faulted world's NaN is not averaged in
    assert out["Train/mean_episode_length"] == 1.0


def _train(run, *extra, iterations=40, save_interval=1):
    """``train.py`` in a process of its own, on the short simulation (tests/short_sim.py)."""
    argv = [
        sys.executable,
        str(short_sim.SCRIPT),
        "--mode",
        "single",
        "--iterations",
        str(iterations),
        "--save-interval",
        str(save_interval),
        "--run-dir",
        str(run),
        *CPU,
        *extra,
    ]
    env = dict(os.environ, WARPFALL_COMMIT="test", PYTHONUNBUFFERED="1")
    return subprocess.Popen(
        argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _wait_for(path, proc, timeout=240):
    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, proc.stdout.read()
        assert time.time() - t0 < timeout, f"{path} never appeared"
        time.sleep(0.2)


def test_sigkill_between_checkpoints_resumes_from_the_last_complete_one(tmp_path, capsys, monkeypatch):
    """A training process killed (no handler runs) resumes from its last complete checkpoint; the
    resume is train.py's in this process: the killed one left nothing but its files."""
    run = tmp_path / "run"
    proc = _train(run)
    _wait_for(run / "model_1.pt", proc)
    proc.kill()  # SIGKILL: no handler runs
    proc.wait()
    done = sorted(int(p.stem.split("_")[1]) for p in run.glob("model_*.pt"))
    last = done[-1]
    # a half-written file from a crash mid-save must be ignored by the resume
    (run / f".model_{last + 1}.pt.crash.tmp").write_bytes(b"\x80\x02partial")
    monkeypatch.setenv("WARPFALL_COMMIT", "test")
    code = short_sim.load_train().main(["--resume", str(run), "--iterations", str(last + 2)])
    out = capsys.readouterr()
    assert code == 0, out.out + out.err
    assert f"model_{last}.pt" in out.out + out.err  # resumed from the last complete checkpoint
    assert (run / f"model_{last + 1}.pt").is_file()
    ckpt = torch.load(run / f"model_{last + 1}.pt", weights_only=True)
    first = torch.load(run / f"model_{last}.pt", weights_only=True)
    assert ckpt["iteration"] == last + 1
    # the same config, but for the total length asked for by the resume (--iterations)
    for part in ("policy", "ppo"):
        assert ckpt["config"][part] == first["config"][part]
    strip = lambda c: {k: v for k, v in c["runner"].items() if k != "max_iterations"}  # noqa: E731
    assert strip(ckpt["config"]) == strip(first["config"])
    record = json.loads((run / "config.json").read_text())
    assert len(record["resumes"]) == 1


def _wait_for_output(proc, text, timeout=240):
    """Read ``proc``'s output until ``text`` appears (a progress bar ends its lines with \\r, so
    it is read a character at a time); returns what was read. The reading runs in a thread so
    that ``timeout`` holds while the process prints nothing, too."""
    seen, done = [], threading.Event()

    def read():
        while c := proc.stdout.read(1):
            seen.append(c)
            if "".join(seen[-len(text) :]) == text:
                break
        done.set()  # found, or the output ended

    threading.Thread(target=read, daemon=True).start()
    if not done.wait(timeout):
        proc.kill()
        raise AssertionError(f"{text!r} never printed in {timeout} s: {''.join(seen)}")
    out = "".join(seen)
    assert text in out, f"the process ended before printing {text!r}: {out}"
    return out


def test_sigint_writes_a_checkpoint_first(tmp_path):
    run = tmp_path / "run"
    proc = _train(run, save_interval=1000)
    # the progress bar opens after the loop's SIGINT handler is installed (ppo.loop.learn): no
    # guess of how long the start takes on a loaded machine
    seen = _wait_for_output(proc, "PPO:")
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=240)
    out = seen + out
    assert proc.returncode != 0
    assert "interrupted: saved" in out, out
    assert list(run.glob("model_*.pt"))


@pytest.fixture
def evaluate(capsys, monkeypatch):
    """``evaluate(*argv)``: ``(exit code, stdout + stderr)`` of ``evaluate.py argv``, called in this
    process from the checkout's root (the refusals are its ``main``'s; nothing is simulated)."""
    spec = importlib.util.spec_from_file_location("evaluate", ROOT / "evaluate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.chdir(ROOT)
    monkeypatch.setenv("WARPFALL_COMMIT", "test")

    def run(*argv):
        code = module.main([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out + out.err

    return run


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["--all-poses", "--episodes", "0"], "--episodes must be a positive integer"),
        (["--all-poses", "--device", "cuda:9"], "cuda:9"),
        (["--all-poses", "--poses", "625"], "pose ids in [0, 624]"),
        (["--all-poses", "--clustering", "missing.json"], "python -m warpfall.study.clustering.freefall"),
        (["--all-poses", "--method", "broken"], "NAME=PATH"),
        (["--all-poses", "--batch-worlds", "0"], "--batch-worlds must be a positive integer, got 0"),
        (["--all-poses", "--batch-worlds", "-5"], "--batch-worlds must be a positive integer, got -5"),
        (["--all-poses", "--out", "/proc/warpfall"], "--out /proc/warpfall: cannot write there"),
        (
            ["--all-poses", "--out", "README.md/sub"],
            "--out README.md/sub: cannot write there (Not a directory)",
        ),
    ],
)
def test_evaluate_refuses_bad_input_clearly(argv, expected, evaluate):
    if "--device" not in argv:
        argv = [*argv, "--device", "cpu"]
    code, out = evaluate(*argv)
    assert code == 2 and expected in out and "Traceback" not in out, out


def test_evaluate_refuses_corrupt_and_mismatched_policies(tmp_path, evaluate):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    code, out = evaluate("--all-poses", "--method", f"x={bad}", "--device", "cpu", "--poses", "0")
    assert code == 2 and "bad.pt" in out and "corrupt" in out and "Traceback" not in out
    # an actor trained with a one-hot of size 5, which the clustering does not have
    from warpfall.ppo import ActorCritic, TrainConfig

    cfg = TrainConfig()
    ac = ActorCritic(57, 14, cfg.policy)
    torch.save(
        {
            "format": "warpfall-policy",
            "actor_state_dict": {
                k: v for k, v in ac.state_dict().items() if k.startswith(("actor.", "obs_normalizer."))
            },
            "num_obs": 57,
            "num_actions": 14,
            "config": cfg.to_dict(),
            "iteration": 0,
        },
        tmp_path / "k5.pt",
    )
    code, out = evaluate(
        "--all-poses", "--method", f"x={tmp_path / 'k5.pt'}", "--device", "cpu", "--poses", "0"
    )
    assert code == 2 and "size 5" in out and "Traceback" not in out


def test_freefall_refuses_bad_input_clearly(tmp_path, capsys, monkeypatch):
    """``python -m warpfall.study.clustering.freefall``'s refusals, its ``main`` in this process."""
    from warpfall.study.clustering import freefall

    monkeypatch.chdir(ROOT)
    for argv, expected in (
        (["--episodes", "0", "--device", "cpu"], "positive integer"),
        (["--cluster", "--csv", str(tmp_path / "none.csv"), "--out", str(tmp_path / "c.json")], "none.csv"),
    ):
        code = freefall.main(argv)
        err = capsys.readouterr().err
        assert code == 2 and expected in err and "Traceback" not in err, err


def test_pose_outside_the_limits_or_of_the_wrong_length_is_refused():
    env = FallEnv(EnvConfig(world_count=2), device="cpu")
    lo = np.zeros((1, 14), np.float32)
    hi = lo.copy()
    hi[0, 3] = 3.0  # the elbow's upper limit is 135 deg = 2.356 rad
    with pytest.raises(ValueError, match=r"r_elbow = \[0.0000, 3.0000\] rad is outside its range"):
        env.set_pose_boxes(lo, hi)
    with pytest.raises(ValueError, match=r"pose boxes must be \(P, 14\)"):
        env.set_pose_boxes(np.zeros((1, 4)), np.zeros((1, 4)))
    with pytest.raises(ValueError, match="pose choice"):
        env.set_pose_boxes(lo, lo, choice=np.array([0, 5]))


def test_drop_faulted_keeps_the_other_episodes_and_names_a_pose_left_empty():
    from warpfall.study.protocol.episodes import drop_faulted

    nan = np.nan
    ep = {
        "pose_id": np.array([3, 3, 8, 8]),
        "episode": np.array([0, 1, 0, 1]),
        "mcf": np.array([10.0, nan, 30.0, 40.0]),
    }
    ep["fault"] = ~np.isfinite(ep["mcf"])
    kept, faults = drop_faulted(ep, np.array([3, 8]), "test")
    assert faults == [[3, 1]]
    np.testing.assert_array_equal(kept["mcf"], [10.0, 30.0, 40.0])
    np.testing.assert_array_equal(kept["pose_id"], [3, 8, 8])
    ep["mcf"][0] = nan
    ep["fault"] = ~np.isfinite(ep["mcf"])
    with pytest.raises(RuntimeError, match=r"test: every episode of pose\(s\) \[3\].*\[\[3, 0\], \[3, 1\]\]"):
        drop_faulted(ep, np.array([3, 8]), "test")
