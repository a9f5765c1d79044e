"""Effort-derived acceleration limits: the actuators CAN deliver every acceleration in the bound
box at every sampled state of the joint box (Drake's exact M and inverse dynamics)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import pendulums, robots
from robust_dexterity.synthesis.torque_bounds import (
    _PlantDynamics,
    derive_acceleration_limits,
    sample_states,
)
from robust_dexterity.systems.robot_filter import robot_joints


def _worst_torque_ratio(plant, rj, a_max, v_max, count, seed):
    """max over fresh states and over the vertices of [-a, a] of |tau_i| / effort_i."""
    dyn = _PlantDynamics(plant, rj.velocity_indices, rj.position_indices)
    q, v = sample_states(
        rj.limits.q_min, rj.limits.q_max, v_max, count, np.random.default_rng(seed)
    )
    worst = 0.0
    for qk, vk in zip(q, v, strict=True):
        M, h = dyn.at(qk, vk)
        reach = np.abs(M) @ a_max  # max over the box's vertices of |(M a)_i|
        worst = max(worst, float(np.max((np.abs(h) + reach) / rj.effort)))
    return worst


def _args(rj):
    L = rj.limits
    return (
        rj.velocity_indices,
        rj.position_indices,
        L.q_min,
        L.q_max,
        L.v_max,
        rj.effort,
        rj.damping,
    )


def test_interval_bounds_are_deliverable_everywhere_on_the_double_pendulum():
    plant = MultibodyPlant(0.0)
    instance = pendulums.add_double_pendulum(plant)
    plant.Finalize()
    rj = robot_joints(plant, instance, 1.0)
    derived = derive_acceleration_limits(plant, *_args(rj), method="interval")
    assert derived.certified and np.all(derived.a_max > 0.0)
    # 4000 states, corners included; every vertex of the acceleration box.
    assert _worst_torque_ratio(plant, rj, derived.a_max, rj.limits.v_max, 4000, 7) <= 1.0
    # Not vacuous: the sampled exact scale is larger, and 1.3x the bound is not deliverable.
    assert derived.sampled_scale > derived.scale
    assert (
        _worst_torque_ratio(
            plant, rj, 1.3 * derived.sampled_scale * derived.direction, rj.limits.v_max, 4000, 7
        )
        > 1.0
    )


def test_finer_cells_are_less_conservative():
    plant = MultibodyPlant(0.0)
    instance = pendulums.add_double_pendulum(plant)
    plant.Finalize()
    rj = robot_joints(plant, instance, 1.0)
    coarse = derive_acceleration_limits(plant, *_args(rj), method="interval", iterations=0)
    fine = derive_acceleration_limits(plant, *_args(rj), method="interval", iterations=10)
    assert 0.0 < coarse.scale < fine.scale <= fine.sampled_scale


@pytest.mark.parametrize("name, fraction", [("ur5", 0.25), ("kinova", 1.0), ("panda", 0.1)])
def test_certified_bounds_are_deliverable_on_the_arms(name, fraction):
    # The certificate on the arms' whole position box (one cell, no splitting: seconds), and
    # Drake's exact torques at 3000 fresh states of the box (a quarter at |v| = v_max, q
    # anywhere) at every vertex of the certified acceleration box.
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, name)
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=h.position_limits)
    derived = derive_acceleration_limits(
        plant,
        *_args(rj),
        method="interval",
        samples=300,
        refine=2,
        iterations=0,
        velocity_fraction=fraction,
    )
    assert derived.certified and derived.certificate.frozen == (0,)
    assert 0.05 * derived.sampled_scale < derived.scale < derived.sampled_scale
    v_max = fraction * rj.limits.v_max
    assert _worst_torque_ratio(plant, rj, derived.a_max, v_max, 3000, 13) <= 1.0


@pytest.mark.parametrize("name", ["ur5", "kinova"])
def test_sampled_bounds_hold_on_fresh_states(name):
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, name)
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=h.position_limits)
    derived = derive_acceleration_limits(plant, *_args(rj), samples=1000, refine=2)
    assert not derived.certified
    assert _worst_torque_ratio(plant, rj, derived.a_max, rj.limits.v_max, 2000, 11) <= 1.0


def test_interval_method_says_when_it_cannot_certify_an_arm_and_missing_efforts():
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, "panda")
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=h.position_limits)
    with pytest.raises(ValueError, match="certified no positive acceleration"):
        derive_acceleration_limits(
            plant,
            *_args(rj),
            method="interval",
            samples=10,
            refine=0,
            iterations=0,
            velocity_fraction=0.5,
        )
    args = list(_args(rj))
    args[5] = np.full(7, np.inf)
    with pytest.raises(ValueError, match="no finite effort limit"):
        derive_acceleration_limits(plant, *args)


def test_panda_efforts_cannot_hold_all_joints_at_full_speed():
    # A finding, not a defect: with every joint at v_max at once, Coriolis torques exceed the
    # wrists' 12 N m; over half the speed range the bounds exist.
    plant = MultibodyPlant(0.0)
    h = robots.add_robot(plant, "panda")
    rj = robot_joints(plant, h.model_instance, 1.0, position_limits=h.position_limits)
    with pytest.raises(ValueError, match="cannot hold"):
        derive_acceleration_limits(plant, *_args(rj), samples=500, refine=3)
    half = derive_acceleration_limits(
        plant, *_args(rj), samples=500, refine=3, velocity_fraction=0.5
    )
    assert np.all(half.a_max > 0.0)
