"""The command lines answer at once: --help and bad values of every documented command load
neither torch nor the simulator (nor MuJoCo, scikit-learn, matplotlib), and Warp says nothing about
a missing CUDA driver on a machine that has none. What is measured is the modules a refusal loads,
not its time."""

from __future__ import annotations

import subprocess
import sys

import pytest

from warpfall import paths

HEAVY = ("torch", "warp", "newton", "mujoco", "mujoco_warp", "sklearn", "matplotlib")
PROBE = """
import runpy, sys
sys.argv = [{target!r}, *{argv!r}]
try:
    if {target!r}.endswith(".py"):
        runpy.run_path({target!r}, run_name="__main__")
    else:
        runpy.run_module({target!r}, run_name="__main__", alter_sys=True)
except SystemExit as exc:
    print("exit", exc.code)
print("loaded", sorted(m for m in {heavy!r} if m in sys.modules))
"""

SCRIPTS = (
    "train.py",
    "evaluate.py",
    *(
        f"scripts/{n}"
        for n in (
            "check_end_rule.py",
            "contact_sensitivity.py",
            "make_freefall_reference.py",
            "make_report.py",
            "profile_kernels.py",
            "solver_accuracy.py",
            "time_update.py",
        )
    ),
)
MODULES = (
    "lease.budget",
    "lease.device_tree",
    "lease.kernel_cache",
    "warpfall.media.video",
    "warpfall.sim.pose_census",
    "warpfall.sim.robot",
    "warpfall.sim.robot_docs",
    "warpfall.study.clustering.freefall",
    "warpfall.study.evaluation.bench",
    "warpfall.study.evaluation.census",
    "warpfall.study.evaluation.contact_sensitivity",
    "warpfall.study.evaluation.curves",
    "warpfall.study.evaluation.deploy",
    "warpfall.study.evaluation.end_rule",
    "warpfall.study.evaluation.oracle",
    "warpfall.study.evaluation.robustness",
    "warpfall.study.evaluation.sim2sim",
    "warpfall.study.training.rundir",
    # the old names that committed results record, kept as aliases
    *(f"warpfall.study.{n}" for n in ("bench", "deploy", "freefall", "oracle", "robustness", "sim2sim")),
)
BAD_VALUES = [  # (command, argv, a part of the message): each exits with 2 before any simulation
    ("train.py", ["--no-such-flag"], "unrecognized arguments"),
    ("train.py", ["--iterations", "x"], "invalid int value: 'x'"),
    ("train.py", ["--num-envs", "8"], "choose a method"),
    ("train.py", ["--mode", "single", "--iterations", "0"], "--iterations must be a positive integer"),
    ("train.py", ["--mode", "single", "--num-envs", "-3"], "--num-envs must be a positive integer"),
    ("train.py", ["--mode", "curriculum", "--curriculum-threshold", "nan"], "positive finite"),
    ("train.py", ["--mode", "single", "--randomized-joints", "7"], "must be 1..4"),
    ("train.py", ["--mode", "single", "--snapshots", "0.5,1"], "strictly between 0 and 1"),
    ("evaluate.py", ["--all-poses", "--no-such-flag"], "unrecognized arguments"),
    ("evaluate.py", ["--all-poses", "--episodes", "0"], "--episodes must be a positive integer, got 0"),
    ("evaluate.py", ["--all-poses", "--batch-worlds", "0"], "--batch-worlds must be a positive integer"),
    ("evaluate.py", ["--all-poses", "--poses", "700"], "--poses must be pose ids in [0, 624]"),
    ("evaluate.py", ["--asymmetric", "0"], "N must be a positive integer"),
    ("warpfall.study.evaluation.end_rule", ["--every", "0"], "must be positive integers"),
    ("warpfall.study.evaluation.end_rule", ["--poses", "900"], "--poses must be grid pose ids 0..624"),
    ("scripts/check_end_rule.py", ["--poses", "900"], "--poses must be grid pose ids 0..624"),
    (
        "warpfall.study.evaluation.contact_sensitivity",
        ["--episodes", "0"],
        "--episodes must be a positive integer",
    ),
    ("scripts/contact_sensitivity.py", ["--episodes", "0"], "--episodes must be a positive integer"),
    ("scripts/profile_kernels.py", ["--steps", "0"], "must be positive integers"),
    ("scripts/solver_accuracy.py", ["--poses", "0"], "must be positive"),
    ("scripts/time_update.py", ["--updates", "0"], "must be positive integers"),
    ("warpfall.media.video", ["--pose", "9999"], "pose id must be in [0, 624], got 9999"),
    ("warpfall.media.video", ["--pose", "3", "--fps", "0"], "--fps must be a positive number"),
    ("warpfall.study.evaluation.bench", ["--steps", "0"], "--steps must be a positive integer"),
    ("warpfall.study.evaluation.bench", ["--worlds", "0"], "--worlds takes positive world counts"),
    (
        "warpfall.study.evaluation.bench",
        ["--out", "results"],
        "this would replace the committed results/bench",
    ),
    ("lease.budget", ["status", "--fraction", "2"], "outside [0.25, 1]"),
    ("warpfall.study.evaluation.census", ["--worlds", "0"], "--worlds must be >= 1"),
    ("warpfall.study.evaluation.census", ["--every", "0"], "--every must be >= 1"),
    ("warpfall.study.evaluation.deploy", [], "this would replace the committed policies/multi_deployed"),
    ("warpfall.study.evaluation.deploy", ["--overwrite", "--policies", "no/such/folder"], "not found"),
    (
        "warpfall.study.clustering.freefall",
        ["--episodes", "0"],
        "--episodes must be a positive integer, got 0",
    ),
    ("warpfall.study.clustering.freefall", ["--episodes", "x"], "invalid int value: 'x'"),
    ("warpfall.study.evaluation.oracle", ["--candidates", "0"], "--candidates must be a positive integer"),
    ("warpfall.study.evaluation.oracle", ["--poses", "700"], "--poses must be grid pose ids in [0, 624]"),
    (
        "warpfall.study.evaluation.oracle",
        ["--objective", "mcf_wrist", "--wrist-limit", "0"],
        "--wrist-limit must be a finite number > 0",
    ),
    ("warpfall.study.evaluation.robustness", ["--episodes", "0"], "--episodes must be a positive integer"),
    ("warpfall.study.evaluation.robustness", ["--poses", "9999"], "--poses must be pose ids in [0, 624]"),
    ("warpfall.study.evaluation.curves", ["--episodes", "0"], "--episodes must be a positive integer"),
    ("warpfall.study.evaluation.curves", ["--poses", "700"], "--poses must be grid pose ids in [0, 624]"),
    ("warpfall.study.evaluation.curves", ["--fractions", "0"], "strictly between 0 and 1"),
    ("warpfall.study.evaluation.sim2sim", ["--poses", "0"], "--poses must be 1..25"),
    ("warpfall.study.evaluation.sim2sim", ["--episodes", "0"], "--episodes must be 1..20"),
    ("warpfall.study.training.rundir", ["no/such/model_1.pt", "p.pt"], "does not exist"),
]


def _probe(target: str, argv: list[str]) -> subprocess.CompletedProcess:
    script = str(paths.ROOT / target) if target.endswith(".py") else target
    code = PROBE.format(target=script, argv=argv, heavy=HEAVY)
    return subprocess.run([sys.executable, "-c", code], cwd=paths.ROOT, capture_output=True, text=True)


@pytest.mark.parametrize("target", [*SCRIPTS, *MODULES])
def test_help_loads_nothing_heavy(target):
    r = _probe(target, ["--help"])
    assert "exit 0" in r.stdout and "usage:" in r.stdout, r.stdout + r.stderr
    assert "loaded []" in r.stdout, r.stdout


@pytest.mark.parametrize(("target", "argv", "message"), BAD_VALUES)
def test_bad_values_are_refused_before_anything_heavy_loads(target, argv, message):
    r = _probe(target, argv)
    assert "exit 2" in r.stdout, r.stdout + r.stderr
    assert message in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert "loaded []" in r.stdout, r.stdout


def test_train_flag_conflicts_load_nothing_heavy():
    r = _probe("train.py", ["--cluster", "3", "--mode", "single"])
    assert "exit 2" in r.stdout and "not allowed with argument --cluster" in r.stderr
    assert "loaded []" in r.stdout, r.stdout


def test_warp_starts_without_a_cuda_warning():
    code = "from warpfall.sim.env import init_warp, resolve_device; init_warp(); print(resolve_device(None))"
    r = subprocess.run([sys.executable, "-c", code], cwd=paths.ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "CUDA warning" not in r.stderr and "Could not find or load" not in r.stderr, r.stderr
    assert "Warp" not in r.stdout  # quiet: no initialisation banner


def _load(script: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(script[:-3], paths.ROOT / script)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
def test_every_option_has_help(script):
    parser = _load(script).build_parser()
    bare = [a.option_strings for a in parser._actions if a.option_strings and not a.help]
    assert bare == []


def test_train_options_come_in_groups():
    parser = _load("train.py").build_parser()
    titles = [g.title for g in parser._action_groups]
    for word in ("method", "budget", "environment", "output", "speed"):
        assert any(t.startswith(word) for t in titles), titles
    loose = [a.dest for a in parser._action_groups[1]._group_actions if a.dest != "help"]  # "options"
    assert loose == []


def test_the_onnx_snippet_has_an_extra():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    extras = tomllib.loads((paths.ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert any(d.startswith("onnxruntime") for d in extras["deploy"])
