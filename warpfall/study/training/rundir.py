"""Run directories: creating and clearing them, ``config.json``, and what a finished run exports."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

from warpfall.io import atomic_write_text, check_writable_dir
from warpfall.ppo import (
    TrainConfig,
    export_checkpoint,
)
from warpfall.ppo.checkpoint import CHECKPOINT_PATTERN
from warpfall.provenance import provenance
from warpfall.sim import robot
from warpfall.sim.config import LEGACY_ENV_DEFAULTS, EnvConfig
from warpfall.study.methods import save_policy_file
from warpfall.study.training.args import (
    CONFIG_FILE,
    CURRICULUM_FILE,
    POLICY_FILE,
    TrainArgs,
    TrainError,
    jsonable,
    log,
    method_name,
)

MANIFEST_FILE = "manifest.json"  # of a multi-policy folder (read by warpfall.study.evaluation.multi_method)


# ---------------------------------------------------------------------------- run directory


def _is_run_file(name: str) -> bool:
    return (
        name in (CONFIG_FILE, CURRICULUM_FILE, POLICY_FILE, "policy.pt", "policy.onnx")
        or CHECKPOINT_PATTERN.fullmatch(name) is not None
        or re.fullmatch(r"\.model_\d+\.pt\..*\.tmp", name) is not None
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


def last_iteration(run_dir: Path) -> int:
    """Iteration of the latest ``model_<it>.pt`` in ``run_dir``; -1 if there is none."""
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
        raise TrainError(f"{path} is unreadable ({type(exc).__name__}: {exc})") from None
    return record


def env_config_from(record: dict[str, Any]) -> EnvConfig:
    """The run's EnvConfig; keys its record predates get the values that reproduce it."""
    data = {**LEGACY_ENV_DEFAULTS, **record["env"]}
    data["tilt_deg"] = tuple(data["tilt_deg"])
    data["model_path"] = Path(data["model_path"])
    return EnvConfig(**data)


# ---------------------------------------------------------------------------- after training


def write_policy_file(checkpoint: Path, out: Path, record: dict[str, Any]) -> Path:
    """:func:`warpfall.study.methods.save_policy_file` (actor + normaliser + TrainConfig, no critic, no
    optimiser) with the run's ``config.json`` record as ``run_config``; read with
    :func:`warpfall.study.methods.load_actor`."""
    return save_policy_file(checkpoint, out, run_config={k: v for k, v in record.items() if k != "resumes"})


def write_manifest(folder: Path, k: int) -> Path:
    """``manifest.json`` of a multi-policy folder: ``k`` and the policy file of every member."""
    manifest = {"k": k, "members": {str(c): f"cluster_{c}.pt" for c in range(k)}}
    return atomic_write_text(folder / MANIFEST_FILE, json.dumps(manifest, indent=1) + "\n")


def finish(args: TrainArgs, record: dict[str, Any]) -> Path:
    """Export the final actor (TorchScript + ONNX) into the run dir and write the policy file."""
    checkpoint = final_checkpoint(args)
    scripted, onnx = export_checkpoint(checkpoint, args.run_dir)
    policy = write_policy_file(checkpoint, args.policy_out, record)
    log(f"exported {scripted} and {onnx}; policy file {policy}")
    return policy
