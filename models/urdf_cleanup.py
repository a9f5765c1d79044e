"""Make a URDF from ``example-robot-data`` usable by Drake for the viability studies.

The robots of that package share the same few problems for Drake, so the fixes live here once
(used by :mod:`models.baxter` and :mod:`models.robots`):

* ``.DAE`` collision meshes do not parse in Drake (collision meshes must be .obj/.vtk/.gltf):
  they are dropped (``.DAE`` *visual* meshes stay; they render in Meshcat). With
  ``collision_geometry=False`` every collision shape goes (the studies model no contact).
* Joints that do not move in a study (grippers, heads) become ``fixed``; their ``<limit>``,
  ``<mimic>``, ``<dynamics>`` and ``<axis>`` go with them, so no mimic constraint is left over.
* ``<transmission>`` tags are dropped (actuators are added uniformly by the loaders, with the
  URDF effort limits) and Gazebo-only tags are dropped (they only make parser warnings).
* A material defined twice (Kinova) keeps its first definition (Drake refuses redefinitions).
* Optionally, ``continuous`` joints become ``revolute`` with the ``lower``/``upper`` that the
  URDF's own ``<limit>`` tag states (Kinova's URDF marks three joints continuous but gives them
  +-2 pi there); a continuous joint without such a tag is an error naming it.

The text is rebuilt in memory (the package files are never modified, nothing is written).
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np


@dataclasses.dataclass(frozen=True)
class UrdfCleanup:
    """What a cleanup changed, so tests and docs can state it exactly."""

    dropped_collision_meshes: tuple[str, ...]
    welded_joints: tuple[str, ...]
    dropped_transmissions: tuple[str, ...]
    continuous_made_revolute: tuple[str, ...] = ()


@dataclasses.dataclass(frozen=True)
class UrdfLimits:
    """Per-joint limits as a URDF's ``<limit>`` tags state them (in the order asked for)."""

    names: tuple[str, ...]
    q_min: np.ndarray  # rad (m for prismatic joints)
    q_max: np.ndarray
    v_max: np.ndarray  # rad/s
    effort: np.ndarray  # N m (N)


def clean_urdf(
    root: ET.Element,
    moving_joints: Iterable[str],
    *,
    collision_geometry: bool = False,
    continuous_as_revolute: bool = False,
    order_key: Callable[[ET.Element], int] | None = None,
) -> UrdfCleanup:
    """Applies the fixes of the module docstring to ``root`` (in place); returns what changed.

    ``moving_joints``: the joints that keep their type; every other non-fixed joint is welded.
    ``order_key``: optional sort key over the top-level elements (stable), e.g. to list one arm's
    links first so Drake numbers its joints first.
    """
    moving = set(moving_joints)
    names = {j.get("name") for j in root.findall("joint")}
    missing = sorted(moving - names)
    if missing:
        raise ValueError(f"the URDF has no joints {missing}; its joints are {sorted(names)}")

    dropped_meshes = []
    for link in root.findall("link"):
        for collision in link.findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is not None and mesh.get("filename", "").lower().endswith(".dae"):
                dropped_meshes.append(mesh.get("filename").rsplit("/", 1)[-1])
                link.remove(collision)
            elif not collision_geometry:
                link.remove(collision)

    welded, made_revolute = [], []
    for joint in root.findall("joint"):
        name = joint.get("name")
        kind = joint.get("type")
        if kind != "fixed" and name not in moving:
            joint.set("type", "fixed")
            for tag in ("limit", "mimic", "dynamics", "axis"):
                for child in joint.findall(tag):
                    joint.remove(child)
            welded.append(name)
        elif kind == "continuous" and continuous_as_revolute:
            limit = joint.find("limit")
            if limit is None or limit.get("lower") is None or limit.get("upper") is None:
                raise ValueError(
                    f"continuous joint {name!r} has no lower/upper in its <limit> tag; "
                    "give it position limits explicitly"
                )
            joint.set("type", "revolute")
            made_revolute.append(name)
        for child in joint.findall("safety_controller"):  # ROS-only, a parser warning
            joint.remove(child)
        if name in moving and joint.find("mimic") is not None:
            raise ValueError(f"joint {name!r} mimics another joint; weld it or filter its master")

    dropped_transmissions = []
    for transmission in root.findall("transmission"):
        dropped_transmissions.append(transmission.get("name"))
        root.remove(transmission)
    for gazebo in root.findall("gazebo"):
        root.remove(gazebo)

    if order_key is not None:
        elements = list(root)
        for element in elements:
            root.remove(element)
        for element in sorted(elements, key=order_key):
            root.append(element)
    # Kinova's URDF defines material 'carbon_fiber' twice with different colours, which Drake
    # refuses: later definitions become references to the first one.
    defined = set()
    for material in root.iter("material"):
        name = material.get("name")
        if name and (material.find("color") is not None or material.find("texture") is not None):
            if name in defined:
                for child in list(material):
                    material.remove(child)
            defined.add(name)

    return UrdfCleanup(
        tuple(dropped_meshes), tuple(welded), tuple(dropped_transmissions), tuple(made_revolute)
    )


def read_urdf_limits(path: Path, joint_names: Iterable[str]) -> UrdfLimits:
    """The ``<limit>`` values of ``joint_names`` in ``path`` (a missing tag or value is an error
    naming the joint)."""
    robot = ET.parse(path).getroot()
    by_name = {joint.get("name"): joint for joint in robot.findall("joint")}
    names = tuple(joint_names)
    rows = []
    for name in names:
        if name not in by_name:
            raise RuntimeError(f"{Path(path).name} has no joint {name!r}")
        limit = by_name[name].find("limit")
        if limit is None:
            raise RuntimeError(f"{Path(path).name} gives joint {name!r} no <limit>")
        row = []
        for key in ("lower", "upper", "velocity", "effort"):
            if limit.get(key) is None:
                raise RuntimeError(f"{Path(path).name}: joint {name!r} has no <limit {key}=...>")
            row.append(float(limit.get(key)))
        rows.append(row)
    table = np.array(rows, dtype=float).reshape(len(names), 4)
    return UrdfLimits(names, *(table[:, i].copy() for i in range(4)))
