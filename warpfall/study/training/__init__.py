"""Training of the paper's four methods: the engine of ``train.py``.

``args`` (what to train, its cheap checks), ``resolve`` (the defaults that need the device and the
clustering), ``scenario`` (configs, pose boxes, env), ``rundir`` (run directories, ``config.json``,
exports), ``curriculum`` (the curriculum's schedule) and ``run`` (the methods, from parsed flags to
finished runs; its docstring describes them), ``distill`` and ``teacher`` (``--distill``: a
student imitating the multi-policy), ``finetune`` (``--finetune``: PPO from that student).

The names below are loaded on first use, so that ``train.py --help`` reads ``args`` without
importing the simulator or torch.
"""

from warpfall.lazy import lazy_names

_WHERE = {
    "args": (
        "CONFIG_FILE",
        "CPU_MINI_BATCH",
        "CPU_NUM_ENVS",
        "CURRICULUM_FILE",
        "CURRICULUM_THRESHOLD",
        "DISTILL_ITERATIONS",
        "FINETUNE_ITERATIONS",
        "FINETUNE_NOISE_STD",
        "MODES",
        "MOTIVATING_JOINTS",
        "POLICIES",
        "POLICY_FILE",
        "RUNS",
        "TrainArgs",
        "TrainError",
        "TrainingInterrupted",
        "method_name",
    ),
    "resolve": ("default_mini_batch", "load_args_clustering", "resolve_args"),
    "curriculum": (
        "R_EB_SCALAR",
        "Curriculum",
        "curriculum_callback",
        "load_curriculum",
        "settle_iterations",
    ),
    "rundir": ("MANIFEST_FILE", "prepare_run_dir", "read_config"),
    "run": ("USER_ERRORS", "args_from_cli", "train"),
    "scenario": ("make_env", "run_configs", "scenario_data"),
    "distill": ("resolve_distill_args", "train_distill"),
    "finetune": ("resolve_finetune_args", "start_from_student"),
    "teacher": ("GatedTeacher", "load_teacher"),
}
__getattr__, __all__ = lazy_names(__name__, _WHERE)
