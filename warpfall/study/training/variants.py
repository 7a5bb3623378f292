"""Named learning variants: the settings of the learning fixes, one table for the ablation.

A variant is a set of overrides of :class:`~warpfall.sim.config.EnvConfig`,
:class:`~warpfall.ppo.PolicyConfig` and :class:`~warpfall.ppo.PPOConfig` on top of their
defaults. ``default`` changes nothing: it is today's configuration. ``legacy`` is the configuration
before the learning fixes (the paper's lump reward with the at-rest end rule and rsl_rl's PPO);
each ``legacy+<fix>`` adds one fix to it, so that every fix is measured alone and together
(``python train.py --motivating --variants ...``, docs/LEARNING.md). ``legacy_torque`` keeps
today's learning settings but the damage term r_ej of runs saved before the total joint torque.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

from warpfall.sim.config import LEGACY_ENV_DEFAULTS, EnvConfig

if TYPE_CHECKING:  # plain data at import: the CLI reads the table before torch is loaded
    from warpfall.ppo import PolicyConfig, PPOConfig, TrainConfig

DEFAULT = "default"

LEGACY: dict[str, dict[str, Any]] = {
    # lump reward, at-rest end, time limits bootstrapped (the damage measure stays today's)
    "env": {k: v for k, v in LEGACY_ENV_DEFAULTS.items() if k != "joint_torque"},
    "policy": {"value_normalization": False},
    "ppo": {"entropy_coef": 0.01, "bounds_loss_coef": 0.0, "lr_update": "mini_batch"},
}

FIXES: dict[str, dict[str, dict[str, Any]]] = {
    "no_double_count": {"env": {"bootstrap_time_limit": False}},
    "value_norm": {"policy": {"value_normalization": True}},
    "ground_end": {"env": {"end_rule": "ground"}},
    "dense": {"env": {"reward_mode": "dense"}},
    "rl_games_ppo": {"ppo": {"entropy_coef": 0.0, "bounds_loss_coef": 0.001, "lr_update": "epoch"}},
}
"""Each fix as overrides of :data:`LEGACY`; all of them together are today's defaults."""


def _merge(*parts: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {"env": {}, "policy": {}, "ppo": {}}
    for part in parts:
        for section, values in part.items():
            out[section].update(values)
    return out


LEGACY_TORQUE = "legacy_torque"
"""Today's settings with the damage measure's joint term as it was: r_ej from the drive torque alone
(``EnvConfig.joint_torque="drive"``), not the total torque the joint carries (end stops included)."""

VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    DEFAULT: _merge(),
    "legacy": _merge(LEGACY),
    **{f"legacy+{name}": _merge(LEGACY, fix) for name, fix in FIXES.items()},
    LEGACY_TORQUE: _merge({"env": {"joint_torque": "drive"}}),
}


def check_variant(name: str) -> None:
    """``ValueError`` naming the accepted variants when ``name`` is not one of them."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; accepted: {', '.join(VARIANTS)}")


def apply_variant(name: str, env_cfg: EnvConfig, train_cfg: TrainConfig) -> tuple[EnvConfig, TrainConfig]:
    """``env_cfg`` and ``train_cfg`` with variant ``name``'s overrides (validated by the configs)."""
    check_variant(name)
    v = VARIANTS[name]
    env_cfg = dataclasses.replace(env_cfg, **v["env"])
    policy: PolicyConfig = dataclasses.replace(train_cfg.policy, **v["policy"])
    ppo: PPOConfig = dataclasses.replace(train_cfg.ppo, **v["ppo"])
    return env_cfg, dataclasses.replace(train_cfg, policy=policy, ppo=ppo)
