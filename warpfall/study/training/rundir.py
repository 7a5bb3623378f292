"""Run directories: creating and clearing them, ``config.json`` (a new run's, a resumed run's), and what a
finished run exports.

Torch, the simulator and the clustering load inside the functions that need them, so that the
command line (:func:`main`) answers ``--help`` and a wrong path at once."""

from __future__ import annotations

import dataclasses
import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from warpfall.io import atomic_write_text, check_writable_dir, check_writable_file
from warpfall.ppo.config import TrainConfig
from warpfall.provenance import provenance
from warpfall.sim import robot
from warpfall.sim.config import LEGACY_ENV_DEFAULTS, EnvConfig
from warpfall.study.training.args import (
    CONFIG_FILE,
    CURRICULUM_FILE,
    POLICY_FILE,
    RESUMABLE,
    TrainArgs,
    TrainError,
    jsonable,
    log,
    method_name,
    uses_clustering,
)

MANIFEST_FILE = (
    "manifest.json"  # of a multi-policy folder (read by warpfall.study.evaluation.run.multi_method)
)


# ---------------------------------------------------------------------------- run directory


def _is_run_file(name: str) -> bool:
    from warpfall.ppo.checkpoint import CHECKPOINT_PATTERN

    return (
        name in (CONFIG_FILE, CURRICULUM_FILE, POLICY_FILE, "policy.pt", "policy.onnx")
        or CHECKPOINT_PATTERN.fullmatch(name) is not None
        or re.fullmatch(r"policy_\d+\.pt", name) is not None  # --snapshots
        or re.fullmatch(r"dagger_buffer_\d+\.pt", name) is not None  # --distill's buffer
        or re.fullmatch(r"\.(model|policy|dagger_buffer)_\d+\.pt\..*\.tmp", name) is not None
        or name.startswith("events.out.tfevents.")
    )


def prepare_run_dir(run_dir: Path, overwrite: bool) -> None:
    """Create a fresh run directory; refuse one that holds a run unless ``overwrite`` (then clear it)."""
    if run_dir.exists() and not run_dir.is_dir():
        raise TrainError(f"run directory {run_dir} is a file; choose another --run-dir")
    entries = sorted(run_dir.iterdir()) if run_dir.is_dir() else []
    if not entries:
        try:
            check_writable_dir(run_dir, "--run-dir")
        except ValueError as exc:
            raise TrainError(str(exc)) from None
        return
    if not overwrite:
        raise TrainError(
            f"run directory {run_dir} already holds a run ({len(entries)} entries); pass "
            f"--resume {run_dir} to continue it, --overwrite to replace it, or choose another "
            "--run-dir"
        )
    foreign = [p.name for p in entries if not (p.is_file() and _is_run_file(p.name))]
    if foreign:
        raise TrainError(
            f"--overwrite: {run_dir} holds files that no run writes ({', '.join(foreign[:5])}); "
            "not deleting them. Choose another --run-dir or remove them yourself"
        )
    for path in entries:
        path.unlink()
    log(f"--overwrite: cleared {run_dir}")


def check_policy_out(args: TrainArgs) -> None:
    """Refuse a policy file that could not be written once the training is over, before any run
    directory is touched (:class:`TrainError` naming ``--policy-out``). One inside the run
    directory is left to that directory's own check, which names ``--run-dir``."""
    if args.run_dir is not None and args.policy_out.is_relative_to(args.run_dir):
        return
    try:
        check_writable_file(args.policy_out, "--policy-out")
    except ValueError as exc:
        raise TrainError(str(exc)) from None


def last_iteration(run_dir: Path) -> int:
    """Iteration of the latest ``model_<it>.pt`` in ``run_dir``; -1 if there is none."""
    from warpfall.ppo.checkpoint import CHECKPOINT_PATTERN

    found = [int(m.group(1)) for p in run_dir.iterdir() if (m := CHECKPOINT_PATTERN.fullmatch(p.name))]
    return max(found, default=-1)


def final_checkpoint(args: TrainArgs) -> Path:
    return args.run_dir / f"model_{args.iterations - 1}.pt"


def config_record(
    args: TrainArgs, scenario: dict[str, Any], env_cfg: EnvConfig, train_cfg: TrainConfig
) -> dict[str, Any]:
    """The content of ``config.json``."""
    return {
        "train_args": args.to_json(),
        "method": method_name(args),
        "scenario": scenario,
        "env": jsonable(dataclasses.asdict(env_cfg)),
        "train": train_cfg.to_dict(),
        "model_id": robot.model_id(),
        "provenance": provenance(args.device),
        "resumes": [],
    }


def write_config(run_dir: Path, record: dict[str, Any]) -> None:
    atomic_write_text(run_dir / CONFIG_FILE, json.dumps(record, indent=1) + "\n")


def read_config(run_dir: Path) -> dict[str, Any]:
    path = Path(run_dir) / CONFIG_FILE
    if not path.is_file():
        raise TrainError(f"{path} not found: {run_dir} is not a run directory of train.py")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        record["train_args"]  # noqa: B018 - presence check
    except (ValueError, KeyError, TypeError) as exc:
        raise TrainError(
            f"{path} is unreadable ({type(exc).__name__}: {exc}); restore it from a copy of the run, "
            f"or start the run afresh: the same command with --run-dir {run_dir} --overwrite"
        ) from None
    return record


def env_config_from(record: dict[str, Any]) -> EnvConfig:
    """The run's EnvConfig; keys its record predates get the values that reproduce it."""
    data = {**LEGACY_ENV_DEFAULTS, **record["env"]}
    data["tilt_deg"] = tuple(data["tilt_deg"])
    data["model_path"] = Path(data["model_path"])
    return EnvConfig(**data)


# ---------------------------------------------------------------------------- after training


def write_policy_file(checkpoint: Path, out: Path, record: dict[str, Any]) -> Path:
    """:func:`warpfall.study.protocol.methods.save_policy_file` (actor + normaliser + TrainConfig, no
    critic, no optimiser) with the run's ``config.json`` record as ``run_config``; read with
    :func:`warpfall.study.protocol.methods.load_actor`."""
    from warpfall.study.protocol.methods import save_policy_file

    return save_policy_file(checkpoint, out, run_config={k: v for k, v in record.items() if k != "resumes"})


def write_manifest(folder: Path, k: int) -> Path:
    """``manifest.json`` of a multi-policy folder: ``k`` and the policy file of every member."""
    manifest = {"k": k, "members": {str(c): f"cluster_{c}.pt" for c in range(k)}}
    return atomic_write_text(folder / MANIFEST_FILE, json.dumps(manifest, indent=1) + "\n")


def finish(args: TrainArgs, record: dict[str, Any]) -> Path:
    """Export the final actor (TorchScript + ONNX) into the run dir and write the policy file."""
    from warpfall.ppo.export import export_checkpoint

    checkpoint = final_checkpoint(args)
    scripted, onnx = export_checkpoint(checkpoint, args.run_dir)
    policy = write_policy_file(checkpoint, args.policy_out, record)
    log(f"exported {scripted} and {onnx}; policy file {policy}")
    return policy


# ---------------------------------------------------------------------------- run records


def new_run(args: TrainArgs, world_size: int = 1, extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Everything checked, then a fresh run directory with its ``config.json``; returns the record.

    ``world_size`` > 1 (data-parallel ranks) is recorded as ``world_size``; ``extra`` entries are
    added to the record (a concurrent run's ``concurrent``).
    """
    from warpfall.study.training.resolve import load_args_clustering
    from warpfall.study.training.scenario import run_configs, scenario_data

    clustering = load_args_clustering(args) if uses_clustering(args.mode) else None
    scenario = scenario_data(args, clustering)
    record = config_record(args, scenario, *run_configs(args))
    if world_size > 1:
        record["world_size"] = world_size
    record.update(extra or {})
    check_policy_out(args)
    prepare_run_dir(args.run_dir, args.overwrite)
    write_config(args.run_dir, record)
    return record


def continue_run(
    args: TrainArgs, world_size: int = 1, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """The stored record of a run to resume, updated with the resumable settings of ``args`` and
    the ``extra`` entries (written only when something changed).

    A data-parallel run may be resumed with another number of ranks (``world_size``): a warning only.
    """
    record = read_config(args.run_dir)
    check_policy_out(args)
    if last_iteration(args.run_dir) >= 0:  # a bad checkpoint is refused before config.json changes
        from warpfall.ppo.checkpoint import find_latest_checkpoint, read_checkpoint

        read_checkpoint(find_latest_checkpoint(args.run_dir))
    stored_ranks = record.get("world_size", 1)
    if stored_ranks != world_size:
        log(
            f"warning: {args.run_dir} was trained with {stored_ranks} process(es), now {world_size}: each "
            f"update sees {world_size} x {args.num_envs} worlds, not {stored_ranks} x {args.num_envs}"
        )
    if record["model_id"] != robot.model_id():
        raise TrainError(
            f"{args.run_dir} was trained on robot model {record['model_id']} but "
            f"models/miroki.usda is now {robot.model_id()}; start a new run"
        )
    last = last_iteration(args.run_dir)
    if last > args.iterations - 1:
        raise TrainError(
            f"{args.run_dir} has run {last + 1} iterations, more than --iterations "
            f"{args.iterations}; pass a larger --iterations"
        )
    changed = any(record.get(key) != value for key, value in (extra or {}).items())
    record.update(extra or {})
    if last < args.iterations - 1 or record["train_args"]["iterations"] != args.iterations:
        # a new total (also one that ends the run at its last checkpoint) is recorded
        runner = dict(
            record["train"]["runner"],
            max_iterations=args.iterations,
            save_interval=args.save_interval,
            device=args.device,
            graph_update=args.graph_update,
        )
        record["train"] = dict(record["train"], runner=runner)
        record["train_args"].update({k: jsonable(getattr(args, k)) for k in RESUMABLE})
        record["resumes"].append(
            provenance(args.device)
            if world_size == 1
            else {**provenance(args.device), "world_size": world_size}
        )
        if world_size > 1 or "world_size" in record:
            record["world_size"] = world_size
        changed = True
    if changed:
        write_config(args.run_dir, record)
    return record


def main(argv: list[str] | None = None) -> None:
    """``python -m warpfall.study.training.rundir CHECKPOINT OUT``: the policy file of a run's checkpoint
    (e.g. one that a time limit left before the run's end), with the run's ``config.json`` beside it."""
    import argparse

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("checkpoint", type=Path, help="model_<it>.pt in a run directory")
    parser.add_argument("out", type=Path, help="the policy file to write (.pt)")
    args = parser.parse_args(argv)
    if not args.checkpoint.is_file():
        parser.error(f"checkpoint {args.checkpoint} does not exist; pass a run directory's model_<it>.pt")
    try:
        record = read_config(args.checkpoint.parent)
    except TrainError as exc:
        parser.error(str(exc))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    print(write_policy_file(args.checkpoint, args.out, record))


if __name__ == "__main__":
    main()
