"""Scenes: a batch of flames with their layout, cloth, parameters and time stepping.

A scene is built in Python (:meth:`Scene.grid`, or the constructor with explicit offsets) or read
from a TOML scene file (:meth:`Scene.load`). Scene file format::

    name = "torch"               # optional, defaults to the file name
    description = "..."          # optional
    frames = 600                 # frames `silkflame run` simulates by default, >= 1
    frame_dt = 0.01              # seconds per frame, > 0
    substeps = 1                 # integration steps per frame, >= 1
    seed = 0                     # seeds random per-flame values, >= 0
    heat = false                 # true: the heat model (temperatures, heat-driven buoyancy)

    [cloth]                      # silkflame_warp.Cloth fields
    width = 10
    height = 10

    [layout]                     # either flames (+ separation) on a square grid, or offsets
    flames = 144
    separation = 12.0            # metres between neighbouring flames
    # offsets = [[0, 0, 0], [12, 0, 0]]
    orient = [0.0, 0.0, 0.0]     # rest orientation, Euler XYZ degrees: one for all, one per flame,
                                 # or { min = [...], max = [...] } random per flame, from the seed

    [motion]                     # every flame's base, on top of its offset and orient (silkflame_warp.Motion)
    path = [[0.0, 0, 0, 0], [1.5, 8, 2, 0], [3.0, 0, 0, 0]]   # t (s), dx, dy, dz (m)
    rotate = [[0.0, 0, 0, 0], [3.0, 0, 180, 0]]                  # t (s), rx, ry, rz (degrees, XYZ)
    interp = "smooth"            # linear | smooth (C1 through the keys)

    [emit]                       # or: the flames placed from a USD layout stage (instead of [layout], [motion];
    stage = "shot.usda"          #   see silkflame_warp.core.emit and silkflame_warp.load_scene)
    prims = ["/World/Torches/*"]
    follow = true

    [params]                     # silkflame_warp.FlameParams fields; each value is one of:
    stiffness = 100.0            #   a scalar (a 3-list for wind and air) for every flame,
    mass = [9.0, 10.0, 11.0]     #   a list with one value per flame,
    phase = { min = 0.0, max = 6.0 }   # uniform random per flame, from the seed,
    wind = { keys = [[0, 0, 0, 0], [2, 0, 0, -10]], interp = "smooth" }  # or keyed over time

    [look]                       # how flames are drawn and exported
    textures = [0, 3, 5]         # flame texture per flame (0..7), one for all, or omitted: random
    textured = true              # false: the plain cloth texture instead of flames
    sequencing = false           # true: textures cycle over time, opacity follows the motion
    lights = true                # false: export no flame lights (and light nothing in previews)
    light_intensity = 10.0       # intensity of each flame's light, >= 0
    ground = false               # true: a ground plane at Y = 0, lit by the flames (previews, USD)
    merge = false                # true: USD holds one mesh per material and a few lights (crowds)

    [[colliders]]                # any number of spheres and capsules, world space
    type = "sphere"              # or "capsule", with a = [x, y, z] and b = [x, y, z]
    center = [0.0, 5.0, 1.0]
    radius = 1.5
    path = [[1.0, -12.0, 0.0, 0.0], [5.0, 12.0, 0.0, 0.0]]   # optional [t, dx, dy, dz] keys

Unknown keys are errors. Scene files shipped with the package are found by name
(``Scene.load("torch")``); :func:`builtin_scenes` lists them. A file with ``[emit]`` reads a USD stage,
which the io layer does: load it with :func:`silkflame_warp.load_scene`, which reads every scene file
(:meth:`Scene.load` reads those without ``[emit]``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import InitVar, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .emit import Emit, Placement, Shot
from .memory import check_host_memory
from .params import (
    VECTOR_FIELDS,
    Cloth,
    Collider,
    Curve,
    FlameParams,
    Motion,
    ParamError,
    _numbers,
    broadcast_params,
    check_int,
    check_real,
)
from .stability import check_stability
from .topology import Topology

__all__ = ["Scene", "builtin_scenes", "read_scene_file", "scene_key"]


@dataclass
class Scene:
    """A batch of flames ready to simulate.

    Attributes:
        offsets: ``(n_flames, 3)`` world position of each flame's base centre, metres. Flames
            stand in their local XY plane, facing +Z, Y up.
        orient: ``(n_flames, 3)`` rest orientation of each flame's base, Euler XYZ degrees (about X,
            then Y, then Z, as USD's ``rotateXYZ``): one triple for all, one per flame, or None for
            upright. Buoyancy stays along world +Y, so a tilted flame still rises.
        motion: How the flames' bases move (:class:`~silkflame_warp.Motion`), on top of their offsets
            and orientations: one for every flame, a list of one per flame (None for a still one), or
            None: still.
        params: Per-flame dynamics.
        cloth: The cloth grid every flame shares.
        frame_dt: Seconds per frame, > 0. Default 0.01, the original program's 10 ms timer.
        substeps: Integration steps per frame, 1 .. 2**31 - 1; each step is ``frame_dt / substeps``.
        frames: Frames a run of this scene simulates by default, >= 1.
        seed: Seed for random per-flame values, >= 0.
        name: Short name, used for output files.
        description: One line about the scene.
        textures: Flame texture of each flame, 0..7: one int for all, one per flame, or None to
            draw them at random from ``seed`` (reproducibly). Stored as an ``(n_flames,)`` array.
        textured: Draw flame textures; False draws the plain cloth texture instead.
        sequencing: Cycle each flame through the textures over time, with opacity that follows
            the cloth's motion (see :mod:`silkflame_warp.io.usd`).
        heat: Simulate each point's temperature (see :mod:`silkflame_warp.kernels.heat`): it
            adds to buoyancy and tints the flames. False is exactly the plain model.
        colliders: Spheres and capsules the cloth stays out of (:class:`~silkflame_warp.Collider`).
        lights: Give each flame a light: a UsdLux.SphereLight in USD, and the light that shines
            on the preview's ground (see :mod:`silkflame_warp.core.look`).
        light_intensity: Intensity of each flame's light at its brightest, >= 0.
        ground: Previews draw an opaque ground plane at Y = 0, lit by the flames' lights, and USD
            exports it with a plain material.
        merge: USD exports hold one mesh per material with all its flames, and a few representative lights
            instead of one per flame, for crowds (see :mod:`silkflame_warp.io.usd_merge`).
        shot: Where the flames were placed from (:class:`~silkflame_warp.core.emit.Shot`): the layout stage
            of ``[emit]``, its clock (time codes per second, start and end) and each flame's prim; None for
            flames laid out otherwise.
    """

    offsets: np.ndarray
    params: FlameParams = field(default_factory=FlameParams)
    cloth: Cloth = field(default_factory=Cloth)
    frame_dt: float = 0.01
    substeps: int = 1
    frames: int = 600
    seed: int = 0
    name: str = "scene"
    description: str = ""
    textures: Any = None
    textured: bool = True
    sequencing: bool = False
    heat: bool = False
    colliders: Any = ()
    lights: bool = True
    light_intensity: float = 10.0
    ground: bool = False
    merge: bool = False
    orient: Any = None
    motion: Any = None
    shot: Any = None
    _resolved: InitVar[dict | None] = None  # the params already resolved for these flames (broadcast or not)

    def __post_init__(self, _resolved: dict | None = None) -> None:
        self.offsets = _check_offsets(self.offsets, "offsets")
        if len(self.offsets) > MAX_FLAMES:
            raise ParamError(f"offsets: {len(self.offsets):,} flames; a scene holds at most {MAX_FLAMES:,}")
        check_host_memory(self.n_flames * HOST_BYTES_PER_FLAME, f"a scene of {self.n_flames:,} flames")
        self.frame_dt = check_real("frame_dt", self.frame_dt, 0.0, lower_open=True, unit="seconds")
        for name, lower, upper in (("substeps", 1, MAX_SUBSTEPS), ("frames", 1, None), ("seed", 0, None)):
            setattr(self, name, check_int(name, getattr(self, name), lower, upper))
        for name in ("textured", "sequencing", "lights", "ground", "merge"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParamError(f"look.{name} = {getattr(self, name)!r}: must be true or false")
        if not isinstance(self.heat, (bool, np.bool_)):
            raise ParamError(f"heat = {self.heat!r}: must be true or false")
        self.light_intensity = check_real("look.light_intensity", self.light_intensity, 0.0)
        colliders = list(self.colliders) if isinstance(self.colliders, (list, tuple)) else None
        if colliders is None or not all(isinstance(c, Collider) for c in colliders):
            raise ParamError(f"colliders = {self.colliders!r}: must be a list of Collider")
        self.colliders = tuple(colliders)
        self.textures = _resolve_textures(self.textures, self.n_flames, self.seed)
        self.orient = np.zeros((self.n_flames, 3)) if self.orient is None else _check_orient(self.orient, self.n_flames)
        self.motion = _check_motion(self.motion, self.n_flames)
        if self.shot is not None and not (isinstance(self.shot, Shot) and len(self.shot.prims) == self.n_flames):
            what = f"names {len(self.shot.prims)} prims" if isinstance(self.shot, Shot) else f"= {self.shot!r}"
            raise ParamError(f"shot {what}: must be a Shot naming the prim of each of the {self.n_flames} flames, "
                             "or None (flames laid out anew come from no stage)")
        # a field given as one value is checked as that value; per-flame arrays wait for validated_params()
        resolved = self.params.resolve(self.n_flames, self.cloth, False) if _resolved is None else _resolved
        self._validated = (self._validation_key(), self._check_params(resolved, self.params), None)

    @property
    def n_flames(self) -> int:
        """Number of flames."""
        return len(self.offsets)

    @property
    def sim_dt(self) -> float:
        """Seconds per integration step: ``frame_dt / substeps``."""
        return self.frame_dt / self.substeps

    def resolve_params(self, params: FlameParams) -> dict[str, np.ndarray]:
        """Validate ``params`` for this scene, including the stability of its time step.

        Returns:
            Per-flame arrays, as :meth:`FlameParams.resolve`.

        Raises:
            ParamError: A value is out of range or makes the time step unstable.
        """
        return broadcast_params(self._check_params(params.resolve(self.n_flames, self.cloth, False), params),
                                self.n_flames)

    def validated_params(self) -> dict[str, np.ndarray]:
        """This scene's own :attr:`params` resolved per flame, as validated when it was made.

        Validated again only if a field they depend on was replaced since (edits inside the
        ``params`` object are not seen: replace it, or use :func:`dataclasses.replace`). The
        per-flame arrays are made at the first call, and kept.
        """
        key, checked, per_flame = self._validated = self._checked()
        if per_flame is None:
            self._validated = (key, checked, per_flame := broadcast_params(checked, self.n_flames))
        return per_flame

    def _checked(self) -> tuple[tuple, dict[str, np.ndarray], dict[str, np.ndarray] | None]:
        """``(validation key, params as resolve(..., broadcast=False) gives them, per-flame arrays or None)``
        for :attr:`params` as they are now, validated again if a field they depend on was replaced."""
        (params, *rest), checked, per_flame = self._validated
        key = self._validation_key()
        if params is not key[0] or tuple(rest) != key[1:]:
            return key, self._check_params(self.params.resolve(self.n_flames, self.cloth, False), self.params), None
        return key, checked, per_flame

    def curves(self) -> dict[str, Curve | tuple]:
        """Everything keyed over time, by what it drives: the parameters keyed in :attr:`params`
        (:meth:`FlameParams.curves`), and the bases' ``path`` and ``rotate`` from :attr:`motion`. Each is a
        :class:`~silkflame_warp.Curve` for every flame or a tuple of one per flame (None: none)."""
        out = self.params.curves()
        if isinstance(self.motion, Motion):
            out.update({name: c for name in ("path", "rotate") if (c := getattr(self.motion, name)) is not None})
        elif self.motion is not None:
            for name in ("path", "rotate"):
                own = tuple(None if m is None else getattr(m, name) for m in self.motion)
                if any(c is not None for c in own):
                    out[name] = own
        return out

    @property
    def directed(self) -> bool:
        """Whether anything of the flames changes over time beyond the plain model: a moving base, a keyed
        parameter, or air drag (the step kernels that handle these run only then)."""
        return bool(self.curves()) or bool(np.any(self._checked()[1]["drag"]))

    def _validation_key(self) -> tuple:
        return self.params, self.cloth, self.frame_dt, self.substeps, self.heat, len(self.offsets)

    def _check_params(self, resolved: dict[str, np.ndarray], params: FlameParams) -> dict[str, np.ndarray]:
        """The scene's checks of ``params``, resolved (broadcast or not): time step stability over all time,
        and the heat update's rate."""
        check_stability(Topology.build(self.cloth), resolved, self.sim_dt, self.substeps, params.curves())
        if self.heat:
            rate = resolved["heat_rise"] + resolved["cooling"]
            bad = np.flatnonzero(rate * self.sim_dt > 1.0)
            if bad.size:
                i = int(bad[0])
                raise ParamError(
                    f"heat_rise + cooling = {rate[i]:g} 1/s for flame {i}: must be <= 1 / step = "
                    f"{1.0 / self.sim_dt:g} 1/s for the explicit heat update; lower them or raise substeps")
        return resolved

    @classmethod
    def grid(
        cls,
        n_flames: int,
        params: FlameParams | None = None,
        separation: float | None = None,
        *,
        cloth: Cloth | None = None,
        **kwargs: Any,
    ) -> Scene:
        """Lay ``n_flames`` out on a square grid in the XZ (ground) plane, centred on the origin.

        Flame ``i`` goes to column ``i % c`` and row ``i // c`` with ``c = ceil(sqrt(n_flames))``,
        like the original program's 1, 4, 9 ... 144 flame selector.

        Args:
            n_flames: Number of flames, >= 1.
            params: Per-flame dynamics; defaults to :class:`FlameParams` ``()``.
            separation: Distance between neighbouring flames, metres (not the cloth's point
                spacing). Default: the cloth's width plus three point spacings.
            cloth: The shared cloth grid; defaults to :class:`Cloth` ``()``.
            **kwargs: Other :class:`Scene` fields (frame_dt, substeps, frames, seed, name, ...).
        """
        cloth = cloth or Cloth()
        return cls(offsets=grid_offsets(n_flames, separation, cloth), params=params or FlameParams(),
                   cloth=cloth, **kwargs)

    def slice(self, start: int, stop: int) -> Scene:
        """Flames ``start .. stop - 1`` as a scene of their own.

        The slice keeps those flames' offsets, orientations, motions, per-flame parameters (resolved, so
        random values stay as drawn; curves as they are) and textures, and everything the flames share: cloth,
        clock, look and colliders. Flames are independent, so simulating the slice gives exactly those flames
        of the whole scene.

        Raises:
            ParamError: The range is empty or outside ``0 .. n_flames``.
        """
        n = self.n_flames
        if not all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (start, stop)) \
                or not 0 <= start < stop <= n:
            raise ParamError(f"flame range {start!r}..{stop!r}: must satisfy 0 <= start < stop <= {n}")
        _, checked, _ = self._validated = self._checked()
        part = broadcast_params({name: values[start:stop] if len(values) == n else values
                                 for name, values in checked.items()}, stop - start)
        keyed = {name: curve[start:stop] if isinstance(curve, tuple) else curve
                 for name, curve in self.params.curves().items()}
        motion = self.motion[start:stop] if isinstance(self.motion, tuple) else self.motion
        shot = None if self.shot is None else self.shot.slice(start, stop)
        return dataclasses.replace(self, offsets=self.offsets[start:stop], params=FlameParams(**{**part, **keyed}),
                                   textures=self.textures[start:stop], orient=self.orient[start:stop], motion=motion,
                                   shot=shot, _resolved=part)

    @classmethod
    def load(cls, source: str | Path, overrides: dict[str, Any] | None = None) -> Scene:
        """Read a TOML scene file, or a packaged scene by name (see :func:`builtin_scenes`).

        A file with an ``[emit]`` table places its flames from a USD stage: read it with
        :func:`silkflame_warp.load_scene`, which reads every scene file.

        Args:
            source: A path, or the name of a packaged scene.
            overrides: Values that replace the file's before the scene is built, keyed by
                scene-file key (``"params.stiffness"``, ``"cloth.width"``, ``"seed"``) or by a
                field's bare name (``"stiffness"``; see :func:`scene_key`). Random per-flame
                values and textures are then drawn as the file would draw them.

        Raises:
            ParamError: The file is missing or unreadable, or a value is invalid, or it has ``[emit]``; the
                message names the file, the key and what is allowed.
        """
        return cls.from_table(*read_scene_file(source, overrides))

    @classmethod
    def from_table(cls, data: dict, path: Path, emitters: Callable[[Emit, float], Placement] | None = None) -> Scene:
        """The scene a scene file's table describes.

        Args:
            data: The file's table (:func:`read_scene_file`).
            path: The file: its name starts every message, its stem is the default name, and ``[emit]``'s
                stage is relative to its folder.
            emitters: What reads ``[emit]``: a function of the :class:`~silkflame_warp.core.emit.Emit` (its stage
                relative to ``path``'s folder, its seed given) and the scene's seconds per frame, returning the
                flames' :class:`~silkflame_warp.core.emit.Placement` (``silkflame_warp.io.layout.read_layout``).
                None: a file with ``[emit]`` is refused.

        Raises:
            ParamError: A value is invalid; the message names the file, the key and what is allowed.
        """
        try:
            return _scene_from_dict(data, path, emitters)
        except ParamError as e:
            raise ParamError(f"{path.name}: {e}") from None


def read_scene_file(source: str | Path, overrides: dict[str, Any] | None = None) -> tuple[dict, Path]:
    """The table of a TOML scene file, or of a packaged scene by name, with ``overrides`` in it
    (:meth:`Scene.load`), and the file's path.

    Raises:
        ParamError: The file is missing or unreadable, not TOML, or an override names no scene field.
    """
    path = Path(source)
    if not path.is_file():
        packaged = resources.files("silkflame_warp.scenes") / f"{source}.toml"
        if "/" in str(source) or not packaged.is_file():
            names = ", ".join(builtin_scenes())
            what = "is a folder, not a file" if path.is_dir() else "not found"
            raise ParamError(f"scene {str(source)!r} {what}: give a .toml file or one of: {names}")
        path = Path(str(packaged))
    data = read_toml(path, "scene file")
    for key, value in (overrides or {}).items():
        *tables, name = scene_key(key).split(".")
        table = data
        for t in tables:
            table = table.setdefault(t, {})
        table[name] = value
    return data, path


def read_toml(path: Path, what: str) -> dict:
    """The table in the TOML file at ``path``.

    Raises:
        ParamError: The file cannot be read, or is not valid TOML; the message names the file and ``what``.
    """
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as e:
        raise ParamError(f"{path}: cannot read {what}: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ParamError(f"{path.name}: not valid TOML: {e}") from None


def builtin_scenes() -> list[str]:
    """Names of the scene files shipped with the package."""
    files = resources.files("silkflame_warp.scenes").iterdir()
    return sorted(f.name[: -len(".toml")] for f in files if f.name.endswith(".toml"))


def scene_key(name: str) -> str:
    """The scene-file key of a field: ``"stiffness"`` -> ``"params.stiffness"``, ``"width"`` -> ``"cloth.width"``.

    Takes a :class:`FlameParams`, :class:`Cloth`, ``[layout]``, ``[look]`` or ``[emit]`` field by its bare
    name, a top-level field (``frames``, ``frame_dt``, ``substeps``, ``seed``, ``heat``; ``seed`` is the
    scene's, ``emit.seed`` the scatter's), or a dotted key already (``"params.stiffness"``).

    Raises:
        ParamError: No scene field has that name.
    """
    tables = {"params": set(FlameParams.field_names()), "cloth": {f.name for f in dataclasses.fields(Cloth)},
              "layout": _LAYOUT_KEYS, "look": _LOOK_KEYS, "": _SCALAR_KEYS, "emit": _EMIT_KEYS}
    table, _, field_name = str(name).rpartition(".")
    if table in tables and field_name in tables[table]:
        return str(name)
    if not table:
        for prefix, names in tables.items():
            if field_name in names:
                return f"{prefix}.{field_name}" if prefix else field_name
    allowed = sorted(set().union(*tables.values()))
    raise ParamError(f"unknown field {str(name)!r}; allowed: {', '.join(allowed)} (or table.field, e.g. cloth.width)")


def grid_offsets(n_flames: int, separation: float | None, cloth: Cloth) -> np.ndarray:
    """``(n_flames, 3)`` base positions on a square grid in the XZ plane, centred on the origin."""
    n_flames = check_int("layout.flames", n_flames, 1, MAX_FLAMES)
    check_host_memory(int(n_flames) * HOST_BYTES_PER_FLAME, f"layout.flames = {n_flames:,}")
    if separation is None:
        separation = (cloth.width - 1 + 3) * float(cloth.spacing)
    separation = check_real("layout.separation", separation, 0.0, lower_open=True, unit="metres")
    if separation * math.ceil(math.sqrt(n_flames)) / 2.0 >= MAX_OFFSET:
        raise ParamError(f"layout.separation = {separation!r}: the grid of {n_flames} flames must stay within "
                         f"{MAX_OFFSET:g} m of the origin")
    columns = math.ceil(math.sqrt(n_flames))
    rows = math.ceil(n_flames / columns)
    grid = np.zeros((rows, columns, 3))  # filled a row and a column at a time: no per-flame temporaries
    grid[:, :, 0] = (np.arange(columns) - (columns - 1) / 2.0) * separation
    grid[:, :, 2] = ((np.arange(rows) - (rows - 1) / 2.0) * separation)[:, None]
    return grid.reshape(-1, 3)[:n_flames]


MAX_SUBSTEPS = 2**31 - 1
"""The most integration steps a frame may have: one frame's steps fit one launch."""
MAX_FLAMES = 2**31 - 1
"""The most flames a scene may have: Warp arrays index each axis with 32-bit integers."""
MAX_OFFSET = 1e38
"""Largest flame offset, metres: world positions are float32 (at most 3.4e38), with room for the cloth."""
HOST_BYTES_PER_FLAME = 256
"""Host memory a scene needs per flame, bytes: offsets, textures and per-flame parameters, with the
temporaries that validating them takes."""


def _check_offsets(value: Any, where: str) -> np.ndarray:
    """``(n_flames, 3)`` float64 flame offsets, each finite and within :data:`MAX_OFFSET` metres."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        shown = f"has shape {arr.shape}" if arr.dtype.kind in "iuf" else f"= {value!r}"
        raise ParamError(f"{where} {shown}: must be a list of [x, y, z] positions (numbers, metres), "
                         "shape (n_flames >= 1, 3)")
    arr = arr.astype(np.float64)
    if -MAX_OFFSET < arr.min() and arr.max() < MAX_OFFSET:  # NaN fails too: min and max propagate it
        return arr
    ok = np.isfinite(arr).all(axis=1) & (np.abs(arr) < MAX_OFFSET).all(axis=1)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        raise ParamError(f"{where}[{i}] = {arr[i].tolist()}: every coordinate must be finite and within "
                         f"{MAX_OFFSET:g} m of the origin")
    return arr


# the scene file's keys, in file order (scene_keys documents them in this order)
_SCALAR_KEYS = ("frames", "frame_dt", "substeps", "seed", "heat")
_TOP_KEYS = ("name", "description", *_SCALAR_KEYS, "cloth", "layout", "motion", "emit", "params", "look",
             "colliders")
_LAYOUT_KEYS = ("flames", "separation", "offsets", "orient")
_MOTION_KEYS = tuple(f.name for f in dataclasses.fields(Motion))
_EMIT_KEYS = tuple(f.name for f in dataclasses.fields(Emit))
_LOOK_KEYS = ("textures", "textured", "sequencing", "lights", "light_intensity", "ground", "merge")
_COLLIDER_KEYS = tuple(f.name for f in dataclasses.fields(Collider))


def _check_orient(value: Any, n_flames: int) -> np.ndarray:
    """``(n_flames, 3)`` float64 Euler angles, degrees: one triple for every flame or one per flame."""
    arr = _numbers(value)
    if arr.shape == (3,):
        arr = np.broadcast_to(arr, (n_flames, 3)).copy()
    if arr.shape != (n_flames, 3) or not np.isfinite(arr).all():
        raise ParamError(f"layout.orient = {value!r}: must be three finite angles (degrees, XYZ) for every flame, "
                         f"or {n_flames} such triples")
    return arr


def _check_motion(value: Any, n_flames: int) -> Motion | tuple | None:
    """A :class:`Motion` for every flame, a tuple of one (or None) per flame, or None."""
    if value is None or isinstance(value, Motion):
        return value
    if isinstance(value, (list, tuple)) and len(value) == n_flames and all(m is None or isinstance(m, Motion)
                                                                            for m in value):
        return tuple(value) if any(m is not None for m in value) else None
    raise ParamError(f"motion = {value!r}: must be a Motion, a list of {n_flames} (a Motion or None each), or None")


def _resolve_textures(textures: Any, n_flames: int, seed: int) -> np.ndarray:
    """``(n_flames,)`` int32 flame texture indices, drawn from ``seed`` when ``textures`` is None."""
    from ..textures import N_FLAME_TEXTURES, choose_textures

    if textures is None:
        return choose_textures(n_flames, seed)
    try:
        arr = np.asarray(textures)
    except (TypeError, ValueError):  # ragged lists
        arr = np.asarray(None)
    if arr.ndim == 0:
        arr = np.full(n_flames, arr)
    if arr.shape != (n_flames,) or not np.issubdtype(arr.dtype, np.integer):
        raise ParamError(f"look.textures = {textures!r}: must be an integer or {n_flames} integers, each 0..7")
    bad = np.flatnonzero((arr < 0) | (arr >= N_FLAME_TEXTURES))
    if bad.size:
        raise ParamError(f"look.textures = {int(arr[bad[0]])} for flame {bad[0]}: must be 0..{N_FLAME_TEXTURES - 1}")
    return arr.astype(np.int32)


def _check_keys(table: Any, allowed, where: str) -> dict:
    if not isinstance(table, dict):
        raise ParamError(f"{where or 'scene'} must be a table")
    unknown = sorted(set(table).difference(allowed))
    if unknown:
        prefix = f"{where}." if where else ""
        raise ParamError(f"unknown key {prefix + unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
    return table


def _scene_from_dict(data: dict, path: Path, emitters: Callable[[Emit, float], Placement] | None) -> Scene:
    _check_keys(data, _TOP_KEYS, "")
    cloth_table = _check_keys(data.get("cloth", {}), {f.name for f in dataclasses.fields(Cloth)}, "cloth")
    cloth = Cloth(**cloth_table)
    seed = check_int("seed", data.get("seed", 0), 0)
    kwargs = {k: data[k] for k in ("frames", "frame_dt", "substeps", "description", "heat") if k in data}
    own: dict[str, tuple] = {}
    if "emit" in data:
        frame_dt = check_real("frame_dt", data.get("frame_dt", _DEFAULTS["frame_dt"]), 0.0, lower_open=True,
                              unit="seconds")
        placement = _placement(data, path, seed, frame_dt, emitters)
        offsets, orient, motion, own = placement.offsets, placement.orient, placement.motion, placement.params
        kwargs["shot"] = placement.shot
        if "frames" not in data and placement.shot.seconds > 0.0:  # the shot's length
            kwargs["frames"] = max(1, math.ceil(placement.shot.seconds / frame_dt - 1e-9))
    else:
        offsets, orient, motion = _laid_out(data, cloth, seed)
    params, resolved = _params(data.get("params", {}), len(offsets), seed, cloth, own)
    kwargs.update(_check_keys(data.get("look", {}), _LOOK_KEYS, "look"))
    kwargs["colliders"] = _colliders(data.get("colliders", []))
    return Scene(offsets=offsets, params=params, cloth=cloth, seed=seed, name=str(data.get("name", path.stem)),
                 orient=orient, motion=motion, _resolved=resolved, **kwargs)


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(Scene)}


def _laid_out(data: dict, cloth: Cloth, seed: int) -> tuple[np.ndarray, Any, Motion | None]:
    """The offsets, orientations and motion of ``[layout]`` and ``[motion]``."""
    layout = _check_keys(data.get("layout", {}), _LAYOUT_KEYS, "layout")
    if "offsets" in layout:
        if "separation" in layout:
            raise ParamError("layout: give either offsets or separation, not both")
        offsets = _check_offsets(layout["offsets"], "layout.offsets")
        if "flames" in layout and layout["flames"] != len(offsets):
            raise ParamError(f"layout.flames = {layout['flames']!r} but layout.offsets lists {len(offsets)} "
                             f"flame{'s' if len(offsets) != 1 else ''}")
    else:
        offsets = grid_offsets(layout.get("flames", 1), layout.get("separation"), cloth)
    orient = layout.get("orient")
    if isinstance(orient, dict):
        orient = _random_range("layout.orient", orient, (len(offsets), 3), np.random.default_rng([seed, 1000]))
    motion = None
    if "motion" in data:
        try:
            motion = Motion(**_check_keys(data["motion"], _MOTION_KEYS, "motion"))
        except ParamError as e:
            raise ParamError(f"motion.{e}") from None
    return offsets, orient, motion


def _placement(data: dict, path: Path, seed: int, frame_dt: float,
               emitters: Callable[[Emit, float], Placement] | None) -> Placement:
    """Where ``[emit]`` places the flames, read by ``emitters``; its stage is relative to the file at ``path``."""
    for table in ("layout", "motion"):
        if table in data:
            raise ParamError(f"{table}: [emit] places the flames (and moves them) from its stage; give [{table}] "
                             "or [emit], not both")
    emit = Emit(**{"seed": seed, **_check_keys(data["emit"], _EMIT_KEYS, "emit")})
    if emitters is None:
        raise ParamError("emit: [emit] places the flames from a USD stage, which silkflame_warp.load_scene reads "
                         "(as silkflame run does); Scene.load reads scene files without [emit]")
    return emitters(dataclasses.replace(emit, stage=path.parent / emit.stage), frame_dt)


def _params(table: Any, n_flames: int, seed: int, cloth: Cloth,
            own: dict[str, tuple]) -> tuple[FlameParams, dict[str, np.ndarray]]:
    """``[params]`` as FlameParams, with flames' own values (``own``) over the file's, and the values resolved as
    ``resolve(..., broadcast=False)`` gives them."""
    names = FlameParams.field_names()
    table = _check_keys(table, set(names), "params")
    values = {
        key: _per_flame_value(key, value, n_flames, np.random.default_rng([seed, names.index(key)]))
        for key, value in table.items()
    }
    try:
        for name, per_flame in own.items():
            values[name] = _overridden(name, values, per_flame, n_flames, cloth)
        params = FlameParams(**values)
        resolved = params.resolve(n_flames, cloth, False)  # the scene checks the rest, without resolving again
    except ParamError as e:
        raise ParamError(f"params.{e}") from None
    return params, resolved


def _overridden(name: str, values: dict[str, Any], own: tuple, n_flames: int, cloth: Cloth) -> Any:
    """Field ``name`` per flame: each flame's own value (``own[i]``: a value or a Curve) where it has one, else the
    file's (``values[name]``, or the field's default): an array, or a list of curves where any is keyed."""
    base = FlameParams(**{name: values[name]}) if name in values else FlameParams()
    keyed = base.curves().get(name)
    if keyed is None and not any(isinstance(value, Curve) for value in own):
        out = base.resolve(n_flames, cloth)[name].copy()
        for i, value in enumerate(own):
            if value is not None:
                out[i] = value
        return out
    if keyed is None:
        keyed = tuple(Curve([0.0], [value]) for value in base.resolve(n_flames, cloth)[name])
    elif isinstance(keyed, Curve):
        keyed = (keyed,) * n_flames
    return [keyed[i] if value is None else value if isinstance(value, Curve) else Curve([0.0], [value])
            for i, value in enumerate(own)]


def _colliders(tables: Any) -> list[Collider]:
    if not isinstance(tables, list):
        raise ParamError("colliders must be an array of tables: [[colliders]]")
    out = []
    for i, table in enumerate(tables):
        where = f"colliders[{i}]"
        _check_keys(table, _COLLIDER_KEYS, where)
        try:
            out.append(Collider(**table))
        except ParamError as e:
            raise ParamError(f"{where}.{e}") from None
    return out


def _per_flame_value(key: str, value: Any, n_flames: int, rng: np.random.Generator) -> Any:
    """A scene-file value as FlameParams takes it; ``{min, max}`` tables become random arrays, ``{keys, interp}``
    tables curves."""
    if not isinstance(value, dict):
        return value
    vector = key in VECTOR_FIELDS
    if "keys" in value:
        return Curve.parse(f"params.{key}", value, width=3 if vector else None)
    return _random_range(f"params.{key}", value, (n_flames, 3) if vector else (n_flames,), rng)


def _random_range(where: str, value: dict, shape: tuple[int, ...], rng: np.random.Generator) -> np.ndarray:
    """Values of ``shape`` drawn uniformly from a ``{min, max}`` table (``where`` names it in messages)."""
    _check_keys(value, {"min", "max"}, where)
    if set(value) != {"min", "max"}:
        raise ParamError(f"{where}: a random range needs both min and max")
    try:
        lo, hi = (np.broadcast_to(np.asarray(value[k], dtype=np.float64), shape[1:]) for k in ("min", "max"))
    except (TypeError, ValueError):
        raise ParamError(f"{where}: min and max must be {'3-vectors' if shape[1:] else 'numbers'}") from None
    if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo <= hi).all()):
        raise ParamError(f"{where}: range min = {value['min']!r}, max = {value['max']!r} "
                         "must be finite with min <= max")
    return rng.uniform(lo, hi, size=shape)
