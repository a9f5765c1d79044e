"""The one-link, one-revolute-joint model of the single-joint study (thesis Section 2.4.1)."""

from __future__ import annotations

from pydrake.multibody.plant import MultibodyPlant
from robust_dexterity.models import add_package_sdf, make_parser

SINGLE_JOINT_SDF = "single_joint.sdf"
TIP_FRAME = "tip"  # the link's free end, an end-effector frame for task-space tests


def add_single_joint(plant: MultibodyPlant):
    """Adds the model (joint about world z, so gravity exerts no torque); returns its instance."""
    (instance,) = add_package_sdf(make_parser(plant), SINGLE_JOINT_SDF)
    return instance
