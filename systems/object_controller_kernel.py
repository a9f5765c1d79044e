"""One tick of :class:`systems.object_controller.ObjectStateFeedback`'s fast path, compiled.

The law of a tick (estimate, J_h, the rolled grasp map's pseudo-inverse, the cone QP, tau) is a few
hundred floating-point operations on 4- and 6-vectors. As numpy calls their dispatch, not the
arithmetic, was the cost; as Python floats (the former fast path) the interpreter still took about
45 us. Here it is one Numba function that reads the hand state, the reference and the rolling
origin and writes tau, x_hat, f_command and lambda straight into the controller's discrete state.

The arithmetic is :func:`systems.object_controller.control_law`'s: the same expressions, term by
term and in the same order as the Python-float version it replaces, compiled without fast-math (so
nothing is contracted or reassociated), with the same ``math`` functions. Only the matrix products
of the reference are written out as sums, which differ from numpy's in the last bits, and the
cone QP is its closed form (:func:`systems.object_controller.internal_force`), with Python's
``min``/``max`` written out so NaN goes through the same way. An empty intersection of the cone
constraints is returned as ``QP_INFEASIBLE`` for the caller to raise the reference's error.
tests/systems/test_object_controller.py compares with ``control_law`` to 1e-12, and
tests/sims/hand/test_closed_loop.py whole closed-loop trajectories to 1e-9.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, types

# Layout of the packed constants built by ``pack_constants`` (offsets into one float array).
SIGNS = 0  # 2: +1 or -1, each finger's joint axis (+-z)
LINKS = 2  # 2 x 2: (l1, l2) of finger i at LINKS + 2 i
BASES = 6  # 2 x 2: (x, y) of finger i's base at BASES + 2 i
TILT, RHO, HALF, R0 = 10, 11, 12, 13  # mounting tilt, fingertip radius, r0 + rho, r0
NORMALS = 14  # 2 x 2: (x, y) of contact i's outward normal (object frame) at NORMALS + 2 i
DIRECTIONS = 18  # 2 x 2 x 2: component k of contact i, axis a at DIRECTIONS + 4 i + 2 a + k
X_O_EQ = 26  # 3
GAIN = 29  # 3 x 6, row-major: L_c[r, k] at GAIN + 6 r + k
NORMAL_FORCE, MU_C, MIN_NORMAL_FORCE, PREFILTER, CONE_QP = 47, 48, 49, 50, 51
SIZE = 52

OK, QP_INFEASIBLE = 0, 1


def pack_constants(
    signs,
    links,
    bases,
    mount_tilt,
    fingertip_radius,
    r0,
    normals,
    directions,
    x_o_eq,
    gain,
    normal_force,
    mu_c,
    min_normal_force,
    prefilter,
    cone_qp,
) -> np.ndarray:
    """The constants of one parameter set, in the layout above."""
    constants = np.zeros(SIZE)
    constants[SIGNS : SIGNS + 2] = signs
    constants[LINKS : LINKS + 4] = np.ravel(links)
    constants[BASES : BASES + 4] = np.ravel(bases)
    constants[TILT] = mount_tilt
    constants[RHO] = fingertip_radius
    constants[HALF] = r0 + fingertip_radius
    constants[R0] = r0
    constants[NORMALS : NORMALS + 4] = np.ravel(normals)
    constants[DIRECTIONS : DIRECTIONS + 8] = np.ravel(directions)
    constants[X_O_EQ : X_O_EQ + 3] = x_o_eq
    constants[GAIN : GAIN + 18] = np.ravel(gain)
    constants[NORMAL_FORCE] = normal_force
    constants[MU_C] = mu_c
    constants[MIN_NORMAL_FORCE] = min_normal_force
    constants[PREFILTER] = 1.0 if prefilter else 0.0
    constants[CONE_QP] = 1.0 if cone_qp else 0.0
    return constants


@njit(inline="always")
def _python_max(a, b):
    return b if b > a else a  # max(a, b) of Python: the first one unless the second is larger


@njit(inline="always")
def _python_min(a, b):
    return b if b < a else a


@njit(inline="always")
def _fingertip(hand, constants, i):
    """Centre of fingertip i, its velocity, and (cos, sin) of the proximal link's angle."""
    sign = constants[SIGNS + i]
    l1, l2 = constants[LINKS + 2 * i], constants[LINKS + 2 * i + 1]
    qa = hand[2 * i] + constants[TILT]  # the mounting tilt of the zero-angle direction
    qab = qa + hand[2 * i + 1]
    ca, sa, cab, sab = math.cos(qa), math.sin(qa), math.cos(qab), math.sin(qab)
    centre_x = constants[BASES + 2 * i] + sign * (l1 * ca + l2 * cab)
    centre_y = constants[BASES + 2 * i + 1] + (l1 * sa + l2 * sab)
    # The centre's rate: fingertip_centre_jacobian(q) @ v.
    dbx, dby = l2 * -sign * sab, l2 * cab
    jax, jay = l1 * -sign * sa + dbx, l1 * ca + dby
    va, vb = hand[4 + 2 * i], hand[4 + 2 * i + 1]
    return centre_x, centre_y, jax * va + dbx * vb, jay * va + dby * vb, ca, sa


@njit(cache=True)
def tick(hand, reference, origin, feedforward, constants, tau, x_hat, f_command, lam):
    """control_law(hand[:4], hand[4:], reference, ...) into ``tau`` (4), ``x_hat`` (6),
    ``f_command`` (4) and ``lam`` (1). ``origin``: (q_0, theta_0) (5) of the rolling-contact
    estimate, or empty for the fixed contacts; ``feedforward``: the wrench (3) or empty. Returns
    OK, or QP_INFEASIBLE (the outputs are then incomplete)."""
    rho, half, r0 = constants[RHO], constants[HALF], constants[R0]
    c1x, c1y, v1x, v1y, ca1, sa1 = _fingertip(hand, constants, 0)
    c2x, c2y, v2x, v2y, ca2, sa2 = _fingertip(hand, constants, 1)

    # estimate_object_state
    dx, dy = c1x - c2x, c1y - c2y
    alpha = math.atan2(dy, dx)
    ddx, ddy = v1x - v2x, v1y - v2y
    alpha_dot = (dx * ddy - dy * ddx) / (dx * dx + dy * dy)
    mx, my = 0.5 * (c1x + c2x), 0.5 * (c1y + c2y)
    mvx, mvy = 0.5 * (v1x + v2x), 0.5 * (v1y + v2y)
    rolling = origin.shape[0] != 0
    s1 = s2 = 0.0
    if not rolling:
        x_hat[0], x_hat[1], x_hat[2] = mx, my, alpha
        x_hat[3], x_hat[4], x_hat[5] = mvx, mvy, alpha_dot
    else:
        sign1, sign2 = constants[SIGNS], constants[SIGNS + 1]
        theta0 = origin[4]
        dphi1 = sign1 * (hand[0] + hand[1] - origin[0] - origin[1])
        dphi2 = sign2 * (hand[2] + hand[3] - origin[2] - origin[3])
        phi1_dot, phi2_dot = sign1 * (hand[4] + hand[5]), sign2 * (hand[6] + hand[7])
        theta = alpha
        for _ in range(8):
            spread = rho * (dphi1 + dphi2) - 2.0 * rho * (theta - theta0)
            k = 2.0 * half / (4.0 * half**2 + spread**2)
            step = (theta + math.atan2(spread, 2.0 * half) - alpha) / (1.0 - 2.0 * rho * k)
            theta -= step
            if abs(step) < 1e-13:
                break
        spread = rho * (dphi1 + dphi2) - 2.0 * rho * (theta - theta0)
        k = 2.0 * half / (4.0 * half**2 + spread**2)
        theta_dot = (alpha_dot - k * rho * (phi1_dot + phi2_dot)) / (1.0 - 2.0 * rho * k)
        shift, shift_dot = rho * (dphi1 - dphi2), rho * (phi1_dot - phi2_dot)
        c, s = math.cos(theta), math.sin(theta)
        x_hat[0] = mx - 0.5 * shift * -s
        x_hat[1] = my - 0.5 * shift * c
        x_hat[2] = theta
        x_hat[3] = mvx - 0.5 * shift_dot * -s + 0.5 * shift * theta_dot * c
        x_hat[4] = mvy - 0.5 * shift_dot * c + 0.5 * shift * theta_dot * s
        x_hat[5] = theta_dot
        # contact_shifts: how far each contact has rolled along its face.
        dtheta = theta - theta0
        s1, s2 = rho * (dphi1 - dtheta), -rho * (dphi2 - dtheta)
    theta = x_hat[2]

    # u = e - L_c x_tilde (eq. 15), with the prefilter e of the reference, plus the feed-forward.
    x_tilde = (
        x_hat[0] - constants[X_O_EQ],
        x_hat[1] - constants[X_O_EQ + 1],
        x_hat[2] - constants[X_O_EQ + 2],
        x_hat[3],
        x_hat[4],
        x_hat[5],
    )
    prefilter = constants[PREFILTER] != 0.0
    with_rate = reference.shape[0] == 6
    w0 = w1 = w2 = 0.0
    for r in range(3):
        row = GAIN + 6 * r
        u = 0.0
        for k in range(6):
            u += constants[row + k] * x_tilde[k]
        u = -u
        if prefilter:
            e = 0.0
            for k in range(3):
                e += constants[row + k] * (reference[k] - constants[X_O_EQ + k])
            u += e
            if with_rate:
                e = 0.0
                for k in range(3):
                    e += constants[row + 3 + k] * reference[3 + k]
                u += e
        if feedforward.shape[0] != 0:
            u = u + feedforward[r]
        if r == 0:
            w0 = u
        elif r == 1:
            w1 = u
        else:
            w2 = u

    # The world wrench in the object frame, then G^+ body = G^T (G G^T)^-1 body for
    # G = [[0, -1, 0, 1], [1, 0, -1, 0], [r0, s1, r0, -s2]] (estimated_grasp_map), whose
    # G G^T = [[2, 0, a], [0, 2, 0], [a, 0, cc]] is solved in closed form.
    c, s = math.cos(theta), math.sin(theta)
    b0, b1, b2 = c * w0 + s * w1, -s * w0 + c * w1, w2
    a, cc = -(s1 + s2), 2.0 * r0 * r0 + s1 * s1 + s2 * s2
    det = 2.0 * cc - a * a
    y0, y1, y2 = (cc * b0 - a * b2) / det, 0.5 * b1, (2.0 * b2 - a * b0) / det
    f0, f1, f2, f3 = y1 + r0 * y2, -y0 + s1 * y2, -y1 + r0 * y2, y0 - s2 * y2
    t = -(s1 - s2) / (2.0 * r0)
    norm = math.sqrt(2.0 * (1.0 + t * t))
    null_t, null_n = t / norm, 1.0 / norm  # N_G = (null_t, null_n, null_t, null_n)

    # internal_force: lambda_nom clipped to the half-lines of the cone constraints.
    lam_nom = constants[NORMAL_FORCE] / null_n
    squeeze = lam_nom
    if constants[CONE_QP] != 0.0:
        mu_c, f_min = constants[MU_C], constants[MIN_NORMAL_FORCE]
        lower, upper = -math.inf, math.inf
        for i in range(2):
            tangential, normal = (f0, f1) if i == 0 else (f2, f3)
            for j in range(3):
                # coefficient * lambda <= rhs
                if j == 0:
                    coefficient, rhs = null_t - mu_c * null_n, mu_c * normal - tangential
                elif j == 1:
                    coefficient, rhs = -null_t - mu_c * null_n, mu_c * normal + tangential
                else:
                    coefficient, rhs = -null_n, normal - f_min
                if coefficient < 0:
                    lower = _python_max(lower, rhs / coefficient)
                elif coefficient > 0:
                    upper = _python_min(upper, rhs / coefficient)
                elif rhs < 0:
                    upper = -math.inf
            if lower > upper:
                return QP_INFEASIBLE
        squeeze = _python_min(_python_max(lam_nom, lower), upper)
    lam[0] = squeeze
    f_command[0] = f0 + squeeze * null_t
    f_command[1] = f1 + squeeze * null_n
    f_command[2] = f2 + squeeze * null_t
    f_command[3] = f3 + squeeze * null_n

    # tau = J_h^T f_command, J_h = D(theta)^T J_p(q, theta): block diagonal, one 2 x 2 per finger.
    for i in range(2):
        sign = constants[SIGNS + i]
        l1 = constants[LINKS + 2 * i]
        bx, by = constants[BASES + 2 * i], constants[BASES + 2 * i + 1]
        centre_x, centre_y = (c1x, c1y) if i == 0 else (c2x, c2y)
        ca, sa = (ca1, sa1) if i == 0 else (ca2, sa2)
        nx, ny = constants[NORMALS + 2 * i], constants[NORMALS + 2 * i + 1]
        px = centre_x - rho * (c * nx - s * ny)
        py = centre_y - rho * (s * nx + c * ny)
        r1x, r1y = l1 * sign * ca, l1 * sa
        r2x, r2y = px - (bx + r1x), py - (by + r1y)
        # J_p's 2 x 2 block of finger i (rows x, y; columns the two joints).
        jxa, jya = -sign * (r1y + r2y), sign * (r1x + r2x)
        jxb, jyb = -sign * r2y, sign * r2x
        tau_a = tau_b = 0.0
        for k in range(2):  # component k of contact i: world direction R(theta) C_i[:, k]
            dir_x = constants[DIRECTIONS + 4 * i + k]
            dir_y = constants[DIRECTIONS + 4 * i + 2 + k]
            ux = c * dir_x - s * dir_y
            uy = s * dir_x + c * dir_y
            force = f_command[2 * i + k]
            tau_a += (ux * jxa + uy * jya) * force
            tau_b += (ux * jxb + uy * jyb) * force
        tau[2 * i], tau[2 * i + 1] = tau_a, tau_b
    return OK


# The argument types of the controller's calls (the origin comes read-only from the discrete
# state). Loaded from Numba's cache, or compiled, when this module is imported, i.e. when the
# first controller is built, not at its first tick inside a running simulation.
_VECTOR = types.Array(types.float64, 1, "C")
_READ_ONLY_VECTOR = types.Array(types.float64, 1, "C", readonly=True)
TICK_SIGNATURE = (_VECTOR, _VECTOR, _READ_ONLY_VECTOR, *[_VECTOR] * 6)
tick.compile(TICK_SIGNATURE)
