r"""Object-level state feedback of the planar two-finger hand (paper eqs. 3 and 15) as a Drake system.

Every control period T_c (default 1 ms, 1 kHz) the controller

1. estimates the object state from the hand state alone (the paper's controller has no object
   sensor; an optional ``object_state`` input, a pose sensor, replaces the estimate when
   ``ObjectControllerParams.use_object_sensor`` is set). With the fixed contacts of A.2 the fingertip
   centres sit at x_o + R(theta) (+-(r0 + rho), 0), so the pose is their midpoint and the direction
   from centre 2 to centre 1. Our fingertips are discs that roll on the faces, which that closure
   misreads as object rotation (up to 11 deg of error on the paper's move), so by default
   (``rolling_contacts``) the estimate integrates the rolling from the first tick: contact i moves
   along its face by s_1 = rho (dphi_1 - dtheta), s_2 = -rho (dphi_2 - dtheta) (dphi_i the distal
   link's rotation), see :func:`estimate_object_state`. Rates are the exact time derivatives of the
   estimate (eq. (2) solved by least squares disagrees with it by up to 50 % in theta_dot away from
   theta = 0: it pins the material contact points while the closure pins the fingertip centres);
2. forms x_tilde = [x_o - x_o_eq, x_o_dot] and u = e - L_c x_tilde (eq. 15), u a world-frame wrench,
   with the prefilter e = L_p (r - x_o_eq) + L_d r_dot (L_c = [L_p L_d]; see below);
3. applies eq. (3) with the controller's grasp map G_hat: G(0) of eq. (30) whose contacts are moved by
   the rolling it computed (:func:`estimated_grasp_map`; exactly G(0) with ``rolling_contacts`` off).
   The uncertainty delta stays unknown to it:

       tau = J_h(q, theta_hat)^T (G_hat^+ diag(R(theta_hat), 1)^T (u + w_ff) + N_G lambda),

   with w_ff the estimated gravity wrench N(x_o_hat) of eq. (1) (zero when gravity is normal to the
   hand plane, A.3), and holds tau until the next tick (state output port ``joint_torque``).

Prefilter (no static error). With J_h exact and delta = 0 the wrench that (3) puts on the object is
G_w J_h^{-T} J_h^T (...) = u + w_ff, because G_hat G_hat^+ = I and G_hat N_G = 0. At rest eq. (1)
then reads u + w_ff = N, so every equilibrium of the nominal closed loop has u = 0, i.e.
L_p (x_o - x_o_eq) = L_p (r - x_o_eq): x_o = r whenever L_p is invertible. The DC gain from r to
x_o is the identity for the nonlinear nominal loop at every pose, not only for its linearization.
(The design model of ``synthesis.hand_dynamics.linearize`` holds tau* fixed in joint space, which
adds a squeeze stiffness the law (3) does not have; a prefilter inverted from that model would leave
a static error on the law as implemented.) With delta != 0 the squeeze's moment
(G(delta) N_G lambda = (0, 0, delta f_n)) and the biased pose estimate leave a static error, which
the paper's controller accepts (no integral action).

Internal force (A.5; the paper defers to its ref. [7]). The commanded contact forces are
f = f_motion + N_G lambda, N_G = (t, 1, t, 1)/|.| (equal normal forces, t the tangential pair that
cancels their moment). ``internal_force="cone_qp"`` solves

    min (lambda - lambda_nom)^2   s.t.  |t_i + a_i lambda| <= mu_c (n_i + b_i lambda),
                                        n_i + b_i lambda >= f_min          (i = 1, 2)

with mu_c = cone_margin * friction; every constraint is a half-line in lambda, so the solution is
lambda_nom clipped to their intersection (exact; checked against MathematicalProgram in the tests).
``"fixed"`` keeps lambda = lambda_nom. lambda_nom gives normal components ``normal_force``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import LeafSystem
from robust_dexterity.models.checks import check_finite, check_positive, check_range
from robust_dexterity.models.hand import FINGER_MIRRORED, OUTWARD_NORMALS, XO_EQ, HandGeometry
from robust_dexterity.synthesis.grasp import G_HAT, G_HAT_PINV, N_G_HAT
from robust_dexterity.synthesis.hand_dynamics import (
    CONTACT_DIRECTIONS,
    fingertip_centre_jacobian,
    fingertip_centres,
    hand_jacobian,
    object_level_gravity,
)

INTERNAL_FORCE_STRATEGIES = ("cone_qp", "fixed")
REFERENCE_SIZES = (3, 6)


@dataclass(frozen=True)
class ObjectControllerParams:
    """Parameters of :class:`ObjectStateFeedback` (SI units)."""

    # L_c of eq. (15), (3, 6): u (N, N, N m) per x_tilde (m, m, rad, m/s, m/s, rad/s).
    gain: np.ndarray
    control_period: float = 1e-3  # s, 1 kHz
    # s, phase of the periodic ticks (the initialization tick is at t = 0). In a diagram with a
    # discrete plant of step T_c, ticks at offset T_c / 2 read the state the plant's last step
    # produced and the other systems' new outputs, so the command applies in the very next step
    # (no one-step lag); at offset 0 every same-time update reads the pre-step values.
    control_offset: float = 0.0
    x_o_eq: np.ndarray = field(default_factory=lambda: XO_EQ.copy())  # design equilibrium (IV-B)
    # N per contact, nominal squeeze (our choice, docs/closed_loop.md). Larger than the design
    # equilibrium's F_N_NOMINAL (5 mN, chosen so that the paper's D-region is feasible): law (3)
    # re-evaluates J_h every tick, so at delta = 0 the squeeze does not enter the loop dynamics
    # (measured: same tracking at 0.01, 0.05 and 0.2 N), and 0.2 N keeps the cone ratio lower.
    normal_force: float = 0.2
    internal_force: str = "cone_qp"  # see the module docstring
    friction: float = 0.8  # the controller's friction coefficient (A.5)
    cone_margin: float = 0.7  # mu_c = cone_margin * friction: robustness to delta and estimates
    min_normal_force: float = 0.05  # N, f_min of the cone QP
    prefilter: bool = True  # e = L_p (r - x_o_eq) + L_d r_dot; False: e = 0 (regulation)
    gravity_feedforward: bool = True  # w_ff = N(x_o_hat) (A.3: compensated by the control law)
    use_object_sensor: bool = False  # True: an ``object_state`` input replaces the estimate
    # True: a ``wrench_feedforward`` input (3, the frame of x_o) is added to u before the
    # internal-force QP: loads the fixed-base model leaves out, e.g. a moving hand base
    # (systems.mounted_hand.MountedHandCompensation), so the squeeze is raised against them.
    wrench_feedforward: bool = False
    # True: the estimate accounts for the fingertip discs rolling on the faces (our sphere
    # fingertips do; A.2's fixed contacts would not); False: the fixed-contact closure of G_hat.
    rolling_contacts: bool = True
    reference_size: int = 6  # 3: pose r; 6: [r; r_dot]
    geometry: HandGeometry = field(default_factory=HandGeometry)

    def __post_init__(self):
        gain = np.array(self.gain, dtype=float)
        if gain.shape != (3, 6) or not np.isfinite(gain).all():
            raise ValueError(
                f"gain L_c must be a finite (3, 6) matrix (u in N, N, N m per x_tilde in m, m, "
                f"rad, m/s, m/s, rad/s), got shape {gain.shape}"
            )
        object.__setattr__(self, "gain", gain)
        x_o_eq = np.array(self.x_o_eq, dtype=float)
        if x_o_eq.shape != (3,) or not np.isfinite(x_o_eq).all():
            raise ValueError(f"x_o_eq={self.x_o_eq!r} must be 3 finite numbers (m, m, rad)")
        object.__setattr__(self, "x_o_eq", x_o_eq)
        check_positive("control_period", self.control_period, "s")
        check_finite("control_offset", self.control_offset, "s")
        if not 0 <= self.control_offset < self.control_period:
            raise ValueError(
                f"control_offset={self.control_offset!r} s must lie in [0, control_period = "
                f"{self.control_period!r} s)"
            )
        if self.internal_force not in INTERNAL_FORCE_STRATEGIES:
            raise ValueError(
                f"internal_force={self.internal_force!r}; valid: {INTERNAL_FORCE_STRATEGIES}"
            )
        if self.reference_size not in REFERENCE_SIZES:
            raise ValueError(f"reference_size={self.reference_size!r}; valid: {REFERENCE_SIZES}")
        for name, unit in (("normal_force", "N"), ("friction", ""), ("min_normal_force", "N")):
            check_positive(f"ObjectControllerParams.{name}", getattr(self, name), unit)
        check_range("cone_margin", self.cone_margin, 0.0, 1.0, open_low=True)

    @property
    def nominal_lambda(self) -> float:
        """lambda of the nominal squeeze: N_G lambda has normal components ``normal_force``."""
        return self.normal_force / float(N_G_HAT[1, 0])


def _centre_jacobian(q, geometry: HandGeometry) -> np.ndarray:
    """d(fingertip centres)/dq (4, 4): rows [c1x c1y c2x c2y] (mounting tilt included)."""
    return fingertip_centre_jacobian(q, geometry)


def _distal_angle_changes(q, q_origin) -> tuple[float, float]:
    """World rotation of each distal link since ``q_origin`` (finger 2 turns about -z)."""
    signs = [-1.0 if m else 1.0 for m in FINGER_MIRRORED]
    return (
        signs[0] * (q[0] + q[1] - q_origin[0] - q_origin[1]),
        signs[1] * (q[2] + q[3] - q_origin[2] - q_origin[3]),
    )


def estimate_object_state(
    q, v, geometry: HandGeometry, rolling_origin=None, *, with_jacobian: bool = False
):
    """[x_o_hat, x_o_dot_hat] (6) from the hand state (and J_h at (q, theta_hat) when
    ``with_jacobian``).

    ``rolling_origin`` None: the nominal grasp closure of G_hat (contacts fixed at (+-r0, 0), A.2):
    the pose is the midpoint of the fingertip centres and the direction from centre 2 to centre 1.
    ``rolling_origin`` = (q_0, theta_0) of the first tick: the fingertip discs roll without slipping
    on the faces, so contact i moves along its face by s_1 = rho (dphi_1 - dtheta),
    s_2 = -rho (dphi_2 - dtheta) (dphi_i the distal link's rotation since q_0); the centres then sit
    at x_o + R(theta) (+-(r0 + rho), s_i), and theta solves
    theta + atan(D / (2 (r0 + rho))) = atan2(c_1 - c_2), D = s_1 - s_2 (Newton, contraction
    rho / (r0 + rho)). Velocities are the exact time derivatives of either estimate."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    centres = fingertip_centres(q, geometry)
    d = centres[0] - centres[1]
    alpha = math.atan2(d[1], d[0])
    rates = _centre_jacobian(q, geometry) @ v
    d_dot = rates[0:2] - rates[2:4]
    alpha_dot = (d[0] * d_dot[1] - d[1] * d_dot[0]) / (d @ d)
    midpoint, midpoint_dot = 0.5 * (centres[0] + centres[1]), 0.5 * (rates[0:2] + rates[2:4])
    if rolling_origin is None:
        state = np.array([*midpoint, alpha, *midpoint_dot, alpha_dot])
    else:
        q_origin, theta_origin = np.asarray(rolling_origin[0]), float(rolling_origin[1])
        rho, half = geometry.fingertip_radius, geometry.r0 + geometry.fingertip_radius
        dphi1, dphi2 = _distal_angle_changes(q, q_origin)
        signs = [-1.0 if m else 1.0 for m in FINGER_MIRRORED]
        phi1_dot, phi2_dot = signs[0] * (v[0] + v[1]), signs[1] * (v[2] + v[3])
        theta = alpha
        for _ in range(8):
            spread = rho * (dphi1 + dphi2) - 2.0 * rho * (theta - theta_origin)
            k = 2.0 * half / (4.0 * half**2 + spread**2)
            step = (theta + math.atan2(spread, 2.0 * half) - alpha) / (1.0 - 2.0 * rho * k)
            theta -= step
            if abs(step) < 1e-13:
                break
        spread = rho * (dphi1 + dphi2) - 2.0 * rho * (theta - theta_origin)
        k = 2.0 * half / (4.0 * half**2 + spread**2)
        theta_dot = (alpha_dot - k * rho * (phi1_dot + phi2_dot)) / (1.0 - 2.0 * rho * k)
        shift, shift_dot = rho * (dphi1 - dphi2), rho * (phi1_dot - phi2_dot)  # s_1 + s_2
        c, s = math.cos(theta), math.sin(theta)
        position = midpoint - 0.5 * shift * np.array([-s, c])
        velocity = (
            midpoint_dot
            - 0.5 * shift_dot * np.array([-s, c])
            + 0.5 * shift * theta_dot * np.array([c, s])
        )
        state = np.array([*position, theta, *velocity, theta_dot])
    if not with_jacobian:
        return state
    return state, hand_jacobian(q, state[:3], geometry)


def contact_shifts(q, theta: float, rolling_origin, geometry: HandGeometry) -> np.ndarray:
    """(s_1, s_2): how far each contact has rolled along its face (object-frame y, m) since the
    rolling origin (q_0, theta_0); see :func:`estimate_object_state`."""
    dphi1, dphi2 = _distal_angle_changes(np.asarray(q), np.asarray(rolling_origin[0]))
    dtheta = theta - float(rolling_origin[1])
    rho = geometry.fingertip_radius
    return np.array([rho * (dphi1 - dtheta), -rho * (dphi2 - dtheta)])


def estimated_grasp_map(shifts, r0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(G_hat, G_hat^+, N_G) with contact 1 at (r0, s_1) and contact 2 at (-r0, s_2): eq. (30)'s
    G(0) whose moment row picks up the rolled contact offsets, [r0, s_1, r0, -s_2] (contact 2 at
    y = -delta gives G(delta)'s moment entry delta). N_G = (t, 1, t, 1) normalized,
    t = -(s_1 - s_2) / (2 r0): equal normal forces and the tangential pair that cancels their moment."""
    s1, s2 = float(shifts[0]), float(shifts[1])
    g = G_HAT.copy()
    g[2] = [r0, s1, r0, -s2]
    t = -(s1 - s2) / (2.0 * r0)
    null = np.array([t, 1.0, t, 1.0]) / math.sqrt(2.0 * (1.0 + t * t))
    # G has full row rank: G^+ = G^T (G G^T)^-1 (a 3x3 solve; 8x cheaper than an SVD per tick).
    return g, g.T @ np.linalg.inv(g @ g.T), null


def internal_force(f_motion: np.ndarray, params: ObjectControllerParams, null=None) -> float:
    """lambda of the chosen strategy for commanded motion forces f_motion = G_hat^+ u (4:
    [t1, n1, t2, n2] as the columns of G, eq. 30) and the squeeze direction ``null`` (N_G).

    ``cone_qp``: min (lambda - lambda_nom)^2 s.t. |t_i + a lambda| <= mu_c (n_i + b lambda) and
    n_i + b lambda >= f_min, with (a, b) the squeeze's tangential and normal share at contact i.
    Each constraint is a half-line in lambda, so the QP's solution is lambda_nom clipped to the
    intersection; an empty intersection (the squeeze itself leaves the cone, |a| > mu_c b) raises
    RuntimeError naming the contact."""
    null = N_G_HAT[:, 0] if null is None else np.asarray(null)
    lam_nom = params.normal_force / float(null[1])
    if params.internal_force == "fixed":
        return lam_nom
    mu_c = params.cone_margin * params.friction
    lower, upper = -math.inf, math.inf
    for i in range(2):
        t, n = f_motion[2 * i], f_motion[2 * i + 1]
        a, b = null[2 * i], null[2 * i + 1]
        # coefficient * lambda <= rhs, for t + a lam <= mu_c (n + b lam), -(t + a lam) <= ...,
        # and f_min <= n + b lam.
        for coefficient, rhs in (
            (a - mu_c * b, mu_c * n - t),
            (-a - mu_c * b, mu_c * n + t),
            (-b, n - params.min_normal_force),
        ):
            if coefficient < 0:
                lower = max(lower, rhs / coefficient)
            elif coefficient > 0:
                upper = min(upper, rhs / coefficient)
            elif rhs < 0:
                upper = -math.inf
        if lower > upper:
            raise RuntimeError(
                f"internal-force QP infeasible at contact {i + 1}: no squeeze keeps the commanded "
                f"force (t, n) = ({t:.4g}, {n:.4g}) N inside the cone mu_c = {mu_c:.3g}"
            )
    return min(max(lam_nom, lower), upper)


def control_law(
    q,
    v,
    reference,
    params: ObjectControllerParams,
    object_state=None,
    rolling_origin=None,
    wrench_feedforward=None,
):
    """One tick: (tau (4), x_hat (6), f_command (4), lambda). ``reference`` has 3 or 6 entries;
    ``rolling_origin`` = (q_0, theta_0) selects the rolling-contact estimate and grasp map (see
    :func:`estimate_object_state`, :func:`estimated_grasp_map`), None the fixed contacts of G(0).
    ``wrench_feedforward`` (3, the frame of x_o) is added to u before the internal-force QP."""
    geometry = params.geometry
    if object_state is None:
        x_hat, j_h = estimate_object_state(q, v, geometry, rolling_origin, with_jacobian=True)
    else:
        x_hat = np.asarray(object_state, dtype=float)
        j_h = hand_jacobian(q, x_hat[:3], geometry)
    if rolling_origin is None:
        g_pinv, null = G_HAT_PINV, N_G_HAT[:, 0]
    else:
        shifts = contact_shifts(q, x_hat[2], rolling_origin, geometry)
        _, g_pinv, null = estimated_grasp_map(shifts, geometry.r0)
    x_tilde = np.concatenate([x_hat[:3] - params.x_o_eq, x_hat[3:]])
    e = np.zeros(3)
    if params.prefilter:
        ref = np.asarray(reference, dtype=float)
        e = params.gain[:, :3] @ (ref[:3] - params.x_o_eq)
        if ref.size == 6:
            e = e + params.gain[:, 3:] @ ref[3:]
    u = e - params.gain @ x_tilde
    # u is a world-frame wrench on the object (x_tilde is in world coordinates): the contact
    # components of G are object-fixed, so rotate it into the object frame, G_w = diag(R, 1) G.
    wrench = u.copy()
    if params.gravity_feedforward and geometry.gravity_in_plane != 0.0:
        wrench += object_level_gravity(x_hat[:3], 0.0, geometry)  # N(x_o_hat), eq. (1)
    if wrench_feedforward is not None:
        wrench += np.asarray(wrench_feedforward, dtype=float)
    c, s = math.cos(x_hat[2]), math.sin(x_hat[2])
    body = np.array([c * wrench[0] + s * wrench[1], -s * wrench[0] + c * wrench[1], wrench[2]])
    f_motion = g_pinv @ body
    lam = internal_force(f_motion, params, null)
    f_command = f_motion + lam * null
    tau = j_h.T @ f_command
    return tau, x_hat, f_command, lam


# No rolling origin / no feed-forward for the compiled tick: empty arrays, read-only and writable
# as the discrete state's origin and an evaluated port are, so each call compiles to one version.
_NO_ORIGIN = np.empty(0)
_NO_ORIGIN.setflags(write=False)
_NO_FEEDFORWARD = np.empty(0)


class _FastLaw:
    """``control_law`` for the per-tick path of :class:`ObjectStateFeedback`: one call of the
    compiled tick of :mod:`systems.object_controller_kernel`, with everything that does not
    change per tick (geometry, gain, squeeze limits) packed once. ``control_law`` stays the
    reference; tests compare whole closed-loop trajectories of the two. Falls back to it for the
    rarely used options (object sensor, in-plane gravity feedforward) and to raise the cone QP's
    error when it is infeasible."""

    def __init__(self, params: ObjectControllerParams):
        # Imported here, so Numba loads only with a controller: the import loads the compiled
        # tick from Numba's on-disk cache (compiles it the first time), before any tick runs.
        from robust_dexterity.systems import object_controller_kernel

        self.params = params
        g = params.geometry
        self.reference_only = params.use_object_sensor or (
            params.gravity_feedforward and g.gravity_in_plane != 0.0
        )
        self._tick = object_controller_kernel.tick
        self._ok = object_controller_kernel.OK
        self._constants = object_controller_kernel.pack_constants(
            signs=[-1.0 if m else 1.0 for m in FINGER_MIRRORED],
            links=g.links,
            bases=g.bases,
            mount_tilt=g.mount_tilt,
            fingertip_radius=g.fingertip_radius,
            r0=g.r0,
            normals=OUTWARD_NORMALS,
            directions=CONTACT_DIRECTIONS,
            x_o_eq=params.x_o_eq,
            gain=params.gain,
            normal_force=params.normal_force,
            mu_c=params.cone_margin * params.friction,
            min_normal_force=params.min_normal_force,
            prefilter=params.prefilter,
            cone_qp=params.internal_force == "cone_qp",
        )

    def write(self, hand, reference, origin, feedforward, tau, x_hat, f_command, lam) -> None:
        """One tick into the arrays ``tau`` (4), ``x_hat`` (6), ``f_command`` (4), ``lam`` (1).
        ``hand`` = [q, v] (8); ``origin`` = [q_0, theta_0] (5) or ``_NO_ORIGIN`` (fixed contacts);
        ``feedforward`` (3) or ``_NO_FEEDFORWARD``; float arrays, as the ports and the state give
        them."""
        outputs = (tau, x_hat, f_command, lam)
        if not self.reference_only:
            status = self._tick(hand, reference, origin, feedforward, self._constants, *outputs)
            if status == self._ok:
                return
        # control_law itself (it raises the infeasible cone QP's error).
        result = control_law(
            hand[:4],
            hand[4:],
            reference,
            self.params,
            None,
            None if origin.size == 0 else (origin[:4], origin[4]),
            None if feedforward.size == 0 else feedforward,
        )
        for out, value in zip(outputs, result, strict=True):
            out[:] = value

    def __call__(self, q, v, reference, object_state=None, rolling_origin=None, feedforward=None):
        """Same arguments and results as ``control_law`` (without ``params``)."""
        if self.reference_only:
            return control_law(
                q, v, reference, self.params, object_state, rolling_origin, feedforward
            )
        hand = np.concatenate([np.asarray(q, dtype=float), np.asarray(v, dtype=float)])
        origin = _NO_ORIGIN
        if rolling_origin is not None:
            origin = np.append(np.asarray(rolling_origin[0], dtype=float), rolling_origin[1])
            origin.setflags(write=False)  # as the discrete state gives it: one compiled version
        if feedforward is None:
            feedforward = _NO_FEEDFORWARD
        else:
            feedforward = np.array(feedforward, dtype=float)
        tau, x_hat, f_command, lam = np.empty(4), np.empty(6), np.empty(4), np.empty(1)
        self.write(
            hand,
            np.array(reference, dtype=float),
            origin,
            feedforward,
            tau,
            x_hat,
            f_command,
            lam,
        )
        return tau, x_hat, f_command, float(lam[0])


class ObjectStateFeedback(LeafSystem):
    """Discrete object-level state feedback (see the module docstring).

    Input ports: ``hand_state`` (q, v: 8), ``reference`` (3 or 6, ``params.reference_size``), and
    ``object_state`` (6, only with ``params.use_object_sensor``), ``wrench_feedforward`` (3, only
    with ``params.wrench_feedforward``). Output ports (all held for the
    control period): ``joint_torque`` (4), ``object_estimate`` (6), ``contact_force_command`` (4),
    ``internal_force`` (1).
    """

    def __init__(self, params: ObjectControllerParams, *, reference_law: bool = False):
        """``reference_law`` True evaluates :func:`control_law` itself every tick (slow; the
        reference the per-tick fast path is tested against)."""
        super().__init__()
        self.params = params
        self._law = _FastLaw(params) if not reference_law else None
        self._hand_state = self.DeclareVectorInputPort("hand_state", 8)
        self._reference = self.DeclareVectorInputPort("reference", params.reference_size)
        self._object_state = None
        if params.use_object_sensor:
            self._object_state = self.DeclareVectorInputPort("object_state", 6)
        self._wrench_feedforward = None
        if params.wrench_feedforward:
            self._wrench_feedforward = self.DeclareVectorInputPort("wrench_feedforward", 3)
        self._groups = (
            self.DeclareDiscreteState(4),
            self.DeclareDiscreteState(6),
            self.DeclareDiscreteState(4),
            self.DeclareDiscreteState(1),
        )
        for name, group in zip(
            ("joint_torque", "object_estimate", "contact_force_command", "internal_force"),
            self._groups,
            strict=True,
        ):
            self.DeclareStateOutputPort(name, group)
        # (q_0, theta_0) of the first tick: the origin of the rolling-contact estimate.
        self._origin = self.DeclareDiscreteState(5)
        self.DeclarePeriodicDiscreteUpdateEvent(
            params.control_period, params.control_offset, self._update
        )
        # The first command must exist before the first tick is held.
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)

    def replace_params(self, params: ObjectControllerParams) -> None:
        """New parameters (gain, squeeze, ...) for the following ticks, with the per-tick fast
        path rebuilt from them. The ports are fixed at construction, so ``params`` must keep the
        port layout (reference size, object sensor, feed-forward)."""
        layout = ("reference_size", "use_object_sensor", "wrench_feedforward")
        changed = [k for k in layout if getattr(params, k) != getattr(self.params, k)]
        if changed:
            raise ValueError(f"replace_params cannot change the ports ({', '.join(changed)})")
        law = None if self._law is None else _FastLaw(params)
        self.params, self._law = params, law

    def _initialize(self, context, discrete_state):
        hand = self._hand_state.Eval(context)
        theta_0 = estimate_object_state(hand[:4], hand[4:], self.params.geometry)[2]
        discrete_state.set_value(self._origin, np.append(hand[:4], theta_0))
        self._write(context, discrete_state, discrete_state.get_value(self._origin))

    def _update(self, context, discrete_state):
        # discrete_state starts as a copy of the context's: one call reads the origin.
        self._write(context, discrete_state, discrete_state.get_value(self._origin))

    def _write(self, context, discrete_state, origin):
        """The tick into ``discrete_state``; ``origin`` = [q_0, theta_0] (5), the rolling origin."""
        hand = self._hand_state.Eval(context)
        reference = self._reference.Eval(context)
        law = self._law
        if law is not None and not law.reference_only:
            # The per-tick path: the compiled law writes straight into the held outputs.
            feedforward = _NO_FEEDFORWARD
            if self._wrench_feedforward is not None:
                feedforward = self._wrench_feedforward.Eval(context)
            groups = self._groups
            law.write(
                hand,
                reference,
                origin if self.params.rolling_contacts else _NO_ORIGIN,
                feedforward,
                discrete_state.get_mutable_value(groups[0]),
                discrete_state.get_mutable_value(groups[1]),
                discrete_state.get_mutable_value(groups[2]),
                discrete_state.get_mutable_value(groups[3]),
            )
            return
        object_state = None if self._object_state is None else self._object_state.Eval(context)
        feedforward = None
        if self._wrench_feedforward is not None:
            feedforward = self._wrench_feedforward.Eval(context)
        rolling_origin = (origin[:4], origin[4]) if self.params.rolling_contacts else None
        tau, x_hat, f_command, lam = control_law(
            hand[:4], hand[4:], reference, self.params, object_state, rolling_origin, feedforward
        )
        for group, value in zip(self._groups, (tau, x_hat, f_command, [lam]), strict=True):
            discrete_state.set_value(group, value)


__all__ = [
    "INTERNAL_FORCE_STRATEGIES",
    "ObjectControllerParams",
    "ObjectStateFeedback",
    "contact_shifts",
    "control_law",
    "estimate_object_state",
    "estimated_grasp_map",
    "internal_force",
]
