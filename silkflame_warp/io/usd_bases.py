"""The base transform of each flame in a USD export: its mesh's and its light's first xform ops.

A flame's points are in its own frame, so its base transform is what places them in the world: a
translate op (double precision, so that the float32 points keep their precision however far from
the origin the flame stands), then, for flames whose bases move or turn, an orient op. A still,
upright flame has only the translate op, with its offset as the default value. A moving one has
both, sampled every frame and with no default value: a default authored in the main layer would
hide the samples of the value clips. :mod:`silkflame_warp.io.usd` describes what is written.
"""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, UsdGeom

from ..core.transforms import quat_conjugate, quat_rotate

__all__ = ["Bases"]


class Bases:
    """Every flame's base transform: its xform ops, and their samples frame by frame.

    Args:
        offsets: ``(n_flames, 3)`` world position of each flame's base at rest, metres.
        moving: Whether the bases move or turn: the ops are then sampled from every frame's poses.
        frame_dt: Seconds between frames.
        ops: Per flame, the ``(translate, orient)`` attributes of its sampled ops, as another
            :class:`Bases` defined them (its :attr:`ops`); default: none until :meth:`define`.

    Attributes:
        moving: As given.
        ops: Per flame, the ``(translate, orient)`` attributes of its sampled ops: its mesh's, then its light's.
        paths: Every sampled op's attribute (after :meth:`define`; none for still flames).
    """

    def __init__(self, offsets: np.ndarray, moving: bool, frame_dt: float,
                 ops: list[list[tuple[Sdf.Path, Sdf.Path]]] | None = None) -> None:
        self._offsets, self.moving, self._frame_dt = offsets, bool(moving), frame_dt
        self.ops: list[list[tuple[Sdf.Path, Sdf.Path]]] = ops if ops is not None else [[] for _ in offsets]
        self._previous: tuple[np.ndarray, np.ndarray] | None = None  # the last poses written

    @property
    def paths(self) -> list[Sdf.Path]:
        """Every sampled op's attribute, flame by flame."""
        return [path for ops in self.ops for pair in ops for path in pair]

    def define(self, xformable: UsdGeom.Xformable, index: int) -> None:
        """Add flame ``index``'s base ops to ``xformable`` (its mesh, its light), ahead of any other op."""
        translate = xformable.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
        if not self.moving:
            translate.Set(Gf.Vec3d(*self._offsets[index].tolist()))
            return
        # Float precision is enough for the rotation: it turns points within a few metres of the base,
        # so its rounding moves them by well under a micrometre wherever the (double) translate puts
        # them; and quatf is the orient type DCC importers and USD's own common xform API use.
        orient = xformable.AddOrientOp(UsdGeom.XformOp.PrecisionFloat)
        self.ops[index].append((translate.GetAttr().GetPath(), orient.GetAttr().GetPath()))

    def name(self, index: int, moved) -> None:
        """Flame ``index``'s sampled ops, for moving flames: flame 0's, each path mapped by ``moved`` to this
        flame's."""
        if self.moving:
            self.ops[index] = [(moved(translate), moved(orient)) for translate, orient in self.ops[0]]

    def copy(self, layer: Sdf.Layer, index: int, xformables: list[Sdf.Path]) -> None:
        """Flame ``index``'s base ops on the prims ``xformables`` (its mesh, its light), copies of flame 0's:
        for still flames, its offset as their translate ops' value (moving flames' ops are sampled)."""
        if self.moving:
            return
        offset = Gf.Vec3d(*self._offsets[index].tolist())
        for prim in xformables:
            layer.GetAttributeAtPath(prim.AppendProperty("xformOp:translate")).default = offset

    def local_velocities(self, velocities: np.ndarray, positions: np.ndarray,
                         poses: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """World point ``velocities`` as the flames' meshes take them: relative to the base's own motion and
        in the flame's frame, like the points (unchanged for still flames).

        The base's motion at a point is the velocity the point would have if it were fixed to the
        base, from the base's move since the previous frame written (none before the first):
        ``(T - T' + rotate(R, p) - rotate(R', p)) / frame_dt`` for local point ``p``, the base at
        ``(T, R)`` now and ``(T', R')`` then.

        Args:
            velocities: ``(n_flames, n_points, 3)`` world velocities, m/s.
            positions: ``(n_flames, n_points, 3)`` local positions, metres.
            poses: This frame's ``(translation, rotation)``
                (:func:`~silkflame_warp.io.publish.check_bases`), None for still flames.
        """
        if poses is None:
            return velocities
        translation, rotation = (pose[:, None, :] for pose in poses)
        before, turned = (translation, rotation) if self._previous is None \
            else (pose[:, None, :] for pose in self._previous)
        now = quat_rotate(rotation, positions)
        carried = (translation - before + now - quat_rotate(turned, positions)) / self._frame_dt
        return quat_rotate(quat_conjugate(rotation), velocities - carried).astype(np.float32)

    def write(self, layer: Sdf.Layer, frame: int, poses: tuple[np.ndarray, np.ndarray] | None) -> None:
        """Sample every base op at ``frame`` from this frame's poses (nothing for still flames: None)."""
        if poses is None:
            return
        self._previous = poses
        translation, rotation = poses
        for ops, (x, y, z), (qx, qy, qz, qw) in zip(self.ops, translation.tolist(), rotation.tolist()):
            position, turn = Gf.Vec3d(x, y, z), Gf.Quatf(qw, qx, qy, qz)
            for translate, orient in ops:
                layer.SetTimeSample(translate, frame, position)
                layer.SetTimeSample(orient, frame, turn)
