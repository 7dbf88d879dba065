"""Flames for crowds in USD: one Mesh per material holding all its flames, and a few representative lights.

A stage of 10,000 flames as 10,000 meshes and 10,000 lights is slow to open in a DCC (each prim becomes an
object). :class:`MergedWriter` writes the frames of :class:`~silkflame_warp.io.usd.UsdWriter` with the
flames that share a material in one mesh::

    /Flames                      Xform, the default prim (over a shot: /Fire, a Scope)
        merged_flame_texture_3_flame_0002
                                 Mesh of every flame of texture 3 (one per material: per texture used,
                                 or merged_cloth_... when texturing is off), named after its material and
                                 its first flame; translate op (double) = the mesh's origin, the mean of
                                 its flames' offsets; points in world space relative to that origin,
                                 sampled every frame
        light_flame_0000 ...     SphereLight: the representative lights (unless lights are off), named
                                 after the first flame of each
        ground, Colliders, Looks as in the per-flame export (Looks: the same materials)

The first flame's name keeps the names of two files of different flames apart (a farm's shards, each
merged, compose into one stage of all the meshes and lights).

- **Points.** The mesh's points are its flames' points one flame after another, in the order of
  ``customData["silkflame:flames"]`` (the flames' names), each flame's in the order of the cloth grid.
  They are world positions less the mesh's origin, in float32: the origin is double, so the precision is
  float's relative to the origin (a crowd 100 m across rounds to within 4 µm), and the points are where
  the per-flame export places them (its double translate, its float orientation, its float points), to
  float rounding. Moving flames move in the points themselves: their bases' translation and rotation are
  applied before the points are written, every frame.
- **Primvars.** ``st`` (vertex) is the cloth's UVs for each flame; ``silkflame:texture`` (uniform int, one per
  face) is each face's flame's texture index, and ``silkflame:flame`` (uniform int) its flame's place in
  ``customData["silkflame:flames"]``; with heat, ``displayColor`` and ``displayOpacity`` (vertex) are
  sampled every frame as in the per-flame export; ``velocities`` (world, m/s) where given.
- **Lights.** At most :data:`MERGED_LIGHTS` sphere lights stand for all the flames' lights: the flames are
  grouped by their rest offsets (k-means, seeded deterministically by the farthest-point rule), and each
  group's light sits at the intensity-weighted centroid of its flames' lights, with their summed intensity
  (the same total power as the flames' lights, each of the flame light's radius) and their
  intensity-weighted colour. The values follow :func:`~silkflame_warp.core.look.flame_lights` and are
  written as the keys linear interpolation needs
  (:data:`~silkflame_warp.io.usd_lights.LIGHT_TOLERANCE`, the intensity's relative to the summed
  ``light_intensity`` of the group). With the look's lights off there are none.
- **Not merged.** Texture sequencing animates one material per flame, so a merged export refuses it.

The layer is written where it is asked to be (a data layer of :mod:`silkflame_warp.io.usd_shot`, whose
writer publishes it): saved by :meth:`MergedWriter.close`, with the textures it uses in ``textures/``
beside it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdShade, Vt

from ..core.look import Look, flame_lights, heat_opacity, heat_tint, light_radius, reference_speed, texture_colours
from ..core.params import ParamError, check_real
from ..core.topology import Topology
from ..core.transforms import quat_rotate
from .publish import FrameWriter, check_bases, output_errors
from .usd import _check_names, _check_offsets
from .usd_bases import Bases
from .usd_clock import set_clock
from .usd_colliders import Colliders
from .usd_frames import _check_heat_base, _check_textures, check_frame, heat_fractions
from .usd_ground import define_ground
from .usd_keys import LinearKeys
from .usd_lights import LIGHT_TOLERANCE, mean_speed
from .usd_looks import Looks

__all__ = ["MERGED_LIGHTS", "MergedWriter", "light_groups"]

MERGED_LIGHTS = 8
"""The most representative lights a merged export has."""
ROOT = Sdf.Path("/Flames")


def light_groups(offsets: np.ndarray, k: int = MERGED_LIGHTS, iterations: int = 20) -> np.ndarray:
    """Which of at most ``k`` groups each flame's light joins: k-means over ``offsets (n, 3)``, started from
    the flame nearest the mean and then each flame farthest from those chosen, so the same offsets always
    give the same groups.

    Returns:
        ``(n,)`` group of each flame, ``0 .. min(k, n) - 1``, every group used.
    """
    points = np.asarray(offsets, dtype=np.float64)
    first = int(np.argmin(((points - points.mean(axis=0)) ** 2).sum(axis=1)))
    centres, nearest = [points[first]], ((points - points[first]) ** 2).sum(axis=1)
    while len(centres) < min(k, len(points)) and nearest.max() > 0.0:
        far = int(np.argmax(nearest))
        centres.append(points[far])
        nearest = np.minimum(nearest, ((points - points[far]) ** 2).sum(axis=1))
    centres = np.array(centres)
    for _ in range(iterations):
        group = np.argmin(((points[:, None, :] - centres[None]) ** 2).sum(axis=2), axis=1)
        moved = np.array([points[group == g].mean(axis=0) for g in range(len(centres))])
        if np.array_equal(moved, centres):
            break
        centres = moved
    _, group = np.unique(group, return_inverse=True)  # a group left empty is dropped
    return group


class MergedWriter(FrameWriter):
    """Streams the frames of a batch of flames into a USD layer of one mesh per material (module docstring).

    Args:
        path: The layer to write (.usda, .usdc or .usd); its textures go into ``textures/`` beside it.
        topology: The cloth grid every flame shares.
        offsets: ``(n_flames, 3)`` world position of each flame's base at rest, metres.
        look: Textures, lights, heat, colliders and ground (:class:`~silkflame_warp.core.look.Look`); no
            sequencing.
        frame_dt: Seconds between frames, > 0: time code ``k`` is the ``k``-th frame written.
        names: Optional ``n_flames`` names of the flames (``customData["silkflame:flames"]``).
        moving: Whether every frame comes with the flames' base poses (``bases``).
        root: The prim everything goes under.
        scope: Make ``root`` a Scope (a layer over a shot) instead of the default prim, an Xform.

    Raises:
        ParamError: Sequencing, or an invalid argument.
        OutputError: Writing the textures failed.
    """

    def __init__(self, path: str | os.PathLike, topology: Topology, offsets: np.ndarray, look: Look, *,
                 frame_dt: float, names: list[str] | None = None, moving: bool = False, root: Sdf.Path = ROOT,
                 scope: bool = False) -> None:
        if look.sequencing:
            raise ParamError("merge: texture sequencing animates one material per flame, and a merged export has "
                             "one per texture; turn one of them off")
        self.path = Path(path)
        self._offsets = _check_offsets(offsets)
        n = len(self._offsets)
        textures = _check_textures(look.textures, n)
        self._names, self._topology = _check_names(names, n), topology
        self._frame_dt = check_real("frame_dt", frame_dt, 0.0, lower_open=True, unit="seconds")
        self._bases = Bases(self._offsets, moving, self._frame_dt)  # no ops: the poses' record, for the lights
        self._heat_base = None if look.heat_base is None else _check_heat_base(look.heat_base, n)
        self._looks = Looks(textures, look.textured, False, look.sequence_encoding, self._frame_dt,
                            reference_speed(topology.cloth))
        self._colliders = Colliders(look.colliders)
        intensity = check_real("light_intensity", look.light_intensity, 0.0)
        self._lights = _Lights(self._offsets, textures, intensity, topology) if look.lights else None
        self._meshes: list[dict] = []  # per mesh: its flames and its sampled attributes
        self._n_frames, self._previous = 0, None
        with output_errors(self.path, "writing the textures"):
            self._stage = self._create_stage(Sdf.Path(root), scope, look.ground)

    def _create_stage(self, root: Sdf.Path, scope: bool, ground: bool) -> Usd.Stage:
        stage = Usd.Stage.CreateNew(str(self.path))
        set_clock(stage.GetRootLayer(), 1.0 / self._frame_dt, 0.0, 0.0)
        if scope:
            UsdGeom.Scope.Define(stage, root)
        else:
            stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, root).GetPrim())
        looks = UsdGeom.Scope.Define(stage, root.AppendChild("Looks")).GetPath()
        folder = self.path.parent

        def asset(*parts: str) -> tuple[Path, str]:
            return folder.joinpath(*parts), "./" + "/".join(parts)

        materials = self._looks.define(stage, looks, self._names, self._topology.uvs, asset)
        by_material: dict[str, list[int]] = {}
        for flame, material in enumerate(materials):
            by_material.setdefault(str(material.GetPath()), []).append(flame)
        for path, flames in by_material.items():
            name = f"merged_{Sdf.Path(path).name}_{self._names[flames[0]]}"
            self._define_mesh(stage, root.AppendChild(name), np.array(flames),
                              UsdShade.Material(stage.GetPrimAtPath(path)))
        if self._lights is not None:
            self._lights.define(stage, root, self._names)
        self._colliders.define(stage, root.AppendChild("Colliders"))
        if ground:
            define_ground(stage, root.AppendChild("ground"), looks.AppendChild("ground"), self._topology,
                          self._offsets)
        return stage

    def _define_mesh(self, stage: Usd.Stage, path: Sdf.Path, flames: np.ndarray, material: UsdShade.Material) -> None:
        """The mesh of ``flames`` at ``path``: topology, st, per-face primvars, binding, origin."""
        topo, m = self._topology, len(flames)
        origin = self._offsets[flames].mean(axis=0)
        mesh = UsdGeom.Mesh.Define(stage, path)
        mesh.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Vec3d(*origin.tolist()))
        corners = topo.faces[None].astype(np.int64) + (np.arange(m) * topo.n_points)[:, None, None]
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * (m * len(topo.faces))))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(corners.ravel().astype(np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateDoubleSidedAttr(True)
        primvars = UsdGeom.PrimvarsAPI(mesh)
        uvs = np.tile(np.asarray(topo.uvs, dtype=np.float32), (m, 1))
        primvars.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(
            Vt.Vec2fArray.FromNumpy(uvs))
        per_face = np.repeat(np.arange(m, dtype=np.int32), len(topo.faces))
        for name, values in (("silkflame:texture", self._looks.textures[flames].astype(np.int32)[per_face]),
                             ("silkflame:flame", per_face)):
            primvars.CreatePrimvar(name, Sdf.ValueTypeNames.IntArray, UsdGeom.Tokens.uniform).Set(
                Vt.IntArray.FromNumpy(values))
        mesh.GetPrim().SetCustomDataByKey("silkflame:flames", Vt.StringArray([self._names[f] for f in flames]))
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
        attrs = {"points": mesh.CreatePointsAttr().GetPath(), "extent": mesh.CreateExtentAttr().GetPath(),
                 "velocities": mesh.CreateVelocitiesAttr().GetPath()}
        if self._heat_base is not None:
            for name, kind in (("displayColor", Sdf.ValueTypeNames.Color3fArray),
                               ("displayOpacity", Sdf.ValueTypeNames.FloatArray)):
                attrs[name] = primvars.CreatePrimvar(name, kind, UsdGeom.Tokens.vertex).GetAttr().GetPath()
        self._meshes.append({"flames": flames, "origin": origin, "attrs": attrs})

    # ------------------------------------------------------------------------------ per frame

    def write(self, positions: np.ndarray, velocities: np.ndarray | None = None, *,
              temperatures: np.ndarray | None = None, colliders=None, bases=None) -> None:
        """Append one frame at time code = the number of frames written before it; the arguments are those of
        :meth:`silkflame_warp.io.usd.UsdWriter.write` (``velocities`` in world space)."""
        if self._stage is None:
            raise RuntimeError("MergedWriter.write() after close() or abort()")
        shape = (len(self._offsets), self._topology.n_points, 3)
        local = check_frame("positions", positions, shape)
        poses = check_bases(bases, shape[0], self._bases.moving)
        world = self._world(local, poses)
        velocities = None if velocities is None else check_frame("velocities", velocities, shape)
        heat = heat_fractions(temperatures, self._heat_base, shape[:2])
        geometry = self._colliders.check_frame(colliders)
        layer, frame = self._stage.GetRootLayer(), self._n_frames
        with Sdf.ChangeBlock():
            for mesh in self._meshes:
                self._write_mesh(layer, frame, mesh, world, velocities, heat)
            self._colliders.write(layer, frame, geometry)
            if self._lights is not None:
                own = None if velocities is None else self._bases.local_velocities(velocities, local, poses)
                speed = mean_speed(local, self._previous, own, self._frame_dt)
                self._lights.write(layer, frame, local, world, speed, heat)
            self._bases.write(layer, frame, poses)  # no ops to sample: keeps the poses for the next velocities
        self._previous = local
        self._n_frames += 1

    def _world(self, local: np.ndarray, poses) -> np.ndarray:
        """``(n, n_points, 3)`` float64 world positions of local ``positions``."""
        if poses is None:
            return self._offsets[:, None, :] + local
        translation, rotation = poses
        return translation[:, None, :] + quat_rotate(rotation[:, None, :], local.astype(np.float64))

    @staticmethod
    def _write_mesh(layer: Sdf.Layer, frame: int, mesh: dict, world: np.ndarray, velocities, heat) -> None:
        flames, attrs = mesh["flames"], mesh["attrs"]
        points = (world[flames] - mesh["origin"]).reshape(-1, 3).astype(np.float32)
        layer.SetTimeSample(attrs["points"], frame, Vt.Vec3fArray.FromNumpy(points))
        layer.SetTimeSample(attrs["extent"], frame, Vt.Vec3fArray.FromNumpy(np.stack([points.min(0), points.max(0)])))
        if velocities is not None:
            layer.SetTimeSample(attrs["velocities"], frame,
                                Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(velocities[flames].reshape(-1, 3))))
        if heat is not None:
            u = heat[flames].reshape(-1)
            layer.SetTimeSample(attrs["displayColor"], frame, Vt.Vec3fArray.FromNumpy(heat_tint(u).astype(np.float32)))
            layer.SetTimeSample(attrs["displayOpacity"], frame,
                                Vt.FloatArray.FromNumpy(heat_opacity(u).astype(np.float32)))

    def close(self) -> Path:
        """Save the layer and return its path.

        Raises:
            OutputError: Saving failed (a full disk).
        """
        if self._stage is not None:
            with output_errors(self.path, "saving the stage"):
                self._stage.SetEndTimeCode(max(self._n_frames - 1, 0))
                if self._lights is not None:
                    self._lights.finish(self._stage.GetRootLayer())
                self._stage.Save()
            self._stage = None
        return self.path

    def abort(self) -> None:
        """Drop the stage (the folder it was written in is its caller's to remove)."""
        self._stage = None


class _Lights:
    """The representative lights of a merged export (module docstring)."""

    def __init__(self, offsets: np.ndarray, textures: np.ndarray, intensity: float, topology: Topology) -> None:
        self._group = light_groups(offsets)
        self._n = int(self._group.max()) + 1
        self._colour, self._intensity = texture_colours(textures), intensity
        self._radius, self._reference_speed = light_radius(topology.cloth), reference_speed(topology.cloth)
        fewest = int(np.bincount(self._group).min())  # the smallest group's summed intensity sets the tolerance
        self._keys = LinearKeys(self._n, 7, [LIGHT_TOLERANCE["light_translate"]] * 3
                                + [LIGHT_TOLERANCE["intensity"] * intensity * fewest or 1.0]
                                + [LIGHT_TOLERANCE["color"]] * 3)
        self._attrs: list[tuple[Sdf.Path, Sdf.Path, Sdf.Path]] = []

    def define(self, stage: Usd.Stage, root: Sdf.Path, names: list[str]) -> None:
        for g in range(self._n):
            first = names[int(np.flatnonzero(self._group == g)[0])]
            light = UsdLux.SphereLight.Define(stage, root.AppendChild(f"light_{first}"))
            light.CreateRadiusAttr(self._radius)
            translate = light.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
            self._attrs.append((translate.GetAttr().GetPath(), light.CreateIntensityAttr().GetPath(),
                                light.CreateColorAttr().GetPath()))

    def write(self, layer: Sdf.Layer, frame: int, local: np.ndarray, world: np.ndarray, speed: np.ndarray,
              heat: np.ndarray | None) -> None:
        fraction = None if heat is None else heat.mean(axis=1)
        _, intensity, colour = flame_lights(local, speed, self._colour, self._intensity, self._reference_speed,
                                            fraction)
        centroid = world.mean(axis=1)
        weight = np.maximum(intensity, 1e-12)
        total = np.bincount(self._group, weights=weight, minlength=self._n)
        values = [np.stack([np.bincount(self._group, weights=weight * c[:, j], minlength=self._n) / total
                            for j in range(3)], axis=1) for c in (centroid, colour)]
        summed = np.bincount(self._group, weights=intensity, minlength=self._n)
        self._set(layer, self._keys.push(frame, np.concatenate([values[0], summed[:, None], values[1]], axis=1)))

    def finish(self, layer: Sdf.Layer) -> None:
        with Sdf.ChangeBlock():
            self._set(layer, self._keys.finish())

    def _set(self, layer: Sdf.Layer, due) -> None:
        if due is None:
            return
        frame, which, values = due
        for g, (x, y, z, intensity, r, gr, b) in zip(np.flatnonzero(which).tolist(), values.tolist()):
            translate, power, colour = self._attrs[g]
            layer.SetTimeSample(translate, frame, Gf.Vec3d(x, y, z))
            layer.SetTimeSample(power, frame, intensity)
            layer.SetTimeSample(colour, frame, Gf.Vec3f(r, gr, b))
