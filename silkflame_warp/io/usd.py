"""Writing simulated flames to a USD file, one time sample per frame.

The stage is Y up with one unit per metre (``upAxis = "Y"``, ``metersPerUnit = 1``); time codes
are frame indices, ``timeCodesPerSecond = framesPerSecond = 1 / frame_dt``, from 0 to the last
frame written.

Stage layout (every prim's name is unique in the file and says what it belongs to, so a DCC that
flattens the hierarchy into one list of objects keeps them apart and in order)::

    /Flames                      Xform, the default prim
        flame_0000               Mesh, translate op (double) = the flame's world offset (then, for
                                 moving flames, an orient op; both sampled); points in the flame's
                                 local frame
        flame_0000_light         SphereLight: the flame's translate (and orient), then
                                 translate:centroid (float), the flame's centroid (unless lights are off)
        ...
        ground                   Mesh, the ground plane at Y = 0 (only with Look.ground)
        Colliders                Scope, only when there are colliders
            collider_00          Sphere or Capsule, world space, time-sampled, purpose "guide"
        Looks                    Scope holding the materials
            flame_texture_3      Material for flame texture 3 (one per texture used), or
            cloth                the single cloth material when texturing is off, or
            flame_0000           with sequencing, one material per flame, named like the flame
                Surface          UsdPreviewSurface
                Texture          UsdUVTexture
                StReader         UsdPrimvarReader_float2 reading "st"
                StTransform      UsdTransform2d between StReader and Texture (sequence_encoding
                                 "transform" only)
            ground               the ground's plain material (Look.ground only)

Each mesh has its topology and ``primvars:st`` (vertex texCoord2f) written once, and ``points``
and ``extent`` (plus ``velocities`` when the simulator gives them) sampled every frame, all in
float32 local coordinates; the flame's offset is the mesh's own translate op, in double
precision. It is double sided with ``subdivisionScheme = "none"``. No normals are written: the
cloth deforms every frame, so normals would be as large as the points themselves, and renderers
derive them from the points of an unsubdivided mesh anyway. ``primvars:silkflame:texture``
(constant int) records the flame's texture index. Meshes are bound to their material with
``UsdShade.MaterialBindingAPI``.

Moving flames (a writer made with ``moving``: the flames' bases move, turn or are keyed, or stand
turned): the mesh's translate op (double) is followed by an orient op (``quatf``), and both are
sampled every frame from the base poses each frame is written with (``bases``: the base's world
position, and its rotation about that point), with no default value (one in the main layer would
hide the value clips' samples). The points stay in the flame's own frame, base at the origin and
turned with it, so ``ComputeLocalToWorldTransform`` of the mesh applied to them gives the world
positions, and the light, with the same two ops ahead of its centroid op, follows. Velocities are
in that frame too, relative to the base's own motion over the last frame
(:meth:`~silkflame_warp.io.usd_bases.Bases.local_velocities`), so motion blur does not count the
carry twice, and the speed that sequencing and the lights use is the flame's own. Still, upright
flames have the translate op alone, its offset the one unsampled value.

Flame lights (:attr:`Look.lights`, the default): each flame ``NAME`` has a ``UsdLux.SphereLight``
beside it, ``NAME_light``, whose ``translate:centroid`` op (float, after the double translate of
the flame's offset) follows the centroid of the flame's points, with ``inputs:intensity`` and
``inputs:color`` following the rule of :mod:`silkflame_warp.core.look`, and a constant
``inputs:radius`` (a quarter of the cloth's width). The speed it uses is the mean point speed from
the given velocities, else from the displacement since the previous frame (0 on the first). The
three change smoothly, so they are not sampled every frame: only the keys that USD's linear
interpolation needs are written (:class:`~silkflame_warp.io.usd_keys.LinearKeys`), so that at every
frame the interpolated value is within :data:`~silkflame_warp.io.usd_lights.LIGHT_TOLERANCE` of the
simulated one: 1 mm for the position, 0.1 % of ``light_intensity`` for the intensity, 0.001 for each colour channel. A
light's three attributes share their key frames (one reduction over the seven values, which
costs a third of three). The first and last frame (of each value clip) are always keys, and no
two keys are more than 32 frames apart.

Heat (:attr:`Look.heat_base` given): every mesh also has ``primvars:displayColor`` (vertex color3f, the
heat tint) and ``primvars:displayOpacity`` (vertex float, the heat opacity factor) sampled every
frame from the temperatures passed to :meth:`UsdWriter.write`. The materials keep reading the
texture (UsdPreviewSurface cannot multiply it by a primvar); viewers and engines that show
display colour, and any material that reads these primvars, show the heat (the Blender import
of :mod:`silkflame_warp.io.blender` wires them into the materials).

Colliders (:attr:`Look.colliders` given): ``/Flames/Colliders/collider_NN`` is a ``UsdGeom.Sphere`` (its
double translate op at the centre) or a ``UsdGeom.Capsule`` (axis Y; translate op at the
segment's midpoint, a float quaternion orient op turning +Y onto a -> b, and its height), all
with radius and extent, sampled every frame in world space. They have ``purpose = "guide"``:
they shape the simulation and are not part of the picture, so renderers skip them and viewers
show them only on request (usdview: Display > Display Purposes > Guide; Blender's importer: the
"Guide" purpose option).

Ground (:attr:`Look.ground`): ``/Flames/ground`` is one upward-facing quad at Y = 0 reaching two
cloth rest heights beyond the outermost flames, bound to ``Looks/ground``, a plain rough
UsdPreviewSurface of the preview renderer's ground colour, so the flame lights have something to
light.

Every material is the same small network: the texture's ``rgb`` drives both ``diffuseColor`` and
``emissiveColor``, its ``a`` drives ``opacity`` (``opacityThreshold = 0``, a smooth blend), wrap
is clamp and the colour is read as sRGB. Textures are copied beside the file and referenced by
relative paths: ``<assets>/textures/`` (``<assets>`` below) for .usda/.usdc/.usd, ``textures/``
inside the package for .usdz (whose layer is a .usdc).

Texture sequencing (Balci & Foroosh 2006: a sequence of flame textures with variable transparency)
is written so that any USD viewer plays it with no custom code. The eight flame textures are tiled
into one atlas image, ``atlas.png`` (:data:`~silkflame_warp.io.usd_looks.ATLAS_COLUMNS` across).
Flame ``i`` at frame ``f`` shows texture ``(textures[i] + floor(f * frame_dt * SEQUENCE_RATE)) % 8``,
so flames cycle through the textures at :data:`~silkflame_warp.io.usd_looks.SEQUENCE_RATE`
textures per second, each starting at its own. With :attr:`Look.sequence_encoding` ``"st"`` (the
default) the mesh's ``primvars:st`` is sampled every frame with the cloth's UVs mapped into that
frame's atlas cell (its default value, for readers that take no time, is the first frame's cell);
every DCC reads this, Blender included, and a .usdc stores each of the eight distinct arrays once
however many frames use it. With ``"transform"`` the UVs stay constant and a UsdTransform2d in the
flame's material, with a time-sampled ``translation``, picks the cell: smaller as .usda text, but
Blender reads only a transform's default value and so shows one fixed cell. Either way the cell's
mapping lands st in [0, 1] on the centres of the cell's edge texels, so bilinear filtering never
reads a neighbouring cell, and a change of cell is at most one frame of linear interpolation (only
visible with sub-frame motion blur).

Each sequenced flame gets its own material, whose UsdUVTexture's ``scale`` input is
``(1, 1, 1, opacity)`` with ``opacity = 1 / (1 + s / s_ref)``, where ``s`` is the mean point
speed of the flame that frame (from the given velocities, else from the displacement since the
previous frame, 0 on the first frame) and ``s_ref`` is the cloth's rest height per second: a
calm flame is drawn fully, one whose points move on average by its own height per second at half
opacity, so fast, turbulent motion looks thinner and more wispy. The same opacity is sampled as
the mesh's ``primvars:silkflame:opacity`` (constant float[] of one value), for DCCs that do not read a
time-sampled shader input (Blender: its importer ignores it, and the Blender import of
:mod:`silkflame_warp.io.blender` multiplies the alpha by this primvar instead).

With ``clip_frames`` set, every time-sampled attribute goes into value clips instead of the main
layer: ``<assets>/clips/clip_0000.usdc`` holds frames 0 .. clip_frames - 1 and so on, each saved
and released from memory as soon as it is full, so memory does not grow with the length of the
shot. The main layer keeps the topology, materials and the clip metadata (clip set
``"silkflame"`` on ``/Flames``: assetPaths, primPath, active, times, and a manifest,
``<assets>/clips/manifest.usda``, which declares the attributes the clips hold samples of). Clip
times equal stage times. A default value of a clip-sampled attribute (a sequenced flame's ``st``)
goes into a sublayer, ``<assets>/clips/defaults.usdc``: in the layer holding the clip metadata it
would hide the clips' samples. :class:`~silkflame_warp.io.usd_jobs.ParallelUsdWriter` writes the same
stage with several processes, each with value clips of its own.

``<assets>`` is the package root inside a .usdz. Beside a .usda/.usdc/.usd file it is a folder
unique to each export, ``<file name>.assets/<export id>/`` (``<file name>`` shortened with a hash
where the file-name limit needs it), whose id the main layer also records in its
``customLayerData`` (:data:`EXPORT_KEY`). No export ever writes into an earlier export's folder.

Files appear only when :meth:`UsdWriter.close` succeeds, and the rename of the main file onto the
destination is the one commit point (:mod:`silkflame_warp.io.publish`): everything is written into a
hidden staging folder beside the destination, the export's asset folder is moved in under a new
name, the main file is renamed into place, and then asset folders no file refers to any more, and
staging folders of killed exports, are removed. A failure to write (a full disk) raises
:class:`~silkflame_warp.io.publish.OutputError` and leaves any previous file as it was.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

try:
    from pxr import Sdf, Usd, UsdGeom, UsdShade, UsdUtils, Vt
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("writing USD needs the USD Python bindings: pip install usd-core") from exc

from ..core.look import Look
from ..core.params import ParamError, check_real
from ..core.topology import Topology
from .publish import (
    USD_SUFFIXES,
    FrameWriter,
    OutputError,
    StagingDir,
    check_output_path,
    output_errors,
    short_name,
)
from .usd_clips import CLIP_SET, Clips, keep_defaults
from .usd_frames import Assets, Parts, Samples
from .usd_ground import define_ground

__all__ = ["UsdWriter", "flame_names", "publish_stage"]


ROOT = Sdf.Path("/Flames")
LOOKS = "Looks"
COLLIDERS = "Colliders"
GROUND = "ground"
LIGHT_SUFFIX = "_light"
"""A flame's light is its sibling named like the flame plus this suffix."""
EXPORT_KEY = "silkflame:export"
"""Layer metadata (customLayerData) of a .usda/.usdc/.usd file: the id of its asset folder."""
LEGACY_ASSET_FOLDERS = ("textures", "clips")
"""The asset folders of the layout before ``<export id>/``, which every export of a file shared:
``<file name>.assets/textures`` and ``.../clips``. A file of that layout records no export id, so
while it is the destination's file they are kept; the first export that replaces it sweeps them."""


class UsdWriter(FrameWriter):
    """Streams the frames of a batch of flames into a USD file.

    Use as a context manager: leaving the block normally closes (saves) the file, an exception
    aborts it, leaving any previous file at ``path`` untouched. The writer builds the stage and the
    flames' meshes; its parts each do one job: the materials and the sequencing atlas
    (:class:`~silkflame_warp.io.usd_looks.Looks`), the lights and their key reduction
    (:class:`~silkflame_warp.io.usd_lights.Lights`), the colliders
    (:class:`~silkflame_warp.io.usd_colliders.Colliders`) and the value clips
    (:class:`~silkflame_warp.io.usd_clips.Clips`).

    Args:
        path: Destination, ending in one of :data:`~silkflame_warp.io.publish.USD_SUFFIXES` (.usda,
            .usdc, .usd: binary, .usdz).
        topology: The cloth grid every flame shares.
        offsets: ``(n_flames, 3)`` world position of each flame's local origin, metres.
        look: Textures, lights, heat and colliders (:class:`Look`, e.g. ``Look.from_scene(scene)``).
        frame_dt: Seconds between frames, > 0.
        names: Optional ``n_flames`` distinct USD identifiers for the flame prims, instead of
            ``flame_0000``, ``flame_0001``, ... (``"Looks"`` is reserved).
        clip_frames: Frames per value clip; ``None`` keeps every sample in the main layer.
        clip_set: Name of the value-clip set (with ``clip_frames``). Layers that one stage
            composes (the shards of a farmed export) need distinct names.
        moving: Whether the flames' bases move or turn (a directed or oriented scene): their
            translate and orient ops are then sampled from the poses every frame is written with
            (:meth:`write`'s ``bases``); else each flame's offset is its translate op's one value.

    Raises:
        ParamError: A bad suffix, an unwritable destination or an invalid argument.
        OutputError: Copying the textures failed (a full disk); nothing is left behind.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        topology: Topology,
        offsets: np.ndarray,
        look: Look,
        *,
        frame_dt: float,
        names: list[str] | None = None,
        clip_frames: int | None = None,
        clip_set: str = CLIP_SET,
        moving: bool = False,
    ) -> None:
        if not isinstance(look, Look):
            raise ParamError(f"look must be a silkflame_warp.Look, not {type(look).__name__}")
        self.path = check_output_path(path, USD_SUFFIXES, writable=False)  # the staging folder tells the rest
        self._offsets = _check_offsets(offsets)
        self._names = _check_names(names, len(self._offsets))
        self._frame_dt = check_real("frame_dt", frame_dt, 0.0, lower_open=True, unit="seconds")
        self._clips = Clips(clip_frames, clip_set, self._frame_dt)
        self._topology, self._look = topology, look
        self._parts = Parts.build(look, topology, self._offsets, self._frame_dt, moving)
        self._looks, self._lights, self._bases = self._parts.looks, self._parts.lights, self._parts.bases
        self._colliders, self._heat_base = self._parts.colliders, self._parts.heat_base
        self._ground = bool(look.ground)
        self._n_frames = 0
        self._saved = False
        self._animated: list[dict[str, Sdf.Path]] = []  # per flame: its time-sampled attributes by name
        self._open()
        try:
            self._begin()
        except BaseException:
            self.abort()
            raise

    def _open(self) -> None:
        """Make the staging folder and build the stage in it (the textures copied, nothing sampled)."""
        usdz = self.path.suffix.lower() == ".usdz"
        assets = None if usdz else short_name(self.path.name, len(".assets"), self.path.parent) + ".assets"
        try:
            self._staging = StagingDir(self.path, assets, referenced=_export_ids, legacy=LEGACY_ASSET_FOLDERS)
        except OSError as exc:
            raise ParamError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        try:
            self._layer_name = f"{self.path.stem}.usdc" if usdz else self.path.name
            self._asset = Assets(self._staging.path, "" if usdz else f"{assets}/{self._staging.export_id}")
            with output_errors(self.path, "writing the textures"):
                self._stage = self._create_stage()
        except BaseException:
            self._staging.discard()
            raise

    def _declare(self, animated: list[dict[str, Sdf.Path]], colliders: list[dict[str, Sdf.Path]],
                 bases: list[Sdf.Path]) -> list[tuple[Sdf.Path, Sdf.ValueTypeName]]:
        """The time-sampled attributes of flames' ``animated``, ``colliders`` and ``bases`` ops, each with its
        value type: what value clips declare. A flame's attribute has the type of the first flame's of its
        name (the flames after the first may not be copied yet: :meth:`_copy_flames`)."""
        root = self._stage.GetRootLayer()

        def kind(path: Sdf.Path) -> Sdf.ValueTypeName:
            return root.GetAttributeAtPath(path).typeName

        kinds = {name: kind(path) for name, path in self._animated[0].items()}
        op_kinds = {path.name: kind(path) for pair in self._bases.ops[0] for path in pair}  # translate, orient
        return [(attr, kinds[name]) for attrs in animated for name, attr in attrs.items()] + \
            [(attr, kind(attr)) for attrs in colliders for attr in attrs.values()] + \
            [(attr, op_kinds[attr.name]) for attr in bases]

    def _begin(self) -> None:
        """Get ready for the first frame: here, one :class:`Samples` for every flame."""
        declared = self._declare(self._animated, self._colliders.attrs, self._bases.paths)
        self._samples = Samples(self.path, self._topology.n_points, self._parts, frame_dt=self._frame_dt,
                                clips=self._clips, animated=self._animated, declared=declared,
                                assets=self._asset, main=self._stage.GetRootLayer())

    # ----------------------------------------------------------------------------- public API

    def write(self, positions: np.ndarray, velocities: np.ndarray | None = None, *,
              temperatures: np.ndarray | None = None, colliders=None, bases=None) -> None:
        """Append one frame at time code = the number of frames written before it.

        Args:
            positions: ``(n_flames, n_points, 3)`` local-frame point positions, metres.
            velocities: Optional array of the same shape, world m/s; written as the meshes'
                ``velocities`` (motion blur) and used by texture sequencing and the lights; for moving
                flames, taken relative to the base's motion and turned into the flame's frame
                (:meth:`~silkflame_warp.io.usd_bases.Bases.local_velocities`), as the points are.
            temperatures: ``(n_flames, n_points)`` point temperatures, kelvins above ambient;
                required when the writer was made with ``heat_base``.
            colliders: ``(a, b, radius)`` world geometry of the colliders, as
                :meth:`silkflame_warp.Simulator.collider_geometry` gives; required when the
                writer was made with ``colliders``.
            bases: ``(translation, rotation)`` of every flame's base, ``(n_flames, 3)`` world metres
                and ``(n_flames, 4)`` unit quaternions ``(x, y, z, w)``, as
                :meth:`silkflame_warp.Simulator.base_poses` gives: a point ``p`` of ``positions`` is
                at ``translation + rotate(rotation, p)``. Required when the writer was made with
                ``moving``, refused otherwise.

        Raises:
            ParamError: An array of the wrong shape, or a missing one.
            OutputError: Saving a full value clip failed (a full disk).
            RuntimeError: The writer is already closed.
        """
        if self._stage is None:
            raise RuntimeError("UsdWriter.write() after close() or abort()")
        self._samples.write(positions, velocities, temperatures=temperatures, colliders=colliders, bases=bases)
        self._n_frames += 1

    def close(self) -> Path:
        """Save the file atomically and return its path. Calling it again just returns the path.

        Raises:
            OutputError: Saving, packaging or publishing failed (a full disk); the writer is
                aborted and any previous file is left as it was.
            RuntimeError: The writer was aborted.
        """
        if self._stage is None:
            if not self._saved:
                raise RuntimeError("UsdWriter.close() after abort()")
            return self.path
        try:
            with output_errors(self.path, "saving the stage"):
                self._stage.SetEndTimeCode(max(self._n_frames - 1, 0))
                self._finish_samples()
                self._stage.Save()
            self._stage = None
            publish_stage(self._staging, self.path, self._layer_name)
        except BaseException:
            self.abort()
            raise
        self._saved = True
        return self.path

    def abort(self) -> None:
        """Discard everything written; any previous file at ``path`` stays as it was."""
        self._stage = None
        self._clips.layer = None
        self._staging.discard()

    def _finish_samples(self) -> None:
        """Write the last samples and tie the clips, if any, to the stage (see :func:`keep_defaults`)."""
        self._samples.finish()
        if self._clips.frames:
            with Sdf.ChangeBlock():  # the stage recomposes once, not for every edit
                self._clips.compose(self._stage.GetPrimAtPath(ROOT), self._n_frames, self._asset)
                keep_defaults(self._stage.GetRootLayer(), self._samples.manifest, self._asset, self._frame_dt)

    # ------------------------------------------------------------------------- stage building

    def _create_stage(self) -> Usd.Stage:
        stage = Usd.Stage.CreateNew(str(self._staging.path / self._layer_name))
        fps = 1.0 / self._frame_dt
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        stage.SetTimeCodesPerSecond(fps)
        stage.SetFramesPerSecond(fps)
        stage.SetStartTimeCode(0)
        stage.SetEndTimeCode(0)
        if self._asset.prefix:
            stage.GetRootLayer().customLayerData = {EXPORT_KEY: self._staging.export_id}
        root = UsdGeom.Xform.Define(stage, ROOT)
        stage.SetDefaultPrim(root.GetPrim())
        looks = UsdGeom.Scope.Define(stage, ROOT.AppendChild(LOOKS)).GetPath()
        materials = self._looks.define(stage, looks, self._names, self._topology.uvs, self._asset)
        self._define_flame(stage, 0, self._names[0], int(self._looks.textures[0]), materials[0])
        self._materials = [material.GetPath() for material in materials]
        self._name_flames()
        self._copy_flames(stage.GetRootLayer(), range(1, len(self._names)))
        self._colliders.define(stage, ROOT.AppendChild(COLLIDERS))
        if self._ground:
            self._define_ground(stage, looks.AppendChild(GROUND))
        return stage

    def _define_ground(self, stage: Usd.Stage, material: Sdf.Path) -> None:
        """The ground plane at Y = 0 (:func:`~silkflame_warp.io.usd_ground.define_ground`)."""
        define_ground(stage, ROOT.AppendChild(GROUND), material, self._topology, self._offsets)

    def _define_flame(
        self, stage: Usd.Stage, flame: int, name: str, texture: int, material: UsdShade.Material
    ) -> None:
        """Flame ``flame``'s mesh (and its light), and its time-sampled attributes in :attr:`_animated`."""
        topo = self._topology
        mesh = UsdGeom.Mesh.Define(stage, ROOT.AppendChild(name))
        self._bases.define(mesh, flame)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4] * len(topo.faces)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(topo.faces.ravel().astype(np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        mesh.CreateDoubleSidedAttr(True)
        primvars = UsdGeom.PrimvarsAPI(mesh)
        st = primvars.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex)
        st.Set(self._looks.st(topo.uvs, texture))  # with cells sampled every frame, the first cell
        index = primvars.CreatePrimvar("silkflame:texture", Sdf.ValueTypeNames.Int, UsdGeom.Tokens.constant)
        index.Set(texture)
        UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)

        animated = {
            "points": mesh.CreatePointsAttr().GetPath(),
            "extent": mesh.CreateExtentAttr().GetPath(),
            "velocities": mesh.CreateVelocitiesAttr().GetPath(),
        }
        if self._heat_base is not None:
            animated["displayColor"] = primvars.CreatePrimvar(
                "displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.vertex).GetAttr().GetPath()
            animated["displayOpacity"] = primvars.CreatePrimvar(
                "displayOpacity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).GetAttr().GetPath()
        if self._lights:  # beside the mesh
            animated.update(self._lights.define(stage, ROOT.AppendChild(f"{name}{LIGHT_SUFFIX}"),
                                                lambda light: self._bases.define(light, flame)))
        animated.update(self._looks.animate(primvars, st, material))
        self._animated.append(animated)

    def _moved(self, flame: int):
        """The function that maps a path of the first flame's (its mesh, its light, its material) to flame
        ``flame``'s."""
        (first, first_light), (mesh, light) = self._paths(0), self._paths(flame)
        first_material, material = self._materials[0], self._materials[flame]

        def moved(path: Sdf.Path) -> Sdf.Path:
            path = path.ReplacePrefix(first, mesh).ReplacePrefix(first_light, light)
            return path.ReplacePrefix(first_material, material)

        return moved

    def _paths(self, flame: int) -> tuple[Sdf.Path, Sdf.Path]:
        """Flame ``flame``'s mesh and light paths (the light's whether it has one or not)."""
        return ROOT.AppendChild(self._names[flame]), ROOT.AppendChild(f"{self._names[flame]}{LIGHT_SUFFIX}")

    def _flame_prims(self, flame: int) -> list[Sdf.Path]:
        """Flame ``flame``'s prims: its mesh, and its light if it has one."""
        mesh, light = self._paths(flame)
        return [mesh, light] if self._lights else [mesh]

    def _name_flames(self) -> None:
        """The time-sampled attributes (:attr:`_animated`) and sampled base ops of every flame after the first:
        the first flame's, moved to it (:meth:`_moved`). Nothing is written."""
        for flame in range(1, len(self._names)):
            moved = self._moved(flame)
            self._bases.name(flame, moved)
            self._animated.append({name: moved(path) for name, path in self._animated[0].items()})

    def _copy_flames(self, layer: Sdf.Layer, flames) -> None:
        """Flames ``flames`` (after the first): each a copy of the first's specs (its mesh and light), then what
        is its own, its offset (or its sampled base ops), its texture and its ``st``, and its material, all in
        one change block. The Usd API defining each flame in turn would recompose the stage after every prim
        and every attribute, at a cost that grows with the prims already there; a copy is one edit of the
        layer, and the stage recomposes once, at the end: the same layer, in time linear in the flames
        (bench/NOTES.md)."""
        first = self._flame_prims(0)
        with Sdf.ChangeBlock():
            for flame in flames:
                prims = self._flame_prims(flame)
                for source, prim in zip(first, prims):
                    Sdf.CopySpec(layer, source, layer, prim)
                self._bases.copy(layer, flame, prims)
                texture = int(self._looks.textures[flame])
                mesh = prims[0]
                layer.GetAttributeAtPath(mesh.AppendProperty("primvars:st")).default = \
                    self._looks.st(self._topology.uvs, texture)
                layer.GetAttributeAtPath(mesh.AppendProperty("primvars:silkflame:texture")).default = texture
                layer.GetRelationshipAtPath(mesh.AppendProperty("material:binding")).targetPathList.explicitItems = \
                    [self._materials[flame]]


def _export_ids(path: Path) -> set[str] | None:
    """The asset folders the file at ``path`` refers to: an empty set without a file, None if unknown."""
    if not path.exists():
        return set()
    try:
        value = Sdf.Layer.OpenAsAnonymous(str(path), True).customLayerData.get(EXPORT_KEY)
    except Exception:  # noqa: BLE001 - any unreadable or foreign file: keep every folder
        return None
    return {value} if isinstance(value, str) else None


def publish_stage(staging: StagingDir, path: Path, layer: str) -> None:
    """Publish a stage saved as ``layer`` in ``staging`` at ``path``: packaged first into a .usdz where ``path`` is
    one, then moved into place, the one commit point (:meth:`~silkflame_warp.io.publish.StagingDir.commit`).

    Raises:
        OutputError: Packaging or moving failed; nothing is published.
    """
    if path.suffix.lower() == ".usdz":
        with output_errors(path, "packaging the .usdz"):
            packaged = UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(str(staging.path / layer)),
                                                     str(staging.path / path.name))
        if not packaged:
            raise OutputError(f"cannot write {path}: packaging the .usdz failed")
    with output_errors(path, "moving it into place"):
        staging.commit(path.name)


def flame_names(start: int, stop: int) -> list[str]:
    """Default prim names of flames ``start .. stop - 1``: ``flame_0000``, ``flame_0001``, ..."""
    return [f"flame_{i:04d}" for i in range(start, stop)]


# ------------------------------------------------------------------------------- validation


def _check_offsets(offsets: np.ndarray) -> np.ndarray:
    arr = np.asarray(offsets, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0 or not np.isfinite(arr).all():
        raise ParamError(f"offsets has shape {arr.shape}: must be finite, shape (n_flames >= 1, 3)")
    return arr


def _check_names(names: list[str] | None, n: int) -> list[str]:
    if names is None:
        return flame_names(0, n)
    names = list(names)
    reserved = (LOOKS, COLLIDERS, GROUND)
    bad = [x for x in names if not isinstance(x, str) or not Sdf.Path.IsValidIdentifier(x) or x in reserved]
    name_set = set(names)
    clash = [x for x in names if not bad and f"{x}{LIGHT_SUFFIX}" in name_set]
    if len(names) != n or bad or clash or len(name_set) != n:
        got = f", got {bad[0]!r}" if bad else f", got {clash[0]!r} and {clash[0] + LIGHT_SUFFIX!r}" if clash else ""
        raise ParamError(
            f"names: must be {n} distinct USD identifiers (letters, digits, _; not starting with a digit; "
            f"not {', '.join(map(repr, reserved))}; none another's name + {LIGHT_SUFFIX!r}){got}"
        )
    return names
