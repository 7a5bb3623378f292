"""Hand-written PPO (rsl_rl-style defaults) for vectorised torch environments.

Self-contained: it imports torch, NumPy, TensorBoard and tqdm, nothing else of warpfall. Multi-process
(data-parallel) training goes through the :class:`Collective` its caller passes in.
"""

from warpfall.ppo.algorithm import PPO, adaptive_learning_rate, gaussian_kl
from warpfall.ppo.checkpoint import CheckpointError, find_latest_checkpoint, load_policy, read_checkpoint
from warpfall.ppo.config import PolicyConfig, PPOConfig, RunnerConfig, TrainConfig
from warpfall.ppo.export import export_checkpoint, export_onnx, export_torchscript
from warpfall.ppo.model import ActorCritic, DeterministicPolicy, EmpiricalNormalization
from warpfall.ppo.parallel import Collective, SingleProcess, TorchDistributed
from warpfall.ppo.runner import OnPolicyRunner
from warpfall.ppo.seeding import seed_everything
from warpfall.ppo.storage import MiniBatch, RolloutStorage, bootstrap_timeouts
from warpfall.ppo.vecenv import VecEnv

__all__ = [
    "PPO",
    "ActorCritic",
    "CheckpointError",
    "Collective",
    "DeterministicPolicy",
    "EmpiricalNormalization",
    "MiniBatch",
    "OnPolicyRunner",
    "PPOConfig",
    "PolicyConfig",
    "RolloutStorage",
    "RunnerConfig",
    "SingleProcess",
    "TorchDistributed",
    "TrainConfig",
    "VecEnv",
    "adaptive_learning_rate",
    "bootstrap_timeouts",
    "export_checkpoint",
    "export_onnx",
    "export_torchscript",
    "find_latest_checkpoint",
    "gaussian_kl",
    "load_policy",
    "read_checkpoint",
    "seed_everything",
]
