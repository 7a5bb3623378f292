"""The command lines answer at once: --help and flag errors load neither torch nor the simulator,
and Warp says nothing about a missing CUDA driver on a machine that has none."""

from __future__ import annotations

import subprocess
import sys

import pytest

from warpfall import paths

HEAVY = ("torch", "warp", "newton", "mujoco", "sklearn", "matplotlib")
PROBE = """
import runpy, sys
sys.argv = [{script!r}, *{argv!r}]
try:
    runpy.run_path({script!r}, run_name="__main__")
except SystemExit as exc:
    print("exit", exc.code)
print("loaded", sorted(m for m in {heavy!r} if m in sys.modules))
"""


def _probe(script: str, argv: list[str]) -> subprocess.CompletedProcess:
    code = PROBE.format(script=str(paths.ROOT / script), argv=argv, heavy=HEAVY)
    return subprocess.run([sys.executable, "-c", code], cwd=paths.ROOT, capture_output=True, text=True)


@pytest.mark.parametrize("script", ["train.py", "evaluate.py"])
@pytest.mark.parametrize(("argv", "status"), [(["--help"], 0), (["--no-such-flag"], 2)])
def test_help_and_flag_errors_load_nothing_heavy(script, argv, status):
    r = _probe(script, argv)
    assert f"exit {status}" in r.stdout, r.stdout + r.stderr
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
