r"""Batched kinematics and object-level dynamics of the planar two-finger hand (paper eqs. 1-10).

Every function takes arrays with any leading batch shape ``S`` (q: S+(4,), x_o: S+(3,), delta: S)
and returns arrays with the same leading shape. Units are SI. The closed forms are checked against
Drake's MultibodyPlant in tests/test_hand_dynamics.py.

Model (A.2: the contact points are fixed on the object; A.1: J_h square and invertible)
-------------------------------------------------------------------------------------------
Object pose x_o = (P_x, P_y, theta) in the world (the planar joint's coordinates). Contact i sits at
c_i(delta) in the object frame (c_1 = (r0, 0), c_2 = (-r0, -delta), see ``synthesis.grasp``); the
fingertip is a disc of radius rho whose centre sits at P + R(theta) (c_i + rho nu_i), nu_i the face's
outward normal. This closure fixes q(x_o, delta) by two-link inverse kinematics (elbow branch of
q_eq: q_b in (0, pi)). The finger's contact point is the material point of the distal link at the
contact, p_i = centre_i - rho R(theta) nu_i, and sticking contact gives, in world components,

    J_p(q, theta) q_dot = W(x_o, delta) x_o_dot,   W_i = [I_2, perp(R c_i)],   perp(v) = (-v_y, v_x).

In the object-fixed contact components of eq. (30) (rows d_i^T R^T, d = columns of G's forces) this
is the paper's eq. (2), J_h q_dot = G_w^T x_o_dot with J_h = D^T J_p and G_w = diag(R(theta), 1) G(delta)
(G_w = G at theta = 0).

Object-level dynamics (eq. 1), derived by eliminating the contact forces f (forces on the object):

    fingers: M_h(q) q_ddot + C_h(q, q_dot) q_dot = tau + tau_g,h(q) - J_p^T f_w
    object:  M_o x_o_ddot                        = tau_g,o + W^T f_w
    Gamma   = J_p^{-1} W = J_h^{-1} G_w^T               (q_dot = Gamma x_o_dot)
    q_ddot  = Gamma x_o_ddot + J_p^{-1} (W_dot x_o_dot - J_p_dot q_dot)
    M       = M_o + Gamma^T M_h Gamma
    C x_dot = Gamma^T [C_h q_dot + M_h J_p^{-1} (W_dot x_o_dot - J_p_dot q_dot)]
    N       = -tau_g,o - Gamma^T tau_g,h
    M x_o_ddot + C x_o_dot + N = Gamma^T tau = G_w J_h^{-T} tau

(The paper's eq. (1) prints -M^{-1} G J_h^{-T} tau; its eq. (10) has +M^{-1} G G_hat^+ u. With f the
force the fingers apply on the object the sign is +, consistent with eq. (10); we use +.)

Control map (eq. 3): tau = J_h^T G_hat^+ u + J_h^T N_G lambda with G_hat = G(0), so with J_h exact
(A.4) the object feels the wrench G_w(delta) G_hat^+ u, which is u at delta = 0, theta = 0.

Linearization (eqs. 4-10) at an operating point at rest (x_o*, x_o_dot* = 0, tau*, delta): the
velocity terms are quadratic in x_o_dot, so they drop out and

    A = [[0, I], [d/dx_o (M^{-1} (Gamma^T tau* - N)), 0]],   B = [[0], [M^{-1} G_w(delta) G_hat^+]]

(B with respect to u through tau = tau* + J_h(q*)^T G_hat^+ u, the Jacobian estimated at the
operating point, A.4). ``linearize`` differentiates by complex step (exact to rounding), so every
formula here is written to accept complex arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from robust_dexterity.models.hand import FINGER_MIRRORED, OUTWARD_NORMALS, XO_EQ, HandGeometry
from robust_dexterity.synthesis.grasp import G_HAT_PINV, N_G_HAT, check_delta, grasp_map

DEFAULT_GEOMETRY = HandGeometry()

# Object-frame directions of the contact-force components (columns of G's force part, eq. 30):
# contact 1 (tangential +y, normal -x), contact 2 (tangential -y, normal +x). (contact, xy, component)
CONTACT_DIRECTIONS = np.array([[[0.0, -1.0], [1.0, 0.0]], [[0.0, 1.0], [-1.0, 0.0]]])
_MIRROR_SIGN = np.array([-1.0 if m else 1.0 for m in FINGER_MIRRORED])  # finger axis: +-z


def _perp(v):
    """z x v for planar vectors (last axis)."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _atan2(y, x):
    """atan2 written with holomorphic functions (valid off the negative x axis), so complex-step
    and AutoDiff pass through it."""
    return 2.0 * np.arctan(y / (np.sqrt(x * x + y * y) + x))


def _real(a) -> np.ndarray:
    """The real (value) part of float, complex or AutoDiffXd arrays, for checks."""
    a = np.asarray(a)
    if a.dtype == object:
        return np.vectorize(lambda v: v.value() if hasattr(v, "value") else float(v))(a)
    return np.real(a).astype(float)


def _check_finite(name: str, value) -> None:
    if np.isnan(_real(value)).any():
        raise ValueError(f"{name} contains NaN")
    if not np.isfinite(_real(value)).all():
        raise ValueError(f"{name} contains inf")


def _check_shape(name: str, value, n: int) -> np.ndarray:
    value = np.asarray(value)
    if value.ndim == 0 or value.shape[-1] != n:
        raise ValueError(f"{name} must have last dimension {n}, got shape {value.shape}")
    _check_finite(name, value)
    return value


def contact_points(delta, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """Contact points c_i(delta) in the object frame, shape S+(2, 2) (contact, xy)."""
    delta = np.asarray(delta)
    zeros = np.zeros_like(delta)
    r0 = geometry.r0
    return np.stack(
        [np.stack([zeros + r0, zeros], -1), np.stack([zeros - r0, -delta], -1)], axis=-2
    )


def fingertip_centres(q, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """World positions of the fingertip centres, shape S+(2, 2) (finger, xy)."""
    q = _check_shape("q", q, 4)
    centres = []
    for i in range(2):
        qa, qb = q[..., 2 * i] + geometry.mount_tilt, q[..., 2 * i + 1]
        l1, l2 = geometry.links[i]
        local = np.stack(
            [l1 * np.cos(qa) + l2 * np.cos(qa + qb), l1 * np.sin(qa) + l2 * np.sin(qa + qb)], -1
        )
        local = local * np.array([_MIRROR_SIGN[i], 1.0])
        centres.append(geometry.bases[i] + local)
    return np.stack(centres, axis=-2)


def fingertip_centre_jacobian(q, geometry: HandGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """d(fingertip centres)/dq (4, 4) for one q (4,): rows [c1x c1y c2x c2y], the derivative of
    :func:`fingertip_centres` (mounting tilt included); a per-tick call, so no validation."""
    jac = np.zeros((4, 4))
    for i in range(2):
        qa = q[2 * i] + geometry.mount_tilt
        qab = qa + q[2 * i + 1]
        l1, l2 = geometry.links[i]
        sign = _MIRROR_SIGN[i]
        d_b = l2 * np.array([-sign * np.sin(qab), np.cos(qab)])
        jac[2 * i : 2 * i + 2, 2 * i] = l1 * np.array([-sign * np.sin(qa), np.cos(qa)]) + d_b
        jac[2 * i : 2 * i + 2, 2 * i + 1] = d_b
    return jac


def grasp_centre_targets(x_o, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """Where the fingertip centres must be for a grasp of the object at x_o, S+(2, 2)."""
    x_o = np.asarray(x_o)
    c = contact_points(delta, geometry) + geometry.fingertip_radius * OUTWARD_NORMALS
    rot = _rotation(x_o[..., 2])
    return x_o[..., None, :2] + np.einsum("...ij,...kj->...ki", rot, c)


def inverse_kinematics(x_o, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY, *, check=True):
    """Joint angles q (S+(4,)) grasping the object at x_o with contact uncertainty delta.

    Elbow branch of q_eq (q_b in (0, pi) for both fingers). Raises ValueError naming the pose when
    a fingertip cannot reach its contact (no grasp exists) or an input is NaN/outside Delta.
    """
    x_o = _check_shape("x_o", x_o, 3)
    if check:
        check_delta(_real(delta))
    targets = grasp_centre_targets(x_o, delta, geometry)
    q = []
    for i in range(2):
        l1, l2 = geometry.links[i]
        t = (targets[..., i, :] - geometry.bases[i]) * np.array([_MIRROR_SIGN[i], 1.0])
        cos_b = (t[..., 0] ** 2 + t[..., 1] ** 2 - l1**2 - l2**2) / (2.0 * l1 * l2)
        reach = np.abs(_real(cos_b))
        if check and (reach >= 1.0).any():
            index = np.unravel_index(np.argmax(reach), reach.shape) if reach.ndim else ()
            raise ValueError(
                f"no grasp: finger {i + 1} cannot reach its contact for x_o="
                f"{_real(x_o)[index].tolist()} m/rad (|cos q_b| = {reach[index]:.3f} >= 1; the "
                f"fingertip centre must lie within {abs(l1 - l2):.4f}..{l1 + l2:.4f} m of its base)"
            )
        qb = np.arccos(cos_b)
        qa = _atan2(t[..., 1], t[..., 0]) - _atan2(l2 * np.sin(qb), l1 + l2 * np.cos(qb))
        q += [qa - geometry.mount_tilt, qb]
    return np.stack(q, axis=-1)


def object_pose_from_joints(
    q, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY, *, tolerance: float = 1e-6
):
    """The object pose x_o (S+(3,)) grasped by the hand at joint angles q: the forward map of the
    closed chain, inverse of :func:`inverse_kinematics`. Most q admit no grasp (the fingertip
    centres must be exactly as far apart as the object's two contact-side points); those raise
    ValueError when the distance misses by more than ``tolerance`` (m)."""
    q = _check_shape("q", q, 4)
    delta = check_delta(delta)
    centres = fingertip_centres(q, geometry)
    local = contact_points(delta, geometry) + geometry.fingertip_radius * OUTWARD_NORMALS
    gap_world = centres[..., 0, :] - centres[..., 1, :]
    gap_object = local[..., 0, :] - local[..., 1, :]
    miss = np.abs(np.linalg.norm(gap_world, axis=-1) - np.linalg.norm(gap_object, axis=-1))
    if (miss > tolerance).any():
        index = np.unravel_index(np.argmax(miss), miss.shape) if miss.ndim else ()
        raise ValueError(
            f"q={np.asarray(q)[index].tolist()} rad admits no grasp: the fingertip centres are "
            f"{np.linalg.norm(gap_world[index]) * 1e3:.3f} mm apart, a grasp of the object needs "
            f"{np.linalg.norm(gap_object[index]) * 1e3:.3f} mm (tolerance {tolerance * 1e3} mm)"
        )
    theta = np.arctan2(gap_world[..., 1], gap_world[..., 0]) - np.arctan2(
        gap_object[..., 1], gap_object[..., 0]
    )
    theta = (theta + np.pi) % (2 * np.pi) - np.pi
    position = centres[..., 0, :] - np.einsum(
        "...ij,...j->...i", _rotation(theta), local[..., 0, :]
    )
    return np.concatenate([position, theta[..., None]], axis=-1)


def _contact_kinematics(q, theta, geometry):
    """World points, Jacobian J_p (S+(4,4)) and the lever arms of the finger contact points."""
    centres = fingertip_centres(q, geometry)
    rot = _rotation(theta)
    offset = -geometry.fingertip_radius * np.einsum("...ij,kj->...ki", rot, OUTWARD_NORMALS)
    points = centres + offset
    jac = np.zeros((*np.shape(q)[:-1], 4, 4), dtype=np.result_type(q, theta, float))
    arms = []
    for i in range(2):
        qa = q[..., 2 * i] + geometry.mount_tilt
        l1 = geometry.links[i][0]
        elbow = geometry.bases[i] + l1 * np.stack([_MIRROR_SIGN[i] * np.cos(qa), np.sin(qa)], -1)
        r1 = elbow - geometry.bases[i]
        r2 = points[..., i, :] - elbow
        jac[..., 2 * i : 2 * i + 2, 2 * i] = _MIRROR_SIGN[i] * _perp(r1 + r2)
        jac[..., 2 * i : 2 * i + 2, 2 * i + 1] = _MIRROR_SIGN[i] * _perp(r2)
        arms.append((r1, r2))
    return points, jac, arms


def contact_point_jacobian(q, theta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """J_p (S+(4,4)): world x-y velocities of the finger contact points (material points of the
    distal links at the contacts, rows [p1x p1y p2x p2y]) per joint rate."""
    q = _check_shape("q", q, 4)
    return _contact_kinematics(q, np.asarray(theta), geometry)[1]


def contact_directions_world(theta):
    """D (S+(4,4)), block-diagonal: columns are the world directions of the contact-force
    components of eq. (30), rotating with the object."""
    rot = _rotation(np.asarray(theta))
    dirs = np.einsum("...ij,cjk->...cik", rot, CONTACT_DIRECTIONS)
    d = np.zeros((*np.shape(theta), 4, 4), dtype=dirs.dtype)
    d[..., 0:2, 0:2] = dirs[..., 0, :, :]
    d[..., 2:4, 2:4] = dirs[..., 1, :, :]
    return d


def hand_jacobian(q, x_o=None, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """J_h (S+(4,4)) in the object-fixed contact components of eq. (30): J_h = D^T J_p.

    ``x_o`` only enters through theta (default 0): the contact point on the fingertip disc and
    the component directions turn with the object.
    """
    q = _check_shape("q", q, 4)
    theta = np.zeros(np.shape(q)[:-1]) if x_o is None else np.asarray(x_o)[..., 2]
    jp = _contact_kinematics(q, theta, geometry)[1]
    return hand_jacobian_from_factors(contact_directions_world(theta), jp)


def hand_jacobian_from_factors(d, jp):
    """J_h = D^T J_p from its factors (:func:`hand_jacobian`, :func:`hand_jacobian_factors`)."""
    return np.einsum("...ji,...jk->...ik", d, jp)


def hand_kinematics_constants(geometry: HandGeometry) -> tuple:
    """The constants :func:`hand_jacobian_factors` reads, as Python floats, per finger:
    (mirror sign, l1, l2, base x, base y), then the mounting tilt and the fingertip radius."""
    links, bases = geometry.links, geometry.bases
    fingers = tuple(
        (
            -1.0 if FINGER_MIRRORED[i] else 1.0,
            float(links[i][0]),
            float(links[i][1]),
            float(bases[i][0]),
            float(bases[i][1]),
        )
        for i in range(2)
    )
    return fingers, float(geometry.mount_tilt), float(geometry.fingertip_radius)


def _cos(x: float) -> float:
    """numpy's cos of one float, as the reference's ``np.cos`` on a scalar (the same loop, so the
    same bits on every platform; ``math.cos`` agrees here but need not where numpy's is SIMD)."""
    return float(np.cos(x))


def _sin(x: float) -> float:
    """numpy's sin of one float (see :func:`_cos`)."""
    return float(np.sin(x))


_NORMALS = tuple(tuple(float(c) for c in n) for n in OUTWARD_NORMALS)
_DIRECTIONS = tuple(tuple(tuple(float(c) for c in row) for row in d) for d in CONTACT_DIRECTIONS)


def hand_jacobian_factors(q_hand, theta, kinematics) -> tuple[np.ndarray, np.ndarray]:
    """``(D, J_p)`` (4 x 4 each) of :func:`hand_jacobian` for one hand state (a per-tick call, so
    no validation; ``kinematics`` from :func:`hand_kinematics_constants`),
    J_h = D^T J_p: the same elementwise expressions as ``fingertip_centres``,
    ``_contact_kinematics`` and ``contact_directions_world`` (numpy's cos and sin, one float at a
    time), in Python floats instead of a dozen small numpy calls. Their products with the 0 and
    +-1 entries of the normals and directions are exact, so the two-term sums the reference's
    einsums make are too, in any order."""
    fingers, tilt, rho = kinematics
    theta = float(theta)
    c, s = _cos(theta), _sin(theta)
    rot = ((c, -s), (s, c))
    jp = [[0.0] * 4 for _ in range(4)]
    for i in range(2):
        sign, l1, l2, bx, by = fingers[i]
        qa, qb = float(q_hand[2 * i]) + tilt, float(q_hand[2 * i + 1])
        cos_a, sin_a = _cos(qa), _sin(qa)
        # fingertip_centres
        lx = l1 * cos_a + l2 * _cos(qa + qb)
        ly = l1 * sin_a + l2 * _sin(qa + qb)
        cx, cy = bx + lx * sign, by + ly * 1.0
        # the contact point on the fingertip disc, -rho R(theta) nu_i
        nx, ny = _NORMALS[i]
        px = cx + -rho * (rot[0][0] * nx + rot[0][1] * ny)
        py = cy + -rho * (rot[1][0] * nx + rot[1][1] * ny)
        ex, ey = bx + l1 * (sign * cos_a), by + l1 * sin_a
        r1x, r1y = ex - bx, ey - by
        r2x, r2y = px - ex, py - ey
        jp[2 * i][2 * i] = sign * -(r1y + r2y)
        jp[2 * i + 1][2 * i] = sign * (r1x + r2x)
        jp[2 * i][2 * i + 1] = sign * -r2y
        jp[2 * i + 1][2 * i + 1] = sign * r2x
    d = [[0.0] * 4 for _ in range(4)]
    for k in range(2):
        directions = _DIRECTIONS[k]
        for a in range(2):
            for b in range(2):
                d[2 * k + a][2 * k + b] = (
                    rot[a][0] * directions[0][b] + rot[a][1] * directions[1][b]
                )
    return np.array(d), np.array(jp)


def world_grasp_map(x_o, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """G_w = diag(R(theta), 1) G(delta): contact components -> world wrench (S+(3,4))."""
    x_o = np.asarray(x_o)
    g = grasp_map(_real(delta), geometry.r0) if np.asarray(delta).dtype != object else None
    if g is None or np.iscomplexobj(delta):
        g = np.zeros((*np.shape(delta), 3, 4), dtype=np.result_type(delta, float))
        g[..., 0, 1], g[..., 0, 3], g[..., 1, 0], g[..., 1, 2] = -1.0, 1.0, 1.0, -1.0
        g[..., 2, 0], g[..., 2, 2], g[..., 2, 3] = geometry.r0, geometry.r0, delta
    rot = _rotation(x_o[..., 2])
    out = np.zeros((*np.broadcast_shapes(rot.shape[:-2], g.shape[:-2]), 3, 4), dtype=rot.dtype)
    out = out.astype(np.result_type(rot, g))
    out[..., :2, :] = np.einsum("...ij,...jk->...ik", rot, g[..., :2, :])
    out[..., 2, :] = g[..., 2, :]
    return out


def object_contact_map(x_o, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """W (S+(4,3)): world velocities of the object's contact points per x_o_dot."""
    x_o = np.asarray(x_o)
    arms = np.einsum("...ij,...kj->...ki", _rotation(x_o[..., 2]), contact_points(delta, geometry))
    shape = np.broadcast_shapes(np.shape(x_o)[:-1], arms.shape[:-2])
    w = np.zeros((*shape, 4, 3), dtype=np.result_type(x_o, arms))
    for i in range(2):
        w[..., 2 * i : 2 * i + 2, 0:2] = np.eye(2)
        w[..., 2 * i : 2 * i + 2, 2] = _perp(arms[..., i, :])
    return w, arms


def finger_mass_matrix(q, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """M_h(q) (S+(4,4)), block-diagonal: uniform-rod links, com at mid-link."""
    q = np.asarray(q)
    m = np.zeros((*q.shape[:-1], 4, 4), dtype=np.result_type(q, float))
    masses, inertias = geometry.link_masses, geometry.link_inertias
    for i in range(2):
        (l1, l2), (m1, m2), (i1, i2) = geometry.links[i], masses[i], inertias[i]
        c1, c2 = l1 / 2, l2 / 2
        cb = np.cos(q[..., 2 * i + 1])
        b = 2 * i
        m[..., b, b] = i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cb)
        m[..., b, b + 1] = m[..., b + 1, b] = i2 + m2 * (c2**2 + l1 * c2 * cb)
        m[..., b + 1, b + 1] = i2 + m2 * c2**2
    return m


def finger_bias(q, q_dot, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """C_h(q, q_dot) q_dot (S+(4,)): Coriolis and centrifugal terms (Drake's CalcBiasTerm)."""
    q, q_dot = np.asarray(q), np.asarray(q_dot)
    h = []
    for i in range(2):
        l1, l2 = geometry.links[i]
        m2 = geometry.link_masses[i][1]
        k = m2 * l1 * (l2 / 2) * np.sin(q[..., 2 * i + 1])
        wa, wb = q_dot[..., 2 * i], q_dot[..., 2 * i + 1]
        h += [-k * (2 * wa * wb + wb**2), k * wa**2]
    return np.stack(h, axis=-1)


def finger_gravity(q, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """tau_g,h(q) (S+(4,)): generalized gravity forces for gravity (0, -g) in the hand plane."""
    q = np.asarray(q)
    g = geometry.gravity_in_plane
    tau = []
    for i in range(2):
        l1, l2 = geometry.links[i]
        m1, m2 = geometry.link_masses[i]
        qa = q[..., 2 * i] + geometry.mount_tilt  # the link's angle from the world x axis
        ca, cab = np.cos(qa), np.cos(qa + q[..., 2 * i + 1])
        tau += [-g * (m1 * l1 / 2 * ca + m2 * (l1 * ca + l2 / 2 * cab)), -g * m2 * l2 / 2 * cab]
    return np.stack(tau, axis=-1)


def object_mass_matrix(geometry: HandGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """M_o = diag(m, m, I_zz) for the planar joint at the object's centre of mass."""
    return np.diag([geometry.object_mass, geometry.object_mass, geometry.object_inertia])


def object_gravity(geometry: HandGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    return np.array([0.0, -geometry.object_mass * geometry.gravity_in_plane, 0.0])


@dataclass(frozen=True)
class ObjectLevelTerms:
    """Eq. (1) terms at a batch of states (shapes S+...)."""

    q: np.ndarray  # (4,) joint angles from the grasp closure
    q_dot: np.ndarray  # (4,) = Gamma x_o_dot
    M: np.ndarray  # (3,3)
    C: np.ndarray  # (3,3) with C x_o_dot = Cv (C = 1/2 d(Cv)/d(x_o_dot), Cv is quadratic)
    Cv: np.ndarray  # (3,)
    N: np.ndarray  # (3,)
    Gamma: np.ndarray  # (4,3) = J_h^{-1} G_w^T
    J_h: np.ndarray  # (4,4)
    G_w: np.ndarray  # (3,4)


def _grasp_closure(x_o, x_o_dot, delta, geometry, q=None):
    """q, q_dot, Gamma, J_p and the finger and object lever arms of the grasp closure (no
    validation; complex-step safe)."""
    if q is None:
        q = inverse_kinematics(x_o, delta, geometry, check=False)
    _, jp, arms_f = _contact_kinematics(q, x_o[..., 2], geometry)
    w, arms_o = object_contact_map(x_o, delta, geometry)
    gamma = np.linalg.solve(jp, w)
    q_dot = (gamma @ x_o_dot[..., None])[..., 0]
    return q, q_dot, gamma, jp, arms_f, arms_o


def grasp_closure_state(x_o, x_o_dot, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """(q, q_dot): the joint angles and rates that keep the contacts fixed while the object moves
    at (x_o, x_o_dot), the hand state of :func:`object_level_terms` without its dynamics terms.
    No validation (a per-evaluation call; ``inverse_kinematics`` checks the grasp)."""
    return _grasp_closure(np.asarray(x_o, float), np.asarray(x_o_dot, float), delta, geometry)[:2]


def _object_level(x_o, x_o_dot, delta, geometry, *, q=None):
    """M, Cv, N, Gamma, q, q_dot (no validation; complex-step safe)."""
    q, q_dot, gamma, jp, arms_f, arms_o = _grasp_closure(x_o, x_o_dot, delta, geometry, q)
    # J_p_dot q_dot for material points on the distal links; W_dot x_o_dot = -theta_dot^2 R c_i.
    bias_p, w_dot_x = [], []
    for i in range(2):
        r1, r2 = arms_f[i]
        w1 = _MIRROR_SIGN[i] * q_dot[..., 2 * i]
        w2 = _MIRROR_SIGN[i] * (q_dot[..., 2 * i] + q_dot[..., 2 * i + 1])
        bias_p.append(-(w1**2)[..., None] * r1 - (w2**2)[..., None] * r2)
        w_dot_x.append(-(x_o_dot[..., 2] ** 2)[..., None] * arms_o[..., i, :])
    rhs = np.concatenate(w_dot_x, -1) - np.concatenate(bias_p, -1)
    q_ddot_bias = np.linalg.solve(jp, rhs[..., None])[..., 0]
    m_h = finger_mass_matrix(q, geometry)
    gamma_t = np.swapaxes(gamma, -1, -2)
    m = object_mass_matrix(geometry) + gamma_t @ m_h @ gamma
    finger_terms = finger_bias(q, q_dot, geometry) + (m_h @ q_ddot_bias[..., None])[..., 0]
    cv = (gamma_t @ finger_terms[..., None])[..., 0]
    n = -object_gravity(geometry) - (gamma_t @ finger_gravity(q, geometry)[..., None])[..., 0]
    return m, cv, n, gamma, q, q_dot


def object_level_gravity(x_o, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY) -> np.ndarray:
    """N(x_o) of eq. (1) alone, for a controller's feedforward (no validation: a per-tick call)."""
    x_o = np.asarray(x_o, dtype=float)
    return _object_level(x_o, np.zeros_like(x_o), delta, geometry)[2]


def object_level_terms(
    x_o, x_o_dot=None, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY
) -> ObjectLevelTerms:
    """M, C, N of eq. (1) at object states (x_o, x_o_dot), joint angles from the grasp closure."""
    x_o = _check_shape("x_o", x_o, 3)
    x_o_dot = np.zeros_like(x_o, dtype=float) if x_o_dot is None else x_o_dot
    x_o_dot = _check_shape("x_o_dot", x_o_dot, 3)
    delta = check_delta(delta)
    m, cv, n, gamma, q, q_dot = _object_level(x_o, x_o_dot, delta, geometry)
    inverse_kinematics(x_o, delta, geometry)  # raises if no grasp
    # Cv is a quadratic form in x_o_dot: the exact central difference with unit steps gives its
    # gradient, and C = 1/2 grad(Cv) satisfies C x_o_dot = Cv.
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = 1.0
        plus = _object_level(x_o, x_o_dot + e, delta, geometry, q=q)[1]
        minus = _object_level(x_o, x_o_dot - e, delta, geometry, q=q)[1]
        cols.append((plus - minus) / 4.0)
    c = np.stack(cols, axis=-1)
    j_h = hand_jacobian(q, x_o, geometry)
    return ObjectLevelTerms(
        q=q,
        q_dot=q_dot,
        M=m,
        C=c,
        Cv=cv,
        N=n,
        Gamma=gamma,
        J_h=j_h,
        G_w=world_grasp_map(x_o, delta, geometry),
    )


def control_torques(q, x_o, u, lam=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """Eq. (3): tau = J_h^T G_hat^+ u + J_h^T N_G lambda, G_hat = G(0), J_h at (q, theta)."""
    u = _check_shape("u", u, 3)
    lam = np.asarray(lam, dtype=float)
    _check_finite("lambda", lam)
    return torques_from_hand_jacobian(hand_jacobian(q, x_o, geometry), u, lam)


def torques_from_hand_jacobian(j_h, u, lam):
    """Eq. (3) given J_h: tau = J_h^T (G_hat^+ u + N_G lambda) (no validation: a per-tick call;
    ``lam`` an array)."""
    f = np.einsum("ij,...j->...i", G_HAT_PINV, u) + lam[..., None] * N_G_HAT[:, 0]
    return np.einsum("...ji,...j->...i", j_h, f)


def object_acceleration(
    x_o, x_o_dot, tau, delta=0.0, geometry: HandGeometry = DEFAULT_GEOMETRY, *, check=True
):
    """x_o_ddot = M^{-1} (Gamma^T tau - C x_o_dot - N) (eq. 1, sign as in the module docstring)."""
    if check:
        x_o = _check_shape("x_o", x_o, 3)
        x_o_dot = _check_shape("x_o_dot", x_o_dot, 3)
        tau = _check_shape("tau", tau, 4)
        check_delta(delta)
        inverse_kinematics(x_o, delta, geometry)
    m, cv, n, gamma, _, _ = _object_level(x_o, x_o_dot, delta, geometry)
    rhs = np.einsum("...ki,...k->...i", gamma, tau) - cv - n
    return np.linalg.solve(m, rhs[..., None])[..., 0]


def equilibrium_torques(x_o, delta=0.0, normal_force=1.0, geometry=DEFAULT_GEOMETRY):
    """Joint torques holding the object at rest at x_o: tau = J_h^T f with G_w f = N (gravity,
    minimal norm) plus a squeeze f_n (-delta/(2 r0), 1, -delta/(2 r0), 1) in ker G(delta): equal
    normal forces f_n (N) and the tangential forces that cancel the offset moment. Inside the
    friction cone whenever |delta| / (2 r0) <= mu, i.e. for all of Delta when mu >= 0.143."""
    x_o = _check_shape("x_o", x_o, 3)
    delta = check_delta(delta)
    normal_force = np.asarray(normal_force, dtype=float)
    _check_finite("normal_force", normal_force)
    if (normal_force <= 0).any():
        raise ValueError(f"normal_force={normal_force.min()!r} N must be positive (pushing)")
    q = inverse_kinematics(x_o, delta, geometry)
    zero = np.zeros(np.broadcast_shapes(x_o.shape, (*np.shape(delta), 3)))
    n = _object_level(x_o + zero, zero, delta, geometry, q=q)[2]
    g_w = world_grasp_map(x_o, delta, geometry)
    f = np.einsum("...ij,...j->...i", np.linalg.pinv(g_w), n)
    t = -delta / (2.0 * geometry.r0)
    squeeze = np.stack([t, np.ones_like(t), t, np.ones_like(t)], -1)
    f = f + normal_force[..., None] * squeeze
    return np.einsum("...ji,...j->...i", hand_jacobian(q, x_o, geometry), f)


@dataclass(frozen=True)
class OperatingPoints:
    """A batch of operating points xi = (x_o*, tau*, delta) at rest (shapes (n,3), (n,4), (n,))."""

    x_o: np.ndarray
    tau: np.ndarray
    delta: np.ndarray

    def __post_init__(self):
        x_o = _check_shape("x_o", np.atleast_2d(np.asarray(self.x_o, dtype=float)), 3)
        tau = _check_shape("tau", np.atleast_2d(np.asarray(self.tau, dtype=float)), 4)
        delta = check_delta(np.atleast_1d(np.asarray(self.delta, dtype=float)))
        if not (x_o.shape[0] == tau.shape[0] == delta.shape[0]):
            raise ValueError(
                f"OperatingPoints batch sizes differ: x_o {x_o.shape}, tau {tau.shape}, "
                f"delta {delta.shape}"
            )
        object.__setattr__(self, "x_o", x_o)
        object.__setattr__(self, "tau", tau)
        object.__setattr__(self, "delta", delta)

    def __len__(self) -> int:
        return self.x_o.shape[0]


def _drift(x_o, tau, delta, geometry):
    zero = np.zeros_like(x_o)
    m, _, n, gamma, _, _ = _object_level(x_o, zero, delta, geometry)
    rhs = (np.swapaxes(gamma, -1, -2) @ tau[..., None])[..., 0] - n
    return np.linalg.solve(m, rhs[..., None])[..., 0]


def linearize(
    xi: OperatingPoints,
    geometry: HandGeometry = DEFAULT_GEOMETRY,
    *,
    x_eq=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A (n,6,6), B (n,6,3) and V (n,6) of eqs. (9)-(10) at operating points at rest.

    B is with respect to the object-level input u (tau = tau* + J_h(q*)^T G_hat^+ u).
    V = f(x*, tau*) + A (x_eq - x*) with x_eq = [XO_EQ, 0] by default, so that, with
    x_tilde = x - x_eq, x_tilde_dot ~= A x_tilde + B u + V (eq. 9, tau_eq = tau*).
    """

    inverse_kinematics(xi.x_o, xi.delta, geometry)  # every point must be a grasp
    n = len(xi)
    h = 1e-30
    a = np.zeros((n, 6, 6))
    a[:, 0:3, 3:6] = np.eye(3)
    for k in range(3):
        step = np.zeros(3, dtype=complex)
        step[k] = 1j * h
        a[:, 3:6, k] = np.imag(_drift(xi.x_o + step, xi.tau, xi.delta, geometry)) / h
    m, _, _, _, _, _ = _object_level(xi.x_o, np.zeros_like(xi.x_o), xi.delta, geometry)
    g_w = world_grasp_map(xi.x_o, xi.delta, geometry)
    b = np.zeros((n, 6, 3))
    b[:, 3:6, :] = np.linalg.solve(m, g_w @ G_HAT_PINV)
    f_star = np.zeros((n, 6))
    f_star[:, 3:6] = _drift(xi.x_o, xi.tau, xi.delta, geometry)
    x_eq = np.concatenate([XO_EQ, np.zeros(3)]) if x_eq is None else np.asarray(x_eq, float)
    x_star = np.concatenate([xi.x_o, np.zeros_like(xi.x_o)], axis=-1)
    v = f_star + np.einsum("nij,nj->ni", a, x_eq - x_star)
    return a, b, v


# ---- the design model of the loop as implemented (law (3) re-evaluated every tick) ----------------

DESIGN_MODELS = ("implemented", "paper")
# The loop's squeeze policy (systems.object_controller.ObjectControllerParams defaults): nominal
# normal force, friction coefficient, cone margin and minimum normal force of the cone QP.
LOOP_NORMAL_FORCE = 0.2  # N per contact
LOOP_CONE_MARGIN = 0.7
LOOP_MIN_NORMAL_FORCE = 0.05  # N


def check_design_model(design_model: str) -> str:
    if design_model not in DESIGN_MODELS:
        raise ValueError(f"design_model={design_model!r}; valid: {', '.join(DESIGN_MODELS)}")
    return design_model


def estimated_pose(q, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """The loop's object-pose estimate from the joint angles (S+(3,)): the fixed-contact closure of
    G_hat = G(0) (``systems.object_controller.estimate_object_state`` without rolling): midpoint
    of the fingertip centres and the direction from centre 2 to centre 1. Complex-step safe."""
    centres = fingertip_centres(q, geometry)
    d = centres[..., 0, :] - centres[..., 1, :]
    mid = 0.5 * (centres[..., 0, :] + centres[..., 1, :])
    return np.concatenate([mid, _atan2(d[..., 1], d[..., 0])[..., None]], axis=-1)


def implemented_law_forces(q, wrench, normal_force, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """(tau S+(4,), f_command S+(4,)) of law (3) as the loop applies it, for a commanded world
    wrench (S+(3,), u + feed-forward) at joint angles q: J_h and theta_hat at the estimated pose,
    f = G_hat^+ diag(R(theta_hat), 1)^T wrench + lambda N_G with the nominal squeeze (the cone QP's
    solution wherever its constraints are inactive, checked by :func:`check_loop_squeeze`)."""
    x_hat = estimated_pose(q, geometry)
    j_h = hand_jacobian(q, x_hat, geometry)
    c, s = np.cos(x_hat[..., 2]), np.sin(x_hat[..., 2])
    body = np.stack(
        [
            c * wrench[..., 0] + s * wrench[..., 1],
            -s * wrench[..., 0] + c * wrench[..., 1],
            wrench[..., 2],
        ],
        axis=-1,
    )
    lam = np.asarray(normal_force) / float(N_G_HAT[1, 0])
    f = np.einsum("ij,...j->...i", G_HAT_PINV, body) + lam[..., None] * N_G_HAT[:, 0]
    return np.einsum("...ji,...j->...i", j_h, f), f


def check_loop_squeeze(
    f_command, friction: float, cone_margin=LOOP_CONE_MARGIN, min_normal=LOOP_MIN_NORMAL_FORCE
):
    """Raises ValueError when a commanded contact force leaves the friction cone (with margin
    mu_c = cone_margin * friction) or its normal part falls below the loop's minimum."""
    f = _real(f_command).reshape(-1, 4)
    mu_c = cone_margin * friction
    for i in range(2):
        t, n = f[:, 2 * i], f[:, 2 * i + 1]
        bad = (np.abs(t) > mu_c * n) | (n < min_normal)
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(
                f"squeeze outside the friction cone: contact {i + 1} force (t, n) = "
                f"({t[k]:.4g}, {n[k]:.4g}) N needs |t| <= mu_c n with mu_c = {mu_c:.3g} "
                f"(friction {friction} x margin {cone_margin}) and n >= {min_normal} N; "
                "raise the normal force"
            )


def _finger_blocks(q, theta_plant, theta_law, geometry):
    """Per finger i: (J_p block (..., 2, 2) at the plant's contact point, J_p block at the law's
    contact point, lever arm R(theta) c_i is added by the caller). The contact-point Jacobian is
    block-diagonal (finger i moves only contact i), so every solve below is a closed-form 2x2."""
    out = []
    for i in range(2):
        sign = _MIRROR_SIGN[i]
        qa = q[..., 2 * i] + geometry.mount_tilt
        qab = qa + q[..., 2 * i + 1]
        (l1, l2), base = geometry.links[i], geometry.bases[i]
        ex, ey = base[0] + l1 * sign * np.cos(qa), base[1] + l1 * np.sin(qa)
        cx, cy = ex + l2 * sign * np.cos(qab), ey + l2 * np.sin(qab)
        nx = OUTWARD_NORMALS[i][0]  # the normals are +-x in the object frame
        blocks = []
        for theta in (theta_plant, theta_law):
            # contact point = centre - rho R(theta) nu_i, nu_i = (nx, 0)
            px = cx - geometry.fingertip_radius * nx * np.cos(theta)
            py = cy - geometry.fingertip_radius * nx * np.sin(theta)
            # columns s perp(p - base), s perp(p - elbow); perp(v) = (-v_y, v_x)
            blocks.append(
                (
                    -sign * (py - base[1]),
                    -sign * (py - ey),
                    sign * (px - base[0]),
                    sign * (px - ex),
                )
            )
        out.append(blocks)
    return out


def _law_rhs(x_o, u, delta, normal_force, geometry, q=None):
    """Gamma^T (tau + tau_g,h) + tau_g,o at rest under law (3) (the right-hand side of eq. (1),
    M x_o_ddot = rhs at x_o_dot = 0), with tau the law's torque for the commanded world wrench u
    (u may carry extra leading axes, e.g. several wrenches per point). Elementwise over the batch
    (no matrix calls), complex-step safe; ``q`` = IK(x_o, delta) when already known."""
    theta = x_o[..., 2]
    if q is None:
        q = inverse_kinematics(x_o, delta, geometry, check=False)
    # The law's estimate under the closure: theta_hat = theta + atan(delta / (2 (r0 + rho))).
    theta_hat = theta + np.arctan(delta / (2.0 * (geometry.r0 + geometry.fingertip_radius)))
    blocks = _finger_blocks(q, theta, theta_hat, geometry)
    ch, sh = np.cos(theta_hat), np.sin(theta_hat)
    body = (ch * u[..., 0] + sh * u[..., 1], -sh * u[..., 0] + ch * u[..., 1], u[..., 2])
    lam = normal_force / N_G_HAT[1, 0]
    f = [sum(G_HAT_PINV[j, k] * body[k] for k in range(3)) + lam * N_G_HAT[j, 0] for j in range(4)]
    tau_g = finger_gravity(q, geometry) if geometry.gravity_in_plane != 0.0 else None
    c, s = np.cos(theta), np.sin(theta)
    contact = contact_points(delta, geometry)
    fx_total, fy_total, mz_total = 0.0, 0.0, 0.0
    for i in range(2):
        (p11, p12, p21, p22), (c11, c12, c21, c22) = blocks[i]
        # Commanded world force at contact i: R(theta_hat) (t_i d_t + n_i d_n), d from eq. (30).
        d = CONTACT_DIRECTIONS[i]
        lx = d[0, 0] * f[2 * i] + d[0, 1] * f[2 * i + 1]
        ly = d[1, 0] * f[2 * i] + d[1, 1] * f[2 * i + 1]
        wx, wy = ch * lx - sh * ly, sh * lx + ch * ly
        # tau_i = J_pc_i^T (wx, wy) (+ gravity), then F_i = J_p_i^{-T} tau_i (2x2 closed form).
        ta, tb = c11 * wx + c21 * wy, c12 * wx + c22 * wy
        if tau_g is not None:
            ta, tb = ta + tau_g[..., 2 * i], tb + tau_g[..., 2 * i + 1]
        det = p11 * p22 - p12 * p21
        fx = (p22 * ta - p21 * tb) / det
        fy = (-p12 * ta + p11 * tb) / det
        # W_i^T F_i: the force and its moment about the object's centre, arm R(theta) c_i.
        ax = c * contact[..., i, 0] - s * contact[..., i, 1]
        ay = s * contact[..., i, 0] + c * contact[..., i, 1]
        fx_total, fy_total = fx_total + fx, fy_total + fy
        mz_total = mz_total + ax * fy - ay * fx
    rhs = np.stack([fx_total + 0 * theta, fy_total + 0 * theta, mz_total + 0 * theta], axis=-1)
    return rhs + object_gravity(geometry)


def _object_mass_at_rest(x_o, delta, geometry, q=None):
    """(M = M_o + Gamma^T M_h Gamma (n,3,3), Gamma (n,4,3), q (n,4)) at rest (real arrays)."""
    if q is None:
        q = inverse_kinematics(x_o, delta, geometry, check=False)
    jp = _contact_kinematics(q, x_o[..., 2], geometry)[1]
    w, _ = object_contact_map(x_o, delta, geometry)
    gamma = np.linalg.solve(jp, w)
    m_h = finger_mass_matrix(q, geometry)
    return object_mass_matrix(geometry) + np.swapaxes(gamma, -1, -2) @ m_h @ gamma, gamma, q


def _estimate_rate_map(q, gamma, geometry):
    """C_v (n,3,3) = d x_hat_dot / d x_o_dot at rest: the loop differentiates its estimate along
    the joint rates, q_dot = Gamma x_o_dot (eq. (2): the material contact points move with the
    object, while the fingertip centres, which the estimate reads, also turn with the distal
    links; so C_v differs from the pose map C_p)."""
    n = q.shape[0]
    h = 1e-30
    centres = fingertip_centres(q, geometry)
    d = centres[:, 0] - centres[:, 1]
    dd = (d * d).sum(-1)
    c_v = np.zeros((n, 3, 3))
    for k in range(3):
        rate = np.imag(fingertip_centres(q + 1j * h * gamma[:, :, k], geometry)) / h  # (n,2,2)
        c_v[:, 0:2, k] = 0.5 * (rate[:, 0] + rate[:, 1])
        d_dot = rate[:, 0] - rate[:, 1]
        c_v[:, 2, k] = (d[:, 0] * d_dot[:, 1] - d[:, 1] * d_dot[:, 0]) / dd
    return c_v


def linearize_implemented(
    x_o,
    delta,
    normal_force=LOOP_NORMAL_FORCE,
    geometry: HandGeometry = DEFAULT_GEOMETRY,
    *,
    x_eq=None,
    check_cone: bool = True,
):
    """A (n,6,6), B (n,6,3), V (n,6), u* (n,3) of the object-level dynamics (eq. 1) under law (3)
    as the loop implements it, at operating points at rest (object at x_o, contact offset delta,
    squeeze ``normal_force`` N per contact), in the coordinates of the loop's estimate x_hat.

    The input u is the world wrench the law is asked for (u = e - L_c x_tilde_hat); the law
    re-evaluates J_h at (q, theta_hat) and turns u into the object frame by theta_hat, with the
    nominal squeeze lambda N_G. At rest the object needs u* (the moment of the squeeze at the
    offset contact, and gravity, if any): rhs(x*, u*) = 0, so A = M^-1 d rhs/dx (complex step;
    the dM^-1 term multiplies rhs = 0) and B = M^-1 d rhs/du (the law is linear in u). The loop
    feeds back x_hat = h(x): under the closure theta_hat = theta + atan(delta / (2 (r0 + rho))) and
    the midpoint is P + R(theta) (0, -delta/2), so C_p = dh/dx_o is exact; its rate estimate is
    x_hat_dot = C_v x_o_dot (:func:`_estimate_rate_map`). The returned model is (C A C^-1, C B)
    with C = diag(C_p, C_v): its closed loop A - B L_c has the poles of the loop's
    linearization (tested against central differences of control_law + eq. (1)). V = f(x*, u = 0) + A (x_eq - x*) in x_hat coordinates, x_eq = [XO_EQ, 0].
    ``check_cone``: raise ValueError naming the force when the squeeze at u* leaves the friction
    cone (with the loop's margin) at some point."""
    if geometry.gravity_in_plane != 0.0:
        raise ValueError(
            f"gravity_in_plane={geometry.gravity_in_plane!r}: the implemented-law design model is "
            "derived for the horizontal hand (0, A.3); with in-plane gravity the loop's cone QP "
            "raises the squeeze with the load, which it does not linearize (use design_model "
            "'paper')"
        )
    x_o = _check_shape("x_o", np.atleast_2d(np.asarray(x_o, dtype=float)), 3)
    n = x_o.shape[0]
    delta = check_delta(np.broadcast_to(np.asarray(delta, dtype=float), (n,)))
    normal_force = np.broadcast_to(np.asarray(normal_force, dtype=float), (n,))
    _check_finite("normal_force", normal_force)
    if (normal_force <= 0).any():
        raise ValueError(f"normal_force={normal_force.min()!r} N must be positive (pushing)")
    q_star = inverse_kinematics(x_o, delta, geometry)  # every point must be a grasp
    zero = np.zeros((n, 3))
    # rhs is affine in u: one pass over u = 0, e_1, e_2, e_3 gives rhs0 and the exact columns.
    wrenches = np.concatenate([np.zeros((1, 1, 3)), np.eye(3)[:, None, :]]) + zero
    rhs_all = _law_rhs(x_o, wrenches, delta, normal_force, geometry, q=q_star)
    rhs0 = rhs_all[0]
    k_u = np.moveaxis(rhs_all[1:] - rhs0, 0, -1)
    u_star = -np.linalg.solve(k_u, rhs0[..., None])[..., 0]
    theta_hat = x_o[:, 2] + np.arctan(delta / (2.0 * (geometry.r0 + geometry.fingertip_radius)))
    if check_cone:
        # The commanded contact forces at u*: G_hat^+ diag(R(theta_hat), 1)^T u* + lambda N_G.
        ch, sh = np.cos(theta_hat), np.sin(theta_hat)
        body = np.stack(
            [
                ch * u_star[:, 0] + sh * u_star[:, 1],
                -sh * u_star[:, 0] + ch * u_star[:, 1],
                u_star[:, 2],
            ],
            axis=-1,
        )
        lam = normal_force / N_G_HAT[1, 0]
        check_loop_squeeze(body @ G_HAT_PINV.T + lam[:, None] * N_G_HAT[:, 0], geometry.friction)
    d_rhs = np.zeros((n, 3, 3))
    h = 1e-30
    for k in range(3):
        step = np.zeros(3, dtype=complex)
        step[k] = 1j * h
        d_rhs[:, :, k] = np.imag(_law_rhs(x_o + step, u_star, delta, normal_force, geometry)) / h
    m, gamma, _ = _object_mass_at_rest(x_o, delta, geometry, q_star)
    c_p = np.zeros((n, 3, 3))
    c_p[:, 0, 0] = c_p[:, 1, 1] = c_p[:, 2, 2] = 1.0
    c_p[:, 0, 2] = 0.5 * delta * np.cos(x_o[:, 2])
    c_p[:, 1, 2] = 0.5 * delta * np.sin(x_o[:, 2])
    c_v = _estimate_rate_map(q_star, gamma, geometry)
    # z = C x with C = diag(C_p, C_v): z_dot = C A C^-1 z + C B u, and u = -L_c z gives
    # C (A - B L_c C) C^-1, the loop's linearization up to a similarity.
    a = np.zeros((n, 6, 6))
    a[:, 0:3, 3:6] = c_p @ np.linalg.inv(c_v)
    a[:, 3:6, 0:3] = c_v @ np.linalg.solve(m, d_rhs) @ np.linalg.inv(c_p)
    b = np.zeros((n, 6, 3))
    b[:, 3:6, :] = c_v @ np.linalg.solve(m, k_u)
    x_eq = np.concatenate([XO_EQ, np.zeros(3)]) if x_eq is None else np.asarray(x_eq, float)
    x_hat_pose = x_o.copy()
    x_hat_pose[:, 0] += 0.5 * delta * np.sin(x_o[:, 2])
    x_hat_pose[:, 1] -= 0.5 * delta * np.cos(x_o[:, 2])
    x_hat_pose[:, 2] = theta_hat
    x_hat_star = np.concatenate([x_hat_pose, zero], axis=-1)
    v = np.zeros((n, 6))
    v[:, 3:6] = np.einsum("nij,nj->ni", c_v, np.linalg.solve(m, rhs0[..., None])[..., 0])
    v = v + np.einsum("nij,nj->ni", a, x_eq - x_hat_star)
    return a, b, v, u_star
