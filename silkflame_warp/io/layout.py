"""Flames placed from a USD layout stage: the reader of a scene file's ``[emit]`` table.

:func:`read_layout` opens the stage (only to read it), finds the prims and the mesh that ``[emit]``
names (:class:`~silkflame_warp.core.emit.Emit`), and says where each flame stands and how it moves
(:class:`~silkflame_warp.core.emit.Placement`); :func:`load_scene` reads any scene file with it.

- A prim's flame stands at its world transform's origin (composed through every ancestor), turned by the
  transform's rotation (its scale and shear are left out), so it rises along the prim's +Y.
- A mesh's flames are scattered over its faces (n-gons as fans of triangles), area-weighted, from the
  seed; each stands on its face, its up vector the face's normal blended with world +Y by ``upright``,
  and keeps to its face by barycentric coordinates, turned with the face's frame (its first edge, its
  normal and their cross product).
- Time: the scene's time 0 is the stage's start time code, and ``t`` seconds is time code ``start + t *
  timeCodesPerSecond``. With ``follow``, the world transforms and the mesh's points are read at every
  time code from start to end (and at any sample between), and each simulation frame between two of them
  interpolates them, linearly for the translation and by slerp for the rotation. The flames' motions
  (:class:`~silkflame_warp.Motion`) are keyed at every simulation frame up to the last time code, and at that
  code's own time, with Euler angles kept continuous from key to key, so the linear steps between keys 10 ms
  apart follow the slerp; before the start and after the end the flames hold.

Custom attributes on a prim (a mesh's count for all its flames): ``silkflame:params:<field>`` overrides
that :class:`~silkflame_warp.FlameParams` field (a number, or a 3-vector for ``wind`` and ``air``; with
``follow`` a time-sampled one is keyed over time, linearly), and the bool ``silkflame:emit`` marks the
prims that carry flames when ``[emit]`` names no prims and no surface. No other ``silkflame:``
attribute is read, and one on an emitting prim is an error: a flame's size is the scene's ``[cloth]``,
the same for every flame, so there is no ``silkflame:scale``.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

from ..core.emit import EMIT_ATTRIBUTE, PARAMS_NAMESPACE, Emit, Placement, Shot
from ..core.memory import check_host_memory
from ..core.params import VECTOR_FIELDS, Cloth, Curve, FlameParams, Motion, ParamError
from ..core.scene import Scene, read_scene_file
from ..core.transforms import quat_conjugate, quat_euler_xyz, quat_multiply, slerp

__all__ = ["KEY_BYTES", "load_scene", "read_layout"]

KEY_BYTES = 256
"""Host memory a moving flame's motion takes per frame it is keyed at, bytes: the keys of its translation and
rotation (times and values, float64) with the temporaries that make them."""


def load_scene(source: str | os.PathLike, overrides: dict[str, Any] | None = None, *,
               emit_from: str | os.PathLike | None = None) -> Scene:
    """Read a scene file, or a packaged scene by name, placing its flames from a USD stage where it has an
    ``[emit]`` table (:meth:`Scene.load <silkflame_warp.Scene.load>` reads the others alike).

    Args:
        source: A path, or the name of a packaged scene.
        overrides: Values that replace the file's, as :meth:`Scene.load <silkflame_warp.Scene.load>` takes them
            (``"emit.count"`` and the other ``[emit]`` keys too).
        emit_from: A USD stage to place the flames from instead of the file's ``[layout]`` and ``[motion]``
            (a path relative to the working folder): the file's ``[emit]`` table with this stage, or, for a file
            without one, the prims the stage marks with ``silkflame:emit = true``.

    Raises:
        ParamError: The file, a value or the stage is wrong (a missing stage, a pattern that matches nothing,
            a prim that is not Xformable, a mesh with no faces); the one-line message names the file and the
            key or the prim's path.
    """
    data, path = read_scene_file(source, overrides)
    if emit_from is not None:
        for table in ("layout", "motion"):
            data.pop(table, None)
        emit = data.get("emit", {})
        data["emit"] = {**emit, "stage": str(Path(emit_from).absolute())} if isinstance(emit, dict) else emit
    return Scene.from_table(data, path, read_layout)


def read_layout(emit: Emit, frame_dt: float) -> Placement:
    """Where the prims and the mesh ``emit`` names place flames, and how they move (see the module docstring).

    Args:
        emit: The ``[emit]`` table (its ``stage`` a path as given; its ``seed`` given).
        frame_dt: The scene's seconds per frame: the motions are keyed at every frame.

    Raises:
        ParamError: The stage is missing or not USD, a pattern matches no prim, a matched prim is not
            Xformable, the surface is not a Mesh or has no faces, or an attribute is not what it must be;
            one line naming the stage's file and the key or the prim's path.
    """
    where = str(emit.stage)
    stage = _open(emit.stage)
    prims = _matched(stage, emit, where)
    mesh = _mesh(stage, emit.surface, where) if emit.surface is not None else None
    memo: dict[str, tuple[float, ...]] = {}
    samples = [_chain_samples(p, memo) for p in prims]
    if mesh is not None:
        samples.append(sorted({*_chain_samples(mesh.GetPrim(), memo), *mesh.GetPointsAttr().GetTimeSamples()}))
    tcps, start, end = _clock(stage, samples)
    varying = [len(s) > 1 and emit.follow for s in samples]
    codes = _codes(start, end, samples) if any(varying) else np.array([start])
    translation, rotation = _prim_poses(prims, varying[:len(prims)], codes)
    owners = list(prims)  # the prim of each flame
    if mesh is not None:
        on_mesh = _surface_poses(mesh, emit, codes if varying[-1] else codes[:1], where)
        translation, rotation = (np.concatenate([a, np.broadcast_to(b, (len(codes), *b.shape[1:]))], axis=1)
                                 for a, b in zip((translation, rotation), on_mesh))
        owners += [mesh.GetPrim()] * emit.count
    shot = Shot(where, tcps, start, end, tuple(p.GetPath().pathString for p in owners))
    offsets, orient, motion = _keyed(codes, translation, rotation, shot, frame_dt)
    return Placement(offsets, orient, motion, _own_params(owners, shot, emit.follow, where), shot)


def _open(path: Path):
    """The stage at ``path``, opened to be read."""
    from pxr import Usd

    if not path.is_file():
        raise ParamError(f"emit.stage: {path} is a folder, not a USD stage file" if path.is_dir()
                         else f"emit.stage: no such file {path}")
    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Exception as e:  # pxr raises Tf.ErrorException, whose text can run over lines
        stage, reason = None, str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
    else:
        reason = "USD cannot read it"
    if stage is None:
        raise ParamError(f"emit.stage: cannot open {path} as a USD stage: {reason}")
    return stage


def _matched(stage, emit: Emit, where: str) -> list:
    """The Xformable prims ``emit.prims`` matches (or that are marked, where ``emit`` names nothing), each
    once, in the patterns' order and then the stage's."""
    from pxr import Usd, UsdGeom

    if emit.prims is None and not emit.marked:
        return []
    every = list(stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    found: dict[str, Any] = {}
    if emit.marked:
        found = {p.GetPath().pathString: p for p in every if _marked(p, stage.GetStartTimeCode())}
        if not found:
            raise ParamError(f"emit: no prim of {where} has {EMIT_ATTRIBUTE} = true; name emit.prims or emit.surface")
    for pattern in emit.prims or ():
        regex = _glob(pattern)
        matches = {p.GetPath().pathString: p for p in every if regex.match(p.GetPath().pathString)}
        if not matches:
            raise ParamError(f"emit.prims: {pattern!r} matches no prim of {where}")
        found.update((path, p) for path, p in matches.items() if path not in found)
    for path, prim in found.items():
        if not prim.IsA(UsdGeom.Xformable):
            raise ParamError(f"emit.prims: {path} of {where} is {_kind(prim)}, not Xformable: it has no transform "
                             "to place a flame at")
    return list(found.values())


def _marked(prim, code: float) -> bool:
    attribute = prim.GetAttribute(EMIT_ATTRIBUTE)
    return bool(attribute) and attribute.Get(code) is True


def _glob(pattern: str) -> re.Pattern:
    """A regular expression of a prim path pattern: ``*`` and ``?`` within a segment, ``**`` across segments
    (``/**/`` also none), ``[abc]`` and ``[!abc]`` one character of a set."""
    out, i = [], 0
    while i < len(pattern):
        for token, regex in (("/**/", "/(?:.*/)?"), ("**", ".*"), ("*", "[^/]*"), ("?", "[^/]")):
            if pattern.startswith(token, i):
                out.append(regex)
                i += len(token)
                break
        else:
            end = pattern.find("]", i + 2) if pattern[i] == "[" else -1
            if end > 0:
                body = pattern[i + 1:end]
                out.append("[" + ("^" + re.escape(body[1:]) if body.startswith("!") else re.escape(body)) + "]")
                i = end + 1
            else:
                out.append(re.escape(pattern[i]))
                i += 1
    return re.compile("".join(out) + r"\Z")


def _mesh(stage, path: str, where: str):
    """The Mesh at ``path``, checked to have faces."""
    from pxr import UsdGeom

    prim = stage.GetPrimAtPath(path)
    if not prim or not prim.IsActive():
        raise ParamError(f"emit.surface: no prim {path} in {where}")
    if not prim.IsA(UsdGeom.Mesh):
        raise ParamError(f"emit.surface: {path} of {where} is {_kind(prim)}, not a Mesh")
    return UsdGeom.Mesh(prim)


def _kind(prim) -> str:
    """What a prim is, for a message: ``a Scope``, ``a prim of no type``."""
    return f"a {prim.GetTypeName()}" if prim.GetTypeName() else "a prim of no type"


def _chain_samples(prim, memo: dict[str, tuple[float, ...]]) -> tuple[float, ...]:
    """The time codes at which the transform of ``prim`` or of any ancestor is sampled."""
    from pxr import UsdGeom

    key = prim.GetPath().pathString
    if key not in memo:
        parent = prim.GetParent()
        own = UsdGeom.Xformable(prim).GetTimeSamples() if prim.IsA(UsdGeom.Xformable) else []
        memo[key] = tuple(sorted({*own, *(_chain_samples(parent, memo) if parent else ())}))
    return memo[key]


def _clock(stage, samples: list) -> tuple[float, float, float]:
    """``(timeCodesPerSecond, start, end)``: the stage's range, or where it authors none its samples' span."""
    tcps = float(stage.GetTimeCodesPerSecond())
    if stage.HasAuthoredTimeCodeRange():
        return tcps, float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode())
    every = [c for s in samples for c in s]
    return (tcps, float(min(every)), float(max(every))) if every else (tcps, 0.0, 0.0)


def _codes(start: float, end: float, samples: list) -> np.ndarray:
    """Every time code from ``start`` to ``end``, with the samples between them."""
    whole = np.arange(math.ceil(start), math.floor(end) + 1, dtype=np.float64)
    inner = [c for s in samples for c in s if start <= c <= end]
    return np.unique(np.concatenate([[start, end], whole, np.asarray(inner, dtype=np.float64)]))


def _world_matrices(prims: list, codes: np.ndarray) -> np.ndarray:
    """``(len(codes), len(prims), 4, 4)`` local-to-world matrices (USD's: row vectors, translation last)."""
    from pxr import Usd, UsdGeom

    out = np.empty((len(codes), len(prims), 4, 4))
    cache = UsdGeom.XformCache()
    for i, code in enumerate(codes):
        cache.SetTime(Usd.TimeCode(float(code)))
        for j, prim in enumerate(prims):
            out[i, j] = cache.GetLocalToWorldTransform(prim)
    return out


def _prim_poses(prims: list, varying: list[bool], codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each prim's world translation ``(S, P, 3)`` and rotation ``(S, P, 4)`` at ``codes``; a prim that does not
    vary is read at the first code only."""
    moving = [i for i, v in enumerate(varying) if v]
    still = _world_matrices(prims, codes[:1])
    matrices = np.repeat(still, len(codes), axis=0)
    matrices[:, moving] = _world_matrices([prims[i] for i in moving], codes)
    return matrices[..., 3, :3], _matrix_quat(_rotation(matrices[..., :3, :3].swapaxes(-1, -2)))


def _rotation(m: np.ndarray) -> np.ndarray:
    """The rotations nearest to matrices ``m (..., 3, 3)`` (column vectors): their scale and shear left out, a
    mirror turned back."""
    u, _, vt = np.linalg.svd(m)
    u[..., :, -1] *= np.sign(np.linalg.det(u @ vt))[..., None]
    return u @ vt


def _matrix_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` ``(x, y, z, w)`` of rotation matrices ``m (..., 3, 3)`` (column vectors),
    from the largest component (Shepperd's method), so every component keeps float64 precision."""
    d = np.stack([1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], 1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
                  1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], 1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]], -1)
    xy, xz, yz = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    xw, yw, zw = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    cases = np.stack([np.stack(c, -1) for c in ((d[..., 0], xy, xz, xw), (xy, d[..., 1], yz, yw),
                                                 (xz, yz, d[..., 2], zw), (xw, yw, zw, d[..., 3]))], -2)
    q = np.take_along_axis(cases, np.argmax(d, -1)[..., None, None], -2)[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _surface_poses(mesh, emit: Emit, codes: np.ndarray, where: str) -> tuple[np.ndarray, np.ndarray]:
    """The translation ``(S, count, 3)`` and rotation ``(S, count, 4)`` at ``codes`` of each flame on the mesh."""
    points = _mesh_points(mesh, codes, where)
    corners = points[:, _triangles(mesh, points.shape[1], where)]  # (S, triangles, 3 corners, 3)
    face, bary = _scatter(corners[0], emit.count, emit.seed, where)
    on = corners[:, face]  # (S, count, 3, 3)
    frames = _face_frames(on, mesh, where, codes)
    up = (1.0 - emit.upright) * frames[0, :, :, 1] + emit.upright * np.array([0.0, 1.0, 0.0])
    length = np.linalg.norm(up, axis=-1, keepdims=True)
    up = np.where(length > 1e-9, up / np.maximum(length, 1e-300), [0.0, 1.0, 0.0])
    rest = _turn_from_y(up)
    faces = _matrix_quat(frames)
    rotation = quat_multiply(faces, quat_multiply(quat_conjugate(faces[0]), rest))
    return np.einsum("sfkc,fk->sfc", on, bary), rotation


def _triangles(mesh, n_points: int, where: str) -> np.ndarray:
    """``(T, 3)`` indices into the mesh's ``n_points`` points of its faces as fans of triangles."""
    path = mesh.GetPath()
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
    fans = np.maximum(counts - 2, 0)
    if not fans.sum():
        raise ParamError(f"emit.surface: the Mesh {path} of {where} has no faces to scatter flames on")
    if counts.sum() != len(indices) or indices.min() < 0 or indices.max() >= n_points:
        raise ParamError(f"emit.surface: the Mesh {path} of {where} has faceVertexIndices that do not fit its "
                         f"faceVertexCounts and its {n_points} points")
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    face = np.repeat(np.arange(len(counts)), fans)
    j = np.arange(fans.sum()) - np.repeat(np.cumsum(fans) - fans, fans)
    return np.stack([indices[first[face]], indices[first[face] + j + 1], indices[first[face] + j + 2]], axis=1)


def _mesh_points(mesh, codes: np.ndarray, where: str) -> np.ndarray:
    """``(S, points, 3)`` float64 world positions of the mesh's points at ``codes``."""
    attribute = mesh.GetPointsAttr()
    matrices = _world_matrices([mesh.GetPrim()], codes)[:, 0]
    local = [np.asarray(attribute.Get(float(code)), dtype=np.float64).reshape(-1, 3) for code in codes]
    if any(len(p) != len(local[0]) for p in local):
        raise ParamError(f"emit.surface: the Mesh {mesh.GetPath()} of {where} changes its number of points over "
                         "time: its flames cannot keep to their faces")
    return np.einsum("spc,scd->spd", np.stack(local), matrices[:, :3, :3]) + matrices[:, None, 3, :3]


def _scatter(corners: np.ndarray, count: int, seed: int, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``count`` triangles drawn with probability by area, and a uniform barycentric point on each, from
    ``seed``: ``(count,)`` indices and ``(count, 3)`` weights."""
    areas = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=-1)
    if not areas.sum() > 0.0:
        raise ParamError(f"emit.surface: the faces of the Mesh in {where} have no area to scatter flames on")
    rng = np.random.default_rng(seed)
    face = rng.choice(len(areas), size=count, p=areas / areas.sum())
    root, r = np.sqrt(rng.random(count)), rng.random(count)
    return face, np.stack([1.0 - root, root * (1.0 - r), root * r], axis=-1)


def _face_frames(corners: np.ndarray, mesh, where: str, codes: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices (column vectors) of triangles ``corners (..., 3, 3)``: columns the first
    edge, the normal (as the mesh's orientation has it) and their cross product."""
    edge = corners[..., 1, :] - corners[..., 0, :]
    normal = np.cross(edge, corners[..., 2, :] - corners[..., 0, :])
    if mesh.GetOrientationAttr().Get() == "leftHanded":
        normal = -normal
    with np.errstate(invalid="ignore", divide="ignore"):
        x = edge / np.linalg.norm(edge, axis=-1, keepdims=True)
        y = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
    if not np.isfinite(y).all():
        code = codes[np.argwhere(~np.isfinite(y))[0][0]]
        raise ParamError(f"emit.surface: a face of {mesh.GetPath()} in {where} that carries a flame has no area at "
                         f"time code {code:g}")
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def _turn_from_y(up: np.ndarray) -> np.ndarray:
    """The shortest turns ``(n, 4)`` of +Y onto unit vectors ``up (n, 3)`` (half a turn about X onto -Y)."""
    q = np.concatenate([np.stack([up[:, 2], np.zeros(len(up)), -up[:, 0]], -1), 1.0 + up[:, 1:2]], -1)
    length = np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(length > 1e-12, q / np.maximum(length, 1e-300), [1.0, 0.0, 0.0, 0.0])


def _keyed(codes: np.ndarray, translation: np.ndarray, rotation: np.ndarray, shot: Shot,
           frame_dt: float) -> tuple[np.ndarray, np.ndarray, tuple | None]:
    """Offsets, rest orientations (Euler XYZ degrees) and motions keyed at every simulation frame from poses
    ``(S, n, ...)`` sampled at time codes ``codes``: translations linearly and rotations by slerp between them."""
    offsets, start = translation[0], rotation[0]
    orient = quat_euler_xyz(start)
    if len(codes) == 1:
        return offsets, orient, None
    moving = (np.abs(translation - offsets).max(axis=(0, 2)) > 0.0) | \
             (np.abs(np.abs(np.sum(rotation * start, axis=-1)) - 1.0).max(axis=0) > 1e-15)
    if not moving.any():
        return offsets, orient, None
    n_keys = math.ceil((codes[-1] - shot.start) / shot.time_codes_per_second / frame_dt - 1e-9) + 1
    check_host_memory(n_keys * int(moving.sum()) * KEY_BYTES,
                      f"emit.follow: the motions of {int(moving.sum()):,} flames keyed at {n_keys:,} frames")
    t = np.arange(n_keys) * frame_dt
    t[-1] = min(t[-1], (codes[-1] - shot.start) / shot.time_codes_per_second)  # the last key at the end itself
    code = np.minimum(shot.time_code(t), codes[-1])
    i = np.clip(np.searchsorted(codes, code, side="right") - 1, 0, len(codes) - 2)
    s = np.clip((code - codes[i]) / (codes[i + 1] - codes[i]), 0.0, 1.0)[:, None]
    at = translation[i][:, moving] + s[..., None] * (translation[i + 1][:, moving] - translation[i][:, moving])
    turned = slerp(rotation[i][:, moving], rotation[i + 1][:, moving], s)
    euler = _continuous(quat_euler_xyz(quat_multiply(turned, quat_conjugate(start[moving]))))
    column = np.cumsum(moving) - 1  # each moving flame's place among them
    motion = tuple(Motion(path=Curve(t, at[:, column[f]] - offsets[f]), rotate=Curve(t, euler[:, column[f]]))
                   if moving[f] else None for f in range(len(offsets)))
    return offsets, orient, motion


def _continuous(angles: np.ndarray) -> np.ndarray:
    """Euler XYZ angles ``(K, n, 3)``, degrees, made continuous along the first axis: each key takes, of the two
    equivalent triples ``(x, y, z)`` and ``(x + 180, 180 - y, z + 180)`` and their turns by 360 degrees, the one
    nearest the key before, so that interpolating them channel by channel follows the rotations."""
    out = angles.copy()
    for k in range(1, len(out)):
        before, a = out[k - 1], angles[k]
        near = [before + (c - before + 180.0) % 360.0 - 180.0
                for c in (a, np.stack([a[:, 0] + 180.0, 180.0 - a[:, 1], a[:, 2] + 180.0], -1))]
        first = np.abs(near[0] - before).sum(-1) <= np.abs(near[1] - before).sum(-1)
        out[k] = np.where(first[:, None], near[0], near[1])
    return out


def _own_params(owners: list, shot: Shot, follow: bool, where: str) -> dict[str, tuple]:
    """``silkflame:params:<field>`` of each flame's prim: field to one value (or Curve, or None) per flame."""
    read: dict[str, dict] = {}
    out: dict[str, list] = {}
    for f, prim in enumerate(owners):
        path = prim.GetPath().pathString
        if path not in read:
            read[path] = _prim_params(prim, shot, follow, where)
        for name, value in read[path].items():
            out.setdefault(name, [None] * len(owners))[f] = value
    return {name: tuple(values) for name, values in out.items()}


def _prim_params(prim, shot: Shot, follow: bool, where: str) -> dict[str, Any]:
    """The parameter overrides a prim's ``silkflame:`` attributes give, each checked as a value of its field."""
    out = {}
    fields = FlameParams.field_names()
    for attribute in prim.GetAuthoredAttributes():
        name = attribute.GetName()
        if not name.startswith("silkflame:") or name == EMIT_ATTRIBUTE:
            continue
        field = name[len(PARAMS_NAMESPACE):] if name.startswith(PARAMS_NAMESPACE) else None
        if field not in fields:
            raise ParamError(f"{where}: {prim.GetPath()}.{name}: not an attribute silkflame reads; it reads "
                             f"{EMIT_ATTRIBUTE} and {PARAMS_NAMESPACE}<field> (a FlameParams field: "
                             f"{', '.join(fields)}); a flame's size is the scene's [cloth]")
        codes = attribute.GetTimeSamples() if follow else []
        if len(codes) > 1:
            values = [_param_value(attribute.Get(c), field, f"{prim.GetPath()}.{name}", where) for c in codes]
            out[field] = Curve((np.asarray(codes) - shot.start) / shot.time_codes_per_second, values)
        else:
            out[field] = _param_value(attribute.Get(shot.start), field, f"{prim.GetPath()}.{name}", where)
    return out


def _param_value(value: Any, field: str, attribute: str, where: str) -> Any:
    """An attribute's value as a value of FlameParams field ``field``, checked as one."""
    shape = (3,) if field in VECTOR_FIELDS else ()
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if isinstance(value, bool) or array is None or array.shape != shape:
        raise ParamError(f"{where}: {attribute} = {value!r}: must be {'a 3-vector' if shape else 'a number'}")
    try:
        FlameParams(**{field: array}).resolve(1, Cloth())
    except ParamError as e:  # said of one value: the index of the only flame checked is not the flame's
        raise ParamError(f"{where}: {attribute}: {str(e).replace(' for flame 0', '')}") from None
    return array if shape else float(array)
