"""``train.py --finetune RUN_DIR``: PPO continues a student distilled by ``--distill``.

The run is the single policy's PPO (mode ``single``, every pose joint uniform in its range) in the
student's env (its ``config.json``'s EnvConfig: physics, reward, ``--randomize`` perturbations;
the world count is this run's) with the student's learning variant and network, and its seed
unless ``--seed`` is given. Actor, critic (fitted to the student's returns,
``DistillConfig.train_critic``) and observation and value normalisers start from the student's
last checkpoint (:meth:`~warpfall.ppo.OnPolicyRunner.init_from`); the optimiser, learning rate
and iteration count are a fresh run's. The action noise σ starts at ``--finetune-noise-std``
(:data:`~warpfall.study.training.args.FINETUNE_NOISE_STD`, about the members' final σ): the
student's own σ is the initial 1.0, since the DAgger regression trains only its mean and critic,
and that much noise on actions clipped to ±1 would hide the distilled mean. Defaults: 300
iterations (a member's budget), ``runs/student_ft`` (``runs/student_robust_ft`` for a robust
student; :func:`~warpfall.study.training.args.method_name`).

``config.json`` records the start as ``finetune``: the student's run directory, the checkpoint, its
sha256, iteration and σ. From its first checkpoint on the run is a PPO run and ``--resume``
continues it as any; a resume before that checkpoint starts from the student again, provided its
checkpoint is unchanged. The policy file is a PPO run's (``evaluate.py --method
student_ft=runs/student_ft/policy_file.pt``). Every refusal comes before a run directory is written.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from warpfall.io import file_sha256
from warpfall.ppo import OnPolicyRunner, TrainConfig
from warpfall.ppo.checkpoint import read_checkpoint
from warpfall.ppo.distill_runner import KIND as DISTILL_KIND
from warpfall.sim import robot
from warpfall.sim.config import NUM_BASE_OBS
from warpfall.study.training import scenario
from warpfall.study.training.args import (
    CONFIG_FILE,
    FINETUNE_ITERATIONS,
    FINETUNE_NOISE_STD,
    TrainArgs,
    TrainError,
    check_args,
    jsonable,
)
from warpfall.study.training.resolve import resolve_args
from warpfall.study.training.rundir import env_config_from, last_iteration, read_config

_WHAT = "it takes the run directory of a finished `train.py --distill FOLDER` run (e.g. runs/student)"


def read_student(run_dir: Path) -> tuple[dict[str, Any], Path, dict[str, Any]]:
    """The student run's ``config.json`` record, its final checkpoint's path and content, checked:
    a ``--distill`` run, finished, on today's robot model, of the single policy's sizes."""
    if not run_dir.is_dir():
        raise TrainError(f"--finetune {run_dir}: not a folder; {_WHAT}")
    try:
        record = read_config(run_dir)
    except TrainError as exc:
        raise TrainError(f"--finetune: {exc}; {_WHAT}") from None
    if "distill" not in record or record["train_args"].get("distill") is None:
        raise TrainError(
            f"--finetune {run_dir} is a run of {record.get('method', '?')!r}, not a student of "
            f"--distill; {_WHAT} (a PPO run continues with --resume {run_dir})"
        )
    last, iterations = last_iteration(run_dir), int(record["train_args"]["iterations"])
    if last < 0:
        raise TrainError(
            f"--finetune {run_dir}: no checkpoint model_<it>.pt there (a copy of the run without "
            f"them?); the fine-tune starts from the student's last one: pass the run directory "
            "that holds its checkpoints"
        )
    if last < iterations - 1:
        raise TrainError(
            f"--finetune {run_dir}: the student has run {last + 1} of its {iterations} iterations; "
            f"finish it first (python train.py --resume {run_dir}), then fine-tune it"
        )
    checkpoint = run_dir / f"model_{iterations - 1}.pt"
    ckpt = read_checkpoint(checkpoint)  # CheckpointError: unreadable, incomplete
    if ckpt.get("kind") != DISTILL_KIND:
        raise TrainError(
            f"--finetune {run_dir}: {checkpoint.name} is not a student's checkpoint (kind "
            f"{ckpt.get('kind', 'ppo')!r}, not {DISTILL_KIND!r}); {_WHAT}"
        )
    if record["model_id"] != robot.model_id():
        raise TrainError(
            f"--finetune {run_dir}: the student was trained on robot model {record['model_id']} but "
            f"models/miroki.usda is now {robot.model_id()}; distil a new student (--distill FOLDER)"
        )
    sizes = {
        "num_obs": NUM_BASE_OBS + env_config_from(record).num_clusters,
        "num_actions": len(robot.ACTUATED_JOINTS),
    }
    for key, expected in sizes.items():
        if int(ckpt[key]) != expected:
            raise TrainError(
                f"--finetune {run_dir}: {checkpoint.name} has {key}={ckpt[key]} but the single "
                f"policy's env has {key}={expected}; distil a new student for this env (--distill FOLDER)"
            )
    return record, checkpoint, ckpt


def resolve_finetune_args(args: TrainArgs) -> tuple[TrainArgs, dict[str, Any]]:
    """``args`` with every default filled in from the student of ``args.finetune`` and the run's,
    and the ``config.json`` entries that differ from a plain single-policy run's: ``env`` (the
    student's), ``train`` (the student's network, σ = ``finetune_noise_std``) and ``finetune``."""
    check_args(args)
    source = Path(args.finetune)
    record, checkpoint, ckpt = read_student(source)
    student = TrainArgs.from_json(record["train_args"])
    policy = TrainConfig.from_dict(ckpt["config"]).policy
    sigma = FINETUNE_NOISE_STD if args.finetune_noise_std is None else args.finetune_noise_std
    if policy.max_noise_std is not None and sigma > policy.max_noise_std:
        raise TrainError(
            f"--finetune-noise-std {sigma:g} is above the student's PolicyConfig.max_noise_std "
            f"{policy.max_noise_std:g}, the bound PPO projects σ onto; pass at most that "
            f"(default {FINETUNE_NOISE_STD:g})"
        )
    resolved = resolve_args(
        dataclasses.replace(
            args,
            k=student.k,
            randomize=student.randomize,
            regime=student.regime,
            variant=student.variant,
            clustering=student.clustering,
            seed=student.seed if args.seed is None else args.seed,
            iterations=FINETUNE_ITERATIONS if args.iterations is None else args.iterations,
            finetune_noise_std=sigma,
        )
    )
    env_cfg = dataclasses.replace(env_config_from(record), world_count=resolved.num_envs, seed=resolved.seed)
    train_cfg = scenario.run_configs(resolved)[1]  # PPO and runner: this run's, the student's variant
    train_cfg = dataclasses.replace(train_cfg, policy=dataclasses.replace(policy, init_noise_std=sigma))
    start = {
        "run_dir": str(source),
        "checkpoint": str(checkpoint),
        "sha256": file_sha256(checkpoint),
        "iteration": int(ckpt["iteration"]),
        "noise_std": sigma,
    }
    extra = {"env": jsonable(dataclasses.asdict(env_cfg)), "train": train_cfg.to_dict(), "finetune": start}
    return resolved, extra


def start_from_student(runner: OnPolicyRunner, start: dict[str, Any]) -> Path:
    """Load the student checkpoint of ``config.json``'s ``finetune`` entry ``start`` into the
    fresh ``runner`` (σ = ``start["noise_std"]``); refused if the file is not the recorded one."""
    path = Path(start["checkpoint"])
    if not path.is_file() or file_sha256(path) != start["sha256"]:
        state = "is missing" if not path.is_file() else "has changed (its sha256 differs)"
        raise TrainError(
            f"{path}, the student checkpoint in the fine-tune's {CONFIG_FILE}, {state}; restore it, or "
            f"fine-tune {start['run_dir']} afresh: the fine-tune's command with --overwrite"
        )
    runner.init_from(read_checkpoint(path)["model_state_dict"], float(start["noise_std"]))
    return path
