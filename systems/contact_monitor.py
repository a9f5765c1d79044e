"""Per-fingertip contact forces and slip of the two-finger hand, as a vector for logging.

Input port ``contact_results`` (the plant's ``ContactResults``); output port ``contact`` (12): per
fingertip i = 1, 2 the six values [f_n, f_t, slip_speed, in_contact, f_x, f_y] with f_n the normal
and f_t the tangential magnitude (N) of the force on the object at fingertip i's contact (summed over
its contact pairs), slip_speed (m/s) the tangential sliding speed Drake reports, in_contact 1 or 0,
and (f_x, f_y) the force on the object in world coordinates.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem

FIELDS_PER_CONTACT = 6


class FingertipContactMonitor(LeafSystem):
    """See the module docstring. ``fingertip_bodies`` in contact order (finger 1, finger 2)."""

    def __init__(self, fingertip_bodies, object_body):
        super().__init__()
        self._tips = [body.index() for body in fingertip_bodies]
        self._object = object_body.index()
        self._results = self.DeclareAbstractInputPort("contact_results", Value(ContactResults()))
        self.DeclareVectorOutputPort("contact", FIELDS_PER_CONTACT * len(self._tips), self._calc)

    def _calc(self, context, output):
        results = self._results.Eval(context)
        force = np.zeros((len(self._tips), 2))  # normal, tangential (per contact, summed vectors)
        normal_vec = [np.zeros(3) for _ in self._tips]
        total = [np.zeros(3) for _ in self._tips]
        slip = np.zeros(len(self._tips))
        touching = np.zeros(len(self._tips))
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            a, b = info.bodyA_index(), info.bodyB_index()
            if self._object not in (a, b):
                continue
            tip = a if b == self._object else b
            if tip not in self._tips:
                continue
            i = self._tips.index(tip)
            # contact_force acts on body B; we want the force on the object.
            f_object = info.contact_force() if b == self._object else -info.contact_force()
            total[i] = total[i] + f_object
            normal_vec[i] = normal_vec[i] + info.point_pair().nhat_BA_W
            slip[i] = max(slip[i], info.slip_speed())
            touching[i] = 1.0
        for i in range(len(self._tips)):
            if touching[i]:
                n = normal_vec[i] / np.linalg.norm(normal_vec[i])
                f_n = float(total[i] @ n)
                force[i] = abs(f_n), np.linalg.norm(total[i] - f_n * n)
        planar = np.array([f[:2] for f in total])
        values = np.column_stack([force, slip, touching, planar]).ravel()
        output.SetFromVector(values)
