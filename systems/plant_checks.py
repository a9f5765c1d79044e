"""Checks shared by the systems that drive a MultibodyPlant joint by joint."""

from __future__ import annotations

import numpy as np


def require_one_actuator_per_velocity(plant, who: str) -> int:
    """Raises unless ``plant`` is finalized with an identity actuation matrix (one actuator per
    velocity, in velocity order), the layout in which a torque vector indexes like ``v``.
    Returns the number of velocities."""
    if not plant.is_finalized():
        raise ValueError(f"{who} needs a finalized MultibodyPlant")
    nv = plant.num_velocities()
    actuation = plant.MakeActuationMatrix()
    if actuation.shape != (nv, nv) or not np.array_equal(actuation, np.eye(nv)):
        raise ValueError(
            f"{who} needs one actuator per velocity in velocity order "
            f"(the actuation matrix {actuation.shape} is not the identity)"
        )
    return nv
