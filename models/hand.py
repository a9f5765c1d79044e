"""The planar two-finger hand and its rectangular object (paper Sec. II and IV-B, eq. 30).

Two fingers with two revolute joints each, q = [q1 q2 q3 q4] (Assumption A.1 needs J_h square and
q_eq has four entries; the Fig. 4 caption's "three-degree-of-freedom fingers" contradicts both).
Finger 1 touches the object's +x face (contact 1 of G), finger 2 its -x face (contact 2).
Finger 2 is measured mirrored: its joint angles turn about -z from the -x axis, finger 1's about +z
from the +x axis, so both fingers bend "inwards" with positive angles as in q_eq.

Why finger 2 and not finger 1: with either choice the IC1/IC2 equations have an exact solution with
the same link lengths (the issue worked the finger-1-mirrored one, reproduced by
``solve_finger_geometry(0.0, mirrored=(True, False))`` in the tests), but with finger 1 mirrored the
distal links reach the contacts from inside the object (at IC2 they cut through it); mirroring
finger 2 puts both elbows outside the object, so each fingertip pushes its face from outside.

Each finger's base is mounted with a fixed tilt tau (``HandGeometry.mount_tilt``) of its zero-angle
direction: finger 1's proximal link points along e(q1 + tau), finger 2's along the mirror image of
e(q3 + tau). Without the tilt (tau = 0) the only exact solution of the IC1/IC2 grasp equations has
the fingers crossing each other below the object; tau = 9 deg gives a V-shaped hand (finger 1 on
the right, finger 2 on the left, at least 30 mm apart along the paper's motions; models/README.md).

Forward kinematics of the fingertip centre (SI units, S = I for finger 1, diag(-1, 1) for finger 2):

    p_i(q_a, q_b) = b_i + S (l_1 e(q_a + tau) + l_2 e(q_a + q_b + tau)),   e(phi) = (cos phi, sin phi).

The link lengths and bases solve the eight linear equations "the fingertip centre sits one fingertip
radius behind contact i, along its normal, at IC1 and at IC2" (see :func:`solve_finger_geometry`
and models/README.md). The hand lies in the world x-y plane; gravity (Drake's default, -z) is
perpendicular to it unless ``HandGeometry.gravity_in_plane`` puts a component along -y (A.3).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg
import yaml
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, PlanarJoint
from robust_dexterity.models import MODELS_DIR, add_package_sdf, make_parser
from robust_dexterity.models.checks import check_finite, check_positive, check_range

# Operating points of the paper, SI units (Sec. IV-B and IV-D).
Q_EQ = np.array([0.9250, 1.1170, 0.9250, 1.0647])  # rad, IC1 = design equilibrium
XO_EQ = np.array([-0.0175, 0.0665, 0.0])  # m, m, rad
Q_IC2 = np.array([0.6807, 1.7453, 0.6981, 1.7453])  # rad
XO_IC2 = np.array([-0.0175, 0.0365, 0.0])  # m, m, rad

R0 = 0.0175  # m, half-width of the object (eq. 30)
# rad, mounting tilt of both fingers' zero-angle directions (our choice, models/README.md): inside
# the band 5..20 deg where the fingers do not cross and the paper's motions stay reachable, with
# >= 30 mm between the fingers and sin(q_b) >= 0.76 (a well-conditioned J_h) along them.
MOUNT_TILT = math.radians(9.0)
FINGERTIP_RADIUS = 0.005  # m, our choice (the paper's fingers are drawn as lines)

# Contact points and outward face normals in the object frame at delta = 0 (read from G, eq. 30):
# contact 1 at (+r0, 0) with the finger pushing along -x; contact 2 at (-r0, -delta) pushing along +x.
OUTWARD_NORMALS = np.array([[1.0, 0.0], [-1.0, 0.0]])

HAND_DIR = MODELS_DIR / "hand"
FINGER_FILES = ("hand/finger_1.sdf", "hand/finger_2.sdf")
OBJECT_FILE = "hand/object.sdf"
FINGER_MIRRORED = (False, True)  # see the module docstring


def _unit(angle: float) -> np.ndarray:
    return np.array([math.cos(angle), math.sin(angle)])


def _check_mount_tilt(name: str, value: float) -> float:
    return check_range(name, value, -math.pi / 2, math.pi / 2, "rad", open_low=True, open_high=True)


def solve_finger_geometry(
    fingertip_radius: float = FINGERTIP_RADIUS,
    r0: float = R0,
    mirrored: tuple[bool, bool] = FINGER_MIRRORED,
    mount_tilt: float = MOUNT_TILT,
) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """Base point and link lengths (bx, by, l1, l2) of each finger, in m, such that the fingertip
    centres sit at contact + radius * outward normal for (Q_EQ, XO_EQ) and (Q_IC2, XO_IC2), with
    the zero-angle directions tilted by ``mount_tilt`` (rad).

    Forward kinematics is linear in (bx, by, l1, l2), so each finger is a 4x4 linear system
    (2 coordinates x 2 grasps). Raises ValueError naming the tilt if the solution has a
    non-positive length (the grasps are then unreachable with that tilt).
    """
    check_range("fingertip_radius", fingertip_radius, 0.0, r0, "m", open_high=True)  # [0, r0)
    _check_mount_tilt("mount_tilt", mount_tilt)
    mirror = np.diag([-1.0, 1.0])
    solutions = []
    for finger in range(2):
        rows, rhs = [], []
        for q, x_o in ((Q_EQ, XO_EQ), (Q_IC2, XO_IC2)):
            q_a, q_b = q[2 * finger : 2 * finger + 2]
            s = mirror if mirrored[finger] else np.eye(2)
            rows.append(
                np.column_stack(
                    [np.eye(2), s @ _unit(q_a + mount_tilt), s @ _unit(q_a + q_b + mount_tilt)]
                )
            )
            contact = np.array([r0, 0.0]) if finger == 0 else np.array([-r0, 0.0])
            rhs.append(x_o[:2] + contact + fingertip_radius * OUTWARD_NORMALS[finger])
        bx, by, l1, l2 = scipy.linalg.solve(np.vstack(rows), np.concatenate(rhs))
        if min(l1, l2) <= 0.0:
            raise ValueError(
                f"mount_tilt={mount_tilt!r} rad ({math.degrees(mount_tilt):.2f} deg) makes the "
                f"IC1/IC2 grasps unreachable: finger {finger + 1} would need non-positive link "
                f"lengths ({l1:.4f}, {l2:.4f}) m (fingertip_radius={fingertip_radius})"
            )
        solutions.append((float(bx), float(by), float(l1), float(l2)))
    return solutions[0], solutions[1]


# The move of Sec. IV-D (40 mm along x, about 11 deg; sign ours, see sims.hand.closed_loop).
PAPER_MOVE = np.array([0.040, 0.0, -math.radians(11.0)])


def paper_motion_poses(n: int = 41) -> np.ndarray:
    """Object poses (3 n, 3) along the paper's motions: IC1 -> IC2 and the move from each."""
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.vstack(
        [(1 - s) * XO_EQ + s * XO_IC2, XO_EQ + s * PAPER_MOVE, XO_IC2 + s * PAPER_MOVE]
    )


def check_reach(bases, links, fingertip_radius, r0, mount_tilt, poses) -> None:
    """Raises ValueError naming the tilt when a fingertip cannot reach its contact (delta = 0) at
    one of the object poses (the fingertip centre must lie strictly between |l1 - l2| and
    l1 + l2 from its base)."""
    for finger in range(2):
        (bx, by), (l1, l2) = bases[finger], links[finger]
        sign = 1.0 if finger == 0 else -1.0
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        offset = sign * (r0 + fingertip_radius)
        centre = poses[:, :2] + np.stack([c * offset, s * offset], -1)
        dist = np.hypot(centre[:, 0] - bx, centre[:, 1] - by)
        bad = (dist >= l1 + l2) | (dist <= abs(l1 - l2))
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"mount_tilt={mount_tilt!r} rad ({math.degrees(mount_tilt):.2f} deg) makes the "
                f"paper's motion unreachable: finger {finger + 1} cannot reach its contact with "
                f"the object at {np.round(poses[k] * [1e3, 1e3, 1], 4).tolist()} (mm, mm, rad); "
                "tilts of about 5 to 20 deg work (models/README.md)"
            )


# The default geometry, solved once at import (exact to rounding; a test checks the SDF files).
_SOLVED = tuple(tuple(round(v, 12) for v in finger) for finger in solve_finger_geometry())


@dataclass(frozen=True)
class HandGeometry:
    """Geometry and inertia of the hand and object (SI). Defaults: lengths and bases solved by
    :func:`solve_finger_geometry` for ``fingertip_radius`` = 5 mm (tested to match); masses and
    inertias are our choice (the paper gives none): uniform rods of 5 kg/m and a 0.3 kg object,
    calibrated so that the paper's D-region is feasible (docs/hand.md, "Calibration")."""

    finger1_base: tuple[float, float] = _SOLVED[0][:2]
    finger1_links: tuple[float, float] = _SOLVED[0][2:]
    finger2_base: tuple[float, float] = _SOLVED[1][:2]
    finger2_links: tuple[float, float] = _SOLVED[1][2:]
    fingertip_radius: float = FINGERTIP_RADIUS
    # rad, tilt of both fingers' zero-angle directions (finger 2 mirrored); bases and links above
    # are solved for it: change it through HandGeometry.solved(mount_tilt=...).
    mount_tilt: float = MOUNT_TILT
    # Links are uniform rods: centre of mass at mid-link, izz = m l^2 / 12.
    link_mass_per_length: float = 5.0  # kg/m (calibrated: docs/hand.md "Calibration")
    r0: float = R0  # object half-width (eq. 30)
    object_height: float = 0.06  # m, along the object's y axis (not given in the paper)
    object_mass: float = 0.3  # kg (calibrated: docs/hand.md "Calibration")
    friction: float = 0.8  # Coulomb coefficient, fingertips and object (A.5)
    # In-plane gravity along world -y (m/s^2). 0: the hand plane is horizontal (A.3, neglected).
    gravity_in_plane: float = 0.0

    def __post_init__(self):
        for finger in ("finger1_links", "finger2_links"):
            for i, length in enumerate(getattr(self, finger)):
                check_positive(f"HandGeometry.{finger}[{i}]", length, "m")
        for name, unit in (
            ("link_mass_per_length", "kg/m"),
            ("r0", "m"),
            ("object_height", "m"),
            ("object_mass", "kg"),
        ):
            check_positive(f"HandGeometry.{name}", getattr(self, name), unit)
        check_range(  # [0, r0)
            "HandGeometry.fingertip_radius",
            self.fingertip_radius,
            0.0,
            self.r0,
            "m",
            open_high=True,
        )
        check_positive("HandGeometry.friction", self.friction, allow_zero=True)
        check_finite("HandGeometry.gravity_in_plane", self.gravity_in_plane, "m/s^2")
        _check_mount_tilt("HandGeometry.mount_tilt", self.mount_tilt)

    @classmethod
    def solved(
        cls, fingertip_radius: float = FINGERTIP_RADIUS, mount_tilt: float = MOUNT_TILT, **kwargs
    ) -> HandGeometry:
        """A geometry whose lengths and bases solve the IC1/IC2 grasp equations for this radius
        and mounting tilt; raises ValueError naming the tilt when the grasps are unreachable."""
        (b1x, b1y, l11, l12), (b2x, b2y, l21, l22) = solve_finger_geometry(
            fingertip_radius, kwargs.get("r0", R0), mount_tilt=mount_tilt
        )
        check_reach(
            [(b1x, b1y), (b2x, b2y)],
            [(l11, l12), (l21, l22)],
            fingertip_radius,
            kwargs.get("r0", R0),
            mount_tilt,
            paper_motion_poses(),
        )
        return cls(
            finger1_base=(b1x, b1y),
            finger1_links=(l11, l12),
            finger2_base=(b2x, b2y),
            finger2_links=(l21, l22),
            fingertip_radius=fingertip_radius,
            mount_tilt=mount_tilt,
            **kwargs,
        )

    # Arrays used by the batched kinematics (finger index first).
    @property
    def bases(self) -> np.ndarray:
        return np.array([self.finger1_base, self.finger2_base])

    @property
    def links(self) -> np.ndarray:
        return np.array([self.finger1_links, self.finger2_links])

    def finger_points(self, q) -> np.ndarray:
        """Base, middle joint and fingertip centre of each finger in the world plane, (2, 3, 2) in
        m, at joint angles q (4,) (the drawing's and ``rdex hand info``'s points)."""
        q = np.asarray(q, dtype=float)
        points = []
        for i in range(2):
            sign = -1.0 if FINGER_MIRRORED[i] else 1.0
            a, ab = q[2 * i] + self.mount_tilt, q[2 * i] + q[2 * i + 1] + self.mount_tilt
            base = np.asarray(self.bases[i])
            elbow = base + self.links[i][0] * np.array([sign * math.cos(a), math.sin(a)])
            tip = elbow + self.links[i][1] * np.array([sign * math.cos(ab), math.sin(ab)])
            points.append([base, elbow, tip])
        return np.array(points)

    def object_corners(self, x_o) -> np.ndarray:
        """The object's four corners in the world plane (4, 2) in m, counter-clockwise."""
        w, h = self.r0, self.object_height / 2
        c, s = math.cos(x_o[2]), math.sin(x_o[2])
        local = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
        return local @ np.array([[c, -s], [s, c]]).T + np.asarray(x_o[:2], dtype=float)

    @property
    def link_masses(self) -> np.ndarray:
        return self.link_mass_per_length * self.links

    @property
    def link_inertias(self) -> np.ndarray:
        """izz about each link's centre of mass (kg m^2)."""
        return self.link_masses * self.links**2 / 12.0

    @property
    def object_inertia(self) -> float:
        """izz of the rectangle about its centre (kg m^2)."""
        return self.object_mass * ((2 * self.r0) ** 2 + self.object_height**2) / 12.0

    @property
    def contact_points(self) -> np.ndarray:
        """Nominal contact points (delta = 0) in the object frame, (2, 2)."""
        return np.array([[self.r0, 0.0], [-self.r0, 0.0]])


def load_hand_geometry(source: str | Path) -> HandGeometry:
    """A HandGeometry from YAML (a path or YAML text) holding any subset of its fields, e.g.
    ``fingertip_radius: 0.004`` or ``gravity_in_plane: 9.81``; unknown keys are an error.
    Note: changing the radius alone keeps the default bases; use ``HandGeometry.solved`` to
    re-solve the IC1/IC2 grasp equations for another radius."""

    text = Path(source).read_text() if isinstance(source, Path) else source
    data = yaml.safe_load(text) or {}
    if not isinstance(data, dict):
        raise ValueError(f"hand geometry YAML must be a mapping of field: value, got {data!r}")
    fields = {f.name for f in dataclasses.fields(HandGeometry)}
    unknown = sorted(set(data) - fields)
    if unknown:
        raise ValueError(f"unknown HandGeometry fields {unknown}; valid fields: {sorted(fields)}")
    for key in ("finger1_base", "finger1_links", "finger2_base", "finger2_links"):
        if key in data:
            data[key] = tuple(float(v) for v in data[key])
    return HandGeometry(**data)


@dataclass(frozen=True)
class HandHandles:
    """What a caller needs from :func:`add_hand_and_object`."""

    finger_instances: tuple  # ModelInstanceIndex of finger 1, finger 2
    object_instance: object
    object_body: object
    object_joint: PlanarJoint  # positions (x, y, theta) of the object frame in the world
    finger_joints: tuple  # RevoluteJoints in the order q = [q1 q2 q3 q4]
    fingertip_bodies: tuple  # the distal link of finger 1 and finger 2
    fingertip_frames: tuple  # frames at the fingertip centres (on the distal links)
    mirrored: tuple = FINGER_MIRRORED


def _inertia_xml(mass: float, length: float, com_x: float) -> str:
    izz = mass * length**2 / 12.0
    ixx = max(izz * 1e-3, 1e-12)  # thin rod in the plane; tiny but valid (triangle inequality)
    return (
        f"<inertial><pose>{com_x:.15g} 0 0 0 0 0</pose><mass>{mass:.15g}</mass><inertia>"
        f"<ixx>{ixx:.15g}</ixx><iyy>{izz:.15g}</iyy><izz>{izz:.15g}</izz>"
        "<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
    )


@dataclass
class ContactMaterial:
    """Point-contact compliance of every hand geometry (fingertip spheres and object box), written
    into their SDF ``drake:proximity_properties``. All geometries carry the same values, so Drake's
    combination rules give each fingertip-object pair the same contact parameters. (Not frozen:
    Drake's YAML loader assigns the fields of a nested config.)"""

    point_contact_stiffness: float = 1e4  # N/m, drake:point_contact_stiffness
    # s, SAP's linear dissipation time scale (drake:relaxation_time); None: not written.
    relaxation_time: float | None = 0.05
    # s/m, Hunt-Crossley dissipation for the TAMSI/Lagged/Similar models; None: not written.
    hunt_crossley_dissipation: float | None = None

    def __post_init__(self):
        check_positive(
            "ContactMaterial.point_contact_stiffness", self.point_contact_stiffness, "N/m"
        )
        for name in ("relaxation_time", "hunt_crossley_dissipation"):
            value = getattr(self, name)
            if value is not None:
                check_positive(
                    f"ContactMaterial.{name}",
                    value,
                    allow_zero=True,
                    hint="or None: Drake's default",
                )


# The static models/hand/*.sdf carry this material (the closed loop's, docs/closed_loop.md).
DEFAULT_CONTACT_MATERIAL = ContactMaterial()


def _proximity_xml(mu: float, material: ContactMaterial | None) -> str:
    # repr round-trips the double exactly, so the parsed values equal the parameters.
    extra = ""
    if material is not None:
        extra = (
            "<drake:point_contact_stiffness>"
            f"{float(material.point_contact_stiffness)!r}</drake:point_contact_stiffness>"
        )
        if material.relaxation_time is not None:
            extra += (
                f"<drake:relaxation_time>{float(material.relaxation_time)!r}"
                "</drake:relaxation_time>"
            )
        if material.hunt_crossley_dissipation is not None:
            extra += (
                f"<drake:hunt_crossley_dissipation>{float(material.hunt_crossley_dissipation)!r}"
                "</drake:hunt_crossley_dissipation>"
            )
    return (
        "<drake:proximity_properties>"
        "<drake:hydroelastic_modulus>1e7</drake:hydroelastic_modulus>"
        f"<drake:mu_dynamic>{mu:.15g}</drake:mu_dynamic><drake:mu_static>{mu:.15g}</drake:mu_static>"
        f"{extra}"
        "</drake:proximity_properties>"
    )


def finger_sdf(
    name: str,
    links: tuple[float, float],
    geometry: HandGeometry,
    *,
    contact_offset: float = 0.0,
    material: ContactMaterial | None = DEFAULT_CONTACT_MATERIAL,
    color: str = "0.8 0.2 0.2 1",
) -> str:
    """SDF text of one finger in its own base frame (links along +x at zero angles, axes +z)."""
    l1, l2 = links
    m1, m2 = geometry.link_mass_per_length * l1, geometry.link_mass_per_length * l2
    width = 0.008
    tip = geometry.fingertip_radius + contact_offset

    def box_link(link_name: str, length: float, mass: float, pose_x: float, extra: str) -> str:
        return f"""    <link name="{link_name}">
      <pose>{pose_x:.15g} 0 0 0 0 0</pose>
      {_inertia_xml(mass, length, length / 2)}
      <visual name="{link_name}_visual">
        <pose>{length / 2:.15g} 0 0 0 0 0</pose>
        <geometry><box><size>{length:.15g} {width} {width}</size></box></geometry>
        <material><diffuse>{color}</diffuse></material>
      </visual>{extra}
    </link>
"""

    tip_xml = f"""
      <visual name="fingertip_visual">
        <pose>{l2:.15g} 0 0 0 0 0</pose>
        <geometry><sphere><radius>{geometry.fingertip_radius:.15g}</radius></sphere></geometry>
        <material><diffuse>0.2 0.2 0.2 1</diffuse></material>
      </visual>
      <collision name="fingertip_collision">
        <pose>{l2:.15g} 0 0 0 0 0</pose>
        <geometry><sphere><radius>{tip:.15g}</radius></sphere></geometry>
        {_proximity_xml(geometry.friction, material)}
      </collision>"""
    return f"""<?xml version="1.0"?>
<!-- Generated by models/hand.py (finger_sdf); regenerate with
     `python -m robust_dexterity.models.hand` after changing HandGeometry defaults. -->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="{name}">
    <link name="base">
      {_inertia_xml(1e-3, 0.01, 0.0)}
      <visual name="base_visual">
        <geometry><cylinder><radius>0.008</radius><length>0.01</length></cylinder></geometry>
        <material><diffuse>0.3 0.3 0.3 1</diffuse></material>
      </visual>
    </link>
{box_link("proximal", l1, m1, 0.0, "")}{box_link("distal", l2, m2, l1, tip_xml)}    <joint name="joint_a" type="revolute">
      <parent>base</parent><child>proximal</child>
      <axis><xyz>0 0 1</xyz><limit><lower>-3.2</lower><upper>3.2</upper></limit></axis>
    </joint>
    <joint name="joint_b" type="revolute">
      <pose relative_to="distal">0 0 0 0 0 0</pose>
      <parent>proximal</parent><child>distal</child>
      <axis><xyz>0 0 1</xyz><limit><lower>-3.2</lower><upper>3.2</upper></limit></axis>
    </joint>
    <frame name="fingertip" attached_to="distal"><pose>{l2:.15g} 0 0 0 0 0</pose></frame>
  </model>
</sdf>
"""


def object_sdf(
    geometry: HandGeometry, material: ContactMaterial | None = DEFAULT_CONTACT_MATERIAL
) -> str:
    """SDF text of the rectangular object (frame at its centre, x across the 2 r0 width)."""
    w, h, depth = 2 * geometry.r0, geometry.object_height, 0.02
    izz = geometry.object_inertia
    ixx = geometry.object_mass * (h**2 + depth**2) / 12.0
    iyy = geometry.object_mass * (w**2 + depth**2) / 12.0
    return f"""<?xml version="1.0"?>
<!-- Generated by models/hand.py (object_sdf). -->
<sdf version="1.9" xmlns:drake="http://drake.mit.edu">
  <model name="object">
    <link name="object">
      <inertial><mass>{geometry.object_mass:.15g}</mass><inertia>
        <ixx>{ixx:.15g}</ixx><iyy>{iyy:.15g}</iyy><izz>{izz:.15g}</izz>
        <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>
      <visual name="object_visual">
        <geometry><box><size>{w:.15g} {h:.15g} {depth}</size></box></geometry>
        <material><diffuse>0.9 0.9 0.9 0.9</diffuse></material>
      </visual>
      <collision name="object_collision">
        <geometry><box><size>{w:.15g} {h:.15g} {depth}</size></box></geometry>
        {_proximity_xml(geometry.friction, material)}
      </collision>
    </link>
  </model>
</sdf>
"""


def model_texts(
    geometry: HandGeometry = HandGeometry(),
    *,
    contact_offset: float = 0.0,
    material: ContactMaterial | None = DEFAULT_CONTACT_MATERIAL,
):
    """{relative path under models/: SDF text} for this geometry and contact material."""
    return {
        FINGER_FILES[0]: finger_sdf(
            "finger_1",
            geometry.finger1_links,
            geometry,
            contact_offset=contact_offset,
            material=material,
        ),
        FINGER_FILES[1]: finger_sdf(
            "finger_2",
            geometry.finger2_links,
            geometry,
            contact_offset=contact_offset,
            material=material,
            color="0.2 0.3 0.8 1",
        ),
        OBJECT_FILE: object_sdf(geometry, material),
    }


def write_model_files(directory: Path = MODELS_DIR) -> list[Path]:
    """Regenerates the static SDF files of the default geometry."""
    paths = []
    for rel, text in model_texts().items():
        path = Path(directory, rel)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        paths.append(path)
    return paths


def finger_base_pose(geometry: HandGeometry, finger: int) -> RigidTransform:
    """World pose of finger ``finger`` (0 or 1)'s base frame: R_z(tau) for finger 1, and
    R_y(pi) R_z(tau) for the mirrored finger 2 (its local x axis then points along (-cos tau,
    sin tau) and its joints turn about -z)."""
    bx, by = geometry.bases[finger]
    rotation = RotationMatrix.MakeZRotation(geometry.mount_tilt)
    if FINGER_MIRRORED[finger]:
        rotation = RotationMatrix.MakeYRotation(math.pi) @ rotation
    return RigidTransform(rotation, [bx, by, 0.0])


def add_hand_and_object(
    plant: MultibodyPlant,
    geometry: HandGeometry = HandGeometry(),
    *,
    contact_offset: float = 0.0,
    material: ContactMaterial | None = DEFAULT_CONTACT_MATERIAL,
    parent_frame=None,
) -> HandHandles:
    """Adds both fingers (bases welded to ``parent_frame``, the world by default) and the object on
    a planar joint in that frame (a hand mounted on an arm passes a frame on its wrist).

    The default geometry loads the static files ``models/hand/*.sdf`` (``add_package_sdf``); any
    other geometry parses the same SDF generated for it. ``contact_offset`` (m) inflates only the
    fingertip collision spheres (e.g. for a compliant contact's penetration); kinematics and visuals
    keep ``geometry.fingertip_radius``. ``material`` is the point-contact compliance written into
    every hand geometry's proximity properties (None: Drake's defaults from the plant's
    penetration allowance). ``geometry.gravity_in_plane`` != 0 sets the plant's gravity
    to (0, -g, 0) (the whole plant: A.3 with gravity in the hand plane).
    Call before ``plant.Finalize()``.
    """
    check_positive("contact_offset", contact_offset, "m", allow_zero=True)
    palm = plant.world_frame() if parent_frame is None else parent_frame
    if geometry.gravity_in_plane != 0.0 and parent_frame is not None:
        raise ValueError(
            f"gravity_in_plane={geometry.gravity_in_plane!r} sets the whole plant's gravity along "
            "the hand plane, which only makes sense for a hand fixed to the world; use 0 for a "
            "mounted hand (the plant's own gravity then acts)"
        )
    parser = make_parser(plant)
    use_files = (
        geometry == HandGeometry()
        and contact_offset == 0.0
        and material == DEFAULT_CONTACT_MATERIAL
    )
    texts = (
        None
        if use_files
        else model_texts(geometry, contact_offset=contact_offset, material=material)
    )
    instances = []
    for rel in (*FINGER_FILES, OBJECT_FILE):
        if use_files:
            (instance,) = add_package_sdf(parser, rel)
        else:
            (instance,) = parser.AddModelsFromString(texts[rel], "sdf")
        instances.append(instance)
    finger_instances, object_instance = tuple(instances[:2]), instances[2]
    joints, tip_bodies, tip_frames = [], [], []
    for finger, instance in enumerate(finger_instances):
        plant.WeldFrames(
            palm,
            plant.GetFrameByName("base", instance),
            finger_base_pose(geometry, finger),
        )
        joints += [
            plant.GetJointByName("joint_a", instance),
            plant.GetJointByName("joint_b", instance),
        ]
        tip_bodies.append(plant.GetBodyByName("distal", instance))
        tip_frames.append(plant.GetFrameByName("fingertip", instance))
    object_body = plant.GetBodyByName("object", object_instance)
    object_joint = plant.AddJoint(
        PlanarJoint("object_planar", palm, object_body.body_frame(), [0, 0, 0])
    )
    if geometry.gravity_in_plane != 0.0:
        plant.mutable_gravity_field().set_gravity_vector([0.0, -geometry.gravity_in_plane, 0.0])
    return HandHandles(
        finger_instances=finger_instances,
        object_instance=object_instance,
        object_body=object_body,
        object_joint=object_joint,
        finger_joints=tuple(joints),
        fingertip_bodies=tuple(tip_bodies),
        fingertip_frames=tuple(tip_frames),
    )


def hand_actuation_routing(plant, handles: HandHandles) -> np.ndarray:
    """The matrix taking the finger torques (4, in q order) to the plant's actuation vector (the
    SDF joints carry the actuators; the plant may hold other actuated models)."""
    route = np.zeros((plant.num_actuated_dofs(), 4))
    for k, joint in enumerate(handles.finger_joints):
        (actuator,) = [
            plant.get_joint_actuator(a)
            for a in plant.GetJointActuatorIndices()
            if plant.get_joint_actuator(a).joint().index() == joint.index()
        ]
        route[actuator.input_start(), k] = 1.0
    return route


def set_hand_state(plant, context, handles: HandHandles, q, x_o, q_dot=None, x_o_dot=None):
    """Writes q = [q1..q4] (and rates) and the object pose (x, y, theta) into ``context``."""
    q = np.asarray(q)
    for joint, value in zip(handles.finger_joints, q, strict=True):
        joint.set_angle(context, value)
    handles.object_joint.set_translation(context, np.asarray(x_o)[:2])
    handles.object_joint.set_rotation(context, np.asarray(x_o)[2])
    if q_dot is not None:
        for joint, value in zip(handles.finger_joints, np.asarray(q_dot), strict=True):
            joint.set_angular_rate(context, value)
    if x_o_dot is not None:
        handles.object_joint.set_translational_velocity(context, np.asarray(x_o_dot)[:2])
        handles.object_joint.set_angular_velocity(context, np.asarray(x_o_dot)[2])


def plant_contact_jacobian(plant, context, handles: HandHandles, theta: float, geometry=None):
    """J_h (4x4) from the plant: the translational Jacobians of the finger contact points (the
    material points of the distal links one fingertip radius from the centres, towards the object)
    w.r.t. the finger joint rates, in the object-fixed contact components of eq. (30) (object
    angle ``theta``). The plant-side twin of ``synthesis.hand_dynamics.hand_jacobian``."""

    geometry = HandGeometry() if geometry is None else geometry
    c, s = math.cos(theta), math.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    # Component directions in the object frame: contact 1 (+y, -x), contact 2 (-y, +x), eq. (30).
    directions = (np.array([[0.0, 1.0], [-1.0, 0.0]]), np.array([[0.0, -1.0], [1.0, 0.0]]))
    columns = [j.velocity_start() for j in handles.finger_joints]
    world = plant.world_frame()
    rows = []
    for i, frame in enumerate(handles.fingertip_frames):
        body_frame = handles.fingertip_bodies[i].body_frame()
        point_w = frame.CalcPoseInWorld(context).translation().copy()
        point_w[:2] -= geometry.fingertip_radius * rot @ OUTWARD_NORMALS[i]
        point_b = body_frame.CalcPoseInWorld(context).inverse() @ point_w
        jac = plant.CalcJacobianTranslationalVelocity(
            context, JacobianWrtVariable.kV, body_frame, point_b, world, world
        )[:2][:, columns]
        rows.append((rot @ directions[i].T).T @ jac)
    return np.vstack(rows)


if __name__ == "__main__":
    for written in write_model_files():
        print(written.relative_to(MODELS_DIR))
