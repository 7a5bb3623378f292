"""``train.py --distill FOLDER``: one student with the paper's network imitates the multi-policy.

The student (:class:`~warpfall.ppo.PolicyConfig`'s ``[512, 256, 128]`` ELU, the 52 base
observations, no cluster id) acts on the single policy's scenario (every pose joint uniform in
its whole range, :func:`~warpfall.study.training.scenario.pose_boxes`); each world's state is
labelled by the member of its start pose's cluster (:mod:`warpfall.study.training.teacher`), and
the student's mean action regresses on the label: DAgger (:mod:`warpfall.ppo.distill`), the teacher
acting with probability β early on (``--beta-iterations``, 10 by default). The critic is fitted to
the student's returns on the same rollouts (``DistillConfig.train_critic``).

``--randomize`` perturbs the worlds as for PPO: the student then learns the members' answers to
the perturbed states they see (noisy observations, delayed actions); it cannot learn to do better
than its teachers under a perturbation they were not trained for.

The run directory is a PPO run's (:mod:`warpfall.study.training.rundir`): ``config.json`` (with
``distill``, the DistillConfig, and ``teacher``, the member files and their sha256),
``model_<it>.pt`` (a student :class:`~warpfall.ppo.ActorCritic`), the latest DAgger buffer
``dagger_buffer_<it>.pt``, TensorBoard events (``Loss/distillation``, ``Loss/distillation_rollout``,
``Distill/beta``, ...), then ``policy.pt``/``.onnx`` and the policy file, which
``evaluate.py --method student=RUN_DIR/policy_file.pt`` reads. ``--resume`` continues exactly on
the toy env of the tests; the FallEnv has no state to restore, so a resumed run starts new episodes
(seed + first iteration), as a resumed PPO run does. One process only.
"""

from __future__ import annotations

import dataclasses

from warpfall import distributed
from warpfall.ppo import DistillConfig, DistillRunner, TrainConfig
from warpfall.sim.scenarios import pose_grid
from warpfall.study.training.args import (
    DISTILL_ITERATIONS,
    TrainArgs,
    TrainError,
    check_args,
    log,
    method_name,
)
from warpfall.study.training.resolve import load_args_clustering, resolve_args, train_device
from warpfall.study.training.run import learn_to_the_end
from warpfall.study.training.rundir import continue_run, env_config_from, finish, last_iteration, new_run
from warpfall.study.training.scenario import make_env
from warpfall.study.training.teacher import GatedTeacher, Teacher, load_teacher


def distill_config(args: TrainArgs) -> DistillConfig:
    return DistillConfig(beta_iterations=args.beta_iterations)


def resolve_distill_args(args: TrainArgs) -> tuple[TrainArgs, Teacher]:
    """``args`` with every default filled in (``runs/student``, 300 iterations) and the checked
    teacher; every refusal comes before a run directory is touched."""
    check_args(args)
    teacher = load_teacher(args.distill, load_args_clustering(args), args.clustering)
    iterations = args.iterations if args.iterations is not None else DISTILL_ITERATIONS
    return resolve_args(dataclasses.replace(args, k=teacher.k, iterations=iterations)), teacher


def train_distill(args: TrainArgs):
    """Distil ``args.distill`` into a student (fresh or ``args.resume``); returns the policy file."""
    if distributed.dist_info(args.device).distributed:
        raise TrainError("--distill trains in one process; start it without torchrun")
    fresh = not args.resume
    if fresh:
        args, teacher = resolve_distill_args(args)
        record = new_run(args, extra={"distill": distill_config(args).to_dict(), "teacher": teacher.record()})
    else:
        check_args(args)
        args = dataclasses.replace(args, device=train_device(args.device))
        teacher = load_teacher(args.distill, load_args_clustering(args), args.clustering)
        record = continue_run(args)
        stored = record.get("teacher", {}).get("sha256")
        if stored != teacher.record()["sha256"]:
            raise TrainError(
                f"--resume {args.run_dir}: the member files of {args.distill} are not the ones this "
                "student was distilled from (their sha256 differ); restore them, or start a new run"
            )
    if last_iteration(args.run_dir) == args.iterations - 1:
        log(f"{args.run_dir} has finished its {args.iterations} iterations")
        return finish(args, record)
    env_cfg = env_config_from(record)
    env = make_env(args, env_cfg, record["scenario"])  # mode single: every joint random
    clustering = load_args_clustering(args)
    env.set_cluster_lookup(pose_grid().values, clustering.result(teacher.k).labels)
    gate = GatedTeacher(teacher.members, env.cluster_id, env_cfg.action_clip).to(env.device)
    runner = DistillRunner(
        env,
        gate,
        TrainConfig.from_dict(record["train"]),
        DistillConfig.from_dict(record["distill"]),
        run_dir=args.run_dir,
        device=env.device,
    )
    if last_iteration(args.run_dir) >= 0:
        log(f"resuming from {runner.resume(args.run_dir)}")
        if not runner.buffer_restored:
            log("warning: no DAgger buffer beside that checkpoint: the buffer starts empty")
        env.cfg.seed = args.seed + runner.iteration  # new episodes, not a replay
    log(
        f"{method_name(args)}: DAgger iterations {runner.iteration}..{args.iterations - 1} of {teacher.k} "
        f"members with {args.num_envs} envs on {args.device} -> {args.run_dir}"
    )
    learn_to_the_end(runner, args)
    return finish(args, record)
