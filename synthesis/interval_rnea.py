"""Interval recursive Newton-Euler inverse dynamics from a float ``MultibodyPlant``'s link data.

``PlantIntervalDynamics`` (``synthesis.intervals``) needs Drake's symbolic mass matrix, which does
not finish for a 7-DOF arm; this module needs none. It reads each joint's fixed frames and axis
and each body's spatial inertia from the (float) plant once, then runs the recursive
Newton-Euler algorithm (body-frame form, gravity as an upward base acceleration) on
:class:`synthesis.intervals.Interval` values: every rotation ``R(axis, q)`` is built from outward
rounded ``cos``/``sin`` enclosures, every product and sum is rounded outward, so the result
encloses ``tau = M(q) qdd + C(q, v) v - tau_g(q) + D v`` (``M`` with the actuators' reflected
inertia) for every state in the boxes (a batch of
boxes per call). On degenerate intervals it reproduces Drake's ``CalcInverseDynamics`` (tested).

Supported: trees of revolute, prismatic and weld joints (the filter's scope).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.multibody.tree import BodyIndex
from robust_dexterity.synthesis.intervals import Interval, icos, isin

_KINDS = ("revolute", "prismatic", "weld")


@dataclasses.dataclass(frozen=True)
class _Joint:
    kind: str
    parent: int  # body index
    child: int
    dof: int  # velocity index, -1 for a weld
    R_PF: np.ndarray
    p_PF: np.ndarray
    R_FM0: np.ndarray  # weld: X_FM rotation; else identity
    p_FM0: np.ndarray
    axis: np.ndarray  # in F (= in M for a revolute joint)
    R_MC: np.ndarray
    p_MC: np.ndarray  # Co in M
    damping: float


@dataclasses.dataclass(frozen=True)
class _Body:
    mass: float
    com: np.ndarray  # in B
    inertia: np.ndarray  # about Bo, in B


class IntervalInverseDynamics:
    """``tau(q, v, qdd)`` for boxes, from the float plant's topology and inertias."""

    def __init__(self, plant):
        if not plant.is_finalized():
            raise ValueError("the plant must be finalized")
        ctx = plant.CreateDefaultContext()
        self.num_velocities = plant.num_velocities()
        self.gravity = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
        world = plant.world_body().index()
        bodies = {}
        for i in range(plant.num_bodies()):
            if i == int(world):
                continue
            M = plant.get_body(BodyIndex(i)).CalcSpatialInertiaInBodyFrame(ctx)
            bodies[i] = _Body(
                float(M.get_mass()),
                np.asarray(M.get_com(), dtype=float),
                np.asarray(M.CalcRotationalInertia().CopyToFullMatrix3(), dtype=float),
            )
        self._bodies = bodies
        joints = []
        for index in plant.GetJointIndices():
            joint = plant.get_joint(index)
            kind = joint.type_name()
            if kind not in _KINDS:
                raise ValueError(
                    f"joint {joint.name()!r} is a {kind} joint: interval inverse dynamics "
                    f"supports {', '.join(_KINDS)} joints"
                )
            X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
            X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
            X_MC = X_CM.inverse()
            if kind == "weld":
                X_FM = joint.X_FM()
                axis, dof, damping = np.zeros(3), -1, 0.0
            else:
                X_FM = None
                axis = np.asarray(
                    joint.revolute_axis() if kind == "revolute" else joint.translation_axis(),
                    dtype=float,
                )
                dof = joint.velocity_start()
                damping = float(joint.default_damping_vector()[0])
            joints.append(
                _Joint(
                    kind=kind,
                    parent=int(joint.parent_body().index()),
                    child=int(joint.child_body().index()),
                    dof=dof,
                    R_PF=X_PF.rotation().matrix(),
                    p_PF=X_PF.translation().copy(),
                    R_FM0=np.eye(3) if X_FM is None else X_FM.rotation().matrix(),
                    p_FM0=np.zeros(3) if X_FM is None else X_FM.translation().copy(),
                    axis=axis,
                    R_MC=X_MC.rotation().matrix(),
                    p_MC=X_MC.translation().copy(),
                    damping=damping,
                )
            )
        # Topological order from the world.
        order, known = [], {int(world)}
        pending = list(joints)
        while pending:
            ready = [j for j in pending if j.parent in known]
            if not ready:
                raise ValueError("the plant's joints do not form a tree rooted at the world")
            for j in ready:
                order.append(j)
                known.add(j.child)
                pending.remove(j)
        self._joints = order
        self._world = int(world)
        # Actuators' reflected (rotor) inertia adds to the mass matrix diagonal.
        self._reflected = np.zeros(self.num_velocities)
        for index in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(index)
            joint = actuator.joint()
            if joint.num_velocities() == 1:
                self._reflected[joint.velocity_start()] += actuator.default_reflected_inertia()

    def torque(self, q: Interval, v: Interval, qdd: Interval, *, gravity: bool = True):
        """Enclosure of the joint torques, shape ``(nv, batch...)``; ``q``, ``v``, ``qdd`` are
        Intervals of shape ``(nv, batch...)`` (plant velocity order; nq == nv)."""
        batch = q.lo.shape[1:]
        zero = Interval(np.zeros(batch))

        def vec(x):
            return [Interval(np.full(batch, float(c))) for c in x]

        g = -self.gravity if gravity else np.zeros(3)
        kin = {self._world: ([zero] * 3, [zero] * 3, vec(g))}  # omega, alpha, a_origin
        rots = {}
        for j in self._joints:
            w_P, al_P, a_P = kin[j.parent]
            R_FP = j.R_PF.T
            # F is rigidly attached to P at p_PF.
            a_F = _rot(
                R_FP, _add(a_P, _add(_cross(al_P, j.p_PF), _cross(w_P, _cross(w_P, j.p_PF))))
            )
            w_F, al_F = _rot(R_FP, w_P), _rot(R_FP, al_P)
            if j.kind == "revolute":
                c, s = icos(q[j.dof]), isin(q[j.dof])
                R_FM = _rodrigues(j.axis, c, s)
                R_MF = _transpose(R_FM)
                qd, qa = v[j.dof], qdd[j.dof]
                w_M0 = _matvec_i(R_MF, w_F)
                ax_qd = [qd * float(a) for a in j.axis]
                w_M = _add(w_M0, ax_qd)
                al_M = _add(
                    _add(_matvec_i(R_MF, al_F), [qa * float(a) for a in j.axis]),
                    _cross(w_M0, ax_qd),
                )
                a_M = _matvec_i(R_MF, a_F)
                p_FM = None
            elif j.kind == "prismatic":
                R_FM = _const(np.eye(3), batch)
                qd, qa, qq = v[j.dof], qdd[j.dof], q[j.dof]
                d = [qq * float(a) for a in j.axis]
                dd = [qd * float(a) for a in j.axis]
                w_M, al_M = w_F, al_F
                a_M = _add(
                    _add(a_F, _add(_cross(al_F, d), _cross(w_F, _cross(w_F, d)))),
                    _add(_scale(_cross(w_F, dd), 2.0), [qa * float(a) for a in j.axis]),
                )
                p_FM = d
            else:
                R_FM = _const(j.R_FM0, batch)
                R_MF = j.R_FM0.T
                p = j.p_FM0
                a_M = _rot(R_MF, _add(a_F, _add(_cross(al_F, p), _cross(w_F, _cross(w_F, p)))))
                w_M, al_M = _rot(R_MF, w_F), _rot(R_MF, al_F)
                p_FM = vec(p)
            R_CM = j.R_MC.T
            pc = j.p_MC
            a_C = _rot(R_CM, _add(a_M, _add(_cross(al_M, pc), _cross(w_M, _cross(w_M, pc)))))
            kin[j.child] = (_rot(R_CM, w_M), _rot(R_CM, al_M), a_C)
            rots[j.child] = (R_FM, p_FM)

        # Backward pass: net wrench on each body about its origin, in its frame.
        force = {}
        for b, (w, al, a) in kin.items():
            if b == self._world or b not in self._bodies:
                continue
            body = self._bodies[b]
            m, c, inertia = body.mass, body.com, body.inertia
            a_com = _add(a, _add(_cross(al, c), _cross(w, _cross(w, c))))
            f = _scale(a_com, m)
            n = _add(
                _add(_matvec(inertia, al), _cross(w, _matvec(inertia, w))), _cross(c, _scale(a, m))
            )
            force[b] = (f, n)
        tau = [None] * self.num_velocities
        for j in reversed(self._joints):
            f_C, n_C = force[j.child]
            R_FM, p_FM = rots[j.child]
            f_M = _rot(j.R_MC, f_C)
            n_M = _add(_rot(j.R_MC, n_C), _cross(j.p_MC, f_M))
            if j.kind != "weld":
                own = v[j.dof] * j.damping + qdd[j.dof] * float(self._reflected[j.dof])
                wrench = n_M if j.kind == "revolute" else f_M
                tau[j.dof] = _dot(j.axis, wrench) + own
            # To the parent: about Fo in F, then about Po in P.
            f_F = _matvec_i(R_FM, f_M)
            n_F = _matvec_i(R_FM, n_M)
            if p_FM is not None:
                n_F = _add(n_F, _cross_ii(p_FM, f_F))
            f_P = _rot(j.R_PF, f_F)
            n_P = _add(_rot(j.R_PF, n_F), _cross(j.p_PF, f_P))
            if j.parent in force:
                fp, npar = force[j.parent]
                force[j.parent] = (_add(fp, f_P), _add(npar, n_P))
        lo = np.stack([np.broadcast_to(t.lo, batch) for t in tau])
        hi = np.stack([np.broadcast_to(t.hi, batch) for t in tau])
        return Interval._raw(lo, hi)


# ---- small 3-vector helpers on lists of Intervals (constant float operands where possible) ----


def _const(matrix, batch):
    return [[Interval(np.full(batch, float(matrix[r][c]))) for c in range(3)] for r in range(3)]


def _add(x, y):
    return [x[i] + y[i] for i in range(3)]


def _scale(x, s):
    return [x[i] * s for i in range(3)]


def _dot(axis, x):
    out = None
    for i in range(3):
        if axis[i] != 0.0:
            term = x[i] * float(axis[i])
            out = term if out is None else out + term
    return out if out is not None else x[0] * 0.0


def _cross(x, y):
    """x cross y, either may be a float 3-vector or a list of Intervals."""
    return [
        _mul(x[1], y[2]) - _mul(x[2], y[1]),
        _mul(x[2], y[0]) - _mul(x[0], y[2]),
        _mul(x[0], y[1]) - _mul(x[1], y[0]),
    ]


_cross_ii = _cross


def _mul(a, b):
    if isinstance(a, Interval):
        return a * (float(b) if not isinstance(b, Interval) else b)
    if isinstance(b, Interval):
        return b * float(a)
    return Interval(np.asarray(float(a) * float(b)))


def _rot(R, x):
    """Float matrix times a vector of Intervals (or floats)."""
    out = []
    for r in range(3):
        acc = None
        for c in range(3):
            coef = float(R[r][c])
            if coef == 0.0:
                continue
            term = _mul(x[c], coef)
            acc = term if acc is None else acc + term
        out.append(acc if acc is not None else _mul(x[0], 0.0))
    return out


def _matvec(M, x):
    return _rot(M, x)


def _matvec_i(R, x):
    """Interval matrix times Interval vector."""
    return [R[r][0] * x[0] + R[r][1] * x[1] + R[r][2] * x[2] for r in range(3)]


def _transpose(R):
    return [[R[c][r] for c in range(3)] for r in range(3)]


def _rodrigues(axis, c: Interval, s: Interval):
    """R = c I + (1 - c) a a^T + s [a]x for a unit axis, from enclosures of cos and sin."""
    a = np.asarray(axis, dtype=float)
    one_minus_c = 1.0 - c
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    R = []
    for r in range(3):
        row = []
        for col in range(3):
            entry = one_minus_c * float(a[r] * a[col])
            if r == col:
                entry = entry + c
            if K[r, col] != 0.0:
                entry = entry + s * float(K[r, col])
            row.append(entry)
        R.append(row)
    return R


def _down(x):
    return np.nextafter(x, -np.inf)


def cell_scales(
    dynamics: IntervalInverseDynamics, lo, hi, v_max, direction, tau_min, tau_max
) -> np.ndarray:
    """Certified scale ``s`` per position cell ``[lo, hi]`` (shape ``(n, cells)``): every
    ``|qdd_j| <= s d_j`` needs torques within ``[tau_min, tau_max]`` at every ``q`` in the cell
    and every ``|v| <= v_max`` (eq. 3.12 with interval RNEA enclosures; ``<= 0`` where even
    ``qdd = 0`` is not certified)."""
    n, cells = lo.shape
    Q = Interval(lo, hi)
    zero = Interval(np.zeros((n, cells)))
    vm = np.asarray(v_max, dtype=float)[:, None]
    V = Interval(np.broadcast_to(-vm, (n, cells)), np.broadcast_to(vm, (n, cells)))
    h = dynamics.torque(Q, V, zero)
    demand = np.zeros((n, cells))
    d = np.asarray(direction, dtype=float)
    for j in range(n):
        e = np.zeros((n, cells))
        e[j] = 1.0
        column = dynamics.torque(Q, zero, Interval(e), gravity=False)  # M[:, j] enclosure
        demand = np.nextafter(demand + column.mag() * d[j], np.inf)
    upper = np.asarray(tau_max, dtype=float)[:, None]
    lower = np.asarray(tau_min, dtype=float)[:, None]
    room = np.minimum(_down(upper - h.hi), _down(h.lo - lower))
    scale = np.where(room < 0.0, room, _down(room / demand))
    return scale.min(axis=0)


def certified_scale(
    dynamics: IntervalInverseDynamics,
    q_min,
    q_max,
    v_max,
    direction,
    tau_min,
    tau_max,
    *,
    iterations: int = 40,
    split: int = 32,
) -> tuple[float, int]:
    """The largest certified scale over the whole position box by branch and bound: the
    ``split`` worst cells are bisected each iteration along the dimension that matters most
    (width times the sensitivity of the root box's scale to that joint), ``iterations`` times.
    Returns ``(scale, cells)``; the scale is certified whatever the budget."""
    q_min = np.asarray(q_min, dtype=float)
    q_max = np.asarray(q_max, dtype=float)
    n = q_min.size
    root = cell_scales(dynamics, q_min[:, None], q_max[:, None], v_max, direction, tau_min, tau_max)
    # Sensitivity: the root scale with one joint frozen at its midpoint.
    lo = np.repeat(q_min[:, None], n, axis=1)
    hi = np.repeat(q_max[:, None], n, axis=1)
    mid = 0.5 * (q_min + q_max)
    lo[np.arange(n), np.arange(n)] = mid
    hi[np.arange(n), np.arange(n)] = mid
    frozen = cell_scales(dynamics, lo, hi, v_max, direction, tau_min, tau_max)
    weight = np.maximum(frozen - root[0], 0.0) + 1e-9
    weight = weight / (q_max - q_min)  # improvement per unit width
    cells_lo, cells_hi = q_min[:, None].copy(), q_max[:, None].copy()
    scales = root.copy()
    for _ in range(iterations):
        worst = np.argsort(scales)[:split]
        keep = np.setdiff1d(np.arange(scales.size), worst)
        w_lo, w_hi = cells_lo[:, worst], cells_hi[:, worst]
        score = (w_hi - w_lo) * (weight[:, None] * (q_max - q_min)[:, None]) * (w_hi - w_lo)
        dim = np.argmax(score, axis=0)
        cut = 0.5 * (w_lo[dim, np.arange(worst.size)] + w_hi[dim, np.arange(worst.size)])
        a_hi = w_hi.copy()
        a_hi[dim, np.arange(worst.size)] = cut
        b_lo = w_lo.copy()
        b_lo[dim, np.arange(worst.size)] = cut
        new_lo = np.concatenate([w_lo, b_lo], axis=1)
        new_hi = np.concatenate([a_hi, w_hi], axis=1)
        new = cell_scales(dynamics, new_lo, new_hi, v_max, direction, tau_min, tau_max)
        cells_lo = np.concatenate([cells_lo[:, keep], new_lo], axis=1)
        cells_hi = np.concatenate([cells_hi[:, keep], new_hi], axis=1)
        scales = np.concatenate([scales[keep], new])
    return float(scales.min()), int(scales.size)
