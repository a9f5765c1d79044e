"""Systems that drive a plant joint by joint refuse plants they cannot drive, with the reason."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia, UnitInertia
from robust_dexterity.systems.acceleration_plant import InverseDynamicsTorque
from robust_dexterity.systems.plant_checks import require_one_actuator_per_velocity


def _pendulum(actuated: bool, finalize: bool = True) -> MultibodyPlant:
    plant = MultibodyPlant(0.0)
    link = plant.AddRigidBody(
        "link", SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    )
    joint = plant.AddJoint(
        RevoluteJoint("pin", plant.world_frame(), link.body_frame(), [0.0, 0.0, 1.0])
    )
    if actuated:
        plant.AddJointActuator("motor", joint)
    if finalize:
        plant.Finalize()
    return plant


def test_actuated_plant_passes():
    assert require_one_actuator_per_velocity(_pendulum(actuated=True), "test") == 1


def test_unactuated_plant_is_refused_with_the_reason():
    with pytest.raises(ValueError, match=r"InverseDynamicsTorque needs one actuator per velocity"):
        InverseDynamicsTorque(_pendulum(actuated=False), dt=0.01)


def test_unfinalized_plant_is_refused():
    with pytest.raises(ValueError, match="finalized"):
        require_one_actuator_per_velocity(_pendulum(actuated=True, finalize=False), "filter")
