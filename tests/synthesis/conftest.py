"""Fixtures shared by the synthesis tests."""

import pytest
from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models.pendulums import add_double_pendulum
from robust_dexterity.synthesis.intervals import PlantIntervalDynamics


@pytest.fixture(scope="module")
def double_pendulum():
    """The double pendulum's float plant and its interval dynamics."""
    plant = MultibodyPlant(0.0)
    add_double_pendulum(plant)
    plant.Finalize()
    return plant, PlantIntervalDynamics(plant)
