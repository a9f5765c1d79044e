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

The same recursion runs on two tighter representations over position cells (used by
``synthesis.torque_certificate``): :meth:`IntervalInverseDynamics.torque_ball` in ball
arithmetic (3-vectors as centre and radius: rotations keep radii, so no wrapping effect along
the chain; best on wide cells) and :meth:`IntervalInverseDynamics.torque_affine` on
:class:`AffineForm` (linear in the position deltas plus an interval remainder; best on narrow
cells).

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


def _merge_welds(plant, ctx, order, bodies, world):
    """Every body welded (directly or through welds) to another becomes part of it: its
    inertia joins its host's (bodies welded to the world drop out) and the moving joints'
    parent frames are re-expressed in their host. Same torques, far fewer operations (Baxter
    has 57 joints, 14 of them moving)."""
    host = {world: world}
    for j in order:  # topological: a parent's host is known before its child's
        host[j.child] = host[j.parent] if j.kind == "weld" else j.child
    merged = {}
    for b, body in bodies.items():
        h = host[b]
        if h == world:
            continue
        X_HB = plant.CalcRelativeTransform(
            ctx,
            plant.get_body(BodyIndex(h)).body_frame(),
            plant.get_body(BodyIndex(b)).body_frame(),
        )
        R, p = X_HB.rotation().matrix(), X_HB.translation()
        com_H = p + R @ body.com
        # Inertia about Ho in H: re-express about Bo, then shift Bo -> Ho by the parallel-axis
        # rule applied through the body's own centre of mass.
        I_Bcm = body.inertia - body.mass * _skew_sq(body.com)
        I_Ho = R @ I_Bcm @ R.T + body.mass * _skew_sq(com_H)
        m0, c0, I0 = merged.get(h, (0.0, np.zeros(3), np.zeros((3, 3))))
        merged[h] = (m0 + body.mass, c0 + body.mass * com_H, I0 + I_Ho)
    out_bodies = {}
    for h, (m, mc, inertia) in merged.items():
        out_bodies[h] = _Body(m, mc / m if m > 0.0 else np.zeros(3), inertia)
    out_joints = []
    for j in order:
        if j.kind == "weld":
            continue
        h = host[j.parent]
        if h != j.parent:
            X_HP = plant.CalcRelativeTransform(
                ctx,
                plant.get_body(BodyIndex(h)).body_frame(),
                plant.get_body(BodyIndex(j.parent)).body_frame(),
            )
            R, p = X_HP.rotation().matrix(), X_HP.translation()
            j = dataclasses.replace(j, parent=h, R_PF=R @ j.R_PF, p_PF=p + R @ j.p_PF)
        out_joints.append(j)
    return out_joints, out_bodies


def _skew_sq(c):
    """``-[c]x^2 = |c|^2 I - c c^T``: the point-mass inertia of unit mass at ``c``."""
    c = np.asarray(c, dtype=float)
    return float(c @ c) * np.eye(3) - np.outer(c, c)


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
        order, bodies = _merge_welds(plant, ctx, order, bodies, int(world))
        self._bodies = bodies
        self._joints = order
        self._world = int(world)
        self.damping = np.zeros(self.num_velocities)  # N m s/rad per velocity (viscous)
        for j in order:
            if j.dof >= 0:
                self.damping[j.dof] = j.damping
        # Actuators' reflected (rotor) inertia adds to the mass matrix diagonal.
        self._reflected = np.zeros(self.num_velocities)
        for index in plant.GetJointActuatorIndices():
            actuator = plant.get_joint_actuator(index)
            joint = actuator.joint()
            if joint.num_velocities() == 1:
                self._reflected[joint.velocity_start()] += actuator.default_reflected_inertia()

    def torque(
        self, q: Interval, v: Interval, qdd: Interval, *, gravity=True, damping: bool = True
    ) -> Interval:
        """Enclosure of the joint torques, shape ``(nv, batch...)``; ``q``, ``v``, ``qdd`` are
        Intervals of shape ``(nv, batch...)`` (plant velocity order; nq == nv). ``gravity``:
        a bool or per-batch factors (0 or 1) of the gravity field; ``damping=False`` leaves
        out the joints' viscous damping ``D v``."""
        tau, batch = self._torque_terms(q, v, qdd, gravity, damping)
        lo = np.stack([np.broadcast_to(t.lo, batch) for t in tau])
        hi = np.stack([np.broadcast_to(t.hi, batch) for t in tau])
        return Interval._raw(lo, hi)

    def torque_affine(
        self, q: AffineForm, v: Interval, qdd: Interval, *, gravity=True, damping: bool = True
    ) -> list:
        """The torques as :class:`AffineForm` (one per velocity, shape ``batch``) over position
        boxes given as affine forms (:meth:`AffineForm.seeded`); ``v`` and ``qdd`` Intervals."""
        tau, _ = self._torque_terms(q, v, qdd, gravity, damping)
        return [t if isinstance(t, AffineForm) else q[0]._lift(t) * 1.0 for t in tau]

    def torque_ball(self, q_mid, q_rad, v: Interval, qdd: Interval, *, gravity=True):
        """Enclosure of ``tau - D v`` (damping left out) for ``q`` in ``q_mid +- q_rad``
        (arrays ``(nv, batch)``) and ``v``, ``qdd`` in Intervals ``(nv, batch)``, by the same
        recursion in **ball arithmetic**: every 3-vector is a centre and a Euclidean radius.
        A rotation keeps a ball's radius, and a rotation by an uncertain angle ``theta_c +- r``
        about a unit axis sweeps the centre's component ``x_perp`` normal to the axis over an
        arc, enclosed by the ball centred on the arc's chord midpoint with radius
        ``|x_perp| sin r`` (``r <= pi/2``; else centred on the axis, radius ``|x_perp|``). So there is no wrapping effect along the
        chain: on a full turn of every joint the enclosure is a triangle-inequality bound
        (exact for a stretched arm), and it shrinks linearly with the cells. Float rounding is
        covered by a relative slack of ``1e-12`` per operation (over 1000 times the error of a
        3-term float dot product)."""
        q_mid = np.asarray(q_mid, dtype=float)
        q_rad = np.asarray(q_rad, dtype=float)
        batch = q_mid.shape[1:]
        vc, vr = v.mid, _up(0.5 * v.width)
        ac, ar = qdd.mid, _up(0.5 * qdd.width)
        factor = np.broadcast_to(np.asarray(gravity, dtype=float), batch)
        zero = _Ball(np.zeros((3, *batch)), np.zeros(batch))
        kin = {self._world: (zero, zero, _Ball(-self.gravity[:, None] * factor, np.zeros(batch)))}
        rots = {}
        for j in self._joints:
            w_P, al_P, a_P = kin[j.parent]
            R_FP = j.R_PF.T
            a_F = (a_P + al_P.cross_const(j.p_PF) + w_P.cross(w_P.cross_const(j.p_PF))).rot(R_FP)
            w_F, al_F = w_P.rot(R_FP), al_P.rot(R_FP)
            if j.kind == "revolute":
                th, r = q_mid[j.dof], q_rad[j.dof]
                ax = j.axis
                qd = _Ball(ax[:, None] * vc[j.dof], vr[j.dof])
                w_M0 = w_F.rot_axis(ax, -th, r)
                w_M = w_M0 + qd
                al_M = al_F.rot_axis(ax, -th, r) + _Ball(ax[:, None] * ac[j.dof], ar[j.dof])
                al_M = al_M + w_M0.cross(qd)
                a_M = a_F.rot_axis(ax, -th, r)
                p_FM = None
            elif j.kind == "prismatic":
                ax = j.axis
                d = _Ball(ax[:, None] * q_mid[j.dof], q_rad[j.dof])
                dd = _Ball(ax[:, None] * vc[j.dof], vr[j.dof])
                w_M, al_M = w_F, al_F
                a_M = a_F + al_F.cross(d) + w_F.cross(w_F.cross(d)) + w_F.cross(dd).scale(2.0)
                a_M = a_M + _Ball(ax[:, None] * ac[j.dof], ar[j.dof])
                p_FM = d
            else:
                R_MF = j.R_FM0.T
                p = j.p_FM0
                a_M = (a_F + al_F.cross_const(p) + w_F.cross(w_F.cross_const(p))).rot(R_MF)
                w_M, al_M = w_F.rot(R_MF), al_F.rot(R_MF)
                p_FM = _Ball(
                    np.repeat(p[:, None], int(np.prod(batch)), 1).reshape(3, *batch),
                    np.zeros(batch),
                )
            R_CM, pc = j.R_MC.T, j.p_MC
            a_C = (a_M + al_M.cross_const(pc) + w_M.cross(w_M.cross_const(pc))).rot(R_CM)
            kin[j.child] = (w_M.rot(R_CM), al_M.rot(R_CM), a_C)
            rots[j.child] = p_FM
        force = {}
        for b, (w, al, a) in kin.items():
            if b == self._world or b not in self._bodies:
                continue
            body = self._bodies[b]
            m, c, inertia = body.mass, body.com, body.inertia
            a_com = a + al.cross_const(c) + w.cross(w.cross_const(c))
            f = a_com.scale(m)
            n = al.matvec(inertia) + w.cross(w.matvec(inertia)) - a.scale(m).cross_const(c)
            force[b] = (f, n)
        lo = np.zeros((self.num_velocities, *batch))
        hi = np.zeros((self.num_velocities, *batch))
        for j in reversed(self._joints):
            f_C, n_C = force[j.child]
            f_M = f_C.rot(j.R_MC)
            n_M = n_C.rot(j.R_MC) - f_M.cross_const(j.p_MC)
            if j.kind != "weld":
                wrench = n_M if j.kind == "revolute" else f_M
                t = wrench.dot_const(j.axis) + Interval._raw(
                    ac[j.dof] - ar[j.dof], ac[j.dof] + ar[j.dof]
                ) * float(self._reflected[j.dof])
                lo[j.dof], hi[j.dof] = t.lo, t.hi
            if j.kind == "revolute":
                f_F = f_M.rot_axis(j.axis, q_mid[j.dof], q_rad[j.dof])
                n_F = n_M.rot_axis(j.axis, q_mid[j.dof], q_rad[j.dof])
            else:
                R_FM = np.eye(3) if j.kind == "prismatic" else j.R_FM0
                f_F, n_F = f_M.rot(R_FM), n_M.rot(R_FM)
                if rots[j.child] is not None:
                    n_F = n_F + rots[j.child].cross(f_F)
            f_P = f_F.rot(j.R_PF)
            n_P = n_F.rot(j.R_PF) - f_P.cross_const(j.p_PF)
            if j.parent in force:
                fp, npar = force[j.parent]
                force[j.parent] = (fp + f_P, npar + n_P)
        return Interval._raw(lo, hi)

    def _torque_terms(self, q, v, qdd, gravity, damping):
        batch = q.lo.shape[1:]
        zero = Interval(np.zeros(batch))
        factor = np.broadcast_to(np.asarray(gravity, dtype=float), batch)

        def vec(x, scale=1.0):
            return [Interval(np.full(batch, float(c)) * scale) for c in x]

        kin = {self._world: ([zero] * 3, [zero] * 3, vec(-self.gravity, factor))}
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
                c, s = _cos(q[j.dof]), _sin(q[j.dof])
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
                R_FM = np.eye(3)  # float: a constant rotation costs no interval products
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
                R_FM = j.R_FM0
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
                own = qdd[j.dof] * float(self._reflected[j.dof])
                if damping:
                    own = own + v[j.dof] * j.damping
                wrench = n_M if j.kind == "revolute" else f_M
                tau[j.dof] = _dot(j.axis, wrench) + own
            # To the parent: about Fo in F, then about Po in P.
            rotate = _rot if isinstance(R_FM, np.ndarray) else _matvec_i
            f_F = rotate(R_FM, f_M)
            n_F = rotate(R_FM, n_M)
            if p_FM is not None:
                n_F = _add(n_F, _cross_ii(p_FM, f_F))
            f_P = _rot(j.R_PF, f_F)
            n_P = _add(_rot(j.R_PF, n_F), _cross(j.p_PF, f_P))
            if j.parent in force:
                fp, npar = force[j.parent]
                force[j.parent] = (_add(fp, f_P), _add(npar, n_P))
        return tau, batch


_EPS = float(np.finfo(float).eps)
_TINY = 1e-290  # absolute slack for underflow in rounding-error bounds
_SUM_SLACK = 1.0 + 1e-13  # relative slack on float sums of a few dozen non-negative terms


class AffineForm(Interval):
    """A first-order form ``x = c + sum_k a_k delta_k + e`` over a box ``|delta_k| <= r_k``:
    float centre ``c``, float coefficients ``a`` (shape ``(m, *c.shape)``), radii ``r`` (shape
    ``(m, *batch)``, shared by every form of one evaluation) and an interval remainder ``e``
    that absorbs everything nonlinear and every float rounding error (bounded by ``2 eps`` per
    operation, four times the round-to-nearest error). Linear dependencies on ``delta`` are
    carried exactly, so the wrapping effect of a chain of interval rotations acts only on the
    second-order remainder (affine arithmetic restricted to the position deltas). ``lo``/``hi``
    are its enclosure. Only what the RNEA pass uses is defined (``+ - *``, cos, sin, indexing).
    """

    __slots__ = ("a", "c", "e", "r")

    def __init__(self, c, a, e: Interval, r):
        self.c, self.a, self.e, self.r = c, a, e, r

    def enclosure(self) -> Interval:
        X = self.spread()
        return Interval._raw(self.c, self.c) + Interval._raw(-X, X) + self.e

    @property
    def lo(self):
        return self.enclosure().lo

    @property
    def hi(self):
        return self.enclosure().hi

    @classmethod
    def seeded(cls, centre, radius, seeds) -> AffineForm:
        """``centre[i] + sum_k seeds[k, i] delta_k`` with ``|delta_k| <= radius[k]``
        (``centre``: shape ``(n, batch...)``; ``radius``: ``(m, batch...)``; ``seeds``:
        ``(m, n)``)."""
        centre = np.asarray(centre, dtype=float)
        seeds = np.asarray(seeds, dtype=float)
        a = np.broadcast_to(
            seeds.reshape(seeds.shape + (1,) * (centre.ndim - 1)), (seeds.shape[0], *centre.shape)
        ).copy()
        return cls(centre, a, Interval(np.zeros(centre.shape)), np.asarray(radius, dtype=float))

    def spread(self) -> np.ndarray:
        """Upper bound of ``|sum_k a_k delta_k|``."""
        return np.sum(np.abs(self.a) * _bcast(self.r, self.a), axis=0) * _SUM_SLACK

    def __getitem__(self, index) -> AffineForm:
        return AffineForm(self.c[index], self.a[(slice(None), index)], self.e[index], self.r)

    def _lift(self, other) -> AffineForm:
        if isinstance(other, AffineForm):
            return other
        iv = Interval._coerce(other)
        shape = np.broadcast_shapes(iv.lo.shape, self.c.shape)
        lo, hi = np.broadcast_to(iv.lo, shape), np.broadcast_to(iv.hi, shape)
        c = 0.5 * (lo + hi)
        e = Interval._raw(lo, hi) - c
        return AffineForm(c, np.zeros((self.a.shape[0], *c.shape)), e, self.r)

    def _rounding(self, c, terms) -> Interval:
        u = 2.0 * _EPS * (np.abs(c) + terms) * _SUM_SLACK + _TINY
        return Interval._raw(-u, u)

    def __add__(self, other) -> AffineForm:
        o = self._lift(other)
        c = self.c + o.c
        a = self.a + o.a
        terms = np.sum(np.abs(a) * _bcast(self.r, a), axis=0)
        return AffineForm(c, a, self.e + o.e + self._rounding(c, terms), self.r)

    __radd__ = __add__

    def __neg__(self) -> AffineForm:
        return AffineForm(-self.c, -self.a, -self.e, self.r)

    def __sub__(self, other) -> AffineForm:
        return self + (-self._lift(other))

    def __rsub__(self, other) -> AffineForm:
        return self._lift(other) + (-self)

    def __mul__(self, other) -> AffineForm:
        if not isinstance(other, Interval):
            k = float(other)
            c, a = self.c * k, self.a * k
            terms = np.sum(np.abs(a) * _bcast(self.r, a), axis=0)
            return AffineForm(c, a, self.e * k + self._rounding(c, terms), self.r)
        o = self._lift(other)
        c = self.c * o.c
        a = self.c * o.a + o.c * self.a
        r = _bcast(self.r, a)
        terms = np.sum((np.abs(self.c) * np.abs(o.a) + np.abs(o.c) * np.abs(self.a)) * r, axis=0)
        X, Y = self.spread(), o.spread()
        sx, sy = Interval._raw(-X, X), Interval._raw(-Y, Y)
        rem = (
            sx * sy
            + (Interval._raw(self.c, self.c) + sx) * o.e
            + (Interval._raw(o.c, o.c) + sy) * self.e
            + self.e * o.e
        )
        return AffineForm(c, a, rem + self._rounding(c, terms), self.r)

    __rmul__ = __mul__


def _bcast(r, a):
    """Radii ``(m, *batch)`` against coefficients ``(m, *lead, *batch)``."""
    extra = a.ndim - r.ndim
    return r.reshape(r.shape[:1] + (1,) * extra + r.shape[1:]) if extra > 0 else r


def _trig(x: AffineForm, primary, slope, curvature) -> AffineForm:
    """``f(c + t) = f(c) + f'(c) t + f''(xi) t^2 / 2`` for ``f`` = cos or sin, ``t`` the form's
    deviation from its centre (``|t| <= R``), ``xi`` within ``R`` of ``c``."""
    c0 = x.c
    R = _up_arr((x.spread() + x.e.mag()) * _SUM_SLACK)
    f, df = primary(c0), slope(c0)
    a = df * x.a
    r = _bcast(x.r, a)
    terms = np.sum((np.abs(a) + np.abs(x.a)) * r, axis=0)
    slope_iv = Interval._raw(df - 2.0 * _EPS, df + 2.0 * _EPS)
    square = Interval._raw(np.zeros_like(R), _up_arr(0.5 * R * R * _SUM_SLACK))
    rem = slope_iv * x.e + curvature(Interval._raw(c0, c0) + Interval._raw(-R, R)) * square
    u = 2.0 * _EPS * (1.0 + terms) + _TINY  # libm's 1 ulp on f and f' included
    return AffineForm(f, a, rem + Interval._raw(-u, u), x.r)


def _cos(x):
    if isinstance(x, AffineForm):
        return _trig(x, np.cos, lambda t: -np.sin(t), lambda iv: -icos(iv))
    return icos(x)


def _sin(x):
    if isinstance(x, AffineForm):
        return _trig(x, np.sin, np.cos, lambda iv: -isin(iv))
    return isin(x)


def _up_arr(x):
    return np.nextafter(x, np.inf)


_SLACK = 1e-12  # relative, per ball operation (see IntervalInverseDynamics.torque_ball)


def _up(x):
    return np.nextafter(x, np.inf)


def _pad(centre, radius):
    """Radius widened to cover the float rounding of one operation on this ball."""
    norm = np.sqrt(np.sum(centre * centre, axis=0))
    return radius * (1.0 + _SLACK) + _SLACK * norm + 1e-300


class _Ball:
    """A batch of 3-vector balls: centre ``(3, batch...)``, Euclidean radius ``(batch...)``."""

    __slots__ = ("c", "r")

    def __init__(self, c, r):
        self.c, self.r = c, r

    def norm(self):
        return np.sqrt(np.sum(self.c * self.c, axis=0))

    def __add__(self, o):
        c = self.c + o.c
        return _Ball(c, _pad(c, self.r + o.r))

    def __sub__(self, o):
        c = self.c - o.c
        return _Ball(c, _pad(c, self.r + o.r))

    def scale(self, k: float):
        c = self.c * k
        return _Ball(c, _pad(c, self.r * abs(k)))

    def rot(self, R):
        """Constant rotation (orthonormal up to rounding: radius kept)."""
        c = np.einsum("ij,j...->i...", R, self.c)
        return _Ball(c, _pad(c, self.r))

    def matvec(self, M):
        """Constant symmetric matrix (an inertia): radius times its spectral norm."""
        c = np.einsum("ij,j...->i...", M, self.c)
        return _Ball(c, _pad(c, self.r * float(np.abs(np.linalg.eigvalsh(M)).max())))

    def cross_const(self, p):
        p = np.asarray(p, dtype=float)
        c = np.cross(self.c, p[:, None] if self.c.ndim == 2 else p, axis=0)
        return _Ball(c, _pad(c, self.r * float(np.linalg.norm(p))))

    def cross(self, o):
        c = np.cross(self.c, o.c, axis=0)
        return _Ball(c, _pad(c, self.norm() * o.r + self.r * o.norm() + self.r * o.r))

    def dot_const(self, axis) -> Interval:
        axis = np.asarray(axis, dtype=float)
        m = np.einsum("i,i...->...", axis, self.c)
        rad = _pad(m[None], self.r * float(np.linalg.norm(axis)))
        return Interval._raw(np.nextafter(m - rad, -np.inf), _up(m + rad))

    def rot_axis(self, axis, theta, r):
        """Rotation by ``theta +- r`` (arrays over the batch) about the unit ``axis``."""
        a = np.asarray(axis, dtype=float)[:, None] if self.c.ndim == 2 else np.asarray(axis)
        along = np.sum(a * self.c, axis=0)
        par = a * along
        perp = self.c - par
        cth, sth = np.cos(theta), np.sin(theta)
        rotated = par + cth * perp + sth * np.cross(a, perp, axis=0)
        rho = np.sqrt(np.sum(perp * perp, axis=0))
        # Smallest ball around the arc {R(theta) perp : |theta - theta_c| <= r}: centred on
        # its chord's midpoint, radius rho sin r (r <= pi/2), else on the axis, radius rho.
        half = r <= 0.5 * np.pi
        c = par + np.where(half, np.cos(np.minimum(r, 0.5 * np.pi)), 0.0) * (rotated - par)
        move = np.where(half, rho * np.sin(np.minimum(r, 0.5 * np.pi)), rho)
        return _Ball(c, _pad(c, self.r + move))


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
