"""Hand-written PPO (rsl_rl-style defaults) for vectorised torch environments.

Self-contained: it imports torch, NumPy, TensorBoard and tqdm, nothing else of warpfall. Multi-process
(data-parallel) training goes through the :class:`Collective` its caller passes in. The names below
are loaded on first use, so that reading the configs (``ppo.config``) does not import torch.
"""

import importlib

_WHERE = {
    "algorithm": ("PPO", "adaptive_learning_rate", "gaussian_kl"),
    "checkpoint": ("CheckpointError", "find_latest_checkpoint", "load_policy", "read_checkpoint"),
    "config": ("DistillConfig", "PolicyConfig", "PPOConfig", "RunnerConfig", "TrainConfig"),
    "distill": ("DAggerBuffer", "Distillation", "distillation_loss"),
    "distill_runner": ("DistillRunner",),
    "export": ("export_checkpoint", "export_onnx", "export_torchscript"),
    "model": ("ActorCritic", "DeterministicPolicy", "EmpiricalNormalization"),
    "parallel": ("Collective", "SingleProcess", "TorchDistributed"),
    "runner": ("OnPolicyRunner",),
    "seeding": ("seed_everything",),
    "storage": ("MiniBatch", "RolloutStorage", "bootstrap_timeouts"),
    "vecenv": ("VecEnv",),
}
# (warpfall.lazy does this for the other packages; ppo/ imports nothing else of warpfall)
_MODULE_OF = {name: module for module, names in _WHERE.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name: str):
    if name in _MODULE_OF:
        return getattr(importlib.import_module(f"{__name__}.{_MODULE_OF[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
