"""The physics of ``world_count`` robots: one Newton model of replicated worlds on a shared ground,
its MuJoCo Warp solver, the collision pipeline and the ground-contact sensor.

:func:`make_solver` is also how the MJCF export (:mod:`warpfall.sim.mjc`) compiles the same model,
so that both read the solver settings of :class:`~warpfall.sim.config.EnvConfig` from one place.
"""

from __future__ import annotations

from dataclasses import dataclass

import newton
import warp as wp

from warpfall.sim.config import EnvConfig


def make_solver(model: newton.Model, cfg: EnvConfig, **options) -> newton.solvers.SolverMuJoCo:
    """The MuJoCo Warp solver of ``model`` with ``cfg``'s solver settings (iterations, tolerance,
    Jacobian, buffer sizes, cone and impedance ratio where set); ``options`` go to
    :class:`~newton.solvers.SolverMuJoCo` besides."""
    return newton.solvers.SolverMuJoCo(
        model,
        iterations=cfg.solver_iterations,
        ls_iterations=cfg.solver_ls_iterations,
        tolerance=cfg.solver_tolerance,
        jacobian=cfg.jacobian,
        njmax=cfg.njmax,
        nconmax=cfg.nconmax,
        **{k: v for k, v in (("cone", cfg.cone), ("impratio", cfg.impratio)) if v is not None},
        **options,
    )


@dataclass
class Worlds:
    """The simulation objects of :func:`build_worlds` (Newton's, unwrapped)."""

    model: newton.Model
    solver: newton.solvers.SolverMuJoCo
    state_0: newton.State
    state_1: newton.State
    control: newton.Control
    pipeline: newton.CollisionPipeline
    contacts: newton.Contacts
    observables: object  # the solver's exported contact forces
    sensor: newton.sensors.SensorContact  # ground force on every body of every world


def worlds_builder(
    robot_builder: newton.ModelBuilder, count: int, contact_gap: float | None = None
) -> newton.ModelBuilder:
    """``count`` copies of ``robot_builder`` in separate worlds over one ground plane, added last;
    ``contact_gap`` [m] the ground's detection distance (``None``: Newton's default)."""
    builder = newton.ModelBuilder(up_axis=newton.Axis.Z)
    newton.solvers.SolverMuJoCo.register_custom_attributes(builder)
    builder.replicate(robot_builder, count)
    if contact_gap is not None:
        builder.rigid_gap = contact_gap
    builder.add_ground_plane()
    return builder


def build_worlds(robot_builder: newton.ModelBuilder, cfg: EnvConfig, device: str) -> Worlds:
    """The model of :func:`worlds_builder` with ``cfg.world_count`` worlds on ``device``, its solver,
    two states, the control, the contacts and a sensor of the ground's force on every body."""
    builder = worlds_builder(robot_builder, cfg.world_count, cfg.contact_gap)
    with wp.ScopedDevice(device):
        model = builder.finalize(device=device)
        solver = make_solver(model, cfg)
        state_0, state_1, control = model.state(), model.state(), model.control()
        pipeline = newton.CollisionPipeline(
            model, rigid_contact_max=solver.get_max_contact_count(), soft_contact_max=0
        )
        contacts = pipeline.contacts()
        observables = solver.observables(kinds={solver.ObservableKind.CONTACT_F}, contacts=contacts)
        sensor = newton.sensors.SensorContact(
            model,
            sensing_bodies=list(range(cfg.world_count * robot_builder.body_count)),
            counterpart_shapes=[model.shape_count - 1],  # the ground, added last
            measure_total=False,
            request_contact_attributes=False,
        )
        return Worlds(model, solver, state_0, state_1, control, pipeline, contacts, observables, sensor)
