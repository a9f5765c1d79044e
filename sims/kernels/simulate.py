"""Simulations of the torque-aware viability filter on torque-limited plants.

One diagram: ``MultibodyPlant`` (continuous) <- ``Saturation`` (effort limits) <-
``TorqueViabilityFilter`` <- a reckless desired acceleration (sinusoids that drive the joints
into their limits), with a bounded torque disturbance on the plant's generalized-force input.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import MeshcatVisualizer
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Saturation, Sine, VectorLogSink
from robust_dexterity.synthesis.kernels import CertifiedInvariantSet
from robust_dexterity.systems.acceleration_plant import HeldDisturbance
from robust_dexterity.systems.torque_viability_filter import TorqueViabilityFilter


@dataclass
class TorqueLimitedHandles:
    plant: object
    scene_graph: object
    filter: TorqueViabilityFilter
    saturation: Saturation
    state_log: VectorLogSink
    command_log: VectorLogSink  # the filter's torque (before saturation)
    applied_log: VectorLogSink  # after saturation


def build_torque_limited_diagram(
    add_model: Callable,
    certified: CertifiedInvariantSet,
    *,
    desired_amplitude: float = 30.0,
    disturbance_kind: str = "random",
    seed: int = 0,
    meshcat=None,
):
    """The diagram of this module; ``add_model(plant)`` adds the robot before ``Finalize``.
    Returns ``(diagram, handles)``."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    add_model(plant)
    plant.Finalize()
    n = plant.num_velocities()
    torque_filter = builder.AddSystem(TorqueViabilityFilter(plant, certified))
    torque_filter.set_name("torque_viability_filter")
    saturation = builder.AddSystem(
        Saturation(plant.GetEffortLowerLimits(), plant.GetEffortUpperLimits())
    )
    saturation.set_name("effort_saturation")
    # incommensurate frequencies so every joint hits both limits in many phase combinations
    desired = builder.AddSystem(
        Sine(
            amplitudes=np.full(n, desired_amplitude),
            frequencies=2.0 * np.pi * np.resize([0.7, 1.13, 1.61, 2.3], n),
            phases=np.zeros(n),
        )
    )
    desired.set_name("reckless_desired_acceleration")
    disturbance = builder.AddSystem(
        HeldDisturbance(certified.torque_disturbance, certified.dt, disturbance_kind, seed=seed)
    )
    disturbance.set_name("torque_disturbance")
    builder.Connect(plant.get_state_output_port(), torque_filter.GetInputPort("state"))
    builder.Connect(desired.get_output_port(0), torque_filter.GetInputPort("desired_acceleration"))
    builder.Connect(torque_filter.GetOutputPort("torque"), saturation.get_input_port())
    builder.Connect(saturation.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(plant.get_state_output_port(), disturbance.GetInputPort("state"))
    builder.Connect(
        disturbance.GetOutputPort("disturbance"), plant.get_applied_generalized_force_input_port()
    )
    state_log = builder.AddSystem(VectorLogSink(2 * n))
    command_log = builder.AddSystem(VectorLogSink(n))
    applied_log = builder.AddSystem(VectorLogSink(n))
    builder.Connect(plant.get_state_output_port(), state_log.get_input_port())
    builder.Connect(torque_filter.GetOutputPort("torque"), command_log.get_input_port())
    builder.Connect(saturation.get_output_port(), applied_log.get_input_port())
    if meshcat is not None:
        MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat)
    diagram = builder.Build()
    return diagram, TorqueLimitedHandles(
        plant, scene_graph, torque_filter, saturation, state_log, command_log, applied_log
    )


@dataclass
class TorqueLimitedRun:
    times: np.ndarray
    q: np.ndarray  # (T, n)
    v: np.ndarray
    commanded_torque: np.ndarray
    applied_torque: np.ndarray
    max_limit_violation: float  # rad or rad/s beyond the joint limits (0 if kept)
    left_certified_set: bool
    saturation_acted: bool


def simulate_torque_limited(
    add_model: Callable,
    certified: CertifiedInvariantSet,
    q0,
    v0,
    duration: float = 3.0,
    *,
    seed: int = 0,
    disturbance_kind: str = "random",
    meshcat=None,
) -> TorqueLimitedRun:
    """Runs the diagram from ``(q0, v0)`` (which should be in the certified set) and reports
    whether the joint limits and the set were kept and whether the saturation ever clipped."""
    diagram, h = build_torque_limited_diagram(
        add_model, certified, seed=seed, disturbance_kind=disturbance_kind, meshcat=meshcat
    )
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = h.plant.GetMyMutableContextFromRoot(context)
    h.plant.SetPositions(plant_context, np.asarray(q0, dtype=float))
    h.plant.SetVelocities(plant_context, np.asarray(v0, dtype=float))
    integrator = simulator.get_mutable_integrator()
    integrator.set_maximum_step_size(certified.dt / 4.0)
    integrator.set_target_accuracy(1e-8)
    if meshcat is not None:
        meshcat.StartRecording()
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    log = h.state_log.FindLog(context)
    n = h.plant.num_velocities()
    x = log.data().T
    q, v = x[:, :n], x[:, n:]
    limits = certified.limits
    violation = max(
        float(np.max(q - limits.q_max)),
        float(np.max(limits.q_min - q)),
        float(np.max(np.abs(v) - limits.v_max)),
        0.0,
    )
    commanded = h.command_log.FindLog(context).data().T
    applied = h.applied_log.FindLog(context).data().T
    return TorqueLimitedRun(
        times=log.sample_times(),
        q=q,
        v=v,
        commanded_torque=commanded,
        applied_torque=applied,
        max_limit_violation=violation,
        # a 1e-7 tolerance: the continuous integrator's error, not the filter's
        left_certified_set=bool(not np.all(certified.contains(q, v, tol=1e-7))),
        saturation_acted=bool(np.any(np.abs(commanded - applied) > 1e-9)),
    )
