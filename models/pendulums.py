"""The pendulums of the torque-limited viability study (thesis Sec. 3.3.3, docs/kernels.md).

``add_simple_pendulum`` builds the thesis' point-mass pendulum in code (its length is a
parameter: the thesis prints l = 1.5 m, its reported numbers fit l = 2.0 m);
``add_double_pendulum`` parses ``double_pendulum.sdf``. Both hang from the world with
``q = 0`` pointing down and gravity along -z, so gravity's torque is ``-m g l sin(q)``: the
thesis' ``g(q) = m l g sin(q)`` of eq. (3.14).
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.tree import RevoluteJoint, RotationalInertia, SpatialInertia
from robust_dexterity.models import add_package_sdf, make_parser
from robust_dexterity.models.checks import check_positive

DOUBLE_PENDULUM_SDF = "double_pendulum.sdf"


def add_simple_pendulum(
    plant, *, mass: float = 1.5, length: float = 1.5, torque_limit: float = 15.0
):
    """A point mass ``mass`` at ``length`` below a revolute joint about y, with an actuator of
    effort limit ``torque_limit``; returns the joint. ``M(q) = m l^2`` exactly (no rotational
    inertia), as in eq. (3.14)."""
    check_positive("mass", mass, "kg")
    check_positive("length", length, "m")
    check_positive("torque_limit", torque_limit, "N m")
    inertia = SpatialInertia.MakeFromCentralInertia(
        mass, np.array([0.0, 0.0, -length]), RotationalInertia(0.0, 0.0, 0.0)
    )
    body = plant.AddRigidBody("pendulum", inertia)
    joint = plant.AddJoint(
        RevoluteJoint("hinge", plant.world_frame(), body.body_frame(), np.array([0.0, 1.0, 0.0]))
    )
    plant.AddJointActuator("hinge_motor", joint, effort_limit=torque_limit)
    return joint


def add_double_pendulum(plant):
    """Parses ``double_pendulum.sdf`` (joints ``shoulder`` and ``elbow``; the SDF ``effort``
    limits, 25 and 10 N m, become the actuators' effort limits); returns the model instance."""
    (instance,) = add_package_sdf(make_parser(plant), DOUBLE_PENDULUM_SDF)
    return instance
