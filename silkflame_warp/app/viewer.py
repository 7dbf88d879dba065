"""An interactive web viewer of a running simulation, served with viser.

``silkflame view`` (or :class:`Viewer`) starts a local web server. Any browser that reaches it
(directly, or through a forwarded port from a remote GPU machine) shows the flames and the
original program's controls, all acting on the live simulation:

* Project: Run, Pause, Reset; simulation and display frames per second; the device.
* Forces: Internal (spring constant, damping, mass, rest length) and External (buoyancy, wind on
  and off times, wind force, air drag and the air's velocity). Each slider sets one value for every flame through
  :meth:`~silkflame_warp.Simulator.set_params`, with no rebuild; a refused value (out of range, or
  an unstable time step) is reported and the slider goes back.
* Draw: wireframe, textured flames or the plain cloth, and the number of flames (a rebuild).
* Scene: load a scene file, a seed for the texture choice (a rebuild), and export to USD.
* Hand: a sphere collider put into the running scene, dragged with a transform control and sized
  with a slider; the flames bend away from it. Or, with Carry, the hand takes hold of the flame
  chosen: dragging and turning the transform control carries that flame's base, with drag on
  (:data:`~silkflame_warp.app.controller.CARRY_DRAG` where it had none), so the cloth trails.

Everything the controls do is :class:`~silkflame_warp.app.controller.ViewerController`'s (no viser
there); this module is the GUI over it: the server, the controls, and the drawing.

How the flames reach the browser: viser's updatable meshes take one colour and opacity each, and
its textured meshes are static, so neither can show alpha-textured cloth that moves. Instead, at
up to ``fps`` times a second, the project's own Warp rasteriser (:class:`~silkflame_warp.pipeline.
sim_render.SimulatorRenderer`, the same pictures as ``silkflame render``) draws the flames from each
browser's camera pose, straight from the device arrays, and the image is sent as the scene's
background. The Draw toggles pick the rasteriser's mode, as ``render --wireframe`` and
``--no-texture`` do: the cloth's quad edges, or the opaque cloth checker texture (which a
single-colour viser mesh could not show).
One image per view is all that crosses the network, whatever the number of flames.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import socket
import threading
import time
import warnings
from typing import Self

import numpy as np

from ..core.extras import missing_extra
from ..core.params import ParamError, check_int, check_real
from ..core.scene import Scene
from .controller import ViewerController, flame_counts

__all__ = ["Viewer", "flame_counts"]

_INSTALL_HINT = missing_extra("the viewer (viser)", "viewer")
log = logging.getLogger("silkflame_warp")

# (field, label, min, max, step) of each slider; "spacing" scales with the cloth's point spacing.
_INTERNAL = (
    ("stiffness", "Spring constant (N/m)", 1.0, 2000.0, 1.0),
    ("damping", "Damping (N s/m)", 0.0, 10.0, 0.01),
    ("mass", "Mass (kg)", 0.1, 50.0, 0.1),
    ("rest_length", "Rest length (m)", 0.1, 3.0, 0.01),
)
_EXTERNAL = (
    ("buoyancy", "Buoyancy (N)", -20.0, 40.0, 0.1),
    ("wind_on", "Wind on (s)", 0.0, 10.0, 0.1),
    ("wind_off", "Wind off (s)", 0.0, 20.0, 0.1),
    ("drag", "Drag (N s/m)", 0.0, 20.0, 0.1),
)
_WIND_LIMIT = 100.0
_AIR_LIMIT = 50.0


def _import_viser():
    try:
        import viser
        import viser.transforms
    except ImportError:
        raise ImportError(_INSTALL_HINT) from None
    return viser


class Viewer:
    """A web viewer that runs a simulation and draws it in the browser.

    The simulation and drawing run on a background thread; the GUI handles are attributes (for
    example :attr:`stiffness`, :attr:`run_button`, :attr:`flames`) and may be driven from Python
    through viser's API (``viewer.stiffness.value = 150.0``) as well as from the browser.

    Args:
        scene: The scene to start with.
        device: Warp device; see :func:`~silkflame_warp.resolve_device`.
        host: Address to listen on. The default, loopback, is reachable only from this machine
            (or through an SSH-forwarded port).
        port: Port to listen on; if it is taken, the next free one is used (see :attr:`port`).
            0 picks any free port.
        fps: Highest rate at which images are drawn and sent, per second.
        resolution: Height in pixels of the images drawn (at most the browser's canvas height);
            the width follows the canvas's aspect ratio.

    Raises:
        ImportError: viser is not installed.

    Example:
        >>> with Viewer(Scene.load("torch"), device="cpu", port=0) as viewer:
        ...     viewer.run_button.value = True     # as if Run were clicked
        ...     print(viewer.url)
    """

    def __init__(self, scene: Scene, device=None, host: str = "127.0.0.1", port: int = 8080,
                 fps: float = 30.0, resolution: int = 360):
        self._viser = _import_viser()
        fps = check_real("fps", fps, 0.0, lower_open=True)
        resolution = check_int("resolution", resolution, 16, 4096)
        self.controller = ViewerController(scene, device=device, say=self._say, on_rebuild=self._on_rebuild)
        self.host, self.requested_port, self.fps, self.resolution = host, int(port), float(fps), resolution
        self.server = None
        self.message = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._syncing = False
        self._renderers: dict = {}
        self._textures: dict = {}
        self._drawn: dict = {}
        self._dirty = True
        self._window = [time.monotonic(), 0, 0]  # start, frames stepped, images sent

    @property
    def sim(self):
        """The running :class:`~silkflame_warp.Simulator` (the controller's)."""
        return self.controller.sim

    @property
    def running(self) -> bool:
        """Whether the simulation is advancing."""
        return self.controller.running

    # --- lifecycle ---------------------------------------------------------------------------

    @property
    def port(self) -> int:
        """The port the server listens on (may differ from the one asked for)."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """Address of the viewer's page."""
        host = "localhost" if self.host in ("0.0.0.0", "::") else self.host
        return f"http://{host}:{self.port}"

    def start(self) -> Self:
        """Start the web server and the simulation thread. Returns ``self``."""
        if self.server is not None:
            return self
        try:  # viser would wait forever for an address it cannot bind
            with socket.create_server((self.host, 0), family=socket.AF_INET6 if ":" in self.host else socket.AF_INET):
                pass
        except OSError as e:
            raise ParamError(f"cannot listen on {self.host!r}: {e.strerror or e}") from None
        with contextlib.redirect_stdout(io.StringIO()):  # viser prints its own banner
            self.server = self._viser.ViserServer(host=self.host, port=self.requested_port, verbose=False)
        # a browser that leaves while its image is being drawn is expected, not a problem
        warnings.filterwarnings("ignore", message="Queued a BackgroundImageMessage on a closed connection")
        self.server.scene.set_up_direction("+y")
        self.server.gui.configure_theme(dark_mode=True, control_width="medium")
        self._build_gui()
        self._frame_cameras()
        self.server.on_client_connect(self._on_connect)
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="silkflame-viewer", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop the simulation thread, cancel any export (nothing half-written is left; said under the
        controls and in the ``silkflame_warp`` log, which ``silkflame view`` prints), and shut the server
        down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
        self._thread = None
        if not self.controller.close(timeout=0.0):
            log.warning(self.controller.message)
        if self.server is not None:
            with contextlib.redirect_stdout(io.StringIO()):
                self.server.stop()
            self.server = None

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    # --- GUI ---------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui, icon, control = self.server.gui, self._viser.Icon, self.controller
        with gui.add_folder("Project"):
            self.run_button = gui.add_button("Run", icon=icon.PLAYER_PLAY)
            self.pause_button = gui.add_button("Pause", icon=icon.PLAYER_PAUSE, disabled=True)
            self.reset_button = gui.add_button("Reset", icon=icon.REFRESH)
            self.sim_fps = gui.add_number("Simulation frames/s", 0.0, disabled=True)
            self.display_fps = gui.add_number("Display frames/s", 0.0, disabled=True)
            self.device_text = gui.add_text("Device", self.sim.device.alias, disabled=True)
        self.run_button.on_click(lambda _: self._set_running(True))
        self.pause_button.on_click(lambda _: self._set_running(False))
        self.reset_button.on_click(lambda _: self._reset())

        self.sliders = {}
        with gui.add_folder("Forces"):
            tabs = gui.add_tab_group()
            for tab, rows in (("Internal", _INTERNAL), ("External", _EXTERNAL)):
                with tabs.add_tab(tab):
                    for name, label, lo, hi, step in rows:
                        self.sliders[name] = gui.add_slider(label, lo, hi, step, lo)
                    if tab == "External":
                        for name, label, limit in (("wind", "Wind force (N)", _WIND_LIMIT),
                                                   ("air", "Air velocity (m/s)", _AIR_LIMIT)):
                            self.sliders[name] = gui.add_vector3(label, (0.0, 0.0, 0.0), min=(-limit,) * 3,
                                                                 max=(limit,) * 3, step=0.1)
        for name, handle in self.sliders.items():
            setattr(self, name, handle)
            handle.on_update(lambda event, name=name: self._on_param(name, event.target))

        with gui.add_folder("Draw"):
            self.wireframe = gui.add_checkbox("Wireframe", False, hint="the cloth's edges only")
            self.textured = gui.add_checkbox("Textured", bool(self.sim.scene.textured),
                                             hint="flame textures; off: the plain cloth texture")
            self.flames = gui.add_dropdown("Flames", ["1"], initial_value="1")
        self.wireframe.on_update(lambda _: self._mark_dirty())
        self.textured.on_update(lambda _: self._unless_syncing(control.set_textured, self.textured.value))
        self.flames.on_update(lambda _: self._unless_syncing(control.set_flames, int(self.flames.value)))

        with gui.add_folder("Hand"):
            self.hand = gui.add_checkbox("Hand", False, hint="a sphere in the scene: drag it to push the flames")
            self.carry = gui.add_checkbox("Carry", False, hint="the hand carries the flame below: drag and turn it")
            self.carried_flame = gui.add_number("Carried flame", 0, min=0, max=0, step=1)
            self.hand_radius = gui.add_slider("Hand radius (m)", 0.1, 5.0, 0.05, 1.0)
        for handle in (self.hand, self.carry, self.carried_flame):
            handle.on_update(lambda _: self._unless_syncing(self._on_hand))
        self.hand_radius.on_update(lambda _: self._unless_syncing(self._on_hand_radius))
        self._hand_control = None

        scene = self.sim.scene
        with gui.add_folder("Scene"):
            self.scene_path = gui.add_text("Scene file", scene.name, hint="a .toml file, or a packaged scene name")
            self.load_button = gui.add_button("Load scene")
            self.seed = gui.add_number("Seed", scene.seed, min=0, step=1, hint="picks each flame's texture")
            self.export_path = gui.add_text("Export to", f"{scene.name}.usdz", hint=".usda, .usdc, .usd or .usdz")
            self.export_frames = gui.add_number("Frames", scene.frames, min=1, step=1)
            self.export_button = gui.add_button("Export", icon=icon.DOWNLOAD)
        self.load_button.on_click(lambda _: self._on_load())
        self.seed.on_update(lambda _: self._unless_syncing(control.set_seed, int(self.seed.value)))
        self.export_button.on_click(
            lambda _: control.export(self.export_path.value.strip(), int(self.export_frames.value)))
        self.message = gui.add_markdown("")
        self._sync_gui()

    def _sync_gui(self) -> None:
        """Show the simulation's parameters, flame count, look and hand in the GUI (no callbacks)."""
        with self.controller.lock:
            self._syncing = True
            try:
                params, scene = self.sim.control.values, self.sim.scene
                spacing = float(scene.cloth.spacing)
                for name, handle in self.sliders.items():
                    value = params[name].mean(axis=0)
                    if name in ("wind", "air"):
                        handle.value = tuple(float(v) for v in value)
                        continue
                    if name == "rest_length":
                        handle.min, handle.max, handle.step = 0.1 * spacing, 3.0 * spacing, 0.01 * spacing
                    handle.min, handle.max = min(handle.min, float(value)), max(handle.max, float(value))
                    handle.value = float(value)
                counts = flame_counts(self.sim.device.is_cuda)
                options = [str(n) for n in sorted(set(counts) | {scene.n_flames})]
                if tuple(self.flames.options) != tuple(options):
                    self.flames.options = options
                self.flames.value = str(scene.n_flames)
                self.textured.value = bool(scene.textured)
                self.seed.value = scene.seed
                self.device_text.value = self.sim.device.alias
                hand, carried = self.controller.hand, self.controller.carried
                self.hand.value = hand is not None or carried is not None
                if self.hand.value:  # off, Carry says what the hand will do when it comes on
                    self.carry.value = carried is not None
                self.carried_flame.max = scene.n_flames - 1
                self.carried_flame.value = carried if carried is not None else min(
                    max(0, int(self.carried_flame.value)), scene.n_flames - 1)
                usual = self.controller.default_hand()[1]  # the range follows the flames' size, not the value
                radius = hand[1] if hand is not None else usual
                self.hand_radius.min, self.hand_radius.max = min(0.1 * usual, radius), max(3.0 * usual, radius)
                self.hand_radius.step = 0.01 * usual
                self.hand_radius.value = radius
            finally:
                self._syncing = False

    def _unless_syncing(self, action, *args) -> None:
        """Run a control's action, unless the control was set by :meth:`_sync_gui`."""
        if not self._syncing:
            action(*args)
            self._dirty = True
            self._sync_gui()  # a refused change goes back

    def _say(self, text: str, error: bool = False) -> None:
        """Show a message under the controls; errors also pop up in every browser."""
        if self.message is None:
            return
        self.message.content = f"**{text}**" if error else text
        if error and self.server is not None:
            for client in self.server.get_clients().values():
                client.add_notification("silkflame", text, color="red", auto_close_seconds=8.0)

    def _mark_dirty(self) -> None:
        self._dirty = True

    # --- actions -----------------------------------------------------------------------------

    def _set_running(self, running: bool) -> None:
        (self.controller.run if running else self.controller.pause)()
        self._reset_counters()
        self.run_button.disabled, self.pause_button.disabled = running, not running

    def _reset(self) -> None:
        self.controller.reset()
        grip = self.controller.grip
        if grip is not None and self._hand_control is not None:  # the carried flame is back where it started
            self._hand_control.position, self._hand_control.wxyz = tuple(grip[0]), tuple(np.roll(grip[1], 1))
        self._dirty = True

    def _on_param(self, name: str, handle) -> None:
        if not self._syncing and not self.controller.set_param(name, handle.value, handle.label):
            self._sync_gui()  # the slider goes back to the value in effect

    def _on_load(self) -> None:
        if self.controller.load(self.scene_path.value.strip()):
            self._syncing = True
            self.export_path.value = f"{self.sim.scene.name}.usdz"
            self.export_frames.value = self.sim.scene.frames
            self._syncing = False

    def _on_rebuild(self, reframe: bool) -> None:
        self._dirty = True
        self._remove_hand_control()
        if self.server is not None:
            self._sync_gui()
            if reframe:
                self._frame_cameras()

    def _on_hand(self) -> None:
        control = self.controller
        control.set_hand(self.hand.value, carry=int(self.carried_flame.value) if self.carry.value else None)
        self._remove_hand_control()
        hand, grip = control.hand, control.grip
        if grip is not None:  # quaternions: viser's (w, x, y, z), the package's (x, y, z, w)
            self._hand_control = self.server.scene.add_transform_controls(
                "/hand", scale=max(1.0, 2.0 * control.default_hand()[1]), position=tuple(grip[0]),
                wxyz=tuple(np.roll(grip[1], 1)))
            self._hand_control.on_update(lambda event: control.move_hand(
                event.target.position, rotation=np.roll(np.asarray(event.target.wxyz, dtype=np.float64), -1)))
        elif hand is not None:
            self._hand_control = self.server.scene.add_transform_controls(
                "/hand", scale=max(1.0, 1.5 * hand[1]), position=tuple(hand[0]), disable_rotations=True)
            self._hand_control.on_update(lambda event: control.move_hand(event.target.position))

    def _on_hand_radius(self) -> None:
        self.controller.set_hand_radius(float(self.hand_radius.value))

    def _remove_hand_control(self) -> None:
        if self._hand_control is not None:
            self._hand_control.remove()
            self._hand_control = None

    # --- the simulation and drawing loop -----------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / self.fps
        next_tick = last = time.monotonic()
        while not self._stop.wait(max(0.0, next_tick - time.monotonic())):
            next_tick = max(next_tick + period, time.monotonic())
            now = time.monotonic()
            try:
                self._tick(now - last)
            except Exception as e:  # noqa: BLE001 -- keep serving; say what went wrong and pause
                self._set_running(False)
                self._say(f"paused: {type(e).__name__}: {e}", error=True)
            last = now

    def _tick(self, elapsed: float) -> None:
        with self.controller.lock:
            stepped = self.controller.tick(elapsed)
            sent = self._draw(force=stepped > 0 or self._dirty)
            self._dirty = False
            if self.running:
                now = time.monotonic()
                self._window[1] += stepped
                self._window[2] += sent
                elapsed = now - self._window[0]
                if elapsed >= 1.0:
                    self.sim_fps.value = round(self._window[1] / elapsed, 1)
                    self.display_fps.value = round(self._window[2] / elapsed, 1)
                    self._window = [now, 0, 0]

    def _reset_counters(self) -> None:
        self._window = [time.monotonic(), 0, 0]
        self.sim_fps.value = self.display_fps.value = 0.0

    def _draw(self, force: bool) -> int:
        """Draw for every browser whose view changed (or all, with ``force``); 1 if any was drawn."""
        mode = "wireframe" if self.wireframe.value else "textured" if self.sim.scene.textured else "cloth"
        drawn = 0
        clients = self.server.get_clients()
        for client_id in set(self._drawn) - set(clients):
            del self._drawn[client_id]
        for client_id, client in clients.items():
            cam = client.camera
            key = (cam.update_timestamp, cam.image_width, cam.image_height)
            if not force and self._drawn.get(client_id) == key or cam.image_height <= 0:
                continue
            height = min(self.resolution, cam.image_height)
            width = max(1, min(16384, round(height * cam.aspect)))
            renderer = self._renderer(width, height, mode)
            renderer.camera = self._camera(cam)
            client.scene.set_background_image(renderer.render(), format="jpeg", jpeg_quality=85)
            self._drawn[client_id] = key
            drawn = 1
        return drawn

    def _renderer(self, width: int, height: int, mode: str):
        from ..pipeline.sim_render import SimulatorRenderer
        from ..textures import N_FLAME_TEXTURES, cloth_texture_path, load_texture

        key = (width, height, mode)
        if any(r.sim is not self.sim for r in self._renderers.values()):  # the hand came or went
            self._renderers.clear()
        if key not in self._renderers:
            if len(self._renderers) > 4:
                self._renderers.clear()
            if mode not in self._textures:
                paths = [cloth_texture_path()] if mode == "cloth" else range(N_FLAME_TEXTURES)
                self._textures[mode] = [load_texture(p) for p in paths]
            self._renderers[key] = SimulatorRenderer(self.sim, width, height, mode=mode, textures=self._textures[mode])
        return self._renderers[key]

    def _camera(self, cam):
        """The rasteriser's camera for a browser's view (viser's camera looks along +Z, -Y up)."""
        from ..render.camera import Camera

        rotation = self._viser.transforms.SO3(np.asarray(cam.wxyz)).as_matrix()
        position = np.asarray(cam.position, dtype=np.float64)
        distance = max(float(np.linalg.norm(np.asarray(cam.look_at) - position)), 1e-3)
        return Camera(position=position, target=position + rotation[:, 2] * distance, up=-rotation[:, 1],
                      fov_y_degrees=math.degrees(cam.fov), near=max(float(cam.near), 1e-3))

    def _on_connect(self, client) -> None:
        with self.controller.lock:
            self._frame_cameras([client])

    def _frame_cameras(self, clients=None) -> None:
        """Point the browsers' cameras (and the initial one) at the whole scene."""
        from ..render.camera import DEFAULT_FOV, Camera

        camera = Camera.for_scene(self.sim.scene, 16.0 / 9.0)
        initial = self.server.initial_camera
        initial.fov = math.radians(DEFAULT_FOV)
        initial.position, initial.look_at = camera.position, camera.target
        for client in self.server.get_clients().values() if clients is None else clients:
            with client.atomic():
                client.camera.fov = math.radians(DEFAULT_FOV)
                client.camera.up_direction = (0.0, 1.0, 0.0)
                client.camera.position = camera.position
                client.camera.look_at = camera.target
        self._dirty = True
