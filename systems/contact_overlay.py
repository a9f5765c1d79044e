"""Contact forces and friction cones at a hand's fingertips, drawn in Meshcat live and recorded.

For fingertip k (in the order given) two Meshcat objects are made once, each in its own frame, so
that drawing a contact only moves them:

* ``{prefix}/force_{k}``: a frame at the contact point with x along the force on the object; its
  child ``length`` is a unit green line along x, scaled in x to ``force_scale * |f|``;
* ``{prefix}/cone_{k}``: a frame at the contact point with x along the inward normal and z normal
  to the hand's plane; a grey wedge of half-angle atan(mu) and length ``cone_length``.

A periodic publish (``publish_period``) sets their transforms, the force's scale, and hides a
fingertip's pair while it is out of contact. Meshcat's animations record transforms and
properties, not geometry, which is why the overlays are fixed shapes moved by transforms: while a
recording is attached (:meth:`record_into`, e.g. ``MeshcatVisualizer.get_mutable_recording()``)
every publish also writes the same transforms and properties into it at the frame of its time,
so a replay shows the forces and cones as they were.

Input port ``contact_results`` (the plant's ``ContactResults``). Forces of several contact pairs
between a fingertip and the object are summed (at their mean point, along their summed normal).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import ContactResults
from pydrake.systems.framework import LeafSystem
from robust_dexterity.models.checks import check_positive

FORCE_COLOUR = Rgba(0.1, 0.75, 0.1, 1.0)
CONE_COLOUR = Rgba(0.55, 0.55, 0.55, 1.0)
MIN_DRAWN_FORCE = 1e-6  # N: below it a contact's force has no direction to draw


class ContactForceOverlay(LeafSystem):
    """See the module docstring. ``fingertip_bodies``: the bodies drawn, in order."""

    def __init__(
        self,
        meshcat,
        fingertip_bodies,
        object_body,
        mu: float,
        *,
        publish_period: float = 1.0 / 30.0,  # s
        force_scale: float = 0.05,  # m of drawn line per N
        cone_length: float = 0.012,  # m
        prefix: str = "/contacts",
        plane_normal=(0.0, 0.0, 1.0),  # the hand's plane (the cones are wedges in it)
    ):
        super().__init__()
        check_positive("mu", mu)
        check_positive("publish_period", publish_period, "s")
        check_positive("force_scale", force_scale, "m/N")
        check_positive("cone_length", cone_length, "m")
        z = np.asarray(plane_normal, dtype=float)
        if z.shape != (3,) or not np.linalg.norm(z) > 0:
            raise ValueError(f"plane_normal = {plane_normal!r}; valid: a nonzero 3-vector")
        self._meshcat, self._mu = meshcat, float(mu)
        self._tips = [body.index() for body in fingertip_bodies]
        self._object = object_body.index()
        self._scale, self._cone_length = float(force_scale), float(cone_length)
        self._z = z / np.linalg.norm(z)
        self._prefix = prefix.rstrip("/")
        self._animation = None
        self._results = self.DeclareAbstractInputPort("contact_results", Value(ContactResults()))
        self.DeclareInitializationPublishEvent(self._initialize)
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._draw)

    # paths of fingertip k's objects
    def force_path(self, k: int) -> str:
        return f"{self._prefix}/force_{k}"

    def force_length_path(self, k: int) -> str:
        return f"{self.force_path(k)}/length"

    def cone_path(self, k: int) -> str:
        return f"{self._prefix}/cone_{k}"

    def record_into(self, animation) -> None:
        """Writes every later publish into ``animation`` (a ``MeshcatAnimation``) too."""
        self._animation = animation

    def stop_recording(self) -> None:
        self._animation = None

    def contacts(self, context) -> list[tuple[int, np.ndarray, np.ndarray, np.ndarray] | None]:
        """Per fingertip: (k, point, inward unit normal, force on the object), or None."""
        results = self._results.Eval(context)
        sums = [None] * len(self._tips)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = info.bodyA_index(), info.bodyB_index()
            if b == self._object and a in self._tips:
                k, sign = self._tips.index(a), 1.0  # contact_force acts on B
            elif a == self._object and b in self._tips:
                k, sign = self._tips.index(b), -1.0
            else:
                continue
            # nhat_BA_W points from B into A; inward into the object is -nhat when B is it.
            normal = -sign * np.asarray(info.point_pair().nhat_BA_W)
            entry = (np.asarray(info.contact_point()), normal, sign * info.contact_force(), 1)
            sums[k] = (
                entry
                if sums[k] is None
                else tuple(x + y for x, y in zip(sums[k], entry, strict=True))
            )
        drawn = []
        for k, entry in enumerate(sums):
            if entry is None:
                drawn.append(None)
                continue
            point, normal, force, count = entry
            drawn.append((k, point / count, normal / np.linalg.norm(normal), np.asarray(force)))
        return drawn

    def _initialize(self, context) -> None:
        edge = self._cone_length / math.hypot(1.0, self._mu)
        wedge = np.array([[edge, 0.0, edge], [-self._mu * edge, 0.0, self._mu * edge], [0, 0, 0]])
        for k in range(len(self._tips)):
            self._meshcat.SetLine(self.cone_path(k), wedge, 2.0, CONE_COLOUR)
            unit = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
            self._meshcat.SetLine(self.force_length_path(k), unit, 4.0, FORCE_COLOUR)
        self._draw(context)

    def _cone_pose(self, point, normal) -> RigidTransform:
        x = normal - (normal @ self._z) * self._z  # in the plane
        x = x / np.linalg.norm(x)
        y = np.cross(self._z, x)
        return RigidTransform(RotationMatrix(np.column_stack([x, y, self._z])), point)

    def _draw(self, context) -> None:
        animation = self._animation
        frame = animation.frame(context.get_time()) if animation is not None else None
        meshcat = self._meshcat

        def set_transform(path, X):
            meshcat.SetTransform(path, X)
            if animation is not None:
                animation.SetTransform(frame, path, X)

        def set_property(path, name, value):
            meshcat.SetProperty(path, name, value)
            if animation is not None:
                animation.SetProperty(frame, path, name, value)

        for k, contact in enumerate(self.contacts(context)):
            force_shown = contact is not None and np.linalg.norm(contact[3]) > MIN_DRAWN_FORCE
            if contact is not None:
                _, point, normal, force = contact
                set_transform(self.cone_path(k), self._cone_pose(point, normal))
                if force_shown:
                    magnitude = float(np.linalg.norm(force))
                    direction = RotationMatrix.MakeFromOneVector(force / magnitude, 0)
                    set_transform(self.force_path(k), RigidTransform(direction, point))
                    set_property(
                        self.force_length_path(k), "scale", [self._scale * magnitude, 1.0, 1.0]
                    )
            set_property(self.cone_path(k), "visible", contact is not None)
            set_property(self.force_path(k), "visible", bool(force_shown))
