"""The grasp map of the planar two-finger grasp (paper eq. 30) and its nominal inverses.

Columns are contact-force components, rows the object wrench (F_x, F_y, M_z) in the object frame:

    G(delta) = [[0,  -1,  0,  1],
                [1,   0, -1,  0],
                [r0,  0,  r0, delta]]

Reading the columns as forces applied at points of the object: contact 1 is at (+r0, 0) with
components (tangential along +y, normal along -x), contact 2 at (-r0, -delta) with components
(tangential along -y, normal along +x); positive normal components push into the object. The moment
of the +x force at contact 2 is -p_y = delta, so delta > 0 moves contact 2 to -y (the sign the
moment row fixes). SI units: r0 and delta in metres.
"""

from __future__ import annotations

import numpy as np
from robust_dexterity.models.checks import check_positive

R0 = 0.0175  # m, object half-width (eq. 30)
DELTA_RANGE = (-0.004, 0.005)  # m, contact-2 location uncertainty (Sec. IV-B)


def check_delta(delta, *, name: str = "delta") -> np.ndarray:
    """``delta`` as a float array, or ValueError if any value is NaN or outside DELTA_RANGE."""
    values = np.asarray(delta, dtype=float)
    if np.isnan(values).any():
        raise ValueError(f"{name} contains NaN; valid values lie in {DELTA_RANGE} m")
    lo, hi = DELTA_RANGE
    bad = (values < lo) | (values > hi)
    if bad.any():
        raise ValueError(
            f"{name}={values[bad].ravel()[0]!r} m lies outside Delta = [{lo}, {hi}] m "
            "(contact-location uncertainty of eq. 30; delta is in metres)"
        )
    return values


def grasp_map(delta=0.0, r0: float = R0) -> np.ndarray:
    """G(delta) of eq. (30); a scalar delta gives (3, 4), an array of shape S gives S + (3, 4)."""
    values = check_delta(delta)
    check_positive("r0", r0, "m")  # the half-width
    g = np.zeros((*values.shape, 3, 4))
    g[..., 0, 1], g[..., 0, 3] = -1.0, 1.0
    g[..., 1, 0], g[..., 1, 2] = 1.0, -1.0
    g[..., 2, 0], g[..., 2, 2] = r0, r0
    g[..., 2, 3] = values
    return g


def grasp_pinv(delta=0.0, r0: float = R0) -> np.ndarray:
    """Moore-Penrose pseudo-inverse G^+ (4x3); G has full row rank 3 for every delta."""
    return np.linalg.pinv(grasp_map(delta, r0))


def grasp_null_space(delta=0.0, r0: float = R0) -> np.ndarray:
    """Unit basis N_G (4x1) of ker G(delta): the squeeze. At delta = 0, (0, 1, 0, 1)/sqrt(2):
    equal normal forces, no tangential force. In general (-d/(2 r0), 1, -d/(2 r0), 1) normalized,
    oriented so the normal components are positive (pushing)."""
    values = check_delta(delta)
    check_positive("r0", r0, "m")  # the half-width
    t = -values / (2.0 * r0)
    basis = np.stack([t, np.ones_like(t), t, np.ones_like(t)], axis=-1)
    basis /= np.linalg.norm(basis, axis=-1, keepdims=True)
    return basis[..., :, None]


G_HAT = grasp_map(0.0)  # the controller's estimate, G(0)
G_HAT_PINV = grasp_pinv(0.0)
N_G_HAT = grasp_null_space(0.0)
