"""The Xi sampler's two hot paths, compiled: the joint-box test of its proposals and the
linearization :func:`synthesis.hand_dynamics.linearize_implemented` of the accepted ones.

In numpy, at 10^5 scenarios, the sampler spent about 0.7 s on the inverse kinematics of its 10^6
proposals and 1.8 s on the linearization: dozens of numpy calls per formula on arrays of a few
values per sample, complex temporaries for the complex step, batched 3x3 solves; their dispatch
and temporaries, not the arithmetic, were the cost. Here each is one Numba loop over the samples,
compiled without fast-math (nothing is contracted or reassociated), with the 2x2 solves in closed
form and the 3x3 ones by Gaussian elimination with partial pivoting (LAPACK's algorithm).

Proposals (:func:`grasp_in_joint_box`): ``in_joint_box(inverse_kinematics(x_o, delta,
check=False))`` of ``synthesis.scenarios``. The inverse kinematics repeats the reference's
floating-point operations in the reference's order, with the libm functions that numpy's float64
ufuncs call, so the joint angles are the reference's bit for bit (NaN where a fingertip cannot
reach its contact). Two shortcuts change no decision: an elbow angle is first judged by its
cosine against the cosines of the box's bounds, widened by ``COS_MARGIN`` (far above acos's
rounding), and the test stops at the first angle outside the box.

Linearization (:func:`linearize_kernel`): the reference's model term by term (``_law_rhs``, the
law's right-hand side at rest; its complex-step derivative along x_o, with the same step;
``_object_mass_at_rest``; ``_estimate_rate_map``; the assembly of C A C^-1, C B and V). The
right-hand side is written once and compiled by Numba for float64 and for complex128. The complex
step enters through the cosine and sine of every angle that moves with it (object, estimate,
links), each perturbed by its rate, i.e. the values cmath gives for a step of 1e-30 (the terms in
h^2 are far below rounding); the joint angles' rates come from the grasp closure's Jacobian instead
of a complex inverse kinematics, and the estimate's rate map from the fingertip centres' Jacobian,
which the reference's complex steps evaluate. That and the solves round differently from the
reference: B and u* agree with it to about 1e-15 relative, A to about 1e-13 of its norm (its
stiffness block is a small difference of larger terms), V to about 1e-14 of
``|V| + |A| |x_eq - x_o|`` (at small delta V is such a difference too), no more than the
reference's own results change when x_o moves by one unit in the last place. Inputs the kernel
does not handle go to the reference, which raises its error: in-plane gravity (the model refuses
it), NaN, delta outside Delta, a non-positive squeeze, a pose without a grasp; the squeeze's
friction cone is checked by the reference's :func:`check_loop_squeeze` on the commanded forces
the kernel returns.

Numba compiles both kernels on first use and caches them next to this file (about 8 s, once).
tests/synthesis/test_hand_dynamics_kernel.py compares the proposal masks with the reference bit
for bit over whole chunks and (A, B, V, u*) to 1e-12 on thousands of operating points.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import njit
from robust_dexterity.models.hand import FINGER_MIRRORED, OUTWARD_NORMALS, XO_EQ, HandGeometry
from robust_dexterity.synthesis import hand_dynamics
from robust_dexterity.synthesis.grasp import DELTA_RANGE, G_HAT_PINV, N_G_HAT
from robust_dexterity.synthesis.hand_dynamics import (
    CONTACT_DIRECTIONS,
    DEFAULT_GEOMETRY,
    LOOP_NORMAL_FORCE,
    check_loop_squeeze,
)

# Layout of the packed constants built by ``pack_constants`` (offsets into one float array).
SIGNS = 0  # 2: +1 or -1, each finger's joint axis (+-z)
LINKS = 2  # 2 x 2: (l1, l2) of finger i at LINKS + 2 i
LINKS_SQUARED = 6  # 2 x 2: (l1**2, l2**2) of finger i
TWO_L1_L2 = 10  # 2: 2 l1 l2 of finger i
BASES = 12  # 2 x 2: (x, y) of finger i's base
TILT = 16  # the fingers' mounting tilt
CENTRES = 17  # 2 x 2: fingertip centre i in the object frame at delta = 0, c_i + rho nu_i
CONTACT_X = 21  # 2: x of contact i in the object frame (contact 2 sits at y = -delta)
RHO_NORMAL_X = 23  # 2: rho nu_i,x (the normals are +-x in the object frame)
ESTIMATE_SPAN = 25  # 2 (r0 + rho): theta_hat = theta + atan(delta / ESTIMATE_SPAN)
G_PINV = 26  # 4 x 3, row-major: G_hat^+[j, k] at G_PINV + 3 j + k
NULL = 38  # 4: N_G of G_hat
DIRECTIONS = 42  # 2 x 2 x 2: component k of contact i, axis a at DIRECTIONS + 4 i + 2 a + k
LINK_MASSES = 50  # 2 x 2: (m1, m2) of finger i
LINK_INERTIAS = 54  # 2 x 2: (i1, i2) of finger i, about the links' centres of mass
OBJECT_MASS, OBJECT_INERTIA = 58, 59
SIZE = 60

COMPLEX_STEP = 1e-30  # the reference's step


def pack_constants(geometry: HandGeometry) -> np.ndarray:
    """The constants of ``geometry``, in the layout above, computed by the reference's own
    expressions (``l1**2``, ``2.0 * l1 * l2``, ...), so that they round as there."""
    constants = np.zeros(SIZE)
    centres = geometry.contact_points + geometry.fingertip_radius * OUTWARD_NORMALS
    for i in range(2):
        l1, l2 = geometry.links[i]
        constants[SIGNS + i] = -1.0 if FINGER_MIRRORED[i] else 1.0
        constants[LINKS + 2 * i : LINKS + 2 * i + 2] = l1, l2
        constants[LINKS_SQUARED + 2 * i : LINKS_SQUARED + 2 * i + 2] = l1**2, l2**2
        constants[TWO_L1_L2 + i] = 2.0 * l1 * l2
        constants[RHO_NORMAL_X + i] = geometry.fingertip_radius * OUTWARD_NORMALS[i][0]
    constants[BASES : BASES + 4] = np.ravel(geometry.bases)
    constants[TILT] = geometry.mount_tilt
    constants[CENTRES : CENTRES + 4] = np.ravel(centres)
    constants[CONTACT_X : CONTACT_X + 2] = geometry.contact_points[:, 0]
    constants[ESTIMATE_SPAN] = 2.0 * (geometry.r0 + geometry.fingertip_radius)
    constants[G_PINV : G_PINV + 12] = np.ravel(G_HAT_PINV)
    constants[NULL : NULL + 4] = N_G_HAT[:, 0]
    constants[DIRECTIONS : DIRECTIONS + 8] = np.ravel(CONTACT_DIRECTIONS)
    constants[LINK_MASSES : LINK_MASSES + 4] = np.ravel(geometry.link_masses)
    constants[LINK_INERTIAS : LINK_INERTIAS + 4] = np.ravel(geometry.link_inertias)
    constants[OBJECT_MASS] = geometry.object_mass
    constants[OBJECT_INERTIA] = geometry.object_inertia
    return constants


# The wrappers' constants, packed once per geometry (the sampler calls them per chunk; the
# kernels only read them).
_constants = functools.lru_cache(maxsize=8)(pack_constants)


# ---- the reference's formulas ---------------------------------------------------------------------


@njit(inline="always")
def _atan2(y, x):
    """hand_dynamics._atan2 (real)."""
    return 2.0 * math.atan(y / (math.sqrt(x * x + y * y) + x))


@njit(inline="always")
def _centre_offset(delta, constants, i):
    """Fingertip centre i in the object frame, c_i(delta) + rho nu_i (contact 2 sits at -delta)."""
    if i == 0:
        return constants[CENTRES], constants[CENTRES + 1]
    return constants[CENTRES + 2], constants[CENTRES + 3] - delta


@njit(inline="always")
def _finger_target(x, y, c, s, delta, constants, i):
    """Where finger i's fingertip centre must be for the object at (x, y) turned by (cos, sin)
    theta = (c, s) (grasp_centre_targets), relative to its base and mirrored for finger 2, and
    the cosine of the elbow angle q_b that reaches it (inverse_kinematics)."""
    ox, oy = _centre_offset(delta, constants, i)
    tx = (x + (c * ox + -s * oy) - constants[BASES + 2 * i]) * constants[SIGNS + i]
    ty = y + (s * ox + c * oy) - constants[BASES + 2 * i + 1]
    l1_squared, l2_squared = constants[LINKS_SQUARED + 2 * i], constants[LINKS_SQUARED + 2 * i + 1]
    cos_b = (tx * tx + ty * ty - l1_squared - l2_squared) / constants[TWO_L1_L2 + i]
    return tx, ty, cos_b


@njit(inline="always")
def _finger_angles(tx, ty, cos_b, constants, i):
    """(q_a, q_b, cos q_b) of finger i from _finger_target: inverse_kinematics' elbow branch
    (NaN angles when the target is out of reach)."""
    l1, l2 = constants[LINKS + 2 * i], constants[LINKS + 2 * i + 1]
    qb = math.acos(cos_b)
    cb = math.cos(qb)
    qa = _atan2(ty, tx) - _atan2(l2 * math.sin(qb), l1 + l2 * cb)
    return qa - constants[TILT], qb, cb


@njit(inline="always")
def _centre_jacobian(ca, sa, cab, sab, constants, i):
    """d(fingertip centre i - base)/d(q_a, q_b), mirrored for finger 2, (j11, j12, j21, j22), for
    (cos, sin) of the proximal link's angle q_a + tilt and of the distal link's q_a + tilt + q_b."""
    l1, l2 = constants[LINKS + 2 * i], constants[LINKS + 2 * i + 1]
    return -l1 * sa - l2 * sab, -l2 * sab, l1 * ca + l2 * cab, l2 * cab


@njit(inline="always")
def _stepped(cos, sin, rate):
    """cos and sin of (angle + i h rate) for the complex step h: cos - i h rate sin and
    sin + i h rate cos (cmath's values: the terms in h^2 are far below rounding)."""
    step = COMPLEX_STEP * rate
    return complex(cos, -step * sin), complex(sin, step * cos)


# Generic in float64 and complex128 from here on (Numba compiles one version per argument types).


@njit(inline="always")
def _lever_arms(c, s, delta, constants):
    """R(theta) c_i of both contacts, (x1, y1, x2, y2): contact 1 at (CONTACT_X_1, 0), contact 2
    at (CONTACT_X_2, -delta)."""
    x1, x2 = constants[CONTACT_X], constants[CONTACT_X + 1]
    return c * x1 - s * 0.0, s * x1 + c * 0.0, c * x2 - s * -delta, s * x2 + c * -delta


@njit(inline="always")
def _finger(ca, sa, cab, sab, c, s, ch, sh, constants, i):
    """Finger i with (cos, sin) of its links' angles (ca, sa), (cab, sab): hand_dynamics.
    _finger_blocks' J_p blocks (p11, p12, p21, p22) at the plant's contact point (object angle
    (c, s)) and at the law's (estimated angle (ch, sh)), and its fingertip centre."""
    sign = constants[SIGNS + i]
    l1, l2 = constants[LINKS + 2 * i], constants[LINKS + 2 * i + 1]
    bx, by = constants[BASES + 2 * i], constants[BASES + 2 * i + 1]
    ex, ey = bx + l1 * sign * ca, by + l1 * sa
    cx, cy = ex + l2 * sign * cab, ey + l2 * sab
    rho_nx = constants[RHO_NORMAL_X + i]
    # contact point = centre - rho R(theta) nu_i; columns s perp(p - base), s perp(p - elbow)
    px, py = cx - rho_nx * c, cy - rho_nx * s
    plant = (-sign * (py - by), -sign * (py - ey), sign * (px - bx), sign * (px - ex))
    px, py = cx - rho_nx * ch, cy - rho_nx * sh
    law = (-sign * (py - by), -sign * (py - ey), sign * (px - bx), sign * (px - ex))
    return plant, law, (cx, cy)


@njit(inline="always")
def _commanded_forces(ch, sh, u0, u1, u2, lam, constants):
    """Law (3)'s contact forces G_hat^+ diag(R(theta_hat), 1)^T u + lambda N_G (4 components)."""
    body = (ch * u0 + sh * u1, -sh * u0 + ch * u1, u2)
    g = G_PINV
    return (
        constants[g] * body[0] + constants[g + 1] * body[1] + constants[g + 2] * body[2]
        + lam * constants[NULL],
        constants[g + 3] * body[0] + constants[g + 4] * body[1] + constants[g + 5] * body[2]
        + lam * constants[NULL + 1],
        constants[g + 6] * body[0] + constants[g + 7] * body[1] + constants[g + 8] * body[2]
        + lam * constants[NULL + 2],
        constants[g + 9] * body[0] + constants[g + 10] * body[1] + constants[g + 11] * body[2]
        + lam * constants[NULL + 3],
    )  # fmt: skip


@njit(inline="always")
def _contact_force(plant, law, tangential, normal, ch, sh, constants, i):
    """The world force on the object at contact i, J_p_i^-T J_pc_i^T (wx, wy), for the
    commanded world force (wx, wy) = R(theta_hat) D_i (tangential, normal) (2x2 closed form)."""
    p11, p12, p21, p22 = plant
    c11, c12, c21, c22 = law
    d = DIRECTIONS + 4 * i
    lx = constants[d] * tangential + constants[d + 1] * normal
    ly = constants[d + 2] * tangential + constants[d + 3] * normal
    wx, wy = ch * lx - sh * ly, sh * lx + ch * ly
    ta, tb = c11 * wx + c21 * wy, c12 * wx + c22 * wy
    det = p11 * p22 - p12 * p21
    return (p22 * ta - p21 * tb) / det, (-p12 * ta + p11 * tb) / det


@njit(inline="always")
def _law_rhs(finger_1, finger_2, c, s, ch, sh, delta, u, lam, constants):
    """hand_dynamics._law_rhs at rest (no gravity) for the commanded world wrench u and squeeze
    lambda: sum_i W_i^T F_i, the contact forces and their moments about the object's centre."""
    ax1, ay1, ax2, ay2 = _lever_arms(c, s, delta, constants)
    f = _commanded_forces(ch, sh, u[0], u[1], u[2], lam, constants)
    fx1, fy1 = _contact_force(finger_1[0], finger_1[1], f[0], f[1], ch, sh, constants, 0)
    fx2, fy2 = _contact_force(finger_2[0], finger_2[1], f[2], f[3], ch, sh, constants, 1)
    return fx1 + fx2, fy1 + fy2, ax1 * fy1 - ay1 * fx1 + ax2 * fy2 - ay2 * fx2


# ---- the kernels ----------------------------------------------------------------------------------

# The joint-box test first compares cos q_b with the cosines of the box's q_b bounds, widened by
# this much (far above acos's rounding), and computes the angles only when that does not decide.
COS_MARGIN = 1e-9


@njit(cache=True, nogil=True)
def grasp_in_joint_box(x_o, delta, constants, q_low, q_high, keep):
    """``keep[k]``: the grasp of the object at ``x_o[k]`` with offset ``delta[k]`` has its joint
    angles in the box [q_low, q_high] (False when a fingertip cannot reach its contact)."""
    # q_b = acos(cos q_b) in [0, pi] decreases with cos q_b.
    cos_b_high = (
        math.cos(max(q_low[1], 0.0)) + COS_MARGIN,
        math.cos(max(q_low[3], 0.0)) + COS_MARGIN,
    )
    cos_b_low = (
        math.cos(min(q_high[1], math.pi)) - COS_MARGIN,
        math.cos(min(q_high[3], math.pi)) - COS_MARGIN,
    )
    for k in range(x_o.shape[0]):
        x, y, theta, dl = x_o[k, 0], x_o[k, 1], x_o[k, 2], delta[k]
        c, s = math.cos(theta), math.sin(theta)
        t1x, t1y, cos_b1 = _finger_target(x, y, c, s, dl, constants, 0)
        t2x, t2y, cos_b2 = _finger_target(x, y, c, s, dl, constants, 1)
        inside = cos_b_low[0] <= cos_b1 <= cos_b_high[0] and cos_b_low[1] <= cos_b2 <= cos_b_high[1]
        for i in range(2):
            if not inside:
                break
            if i == 0:
                qa, qb, _ = _finger_angles(t1x, t1y, cos_b1, constants, 0)
            else:
                qa, qb, _ = _finger_angles(t2x, t2y, cos_b2, constants, 1)
            inside = (
                q_low[2 * i] <= qa <= q_high[2 * i] and q_low[2 * i + 1] <= qb <= q_high[2 * i + 1]
            )
        keep[k] = inside


@njit(inline="always")
def _solve3(m, rhs, columns):
    """rhs[:, :columns] <- m^-1 rhs[:, :columns] by Gaussian elimination with partial pivoting
    (LAPACK's gesv); m (3x3) is overwritten."""
    for col in range(3):
        pivot = col
        for r in range(col + 1, 3):
            if abs(m[r, col]) > abs(m[pivot, col]):
                pivot = r
        if pivot != col:
            for j in range(3):
                m[col, j], m[pivot, j] = m[pivot, j], m[col, j]
            for j in range(columns):
                rhs[col, j], rhs[pivot, j] = rhs[pivot, j], rhs[col, j]
        for r in range(col + 1, 3):
            factor = m[r, col] / m[col, col]
            for j in range(col + 1, 3):
                m[r, j] -= factor * m[col, j]
            for j in range(columns):
                rhs[r, j] -= factor * rhs[col, j]
    for col in range(2, -1, -1):
        for j in range(columns):
            value = rhs[col, j]
            for r in range(col + 1, 3):
                value -= m[col, r] * rhs[r, j]
            rhs[col, j] = value / m[col, col]


@njit(cache=True, nogil=True)
def linearize_kernel(x_o, delta, normal_force, x_eq, constants, a, b, v, u_star, f_command):
    """hand_dynamics.linearize_implemented at every (x_o[k], delta[k], normal_force[k]) into the
    zeroed ``a`` (n,6,6), ``b`` (n,6,3), ``v`` (n,6) and ``u_star`` (n,3), and the commanded
    contact forces at u* into ``f_command`` (n,4). Returns False (the outputs then incomplete)
    at the first pose where a fingertip cannot reach its contact."""
    h = COMPLEX_STEP
    zero = (0.0, 0.0, 0.0)
    units = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    k_u = np.empty((3, 3))
    u_rhs = np.empty((3, 1))
    mass = np.empty((3, 3))
    # M^-1 applied to [d rhs/dx_o (3 columns), k_u = d rhs/du (3), rhs0 (1)]
    solved = np.empty((3, 7))
    cos_qb = np.empty(2)  # cos q_b of each finger
    trig = np.empty((2, 4))  # (cos, sin) of each finger's q_a + tilt and q_a + tilt + q_b
    jacobian = np.empty((2, 4))  # _centre_jacobian of each finger
    joint_rates = np.empty((3, 4))  # d q / d x_o_k of the grasp closure, row k
    gamma = np.empty((4, 3))
    centre_rates = np.empty((2, 2))  # the fingertip centres' velocities per x_o_dot_k
    c_v = np.empty((3, 3))
    c_v_inverse = np.empty((3, 3))
    stiffness = np.empty(3)
    for n in range(x_o.shape[0]):
        x, y, theta, dl = x_o[n, 0], x_o[n, 1], x_o[n, 2], delta[n]
        lam = normal_force[n] / constants[NULL + 1]
        estimate_offset = math.atan(dl / constants[ESTIMATE_SPAN])
        c, s = math.cos(theta), math.sin(theta)
        ch, sh = math.cos(theta + estimate_offset), math.sin(theta + estimate_offset)
        for i in range(2):
            tx, ty, cos_b = _finger_target(x, y, c, s, dl, constants, i)
            if not abs(cos_b) < 1.0:
                return False
            q_a, q_b, cos_qb[i] = _finger_angles(tx, ty, cos_b, constants, i)
            qa = q_a + constants[TILT]
            qab = qa + q_b
            trig[i, 0], trig[i, 1] = math.cos(qa), math.sin(qa)
            trig[i, 2], trig[i, 3] = math.cos(qab), math.sin(qab)
            j11, j12, j21, j22 = _centre_jacobian(
                trig[i, 0], trig[i, 1], trig[i, 2], trig[i, 3], constants, i
            )
            jacobian[i, 0], jacobian[i, 1], jacobian[i, 2], jacobian[i, 3] = j11, j12, j21, j22
            # The grasp closure's joint rates along x, y and theta: the centre's Jacobian
            # inverted on the rate of its target (mirrored for finger 2), the derivative that
            # the reference's complex step takes through inverse_kinematics.
            sign = constants[SIGNS + i]
            ox, oy = _centre_offset(dl, constants, i)
            det = j11 * j22 - j12 * j21
            for k, (dtx, dty) in enumerate(
                ((sign, 0.0), (0.0, 1.0), (sign * (-s * ox - c * oy), c * ox - s * oy))
            ):
                joint_rates[k, 2 * i] = (j22 * dtx - j12 * dty) / det
                joint_rates[k, 2 * i + 1] = (-j21 * dtx + j11 * dty) / det
        finger_1 = _finger(
            trig[0, 0], trig[0, 1], trig[0, 2], trig[0, 3], c, s, ch, sh, constants, 0
        )
        finger_2 = _finger(
            trig[1, 0], trig[1, 1], trig[1, 2], trig[1, 3], c, s, ch, sh, constants, 1
        )
        # rhs is affine in u: rhs0 and the columns rhs(e_k) - rhs0, as the reference.
        rhs0 = _law_rhs(finger_1, finger_2, c, s, ch, sh, dl, zero, lam, constants)
        for k in range(3):
            column = _law_rhs(finger_1, finger_2, c, s, ch, sh, dl, units[k], lam, constants)
            for r in range(3):
                k_u[r, k] = column[r] - rhs0[r]
                solved[r, 3 + k] = k_u[r, k]
        for r in range(3):
            u_rhs[r, 0] = rhs0[r]
            solved[r, 6] = rhs0[r]
        _solve3(k_u, u_rhs, 1)
        u = (-u_rhs[0, 0], -u_rhs[1, 0], -u_rhs[2, 0])
        u_star[n, 0], u_star[n, 1], u_star[n, 2] = u
        f = _commanded_forces(ch, sh, u[0], u[1], u[2], lam, constants)
        f_command[n, 0], f_command[n, 1], f_command[n, 2], f_command[n, 3] = f

        # d rhs / dx_o at u* by complex step along x, y and theta: the step enters through the
        # (cos, sin) of every angle that moves, each with its rate.
        for k in range(3):
            ca1, sa1 = _stepped(trig[0, 0], trig[0, 1], joint_rates[k, 0])
            cab1, sab1 = _stepped(trig[0, 2], trig[0, 3], joint_rates[k, 0] + joint_rates[k, 1])
            ca2, sa2 = _stepped(trig[1, 0], trig[1, 1], joint_rates[k, 2])
            cab2, sab2 = _stepped(trig[1, 2], trig[1, 3], joint_rates[k, 2] + joint_rates[k, 3])
            theta_rate = 1.0 if k == 2 else 0.0
            ck, sk = _stepped(c, s, theta_rate)
            chk, shk = _stepped(ch, sh, theta_rate)
            rhs = _law_rhs(
                _finger(ca1, sa1, cab1, sab1, ck, sk, chk, shk, constants, 0),
                _finger(ca2, sa2, cab2, sab2, ck, sk, chk, shk, constants, 1),
                ck, sk, chk, shk, dl, u, lam, constants,
            )  # fmt: skip
            for r in range(3):
                solved[r, k] = rhs[r].imag / h

        # M = M_o + Gamma^T M_h Gamma, Gamma = J_p^-1 W (J_p block diagonal: 2x2 inverses).
        mass[:] = 0.0
        mass[0, 0] = mass[1, 1] = constants[OBJECT_MASS]
        mass[2, 2] = constants[OBJECT_INERTIA]
        arms = _lever_arms(c, s, dl, constants)
        for i in range(2):
            p11, p12, p21, p22 = (finger_1 if i == 0 else finger_2)[0]
            det = p11 * p22 - p12 * p21
            ax, ay = arms[2 * i], arms[2 * i + 1]
            for j in range(3):  # column j of W_i = [[1, 0, -a_y], [0, 1, a_x]]
                w0 = 1.0 if j == 0 else (-ay if j == 2 else 0.0)
                w1 = 1.0 if j == 1 else (ax if j == 2 else 0.0)
                gamma[2 * i, j] = (p22 * w0 - p12 * w1) / det
                gamma[2 * i + 1, j] = (-p21 * w0 + p11 * w1) / det
            # finger_mass_matrix's block of finger i
            l1, l2 = constants[LINKS + 2 * i], constants[LINKS + 2 * i + 1]
            m1, m2 = constants[LINK_MASSES + 2 * i], constants[LINK_MASSES + 2 * i + 1]
            i1, i2 = constants[LINK_INERTIAS + 2 * i], constants[LINK_INERTIAS + 2 * i + 1]
            c1, c2 = l1 / 2, l2 / 2
            cb = cos_qb[i]
            m_aa = i1 + i2 + m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * cb)
            m_ab = i2 + m2 * (c2**2 + l1 * c2 * cb)
            m_bb = i2 + m2 * c2**2
            for r in range(3):
                ga, gb = gamma[2 * i, r], gamma[2 * i + 1, r]
                for j in range(3):
                    ha, hb = gamma[2 * i, j], gamma[2 * i + 1, j]
                    mass[r, j] += ga * (m_aa * ha + m_ab * hb) + gb * (m_ab * ha + m_bb * hb)

        # C_v = d x_hat_dot / d x_o_dot (_estimate_rate_map): the estimate's midpoint and
        # direction of the fingertip centres, moved along q_dot = Gamma x_o_dot.
        c1x, c1y = finger_1[2]
        c2x, c2y = finger_2[2]
        dx, dy = c1x - c2x, c1y - c2y
        dd = dx * dx + dy * dy
        for k in range(3):
            for i in range(2):
                wa, wb = gamma[2 * i, k], gamma[2 * i + 1, k]
                j = jacobian[i]
                centre_rates[i, 0] = constants[SIGNS + i] * (j[0] * wa + j[1] * wb)
                centre_rates[i, 1] = j[2] * wa + j[3] * wb
            (r1x, r1y), (r2x, r2y) = centre_rates[0], centre_rates[1]
            c_v[0, k] = 0.5 * (r1x + r2x)
            c_v[1, k] = 0.5 * (r1y + r2y)
            c_v[2, k] = (dx * (r1y - r2y) - dy * (r1x - r2x)) / dd
        for r in range(3):
            for j in range(3):
                c_v_inverse[r, j] = 1.0 if r == j else 0.0
                k_u[r, j] = c_v[r, j]  # k_u is spent: the work copy of C_v
        _solve3(k_u, c_v_inverse, 3)

        _solve3(mass, solved, 7)
        # In the estimate's coordinates, C = diag(C_p, C_v) with C_p = [[1, 0, p], [0, 1, q],
        # [0, 0, 1]], C_p^-1 = [[1, 0, -p], [0, 1, -q], [0, 0, 1]]:
        # A = [[0, C_p C_v^-1], [C_v (M^-1 d rhs/dx_o) C_p^-1, 0]], B = [[0], [C_v M^-1 k_u]],
        # V = [0, C_v M^-1 rhs0] + A (x_eq - x_hat*), x_hat* = (P + R(theta) (0, -delta/2),
        # theta_hat, 0).
        p, q = 0.5 * dl * c, 0.5 * dl * s
        for r in range(3):
            shear = p if r == 0 else (q if r == 1 else 0.0)
            for j in range(3):
                a[n, r, 3 + j] = c_v_inverse[r, j] + shear * c_v_inverse[2, j]
            stiffness[:] = 0.0
            for t in range(3):
                for j in range(3):
                    stiffness[j] += c_v[r, t] * solved[t, j]
                    b[n, 3 + r, j] += c_v[r, t] * solved[t, 3 + j]
                v[n, 3 + r] += c_v[r, t] * solved[t, 6]
            a[n, 3 + r, 0] = stiffness[0]
            a[n, 3 + r, 1] = stiffness[1]
            a[n, 3 + r, 2] = stiffness[2] - p * stiffness[0] - q * stiffness[1]
        x_hat = (x + 0.5 * dl * s, y - 0.5 * dl * c, theta + estimate_offset, 0.0, 0.0, 0.0)
        for r in range(6):
            offset = 0.0
            for j in range(6):
                offset += a[n, r, j] * (x_eq[j] - x_hat[j])
            v[n, r] += offset
    return True


# ---- the callers' wrappers ------------------------------------------------------------------------


def proposals_in_joint_box(x_o, delta, q_box, geometry: HandGeometry = DEFAULT_GEOMETRY):
    """``in_joint_box(inverse_kinematics(x_o, delta, geometry, check=False))`` for the box
    ``q_box`` = (low, high) of ``synthesis.scenarios``, compiled; x_o (m,3), delta (m,)."""
    x_o = np.ascontiguousarray(x_o, dtype=float)
    keep = np.empty(x_o.shape[0], dtype=bool)
    low, high = (np.ascontiguousarray(bound, dtype=float) for bound in q_box)
    grasp_in_joint_box(
        x_o, np.ascontiguousarray(delta, dtype=float), _constants(geometry), low, high, keep
    )
    return keep


def _kernel_handles(x_o, delta, normal_force, geometry) -> bool:
    """Inputs the kernel linearizes as the reference would (the reference raises on the rest)."""
    n = x_o.shape[0]
    return bool(
        geometry.gravity_in_plane == 0.0
        and x_o.ndim == 2
        and x_o.shape[1] == 3
        and delta.shape in ((), (n,))
        and normal_force.shape in ((), (n,))
        and np.isfinite(x_o).all()
        and ((delta >= DELTA_RANGE[0]) & (delta <= DELTA_RANGE[1])).all()
        and (np.isfinite(normal_force) & (normal_force > 0)).all()
    )


def linearize_implemented(
    x_o, delta, normal_force=LOOP_NORMAL_FORCE, geometry: HandGeometry = DEFAULT_GEOMETRY
):
    """``hand_dynamics.linearize_implemented(x_o, delta, normal_force, geometry)`` (x_eq =
    [XO_EQ, 0], the friction cone checked), compiled: (A, B, V, u*) to rounding, and the same
    ValueError where the reference raises one (it is called to raise it)."""
    x_o = np.atleast_2d(np.asarray(x_o, dtype=float))
    delta, normal_force = np.asarray(delta, dtype=float), np.asarray(normal_force, dtype=float)
    if not _kernel_handles(x_o, delta, normal_force, geometry):
        return hand_dynamics.linearize_implemented(x_o, delta, normal_force, geometry)
    n = x_o.shape[0]
    a, b, v = np.zeros((n, 6, 6)), np.zeros((n, 6, 3)), np.zeros((n, 6))
    u_star, f_command = np.empty((n, 3)), np.empty((n, 4))
    grasped = linearize_kernel(
        np.ascontiguousarray(x_o),
        np.ascontiguousarray(np.broadcast_to(delta, (n,))),
        np.ascontiguousarray(np.broadcast_to(normal_force, (n,))),
        np.concatenate([XO_EQ, np.zeros(3)]),
        _constants(geometry),
        a, b, v, u_star, f_command,
    )  # fmt: skip
    if not grasped:  # the reference names the pose without a grasp
        return hand_dynamics.linearize_implemented(x_o, delta, normal_force, geometry)
    check_loop_squeeze(f_command, geometry.friction)
    return a, b, v, u_star
