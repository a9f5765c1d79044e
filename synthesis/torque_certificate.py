"""Certified torque-aware acceleration scale on real arms: structure first, intervals over q only.

With ``tau = M(q) a + c(q, v) + g(q) + D v`` (``c`` the Coriolis/centrifugal torques, quadratic in
``v``; ``g`` gravity; ``D`` viscous joint damping), every ``|a_j| <= s d_j`` needs, per joint ``i``,

    tau_i <= g_i(q) + max_v [c_i(q, v) + D_i v_i] + s sum_j |M_ij(q)| d_j   (and the mirror),

and the worst case over ``a`` is exact (a linear function's maximum over a box is at a vertex).
The velocity enters as a quadratic form, ``c_i(q, v) = v^T Gamma_i(q) v``: with ``v_j = t_j
vmax_j``, ``|t| <= 1``,

    c_i in [ sum_j min(P_ijj, 0) - sum_{j<k} |P_ijk|,  sum_j max(P_ijj, 0) + sum_{j<k} |P_ijk| ]

where ``P_ijj = c_i(q, vmax_j e_j)`` and ``P_ijk = c_i(q, vmax_j e_j + vmax_k e_k) - P_ijj -
P_ikk`` (polarization; ``t_j^2`` is in [0, 1] and ``t_j t_k`` in [-1, 1]), plus ``|D_i|
vmax_i``. So only ``q`` needs interval enclosures: every ``M_ij``, ``g_i``, ``P_ijj``, ``P_ijk``
over a position cell comes from the interval RNEA (``synthesis.interval_rnea``, gravity and
damping switched per evaluation, all of them batched in one pass), in the **mean-value form**

    f(Q) in f(q_c) + sum_k f'_k(Q) [-r_k, r_k]    (q_c the centre, r the half-widths)

with ``f'(Q)`` from forward-mode differentiation on intervals, intersected with the natural
enclosure; its excess width shrinks with the square of the cell size instead of linearly.
Polarization differences are taken on the centre values and on the gradient enclosures before
the mean-value form is assembled, so they do not add widths.

Two exact reductions shrink the position box before branch and bound:

* a revolute joint whose range spans a full turn is enclosed on ``[-pi, pi]`` (the dynamics are
  ``2 pi``-periodic in its angle);
* a revolute joint with no moving ancestor whose world axis is parallel to gravity (joint 1 of a
  fixed-base arm) does not change ``M``, ``c`` or ``g`` of the joints it carries (a rigid rotation
  of the whole subtree about the gravity axis), so its angle is held at one value.

Kinematic branches with no moving joint in common (Baxter's two arms) are certified separately:
a joint's torque depends only on its own branch.

Branch and bound bisects the worst cells (along the joint whose half-width times gradient
enclosure contributes most to the binding joint's bound) until every cell certifies
``(1 - tolerance)`` times a target (the sampled estimate) or the round budget ends. Whatever the
budget, the minimum over the cells is a certificate: every operation is rounded outward and
nothing is sampled.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from pydrake.multibody.tree import JointIndex
from robust_dexterity.synthesis.interval_rnea import AffineForm, IntervalInverseDynamics
from robust_dexterity.synthesis.intervals import Interval


@dataclasses.dataclass(frozen=True)
class TorqueCertificate:
    """The certified scale and what the branch and bound did."""

    scale: float  # every |a_j| <= scale d_j is deliverable on the whole box (<= 0: none)
    cells: int  # position cells in the final cover (all branches)
    rounds: int  # bisection rounds (largest over the branches)
    seconds: float
    frozen: tuple[int, ...]  # filtered-joint indices held at one angle (gravity-axis symmetry)
    periodic: tuple[int, ...]  # filtered-joint indices enclosed on [-pi, pi]
    branches: tuple[tuple[int, ...], ...]  # filtered-joint indices certified together
    reached_target: bool  # every cell certified (1 - tolerance) * target


def _axis_in_world(plant, context, joint) -> np.ndarray:
    X_WF = joint.frame_on_parent().CalcPoseInWorld(context)
    return X_WF.rotation().matrix() @ np.asarray(joint.revolute_axis(), dtype=float)


def _moving_ancestors(plant, joint) -> list:
    """The moving joints between ``joint``'s parent body and the world."""
    out = []
    body = joint.parent_body()
    world = plant.world_body().index()
    while body.index() != world:
        (inboard,) = [
            plant.get_joint(JointIndex(int(i)))
            for i in plant.GetJointIndices()
            if plant.get_joint(JointIndex(int(i))).child_body().index() == body.index()
        ]
        if inboard.num_velocities() > 0:
            out.append(inboard)
        body = inboard.parent_body()
    return out


def _structure(plant, velocity_indices):
    """Per filtered joint: its joint object, whether it is frozen (gravity-axis symmetry), and
    the branch (root moving joint) it belongs to."""
    context = plant.CreateDefaultContext()
    by_dof = {}
    for i in plant.GetJointIndices():
        joint = plant.get_joint(JointIndex(int(i)))
        if joint.num_velocities() == 1:
            by_dof[joint.velocity_start()] = joint
    gravity = np.asarray(plant.gravity_field().gravity_vector(), dtype=float)
    joints, frozen, roots, tilt = [], [], [], []
    for dof in velocity_indices:
        joint = by_dof[int(dof)]
        ancestors = _moving_ancestors(plant, joint)
        joints.append(joint)
        roots.append(ancestors[-1].velocity_start() if ancestors else joint.velocity_start())
        is_frozen, sin_tilt = False, 1.0
        if not ancestors and joint.type_name() == "revolute":
            axis = _axis_in_world(plant, context, joint)
            g = np.linalg.norm(gravity)
            sin_tilt = 0.0 if g == 0.0 else float(np.linalg.norm(np.cross(axis, gravity)) / g)
            is_frozen = sin_tilt <= 1e-9
        frozen.append(is_frozen)
        tilt.append(sin_tilt + 1e-15)  # + rounding of the axis and the cross product
    return joints, np.array(frozen), np.array(roots), np.array(tilt)


class StructuredTorqueBounds:
    """Cell-wise certified acceleration scale for the filtered joints of a plant whose other
    joints are held at their default positions at rest (``nq == nv``: revolute, prismatic
    and weld joints)."""

    def __init__(self, plant, velocity_indices, position_indices, q_min, q_max, v_max):
        vi = np.asarray(velocity_indices, dtype=int)
        pi = np.asarray(position_indices, dtype=int)
        if not np.array_equal(vi, pi):
            raise ValueError(
                "the certified method needs each filtered joint's position index equal to its "
                f"velocity index (one-DOF joints only); got q {pi.tolist()} and v {vi.tolist()}"
            )
        self.dynamics = IntervalInverseDynamics(plant)
        self.nv = self.dynamics.num_velocities
        self.vi = vi
        self.n = vi.size
        self.q0 = np.asarray(plant.GetPositions(plant.CreateDefaultContext()), dtype=float)
        self.v_max = np.asarray(v_max, dtype=float).copy()
        joints, self.frozen, roots, tilt = _structure(plant, vi)
        # A frozen joint's gravity torque comes only from the gravity component normal to its
        # axis (|g| sin tilt, tilt ~ 1e-16 from the model's rounding): at most that times
        # sum_b m_b |r_b|, with |r_b| <= the sum of every fixed offset of the tree.
        reach = sum(
            np.linalg.norm(j.p_PF) + np.linalg.norm(j.p_MC) + np.linalg.norm(j.p_FM0)
            for j in self.dynamics._joints
        ) + max((np.linalg.norm(b.com) for b in self.dynamics._bodies.values()), default=0.0)
        reach += sum(
            max(abs(q_min[k]), abs(q_max[k]))
            for k, j in enumerate(joints)
            if j.type_name() == "prismatic"
        )
        mass = sum(b.mass for b in self.dynamics._bodies.values())
        g = float(np.linalg.norm(self.dynamics.gravity))
        self.frozen_gravity = 1.01 * tilt * g * mass * reach  # N m, per filtered joint
        q_min = np.asarray(q_min, dtype=float).copy()
        q_max = np.asarray(q_max, dtype=float).copy()
        periodic = np.array(
            [
                j.type_name() == "revolute" and q_max[k] - q_min[k] >= 2.0 * math.pi
                for k, j in enumerate(joints)
            ]
        )
        q_min[periodic], q_max[periodic] = -math.pi, math.pi
        hold = 0.5 * (q_min + q_max)
        q_min[self.frozen] = q_max[self.frozen] = hold[self.frozen]
        self.q_min, self.q_max = q_min, q_max
        self.periodic = periodic
        self.branches = [np.flatnonzero(roots == r) for r in dict.fromkeys(roots.tolist())]
        self.damping = np.abs(self.dynamics.damping[vi])

    # ---- one batch of cells --------------------------------------------------------------
    def cell_scales(self, lo, hi, direction, tau_min, tau_max, rows=None, affine=True, parent=None):
        """Certified scale per cell (``lo``, ``hi``: shape ``(n, cells)`` over the filtered
        joints), and per cell the joint to bisect next. ``rows``: the filtered joints whose
        torque limits are checked (default all; other joints must be held at one value).
        ``affine``: also use the affine forms (worth their cost on narrow cells only).
        ``parent``: enclosures of a cell containing each of these (the ``parts`` returned for
        it), intersected with the new ones (the ball enclosure is not inclusion-monotone).
        Returns ``(scale, dim, parts)``."""
        nv, C = self.nv, lo.shape[1]
        rows = np.arange(self.n) if rows is None else np.asarray(rows)
        # Only the rows' own joints: a joint's torque does not depend on other branches'
        # accelerations or velocities (M_ij = 0 and no Coriolis coupling across branches).
        n = rows.size
        dof = self.vi[rows]
        vm = self.v_max[rows]
        direction = np.asarray(direction, dtype=float)[rows]
        tau_min, tau_max = np.asarray(tau_min)[rows], np.asarray(tau_max)[rows]
        pairs = [(j, k) for j in range(n) for k in range(j + 1, n)]
        # Combinations: gravity; M columns; c at vmax_j e_j; c at vmax_j e_j + vmax_k e_k;
        # and c over the whole velocity box at once (last).
        K = 2 + 2 * n + len(pairs)
        V = np.zeros((nv, K, C))
        Vr = np.zeros((nv, K, C))
        A = np.zeros((nv, K, C))
        grav = np.zeros((K, C))
        grav[0] = 1.0
        for j in range(n):
            A[dof[j], 1 + j] = 1.0
            V[dof[j], 1 + n + j] = vm[j]
        for p, (j, k) in enumerate(pairs):
            V[dof[j], 1 + 2 * n + p] = vm[j]
            V[dof[k], 1 + 2 * n + p] = vm[k]
        Vr[dof, K - 1] = vm[:, None]
        V, Vr, A = (x.reshape(nv, K * C) for x in (V, Vr, A))
        Vi = Interval(V - Vr, V + Vr)
        Ai = Interval(A)
        grav = grav.reshape(K * C)
        qlo = np.repeat(self.q0[:, None], C, axis=1)
        qhi = qlo.copy()
        qlo[self.vi], qhi[self.vi] = lo, hi
        free = np.flatnonzero(np.any(hi[rows] > lo[rows], axis=1))  # positions in rows
        centre = 0.5 * (qlo + qhi)
        radius = _up(np.maximum(qhi - centre, centre - qlo))
        tiled = (np.tile(centre, (1, K)), np.tile(radius, (1, K)))
        natural = self.dynamics.torque(
            Interval(np.tile(qlo, (1, K)), np.tile(qhi, (1, K))),
            Vi,
            Ai,
            gravity=grav,
            damping=False,
        )
        ball = self.dynamics.torque_ball(*tiled, Vi, Ai, gravity=grav)
        both = Interval._raw(
            np.maximum(natural.lo, ball.lo)[dof].reshape(n, K, C),
            np.minimum(natural.hi, ball.hi)[dof].reshape(n, K, C),
        )
        m = max(free.size, 1)
        rad = np.zeros((m, C))
        rad[: free.size] = radius[dof[free]]
        forms = None
        if affine and free.size:
            seeds = np.zeros((m, nv))
            seeds[np.arange(free.size), dof[free]] = 1.0
            # Combination-major batch: combination p occupies columns p C .. (p + 1) C - 1.
            Q = AffineForm.seeded(tiled[0], np.tile(rad, (1, K)), seeds)
            tau = self.dynamics.torque_affine(Q, Vi, Ai, gravity=grav, damping=False)
            tau = [tau[int(i)] for i in dof]
            forms = (
                np.stack([t.c for t in tau]).reshape(n, K, C),
                np.stack([t.a for t in tau], axis=1).reshape(m, n, K, C),
                np.stack([np.broadcast_to(t.e.lo, (K * C,)) for t in tau]).reshape(n, K, C),
                np.stack([np.broadcast_to(t.e.hi, (K * C,)) for t in tau]).reshape(n, K, C),
            )

        def combine(idx, coef):
            """Enclosure over the cell of sum coef * f_idx: the tighter of the natural/ball
            combination and the affine one (whose linear parts cancel exactly), and the
            affine coefficient magnitudes (zeros without affine forms)."""
            g = both[:, idx[0]] * coef[0]
            for i, c in zip(idx[1:], coef[1:], strict=True):
                g = g + both[:, i] * c
            if forms is None:
                return g, np.zeros((m, n, C))
            cc, aa, elo, ehi = forms
            f = None
            for i, c in zip(idx, coef, strict=True):
                term = AffineForm(cc[:, i], aa[:, :, i], Interval._raw(elo[:, i], ehi[:, i]), rad)
                term = term * c
                f = term if f is None else f + term
            e = f.enclosure()
            return Interval._raw(np.maximum(e.lo, g.lo), np.minimum(e.hi, g.hi)), np.abs(f.a)

        g_enc, g_mag = combine([0], [1.0])
        # A joint about the gravity axis with no moving ancestor feels no gravity torque
        # (g_i = dV/dq_i and the potential V does not change with q_i), up to the model's
        # rounding of its axis (frozen_gravity, ~1e-12 N m).
        still = self.frozen[rows][:, None]
        eps = self.frozen_gravity[rows][:, None]
        g_enc = Interval._raw(
            np.where(still, np.maximum(g_enc.lo, -eps), g_enc.lo),
            np.where(still, np.minimum(g_enc.hi, eps), g_enc.hi),
        )
        columns, m_mags = [], []
        for j in range(n):
            enc, mag = combine([1 + j], [1.0])
            columns.append(enc.mag())
            m_mags.append(mag * float(direction[j]))
        # M is symmetric positive definite: |M_ij| <= sqrt(M_ii M_jj), often far tighter
        # than the enclosure of a light wrist's coupling to the shoulder.
        diag = np.array([columns[j][j] for j in range(n)])  # (n, C): upper bounds of M_jj
        demand = Interval(np.zeros((n, C)))
        for j in range(n):
            cross = _up(np.sqrt(_up(diag * diag[j])))
            demand = demand + Interval(np.minimum(columns[j], cross)) * float(direction[j])
        sens = g_mag.copy()
        v_lo = Interval(np.zeros((n, C)))
        v_hi = Interval(np.zeros((n, C)))
        for j in range(n):
            enc, mag = combine([1 + n + j], [1.0])
            v_lo = v_lo + Interval(np.minimum(enc.lo, 0.0))
            v_hi = v_hi + Interval(np.maximum(enc.hi, 0.0))
            sens = sens + mag
        for p, (j, k) in enumerate(pairs):
            enc, mag = combine([1 + 2 * n + p, 1 + n + j, 1 + n + k], [1.0, -1.0, -1.0])
            v_lo = v_lo - Interval(enc.mag())
            v_hi = v_hi + Interval(enc.mag())
            sens = sens + mag
        # The whole velocity box in one pass (ball/natural) may be tighter than the sum.
        box = both[:, K - 1]
        c_hi = np.minimum(v_hi.hi, box.hi)
        c_lo = np.maximum(v_lo.lo, box.lo)
        parts = {
            "g_lo": g_enc.lo,
            "g_hi": g_enc.hi,
            "c_lo": c_lo,
            "c_hi": c_hi,
            "demand": demand.hi,
        }
        if parent is not None:
            for key, value in parent.items():
                pick = np.minimum if key in ("g_hi", "c_hi", "demand") else np.maximum
                parts[key] = pick(parts[key], value)
        g_enc = Interval._raw(parts["g_lo"], parts["g_hi"])
        c_lo, c_hi = parts["c_lo"], parts["c_hi"]
        damp = Interval(self.damping[rows] * vm)[:, None]
        upper = Interval(tau_max)[:, None] - ((g_enc + Interval._raw(c_hi, c_hi)) + damp)
        lower = ((g_enc + Interval._raw(c_lo, c_lo)) - damp) - Interval(tau_min)[:, None]
        room = np.minimum(upper.lo, lower.lo)  # sound lower bounds of the torque room
        dem = parts["demand"]
        per_row = np.where(room < 0.0, room, (Interval(room) / Interval._raw(dem, dem)).lo)
        scale = per_row.min(axis=0)
        binding = np.argmin(per_row, axis=0)
        dim = np.zeros(C, dtype=int)
        if free.size:
            if forms is None:  # wide cells: the widest free joint
                dim = rows[free[np.argmax(radius[dof[free]], axis=0)]]
            else:  # narrow: half-width times the binding row's affine coefficients
                contribution = sens + np.sum(m_mags, axis=0) * np.maximum(scale, 0.0)
                c_bind = contribution[:, binding, np.arange(C)]
                dim = rows[free[np.argmax(c_bind[: free.size] * rad[: free.size], axis=0)]]
        return scale, dim, parts

    # ---- branch and bound ------------------------------------------------------------------
    def certify(
        self,
        direction,
        tau_min,
        tau_max,
        *,
        target: float = math.inf,
        tolerance: float = 0.1,
        iterations: int = 40,
        split: int = 64,
        chunk: int = 128,
        affine_width: float = 0.6,
    ) -> TorqueCertificate:
        start = time.perf_counter()
        d = np.asarray(direction, dtype=float)
        tau_min, tau_max = np.asarray(tau_min, dtype=float), np.asarray(tau_max, dtype=float)
        goal = (1.0 - tolerance) * target
        scale, cells, rounds, reached = math.inf, 0, 0, True
        for branch in self.branches:
            lo = self.q_min[:, None].copy()
            hi = self.q_max[:, None].copy()
            others = np.setdiff1d(np.arange(self.n), branch)
            # Joints of other branches do not move this branch's torques: hold them.
            lo[others] = hi[others] = 0.5 * (lo[others] + hi[others])
            s, dim, parts = self.cell_scales(lo, hi, d, tau_min, tau_max, rows=branch, affine=False)
            r = 0
            while r < iterations and np.any(s < goal):
                worst = np.argsort(s)[:split]
                worst = worst[s[worst] < goal]
                keep = np.setdiff1d(np.arange(s.size), worst)
                w_lo, w_hi, k = lo[:, worst], hi[:, worst], dim[worst]
                cols = np.arange(worst.size)
                cut = 0.5 * (w_lo[k, cols] + w_hi[k, cols])
                a_hi, b_lo = w_hi.copy(), w_lo.copy()
                a_hi[k, cols] = cut
                b_lo[k, cols] = cut
                new_lo = np.concatenate([w_lo, b_lo], axis=1)
                new_hi = np.concatenate([a_hi, w_hi], axis=1)
                new_s = np.zeros(new_lo.shape[1])
                new_dim = np.zeros(new_lo.shape[1], dtype=int)
                inherited = {k: np.tile(v[:, worst], 2) for k, v in parts.items()}
                new_parts = {k: np.zeros_like(v) for k, v in inherited.items()}
                narrow = np.max(new_hi - new_lo, axis=0) <= affine_width
                for group, use_affine in (
                    (np.flatnonzero(narrow), True),
                    (np.flatnonzero(~narrow), False),
                ):
                    for c0 in range(0, group.size, chunk):
                        idx = group[c0 : c0 + chunk]
                        # A child is inside its parent: the parent's enclosures hold on it.
                        new_s[idx], new_dim[idx], got = self.cell_scales(
                            new_lo[:, idx],
                            new_hi[:, idx],
                            d,
                            tau_min,
                            tau_max,
                            rows=branch,
                            affine=use_affine,
                            parent={k: v[:, idx] for k, v in inherited.items()},
                        )
                        for k in new_parts:
                            new_parts[k][:, idx] = got[k]
                parts = {
                    k: np.concatenate([parts[k][:, keep], new_parts[k]], axis=1) for k in parts
                }
                lo = np.concatenate([lo[:, keep], new_lo], axis=1)
                hi = np.concatenate([hi[:, keep], new_hi], axis=1)
                s = np.concatenate([s[keep], new_s])
                dim = np.concatenate([dim[keep], new_dim])
                r += 1
            scale = min(scale, float(s.min()))
            cells += s.size
            rounds = max(rounds, r)
            reached = reached and bool(np.all(s >= goal))
        return TorqueCertificate(
            scale=scale,
            cells=cells,
            rounds=rounds,
            seconds=time.perf_counter() - start,
            frozen=tuple(int(i) for i in np.flatnonzero(self.frozen)),
            periodic=tuple(int(i) for i in np.flatnonzero(self.periodic)),
            branches=tuple(tuple(int(i) for i in b) for b in self.branches),
            reached_target=reached,
        )


def _up(x):
    return np.nextafter(x, np.inf)
