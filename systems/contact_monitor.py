"""Per-fingertip contact forces and slip of the two-finger hand, as a vector for logging.

Input port ``contact_results`` (the plant's ``ContactResults``); output port ``contact`` (12): per
fingertip i = 1, 2 the six values [f_n, f_t, slip_speed, in_contact, f_x, f_y] with f_n the normal
and f_t the tangential magnitude (N) of the force on the object at fingertip i's contact (summed over
its contact pairs), slip_speed (m/s) the tangential sliding speed Drake reports, in_contact 1 or 0,
and (f_x, f_y) the force on the object in world coordinates.
"""

from __future__ import annotations

import math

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
        # Plain ints: comparing or hashing BodyIndex objects goes through pybind every time.
        self._tip_order = {}
        for i, tip in enumerate(self._tips):
            self._tip_order.setdefault(int(tip), i)
        self._object_int = int(self._object)
        self._results = self.DeclareAbstractInputPort("contact_results", Value(ContactResults()))
        self.DeclareVectorOutputPort("contact", FIELDS_PER_CONTACT * len(self._tips), self._calc)

    def _calc(self, context, output):
        # Plain floats, not small numpy arrays: this runs every logged tick, and numpy's per-call
        # overhead on 3-vectors was 5x the cost of reading the contact results themselves. For
        # the same reason each pybind accessor is called once per contact pair.
        results = self._results.Eval(context)
        n_tips = len(self._tips)
        total = [[0.0, 0.0, 0.0] for _ in range(n_tips)]  # force on the object, world
        normal = [[0.0, 0.0, 0.0] for _ in range(n_tips)]  # summed contact normals
        slip = [0.0] * n_tips
        touching = [0.0] * n_tips
        object_body, tip_order = self._object_int, self._tip_order
        for k in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(k)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            # contact_force acts on body B; we want the force on the object.
            if b == object_body:
                i, sign = tip_order.get(a), 1.0
            elif a == object_body:
                i, sign = tip_order.get(b), -1.0
            else:
                continue
            if i is None:
                continue
            force = info.contact_force().tolist()
            nhat = info.point_pair().nhat_BA_W.tolist()
            summed, n = total[i], normal[i]
            for axis in range(3):
                summed[axis] += sign * force[axis]
                n[axis] += nhat[axis]
            slip[i] = max(slip[i], info.slip_speed())
            touching[i] = 1.0
        values = []
        for i in range(n_tips):
            f_n = f_t = 0.0
            if touching[i]:
                (nx, ny, nz), (tx, ty, tz) = normal[i], total[i]
                length = math.sqrt(nx * nx + ny * ny + nz * nz)
                f_along = (tx * nx + ty * ny + tz * nz) / length
                ex = tx - f_along * nx / length
                ey = ty - f_along * ny / length
                ez = tz - f_along * nz / length
                f_n = abs(f_along)
                f_t = math.sqrt(ex * ex + ey * ey + ez * ez)
            values += [f_n, f_t, slip[i], touching[i], total[i][0], total[i][1]]
        output.SetFromVector(values)
