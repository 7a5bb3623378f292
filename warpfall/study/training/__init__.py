"""Training of the paper's four methods: the engine of ``train.py``.

``args`` (what to train and its checks), ``scenario`` (configs, pose boxes, env), ``rundir`` (run
directories, ``config.json``, exports), ``curriculum`` (the curriculum's schedule) and ``run`` (the
methods, from parsed flags to finished runs; its docstring describes them).
"""

from warpfall.study.training.args import (
    BASELINE_ITERATIONS,
    CLUSTER_ITERATIONS,
    CONFIG_FILE,
    CPU_MINI_BATCH,
    CPU_NUM_ENVS,
    CURRICULUM_FILE,
    CURRICULUM_MAX_ITERATIONS,
    CURRICULUM_THRESHOLD,
    MODES,
    MOTIVATING_ITERATIONS,
    MOTIVATING_JOINTS,
    POLICIES,
    POLICY_FILE,
    RUNS,
    USER_ERRORS,
    TrainArgs,
    TrainError,
    TrainingInterrupted,
    default_mini_batch,
    load_args_clustering,
    method_name,
    resolve_args,
)
from warpfall.study.training.curriculum import (
    R_EB_SCALAR,
    Curriculum,
    curriculum_callback,
    load_curriculum,
    settle_iterations,
)
from warpfall.study.training.run import args_from_cli, train
from warpfall.study.training.rundir import MANIFEST_FILE, prepare_run_dir, read_config
from warpfall.study.training.scenario import make_env, run_configs, scenario_data

__all__ = [
    "BASELINE_ITERATIONS", "CLUSTER_ITERATIONS", "CONFIG_FILE", "CPU_MINI_BATCH", "CPU_NUM_ENVS",
    "CURRICULUM_FILE", "CURRICULUM_MAX_ITERATIONS", "CURRICULUM_THRESHOLD", "MANIFEST_FILE", "MODES",
    "MOTIVATING_ITERATIONS", "MOTIVATING_JOINTS", "POLICIES", "POLICY_FILE", "RUNS", "R_EB_SCALAR",
    "USER_ERRORS", "Curriculum", "TrainArgs", "TrainError", "TrainingInterrupted", "args_from_cli",
    "curriculum_callback", "default_mini_batch", "load_args_clustering", "load_curriculum", "make_env",
    "method_name", "prepare_run_dir", "read_config", "resolve_args", "run_configs", "scenario_data",
    "settle_iterations", "train",
]
