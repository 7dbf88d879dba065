"""Headless preview pictures of flames: a Warp rasteriser that runs where the flames' arrays are.

A :class:`Renderer` draws flames, given as arrays (a cloth :class:`~silkflame_warp.core.topology.
Topology`, the flames' offsets and a :class:`~silkflame_warp.core.look.Look`), with a perspective
:class:`Camera`, in one of three modes (the original program's draw controls):

* ``"textured"``: each flame's texture, alpha blended over a dark background, optionally with an
  additive glow (the premultiplied colour of every layer added on top, so overlaps brighten).
* ``"wireframe"``: the edges of the cloth's quads (not the triangle diagonals) as 1-pixel lines,
  all visible, interiors empty.
* ``"cloth"``: the opaque cloth checker texture, with a depth buffer.

Each :meth:`Renderer.render` takes the frame: the points' positions relative to their flame's
base, in world axes (a Warp array on the renderer's device, such as a simulator's ``state.x``, read
in place; or a NumPy array, uploaded), where the bases are now if they move (default: the
offsets), and, where the look needs them, velocities (for the flame lights), temperatures (the
heat model) and collider geometry. Every step runs as Warp kernels on the renderer's device (see
:mod:`silkflame_warp.kernels.raster`); only the finished image is copied to the host. Device
buffers are allocated in the constructor (those that receive NumPy input, at the first such frame).
:class:`~silkflame_warp.pipeline.sim_render.SimulatorRenderer` draws a running simulator's frames.

Transparency is order independent: weighted blended OIT (McGuire & Bavoil 2013). Nothing is
sorted, and the result does not depend on the order of the flames or triangles. How much of the
background shows through a pixel is exact for any number of layers; where transparent layers
overlap, their colours mix as an average weighted by alpha and by ``(d / z)^4`` (``d`` the
camera's distance to its target), so nearer layers dominate. That is good enough here because
flames are emissive, similarly coloured, soft-edged cards: the visible error of a weighted mix
versus a strict back-to-front "over" is a slight hue shift where flames cross, and the method
needs neither per-pixel lists nor a sort of self-intersecting, folding cloth. ``"cloth"`` mode
is opaque and uses a depth test instead, with ties broken by the smallest fragment id, so it is
exact and deterministic.

Determinism: on the CPU, kernels run their threads in a fixed order, so a render is bit-for-bit
repeatable. On CUDA the blend buffers are summed with float atomics in an unspecified order, so
two renders may differ by float rounding (at most one step in a byte channel); the opaque and
wireframe modes are exact there too.

Colours are blended as stored in the textures (display-referred sRGB values), like the original
program's fixed-function blending. Texture sequencing (``look.sequencing``) is not reproduced:
each flame shows its texture.

With the heat model (``look.heat_base``), textured mode multiplies each texel by the heat tint of
the temperatures around it and its alpha by their opacity factor (:mod:`silkflame_warp.core.look`).
With ``ground`` (default: ``look.ground``), an opaque ground plane at Y = 0 is drawn first, lit by
every flame's light (the rule of :mod:`silkflame_warp.core.look`, a sphere light at the flame's
centroid with inverse-square falloff; see :func:`~silkflame_warp.kernels.lights.shade_ground`), and
the flames are drawn over it, hidden where they are below it. Without ``look.lights`` the ground
has only its ambient light. The look's colliders are drawn the same way, opaque and lit by the
flames, where each frame puts them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import warp as wp

from ..core.look import FLICKER_DIM, FLICKER_REDDEN, GROUND_ALBEDO, Look, light_radius, reference_speed, texture_colours
from ..core.params import ParamError, check_int, check_real
from ..core.topology import Topology
from ..kernels import (
    LightBuffers,
    RasterBuffers,
    camera_view,
    launch_draw_lines,
    launch_flame_lights,
    launch_heat_tints,
    launch_project_points,
    launch_rasterize_triangles,
    launch_resolve_blended,
    launch_resolve_colour,
    launch_shade_ground,
)
from ..kernels.raster import STAGE_BLEND, STAGE_DEPTH, STAGE_PICK, STAGE_SHADE
from ..textures import N_FLAME_TEXTURES, cloth_texture_path, load_texture
from .camera import Camera

__all__ = ["DEFAULT_BACKGROUND", "MAX_IMAGE_SIZE", "MODES", "Renderer"]

MODES = ("textured", "wireframe", "cloth")
"""Drawing modes of :class:`Renderer`."""
MAX_IMAGE_SIZE = 16384
"""Largest image width and height, pixels."""
DEFAULT_BACKGROUND = (0.02, 0.02, 0.035)
"""A dark blue-black, RGB in [0, 1]."""
WIRE_COLOUR = (1.0, 0.62, 0.22)
"""Line colour of wireframe mode, RGB in [0, 1]."""
GROUND_AMBIENT = 0.04
"""Light that reaches the ground from everywhere, besides the flames."""
COLLIDER_ALBEDO = (0.45, 0.5, 0.6)
"""Colour of the colliders under white light: a blue-grey, apart from the ground's warm grey."""


def _texture_array(images: Sequence[np.ndarray], device) -> tuple[wp.array, wp.array]:
    """Premultiplied float texels of ``images``, stacked flat, and their ``(start, w, h)`` table."""
    flat, info, start = [], [], 0
    for k, image in enumerate(images):
        image = np.asarray(image)
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] not in (3, 4) or 0 in image.shape:
            raise ParamError(f"texture {k}: shape {image.shape} dtype {image.dtype}; must be an 8-bit RGB or "
                             "RGBA image")
        if image.shape[2] == 3:
            image = np.concatenate([image, np.full(image.shape[:2] + (1,), 255, np.uint8)], axis=2)
        rgba = image.astype(np.float32) / 255.0
        rgba[..., :3] *= rgba[..., 3:]
        flat.append(rgba.reshape(-1, 4))
        info.append((start, image.shape[1], image.shape[0]))
        start += image.shape[0] * image.shape[1]
    texels = wp.array(np.concatenate(flat), dtype=wp.vec4, device=device)
    return texels, wp.array(np.array(info, dtype=np.int32), dtype=wp.vec3i, device=device)


def _device(device) -> wp.context.Device:
    """The Warp device named ``device`` (None: Warp's default device)."""
    try:
        return wp.get_device(device)
    except (RuntimeError, ValueError) as e:
        raise ParamError(f"device {str(device)!r}: {e}") from None


class Renderer:
    """Draws flames into images on a Warp device: arrays in, pixels out.

    Args:
        topology: The cloth every flame shares.
        offsets: ``(n_flames, 3)`` world position of each flame's local origin, metres: where
            :meth:`render` places the flames unless a frame gives its own ``bases``.
        look: The flames' look: per-flame textures, whether textured, lights, heat model
            (``heat_base``), colliders and ground.
        width: Image width, pixels, 1..16384.
        height: Image height, pixels, 1..16384.
        camera: The view; default :meth:`Camera.for_flames` for this image's aspect ratio. May be
            replaced later through the :attr:`camera` property.
        mode: One of :data:`MODES`; default ``"textured"`` if the look is textured, else ``"cloth"``.
        glow: Textured mode: add each layer's premultiplied colour on top, times this gain
            (``True`` is 1). Overlapping flames then brighten, like additive blending.
        background: RGB in [0, 1].
        alpha: Return RGBA with straight alpha over a transparent background (the background
            colour is then unused) instead of RGB composited over the background.
        textures: Images to draw instead of the packaged ones, each ``(H, W, 3 or 4)`` uint8, row
            0 the top (v = 1). Textured mode indexes them with the look's per-flame texture
            numbers; cloth mode draws the first on every flame.
        ground: Draw the ground plane lit by the flames; default: ``look.ground``.
        bits: Bits per channel of the images returned, 8 (uint8) or 16 (uint16): blending,
            filtering and alpha are computed in float and rounded once, to this precision.
        motion_vectors: Also allocate what :meth:`render_motion` needs (textured mode only);
            ordinary renders do not pay for it either way.
        device: Where the arrays :meth:`render` reads live, and where it draws: ``"cpu"``,
            ``"cuda:0"``, a Warp device, or None for Warp's default device.

    Attributes:
        topology, offsets, look: The flames, as given (``offsets`` as float64).
        n_flames, n_points: The batch: flames, and points per flame.
        width, height, mode, glow, background, ground, bits, motion_vectors: The options, checked.
        channels: 3 (RGB) or 4 (``alpha``).
        device: The Warp device the renderer draws on.

    Example:
        >>> scene = Scene.load("torch")
        >>> topology = Topology.build(scene.cloth)
        >>> renderer = Renderer(topology, scene.offsets, Look.from_scene(scene), 160, 90, device="cpu")
        >>> renderer.render(topology.rest_points[None]).shape  # the flame at rest
        (90, 160, 3)
    """

    def __init__(self, topology: Topology, offsets, look: Look, width: int = 640, height: int = 360, *,
                 camera: Camera | None = None, mode: str | None = None, glow: bool | float = False,
                 background: Sequence[float] = DEFAULT_BACKGROUND, alpha: bool = False,
                 textures: Sequence[np.ndarray] | None = None, ground: bool | None = None, bits: int = 8,
                 motion_vectors: bool = False, device=None):
        self._set_flames(topology, offsets, look)
        self.width = check_int("image width", width, 1, MAX_IMAGE_SIZE)
        self.height = check_int("image height", height, 1, MAX_IMAGE_SIZE)
        self.mode = mode or ("textured" if look.textured else "cloth")
        if self.mode not in MODES:
            raise ParamError(f"mode {self.mode!r}: must be one of {', '.join(MODES)}")
        self.glow = check_real("glow", float(glow) if isinstance(glow, (bool, np.bool_)) else glow, 0.0)
        bg = np.asarray(background, dtype=np.float64)
        if bg.shape != (3,) or not ((bg >= 0.0) & (bg <= 1.0)).all():
            raise ParamError(f"background = {background!r}: must be three numbers in 0..1")
        self.background, self.channels = tuple(bg), 4 if alpha else 3
        ground = look.ground if ground is None else ground
        if not isinstance(ground, (bool, np.bool_)):
            raise ParamError(f"ground = {ground!r}: must be True or False")
        if bits not in (8, 16) or isinstance(bits, bool):
            raise ParamError(f"bits = {bits!r}: must be 8 or 16 bits per channel")
        if motion_vectors and self.mode != "textured":
            raise ParamError(f"motion vectors: drawn in textured mode only, not {self.mode!r}")
        self.ground, self.bits, self.motion_vectors = bool(ground), int(bits), bool(motion_vectors)
        self._backdrop = self.ground or bool(look.colliders)  # drawn before the flames
        self._lit = self._backdrop and bool(look.lights)  # the flames' lights shade the backdrop
        self._heat = look.heat_base is not None
        self._tinted = self.mode == "textured" and self._heat
        self.device = _device(device)
        with wp.ScopedDevice(self.device):
            self._buffers = self._raster_buffers(self._texture_images(textures))
            self._lights = self._light_buffers()
            self._rel_offsets = wp.empty(self.n_flames, dtype=wp.vec3)
            self._ground = wp.zeros((self.height, self.width) if self._backdrop else (1, 1), dtype=wp.vec4)
            self._heat_base = wp.array(np.broadcast_to(look.heat_base, self.n_flames).astype(np.float32)
                                       if self._heat else np.zeros(1, np.float32), dtype=float)
            self._no_temperature = wp.zeros((1, 1), dtype=float)  # what a look without heat passes: never read
        self._uploads: dict[str, wp.array] = {}  # device copies of NumPy inputs, by argument
        self._bases: np.ndarray | None = None  # where the last frame put the flames, if not at the offsets
        self.camera = camera or Camera.for_flames(topology.cloth, self.offsets, self.width / self.height)

    def _set_flames(self, topology: Topology, offsets, look: Look) -> None:
        if not isinstance(topology, Topology):
            raise ParamError(f"topology must be a silkflame_warp.Topology, not {type(topology).__name__}")
        if not isinstance(look, Look):
            raise ParamError(f"look must be a silkflame_warp.Look, not {type(look).__name__}")
        offsets = np.asarray(offsets, dtype=np.float64)
        if offsets.ndim != 2 or offsets.shape[1] != 3 or len(offsets) == 0 or not np.isfinite(offsets).all():
            raise ParamError(f"offsets: shape {offsets.shape}; must be (n_flames, 3) finite numbers, n_flames >= 1")
        if np.shape(look.textures) != (len(offsets),):
            raise ParamError(f"look.textures: shape {np.shape(look.textures)}; must be one texture per flame, "
                             f"({len(offsets)},)")
        self.topology, self.offsets, self.look = topology, offsets, look
        self.n_flames, self.n_points = len(offsets), topology.n_points

    def _texture_images(self, textures: Sequence[np.ndarray] | None) -> list[np.ndarray]:
        if textures is None:
            if self.mode == "cloth":
                textures = [load_texture(cloth_texture_path())]
            else:
                textures = [load_texture(k) for k in range(N_FLAME_TEXTURES)]
        textures = list(textures)
        if not textures:
            raise ParamError("textures: give at least one image")
        used = int(np.max(self.look.textures))
        if self.mode == "textured" and used >= len(textures):
            raise ParamError(f"textures: the scene uses texture {used} but only {len(textures)} were given")
        return textures

    def _raster_buffers(self, textures: list[np.ndarray]) -> RasterBuffers:
        """The raster kernels' arrays, on the current device; ``(1, 1)`` where the mode needs none."""
        topo, n, p = self.topology, self.n_flames, self.n_points
        edges = np.sort(np.concatenate([topo.faces[:, [k, (k + 1) % 4]] for k in range(4)]), axis=1)
        flame_texture = np.zeros(n, np.int32) if self.mode == "cloth" else np.asarray(self.look.textures)
        blend, opaque = self.mode == "textured", self.mode == "cloth"
        full, one = (self.height, self.width), (1, 1)
        texels, texture_info = _texture_array(textures, self.device)
        return RasterBuffers(
            width=self.width, height=self.height,
            screen=wp.empty((n, p), dtype=wp.vec3),
            triangles=wp.array(topo.triangles.astype(np.int32), dtype=wp.vec3i),
            edges=wp.array(np.unique(edges, axis=0).astype(np.int32), dtype=wp.vec2i),
            uvs=wp.array(topo.uvs, dtype=wp.vec2),
            flame_texture=wp.array(flame_texture.astype(np.int32), dtype=wp.int32),
            texture_info=texture_info, texels=texels,
            tint=wp.zeros((n, p) if self._tinted else one, dtype=wp.vec4),
            accum=wp.zeros(full if blend else one, dtype=wp.vec4),
            reveal=wp.zeros(full if blend else one, dtype=float),
            glow=wp.zeros(full if blend else one, dtype=wp.vec3),
            depth=wp.zeros(full if opaque or self._backdrop else one, dtype=float),
            fragment=wp.zeros(full if opaque else one, dtype=wp.int32),
            colour=wp.zeros(one if blend else full, dtype=wp.vec4),
            image=wp.empty(self.height * self.width * self.channels, dtype=wp.uint8 if self.bits == 8 else wp.uint16),
            screen_next=wp.empty((n, p) if self.motion_vectors else one, dtype=wp.vec3),
            motion=wp.zeros(full if self.motion_vectors else one, dtype=wp.vec3))

    def _light_buffers(self) -> LightBuffers:
        """The flame lights' and colliders' arrays, on the current device."""
        n, c = self.n_flames, max(len(self.look.colliders), 1)
        colours = texture_colours(self.look.textures) if self._lit else np.zeros((1, 3))
        return LightBuffers(
            base_colour=wp.array(colours.astype(np.float32), dtype=wp.vec3),
            position=wp.zeros(n, dtype=wp.vec3), rgb=wp.zeros(n, dtype=wp.vec3),
            n_lights=n if self.look.lights else 0, radius=light_radius(self.topology.cloth),
            collider_a=wp.zeros(c, dtype=wp.vec3), collider_b=wp.zeros(c, dtype=wp.vec3),
            collider_radius=wp.zeros(c, dtype=float), n_colliders=len(self.look.colliders))

    @property
    def camera(self) -> Camera:
        """The view. Setting it updates the flames' bases relative to the eye on the device."""
        return self._camera

    @camera.setter
    def camera(self, camera: Camera) -> None:
        if not isinstance(camera, Camera):
            raise ParamError(f"camera must be a Camera, not {type(camera).__name__}")
        self._camera = camera
        self._view = camera_view(camera, self.width / self.height)
        self._place_bases(self._bases)

    def _place_bases(self, bases: np.ndarray | None) -> None:
        """Write the flames' bases (None: their offsets) relative to the eye into the device array the
        kernels read, in place."""
        self._bases = bases
        # base - eye in float64, then float32: precision does not depend on the layout's size
        where = self.offsets if bases is None else bases
        self._rel_offsets.assign((where - np.asarray(self._camera.position)).astype(np.float32))

    def _check_bases(self, bases) -> np.ndarray | None:
        """``bases`` as ``(n_flames, 3)`` float64, or None."""
        if bases is None:
            return None
        try:
            b = np.asarray(bases, dtype=np.float64)
        except (TypeError, ValueError):
            b = np.zeros(0)
        if b.shape != (self.n_flames, 3) or not np.isfinite(b).all():
            raise ParamError(f"bases: shape {b.shape}; must be ({self.n_flames}, 3) finite numbers, each flame's "
                             "base in the world, metres")
        return b

    def render(self, state_x=None, state_v=None, temperature=None, colliders=None, bases=None) -> np.ndarray:
        """Draw one image of the flames at ``state_x``.

        Args:
            state_x: ``(n_flames, n_points)`` vec3 positions relative to each flame's base, in world
                axes, metres (a still, upright flame's local positions): a Warp array on the
                renderer's device (such as a simulator's ``state.x``, read in place) or a
                ``(n_flames, n_points, 3)`` NumPy array (uploaded).
            state_v: Matching velocities, m/s, for the flame lights (read only where they light
                the ground or colliders); default: at rest.
            temperature: ``(n_flames, n_points)`` temperatures, kelvins, Warp or NumPy: needed by a
                look with the heat model, for the heat tint and the lights.
            colliders: ``(a, b, radius)``, where the look's colliders are now (as
                :meth:`~silkflame_warp.Simulator.collider_geometry` gives them): world segment ends
                ``(n_colliders, 3)`` and radii, metres; needed by a look with colliders.
            bases: ``(n_flames, 3)`` world translation of each flame's base in this frame, metres (as
                :meth:`~silkflame_warp.Simulator.base_poses` gives them); default: the offsets. The
                flames and their lights are drawn there; a later frame without ``bases`` is drawn at the
                offsets again.

        Returns:
            ``(height, width, 3)`` uint8 RGB, row 0 the top, or ``(height, width, 4)`` RGBA when
            made with ``alpha=True`` (uint16 when made with ``bits=16``).

        Raises:
            ParamError: No positions, an input of the wrong shape, type or device, or one the look
                needs missing.
        """
        return self._draw(*self._frame(state_x, state_v, temperature, colliders, bases), None)

    def render_motion(self, next_x, state_x=None, state_v=None, temperature=None, colliders=None,
                      bases=None) -> tuple[np.ndarray, np.ndarray]:
        """Draw one image and the screen-space motion of every pixel to the flames at ``next_x``.

        Each vertex's motion is the difference of its projections at ``state_x`` and ``next_x``;
        the rasteriser interpolates it across each triangle, perspective-correctly, like the
        texture coordinates, and a pixel's motion is the mean over the layers that cover it,
        weighted like their colours. Needs a renderer made with ``motion_vectors=True``.

        Args:
            next_x: Positions at the later time, shaped like ``state_x`` and relative to the same
                ``bases`` (add the bases' own motion to them).
            state_x: As for :meth:`render`.
            state_v: As for :meth:`render`.
            temperature: As for :meth:`render`.
            colliders: As for :meth:`render`.
            bases: As for :meth:`render`.

        Returns:
            ``(image, motion)``: the image :meth:`render` would return, and ``(height, width, 2)``
            float32 motion in pixels, x to the right and y down; 0 where nothing is drawn.
        """
        if not self.motion_vectors:
            raise ParamError("render_motion() needs a Renderer made with motion_vectors=True")
        next_x = self._device_array(next_x, "next_x")
        image = self._draw(*self._frame(state_x, state_v, temperature, colliders, bases), next_x)
        m = self._buffers.motion.numpy()
        weight = m[..., 2:]
        motion = np.divide(m[..., :2], weight, out=np.zeros_like(m[..., :2]), where=weight > 0.0)
        return image, motion.astype(np.float32)

    def _frame(self, state_x, state_v, temperature, colliders, bases) -> tuple:
        """The inputs of one frame as device arrays (colliders, bases: host arrays), those the look needs
        checked."""
        if state_x is None:
            raise ParamError("render() needs state_x, the positions to draw (such as a simulator's state.x)")
        x = self._device_array(state_x, "state_x")
        v = None
        if self._lit:
            v = self._still() if state_v is None else self._device_array(state_v, "state_v")
        t = self._no_temperature
        if self._heat:
            if temperature is None:
                raise ParamError("render() needs the temperatures: the look has the heat model (heat_base)")
            t = self._device_array(temperature, "temperature", wp.float32)
        if self.look.colliders:
            colliders = self._collider_arrays(colliders)
        return x, v, t, colliders, self._check_bases(bases)

    def _device_array(self, value, name: str, dtype=wp.vec3) -> wp.array:
        """``value`` as a ``(n_flames, n_points)`` array on the device: a Warp array as it is, a NumPy
        array copied into a buffer kept for ``name``."""
        n, p = self.n_flames, self.n_points
        shape = (n, p, 3) if dtype == wp.vec3 else (n, p)
        if isinstance(value, wp.array):
            if value.dtype == dtype and value.shape == (n, p) and value.device == self.device:
                return value
        else:
            try:
                host = np.asarray(value, dtype=np.float32)
            except (TypeError, ValueError):
                host = None
            if host is not None and host.shape == shape:
                if name not in self._uploads:
                    self._uploads[name] = wp.empty((n, p), dtype=dtype, device=self.device)
                self._uploads[name].assign(host)
                return self._uploads[name]
        kind = "vec3" if dtype == wp.vec3 else "float"
        raise ParamError(f"{name} must be a ({n}, {p}) {kind} Warp array on {self.device.alias} or a {shape} "
                         "NumPy array")

    def _still(self) -> wp.array:
        """Zero velocities, for a frame given none."""
        if "still" not in self._uploads:
            self._uploads["still"] = wp.zeros((self.n_flames, self.n_points), dtype=wp.vec3, device=self.device)
        return self._uploads["still"]

    def _collider_arrays(self, colliders) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = len(self.look.colliders)
        try:
            a, b, r = (np.asarray(g, dtype=np.float64) for g in colliders)
        except (TypeError, ValueError):
            a = b = r = np.zeros(0)
        if a.shape != (c, 3) or b.shape != (c, 3) or r.shape != (c,):
            raise ParamError(f"colliders: the look has {c} collider{'s' if c != 1 else ''}, so every frame needs "
                             f"their geometry (a, b, radius): ({c}, 3), ({c}, 3) and ({c},) arrays")
        return a, b, r

    def _draw(self, x, v, temperature, colliders, bases, next_x) -> np.ndarray:
        buf, view = self._buffers, self._view
        if bases is not None or self._bases is not None:
            self._place_bases(bases)
        launch_project_points(x, self._rel_offsets, view, buf)
        motion = next_x is not None
        if motion:
            launch_project_points(next_x, self._rel_offsets, view, buf, out=buf.screen_next)
            buf.motion.zero_()
        if self._tinted:
            launch_heat_tints(self._heat_base, temperature, buf.tint)
        if self._backdrop:
            self._draw_backdrop(x, v, temperature, colliders)
        self._draw_flames(motion)
        ground = self._ground if self._backdrop else None
        if self.mode == "textured":
            launch_resolve_blended(buf, self.background, self.glow, self.channels, ground)
        else:
            launch_resolve_colour(buf, self.background, self.channels, ground)
        image = buf.image.numpy().reshape(self.height, self.width, self.channels)
        return image.copy() if self.device.is_cpu else image  # on the CPU, numpy() shares the buffer

    def _draw_backdrop(self, x, v, temperature, colliders) -> None:
        """The ground and the colliders, lit by the flames, into the ground colour and the depth buffer."""
        look, lights = self.look, self._lights
        if colliders is not None:  # relative to the eye, like the lights
            eye = np.asarray(self._camera.position)
            a, b, r = colliders
            lights.collider_a.assign((a - eye).astype(np.float32))
            lights.collider_b.assign((b - eye).astype(np.float32))
            lights.collider_radius.assign(r.astype(np.float32))
        if self._lit:
            launch_flame_lights(self._heat_base, x, v, temperature, self._rel_offsets, lights, look.light_intensity,
                                reference_speed(self.topology.cloth), self._heat, FLICKER_DIM, FLICKER_REDDEN)
        launch_shade_ground(lights, self._view, self.ground, GROUND_ALBEDO, COLLIDER_ALBEDO, GROUND_AMBIENT,
                            self._ground, self._buffers.depth)

    def _draw_flames(self, motion: bool) -> None:
        """The flames in the renderer's mode, into the blend or colour buffers."""
        buf = self._buffers
        stages = ()
        if self.mode == "textured":
            buf.accum.zero_()
            buf.reveal.zero_()
            buf.glow.zero_()
            stages = (STAGE_BLEND,)
        elif self.mode == "cloth":
            if not self.ground:
                buf.depth.fill_(math.inf)
            buf.fragment.fill_(np.iinfo(np.int32).max)
            buf.colour.zero_()
            stages = (STAGE_DEPTH, STAGE_PICK, STAGE_SHADE)
        else:
            buf.colour.zero_()
            launch_draw_lines(buf, self._view, (*WIRE_COLOUR, 1.0))
        for stage in stages:
            launch_rasterize_triangles(buf, self._view, stage, tinted=self._tinted, depth_test=self._backdrop,
                                       motion=motion)
