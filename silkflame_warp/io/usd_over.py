"""A layer over a shot: the flames under the prims they came from, the rest under ``/Fire``.

``silkflame run SCENE --out fire.usdc --over`` writes a layer meant to be sublayered onto the layout stage
the scene was placed from (:class:`~silkflame_warp.core.emit.Shot`)::

    over "World"                             the prim's ancestors: over specs, nothing authored
        over "Carrier"
            over "Hand"
                over "Torch"                 the prim a flame came from: over, nothing authored
                    def Mesh "flame_0000"    the flame: xformOp:transform, then its points as in the
                    def SphereLight "flame_0000_light"        stand-alone export (its light likewise)
    def Scope "Fire"                         everything else, in world space
        flame_0003 ...                       flames with no prim to go under (below), as stand-alone
        Looks, Colliders                     the materials and colliders (no ground: the shot has one)

**Under its prim, a flame's own transform is its pose relative to the prim**: one ``xformOp:transform``
(matrix4d) ``L(c) M(c)^-1`` at each time code ``c`` the layer has, where ``L`` is the flame's base pose that
the stand-alone export writes (its translate and orient ops) and ``M`` the prim's local-to-world transform
read from the shot at that code; sampled at every code, or one value where neither moves. Composed with the
shot, the prim's own animation supplies ``M(c)`` again, so at every time code the flame is where the
stand-alone export puts it, to float rounding, and its points, velocities and light, which stay in the
flame's own frame, are written as they are there. This is exact whatever the prim's transform holds (scale
and shear included, which the matrix undoes), and it keeps what parenting is for: the flame is listed,
hidden, deactivated and instanced with its torch, and it follows a retimed or re-posed torch (the
correction ``L M^-1``, which would be the identity for a flame that kept exactly to its prim, is small: the
simulation's interpolation of the prim's motion between the shot's time codes). A world-space flame under
``/Fire`` would land in the same place at every code, but with nothing of its prim.

A flame goes under ``/Fire`` instead, in world space as in the stand-alone export, where a child of its
prim would not compose or would not be its own: flames scattered over a mesh (they ride its faces, not its
transform), flames of a scene placed from no stage, and flames whose prim is not in the shot, is a gprim
(a Mesh, say: gprims do not nest), an instance or inside one (opinions there are ignored), lies under
``/Fire`` or ``/Flames``, or already has a child of the flame's or its light's name.

The layer authors nothing on the shot's prims but the over specs that reach its flames, and refers to
nothing but its own frames and textures. The shot itself is only read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from ..core.emit import Shot
from ..core.params import ParamError
from ..core.transforms import quat_matrix
from .usd_clock import Clock

__all__ = ["FIRE", "open_shot", "placements", "lay_over"]

FIRE = Sdf.Path("/Fire")
"""The scope of an over layer's flames that go under no prim, and of its materials and colliders."""
FLAMES = Sdf.Path("/Flames")
"""The root of a stand-alone export (:mod:`silkflame_warp.io.usd`)."""
TRANSFORM = "xformOp:transform"
LIGHT_SUFFIX = "_light"


def open_shot(shot: Shot, what: str = "--over") -> Usd.Stage:
    """The shot's stage, opened to be read.

    Raises:
        ParamError: It cannot be opened; the message names ``what`` and the file.
    """
    stage = Usd.Stage.Open(shot.stage, Usd.Stage.LoadAll) if Path(shot.stage).is_file() else None
    if stage is None:
        raise ParamError(f"{what}: cannot open the shot {shot.stage}: the stage the scene was placed from")
    return stage


def placements(shot: Shot | None, names: list[str]) -> list[Sdf.Path | None]:
    """The prim each flame goes under in an over layer, or None for ``/Fire`` (see the module docstring; a
    surface's flames have its Mesh as their prim, a gprim).

    Args:
        shot: The scene's shot (each flame's prim), or None: every flame under ``/Fire``.
        names: The flames' prim names.
    """
    if shot is None:
        return [None] * len(names)
    stage = open_shot(shot)
    out: list[Sdf.Path | None] = []
    for path, name in zip(shot.prims, names):
        prim = stage.GetPrimAtPath(path)
        fits = bool(prim) and prim.IsActive() and prim.IsA(UsdGeom.Xformable) \
            and not prim.IsA(UsdGeom.Gprim) and not (prim.IsInstance() or prim.IsInstanceProxy()
                                                      or prim.IsInPrototype()) \
            and not any(prim.GetPath().HasPrefix(root) for root in (FIRE, FLAMES)) \
            and not (prim.GetChild(name) or prim.GetChild(name + LIGHT_SUFFIX))
        out.append(prim.GetPath() if fits else None)
    return out


def lay_over(path: Path, parents: list[Sdf.Path | None], names: list[str], clock: Clock, shot: Shot | None,
             poses: tuple[np.ndarray, np.ndarray]) -> None:
    """Turn the stand-alone export at ``path`` into the over layer of the module docstring, in place.

    Args:
        path: A stand-alone per-flame export (:class:`~silkflame_warp.io.usd.UsdWriter`), not in value clips, its
            time code ``k`` the ``k``-th frame of ``clock``.
        parents: Each flame's prim (:func:`placements`), or None: ``/Fire``.
        names: The flames' prim names.
        clock: Where the frames land on the shot's time codes.
        shot: The shot the prims are read from (needed when any flame has a prim).
        poses: The flames' base translations ``(K, n, 3)`` and rotations ``(K, n, 4)`` (quaternions ``x, y, z, w``)
            at each of the ``K`` frames written (``K = 1``: every frame's).
    """
    layer = Sdf.Layer.FindOrOpen(str(path))
    n_frames = int(round(layer.endTimeCode)) + 1
    relative = _relative_poses(parents, clock, shot, poses, n_frames)
    _retarget(layer)
    edit = Sdf.BatchNamespaceEdit()
    for name, parent in zip(names, parents):
        if parent is None:
            continue
        Sdf.CreatePrimInLayer(layer, parent)  # over specs, up from the prim
        for prim in (name, name + LIGHT_SUFFIX):
            if layer.GetPrimAtPath(FLAMES.AppendChild(prim)):
                edit.Add(Sdf.NamespaceEdit.Reparent(FLAMES.AppendChild(prim), parent, -1))
    edit.Add(Sdf.NamespaceEdit.Rename(FLAMES, FIRE.name))
    if not layer.Apply(edit):
        raise ParamError(f"--over: cannot move the flames of {path} under their prims")
    layer.GetPrimAtPath(FIRE).typeName = "Scope"
    layer.defaultPrim = ""
    for i, (name, parent) in enumerate(zip(names, parents)):
        where = parent if parent is not None else FIRE
        _set_transform(layer, where.AppendChild(name), where.AppendChild(name + LIGHT_SUFFIX), relative[:, i])
    layer.Save()


def _relative_poses(parents: list[Sdf.Path | None], clock: Clock, shot: Shot | None,
                    poses: tuple[np.ndarray, np.ndarray], n_frames: int) -> np.ndarray:
    """``(K, n, 4, 4)`` each flame's pose relative to its parent (row vectors: ``P W^-1``) at each frame, ``K = 1``
    where no pose and no parent is sampled, else ``n_frames``."""
    translation, rotation = (np.asarray(p, dtype=np.float64) for p in poses)
    pose = np.zeros((*translation.shape[:2], 4, 4))
    pose[..., :3, :3] = quat_matrix(rotation).swapaxes(-1, -2)  # row vectors: p R^T + T
    pose[..., 3, :3], pose[..., 3, 3] = translation, 1.0
    inverse = np.broadcast_to(np.eye(4), (1, len(parents), 4, 4)).copy()
    prims = sorted({p for p in parents if p is not None})
    if prims:
        stage, cache = open_shot(shot), UsdGeom.XformCache()
        worlds = np.empty((n_frames, len(prims), 4, 4))
        for k, code in enumerate(clock.codes(n_frames).tolist()):
            cache.SetTime(Usd.TimeCode(code))
            worlds[k] = [cache.GetLocalToWorldTransform(stage.GetPrimAtPath(p)) for p in prims]
        column = {p: j for j, p in enumerate(prims)}
        inverse = np.repeat(inverse, n_frames, axis=0)
        for i, parent in enumerate(parents):
            if parent is not None:
                inverse[:, i] = np.linalg.inv(worlds[:, column[parent]])
    return pose @ inverse


def _retarget(layer: Sdf.Layer) -> None:
    """Every relationship target and attribute connection under ``/Flames`` moved to ``/Fire``."""
    def visit(path: Sdf.Path) -> None:
        if not path.IsPropertyPath():
            return
        spec = layer.GetObjectAtPath(path)
        lists = [spec.targetPathList] if isinstance(spec, Sdf.RelationshipSpec) else \
            [spec.connectionPathList] if isinstance(spec, Sdf.AttributeSpec) else []
        for paths in lists:
            for kind in ("explicitItems", "prependedItems", "appendedItems"):
                items = list(getattr(paths, kind))
                moved = [p.ReplacePrefix(FLAMES, FIRE) for p in items]
                if moved != items:
                    setattr(paths, kind, moved)

    layer.Traverse(Sdf.Path.absoluteRootPath, visit)


def _set_transform(layer: Sdf.Layer, mesh: Sdf.Path, light: Sdf.Path, matrices: np.ndarray) -> None:
    """Replace the base ops of a flame's mesh (and light, ahead of its centroid op) with one transform op: one value,
    or a sample at each frame."""
    base = list(layer.GetAttributeAtPath(mesh.AppendProperty("xformOpOrder")).default)
    for path in (mesh, light):
        spec = layer.GetPrimAtPath(path)
        if spec is None:
            continue
        order = spec.attributes["xformOpOrder"]
        rest = list(order.default)[len(base):]
        for op in base:
            spec.RemoveProperty(spec.attributes[op])
        attribute = Sdf.AttributeSpec(spec, TRANSFORM, Sdf.ValueTypeNames.Matrix4d)
        if (matrices == matrices[0]).all():
            attribute.default = Gf.Matrix4d(matrices[0].tolist())
        else:
            for k, matrix in enumerate(matrices.tolist()):
                layer.SetTimeSample(attribute.path, k, Gf.Matrix4d(matrix))
        order.default = Vt.TokenArray([TRANSFORM, *rest])
