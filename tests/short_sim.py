"""train.py on a short simulation, for the tests of its bookkeeping (run directories, checkpoints,
resumes, runs trained together, processes killed or launched by torchrun).

A new run gets 2 physics substeps per control step instead of 16 and 0.2 s episodes instead of 5 s:
a 24-step PPO iteration then costs about an eighth of the paper's on the CPU, and every world ends
an episode in it (so ``Episode/r_eb``, the curriculum's signal, is logged). The model, the physics
step and Table I's PPO are the paper's; the settings are written to the run's ``config.json``, so
a resume reads them back like any other. Physics tests build their own :class:`EnvConfig`.

    python tests/short_sim.py ARGS   # train.py ARGS on the short simulation (subprocesses, torchrun)
"""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

from warpfall import paths
from warpfall.study.training import scenario

SCRIPT = Path(__file__).resolve()
"""This file: ``python SCRIPT ARGS`` (or ``torchrun ... SCRIPT ARGS``) is train.py on the short simulation."""
SHORT_SIM = {"substeps": 2, "episode_length_s": 0.2}
"""The EnvConfig settings of a short run: 20 control steps of 10 ms per episode."""

_paper_run_configs = scenario.run_configs


def short_run_configs(args):
    """:func:`warpfall.study.training.scenario.run_configs` with :data:`SHORT_SIM`."""
    env_cfg, train_cfg = _paper_run_configs(args)
    return dataclasses.replace(env_cfg, **SHORT_SIM), train_cfg


def use_short_sim(monkeypatch=None) -> None:
    """New runs of this process train on the short simulation (undone with ``monkeypatch``)."""
    if monkeypatch is None:
        scenario.run_configs = short_run_configs
    else:
        monkeypatch.setattr(scenario, "run_configs", short_run_configs)


def load_train():
    """``train.py`` as a module."""
    spec = importlib.util.spec_from_file_location("train", paths.ROOT / "train.py")
    train = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train)
    return train


def cli_runner(train):
    """``run_cli(argv, capsys) -> (exit code, stdout + stderr)`` of ``train.main`` (:func:`load_train`)."""

    def run_cli(argv, capsys):
        code = train.main([str(a) for a in argv])
        out = capsys.readouterr()
        return code, out.out + out.err

    return run_cli


if __name__ == "__main__":
    use_short_sim()
    sys.exit(load_train().main(sys.argv[1:]))
