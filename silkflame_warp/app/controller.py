"""What the viewer does, without its GUI: run, pause, reset, parameters, flames, the hand, export, frames.

:class:`ViewerController` holds the running :class:`~silkflame_warp.Simulator` and every action the
viewer's controls trigger; it has no web server and no viser dependency, so it can be driven and
tested from Python alone. :class:`~silkflame_warp.app.viewer.Viewer` is a thin viser GUI over it.
Every action takes the controller's lock, so the GUI's callbacks and the frame loop's thread may
call it at once.

The hand: :meth:`ViewerController.set_hand` puts a sphere collider into the running scene (the
flames keep their state), which :meth:`~ViewerController.move_hand` and
:meth:`~ViewerController.set_hand_radius` move and size; the frame loop hands the latest place to
:meth:`~silkflame_warp.Simulator.move_collider` before every display frame, so the sphere sweeps
from one place to the next over the frame and pushes the cloth it meets. Or the hand carries a
flame (``set_hand(True, carry=flame)``): it grips the flame's base where it is, and from then on
the frame loop hands each of its frames a step of the way to the hand's pose
(:meth:`~silkflame_warp.Simulator.move_bases`), so the base travels and turns with the hand and
the cloth, with drag on (:data:`CARRY_DRAG`), trails behind it.
"""

from __future__ import annotations

import dataclasses
import os
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..core.params import Collider, FlameParams, ParamError, check_int
from ..core.scene import Scene, grid_offsets
from ..core.transforms import euler_xyz, quat_conjugate, quat_euler_xyz, quat_multiply
from ..io.publish import USD_SUFFIXES, AssetHold, check_output_path, hold
from ..sim.simulator import SimulationError, Simulator

__all__ = ["CARRY_DRAG", "ViewerController", "flame_counts", "hold_file"]

CARRY_DRAG = 2.0
"""Air drag, N s/m, that carrying a flame turns on for it where it has none, so that it trails: at a
walking pace of 3 m/s it leans a default flame's points (6 N of buoyancy) about 45 degrees."""


def flame_counts(cuda: bool) -> list[int]:
    """Choices of the number of flames: 1, 4, 9 ... 144 as in the report, and more on CUDA."""
    counts = [k * k for k in range(1, 13)]
    return counts + [256, 1024, 4096, 16384] if cuda else counts


def _separation(offsets: np.ndarray) -> float | None:
    """Distance between neighbouring flames of a grid layout, or None to use the default."""
    for axis in (0, 2):
        values = np.unique(np.round(offsets[:, axis], 9))
        if len(values) > 1:
            return float(np.diff(values).min())
    return None


def _per_flame(value, n_flames: int):
    """A per-flame array, or tuple (of curves or motions), repeated (or cut) cyclically to ``n_flames``
    entries; anything else (one value for every flame) as it is."""
    if isinstance(value, tuple):
        return tuple(value[i % len(value)] for i in range(n_flames))
    if isinstance(value, np.ndarray):
        return value[np.arange(n_flames) % len(value)]
    return value


def check_export_path(path: str | os.PathLike, frames: int) -> Path:
    """Check, before any work, that an export of ``frames`` frames can be written to ``path``.

    Raises:
        ParamError: Fewer than 1 frame, not a USD file name, or a folder that cannot be written.
    """
    check_int("frames", frames, 1)
    return check_output_path(path, USD_SUFFIXES, "export")


class ViewerController:
    """The running simulation and the viewer's actions on it, with no GUI.

    Args:
        scene: The scene to start with.
        device: Warp device; see :func:`~silkflame_warp.resolve_device`.
        say: Called as ``say(text, error)`` with every message an action gives (default: none);
            the last one is also kept in :attr:`message`.
        on_rebuild: Called as ``on_rebuild(reframe)`` after the simulator was replaced by one of
            a new scene (flame count, seed, scene file); ``reframe``: the layout changed.

    Attributes:
        sim: The running simulator (replaced by a rebuild).
        running: Whether the frame loop advances the simulation.
        message: The last message.
        lock: Held by every action; hold it to read ``sim`` consistently from another thread.
    """

    def __init__(self, scene: Scene, device=None, say: Callable[[str, bool], None] | None = None,
                 on_rebuild: Callable[[bool], None] | None = None):
        self.sim = Simulator(scene, device=device)
        self.running = False
        self.message = ""
        self.lock = threading.RLock()
        self._say_to = say
        self._on_rebuild = on_rebuild
        self._owed = 0.0
        self._stop = threading.Event()
        self.export_thread: threading.Thread | None = None
        self._hand: int | None = None  # the hand's collider index while it is on
        self._hand_place: tuple[np.ndarray, float] | None = None
        self._carried: int | None = None  # the flame the hand carries
        self._grip: tuple[np.ndarray, np.ndarray] | None = None  # the hand's pose while it carries
        self._sent: tuple[np.ndarray, np.ndarray] | None = None  # the carried base's last pose, Euler degrees

    def say(self, text: str, error: bool = False) -> None:
        """Give a message (see ``say`` in the constructor)."""
        self.message = text
        if self._say_to is not None:
            self._say_to(text, error)

    # --- run, pause, reset, parameters --------------------------------------------------------

    def run(self) -> None:
        """Let the frame loop advance the simulation in real time."""
        self._set_running(True)

    def pause(self) -> None:
        """Stop advancing the simulation."""
        self._set_running(False)

    def _set_running(self, running: bool) -> None:
        with self.lock:
            self.running = running
            self._owed = 0.0

    def reset(self) -> None:
        """Every flame at rest, the clock at zero, the bases where the scene puts them; parameters are kept (and
        the hand where it is, or, carrying a flame, gripping it where it is now)."""
        with self.lock:
            self.sim.reset()
            self._owed = 0.0
            if self._carried is not None:
                self._grip_flame()
        self.say("reset: every flame at rest, t = 0")

    def set_param(self, name: str, value, label: str | None = None) -> bool:
        """Set one :class:`~silkflame_warp.FlameParams` field for every flame; False (and an error
        message) if refused, the running value then unchanged."""
        with self.lock:
            try:
                self.sim.set_params(**{name: value})
            except ParamError as e:
                self.say(f"not applied: {e}", error=True)
                return False
        self.say(f"{label or name}: {value}")
        return True

    def set_textured(self, textured: bool) -> None:
        """Draw (and export) flame textures, or the plain cloth texture: the simulation goes on in a copy
        of the running one whose scene says so (a scene is not edited once a simulator is built on it)."""
        with self.lock:
            if bool(textured) != self.sim.scene.textured:
                scene = dataclasses.replace(self.sim.scene, textured=bool(textured), params=self.sim.params)
                self.sim = self.sim.copy(scene)

    # --- rebuilds: flame count, seed, scene file -----------------------------------------------

    def set_flames(self, n: int) -> bool:
        """Rebuild with ``n`` flames on a grid, keeping the parameters in effect and the rest of the scene."""
        with self.lock:
            old = self.sim.scene
            if n == old.n_flames:
                return True
            kept = self.sim.params
            params = FlameParams(**{k: _per_flame(getattr(kept, k), n) for k in FlameParams.field_names()})
            # everything else of the scene (time step, look, heat, colliders, orientations, motion) carries over
            return self._rebuild(lambda: dataclasses.replace(
                old, offsets=grid_offsets(n, _separation(old.offsets), old.cloth), params=params, textures=None,
                orient=_per_flame(old.orient, n), motion=_per_flame(old.motion, n), shot=None), reframe=True)

    def set_seed(self, seed: int) -> bool:
        """Rebuild with another seed (each flame's texture), keeping the parameters in effect."""
        with self.lock:
            old = self.sim.scene
            if seed == old.seed:
                return True
            params = self.sim.params
            return self._rebuild(lambda: dataclasses.replace(old, seed=seed, textures=None, params=params),
                                 reframe=False)

    def load(self, source: str | os.PathLike) -> bool:
        """Replace the scene by a scene file, or a packaged scene by name."""
        return self._rebuild(lambda: Scene.load(source), reframe=True)

    def _rebuild(self, make_scene, reframe: bool) -> bool:
        """Replace the simulator with one of a new scene (at t = 0); on a bad scene, keep the old one."""
        with self.lock:
            try:
                scene = make_scene()
                self.sim = Simulator(scene, device=self.sim.device)
            except ParamError as e:
                self.say(f"not applied: {e}", error=True)
                return False
            self._owed = 0.0
            self._hand = self._hand_place = self._carried = self._grip = self._sent = None
        if self._on_rebuild is not None:
            self._on_rebuild(reframe)
        flames = f"{scene.n_flames} flame{'s' if scene.n_flames != 1 else ''}"
        self.say(f"{scene.name}: {flames}, t = 0")
        return True

    # --- the hand ------------------------------------------------------------------------------

    @property
    def hand(self) -> tuple[np.ndarray, float] | None:
        """``(centre, radius)`` of the hand's sphere, world metres, or None while it is off or carries a flame."""
        with self.lock:
            return None if self._hand_place is None else (self._hand_place[0].copy(), self._hand_place[1])

    @property
    def carried(self) -> int | None:
        """The flame the hand carries, or None."""
        return self._carried

    @property
    def grip(self) -> tuple[np.ndarray, np.ndarray] | None:
        """While the hand carries a flame, its pose: ``(translation, rotation)``, world metres and a unit
        quaternion ``(x, y, z, w)``, where the carried base goes (see :meth:`move_hand`); else None."""
        with self.lock:
            return None if self._grip is None else (self._grip[0].copy(), self._grip[1].copy())

    def default_hand(self) -> tuple[np.ndarray, float]:
        """Where the hand appears: in front of the flames (+Z), half-way up, a fifth of a flame tall."""
        cloth, bases = self.sim.scene.cloth, self.sim.base_poses()[0]
        height = (cloth.height - 1) * float(cloth.spacing)
        radius = 0.2 * height
        centre = np.array([bases[:, 0].mean(), bases[:, 1].mean() + 0.5 * height,
                           bases[:, 2].max() + 0.2 * height + 1.5 * radius])
        return centre, radius

    def set_hand(self, on: bool, carry: int | None = None) -> bool:
        """Put the hand into the running scene, or take it out; the flames keep their state, and the scene's
        own colliders theirs.

        Args:
            on: The hand is in the scene.
            carry: None: the hand is a sphere collider that pushes the cloth. A flame's index: the hand
                grips that flame's base where it is now and carries it (:meth:`move_hand`), with drag
                turned on for it (to :data:`CARRY_DRAG`) where it has none, so it trails.

        Returns:
            False (and an error message) if ``carry`` names no flame, the hand then as it was.
        """
        with self.lock:
            n = self.sim.n_flames
            if carry is not None and not (isinstance(carry, (int, np.integer)) and 0 <= carry < n):
                self.say(f"not applied: carry = {carry!r}: must be a flame index 0..{n - 1}, or none", error=True)
                return False
            carry = int(carry) if on and carry is not None else None
            self._set_sphere(bool(on) and carry is None)
            if carry == self._carried:
                return True
            self._carried = carry
            self._grip = self._sent = None
            if carry is not None:
                self._grip_flame()
                self._drag_on(carry)
        if carry is not None:
            self.say(f"hand: carrying flame {carry}; drag the control to move and turn it")
        else:
            self.say("hand: drag the sphere to push the flames" if on else "hand: off")
        return True

    def _set_sphere(self, on: bool) -> None:
        """Put the hand's sphere collider in or take it out (a copy of the simulator, its state kept)."""
        if on == (self._hand is not None):
            return
        scene = self.sim.scene
        if on:
            centre, radius = self._hand_place or self.default_hand()
            colliders = (*scene.colliders, Collider(type="sphere", radius=radius, center=centre))
        else:
            colliders = tuple(c for i, c in enumerate(scene.colliders) if i != self._hand)
        self.sim = self.sim.copy(dataclasses.replace(scene, colliders=colliders, params=self.sim.params))
        self._hand = len(colliders) - 1 if on else None
        self._hand_place = (np.array(centre, dtype=np.float64), float(radius)) if on else None

    def _grip_flame(self) -> None:
        """Take hold of the carried flame's base where it is now: the hand's pose and the last pose sent."""
        f = self._carried
        translation, rotation = (pose[f] for pose in self.sim.base_poses())
        self._grip = (translation, rotation)
        self._sent = (translation.copy(), self._motion_angles(f))

    def _motion_angles(self, flame: int) -> np.ndarray:
        """Euler XYZ degrees of ``flame``'s base's motion rotation now (applied after its rest orientation)."""
        curve = self.sim.control.keyed.get("rotate")
        if isinstance(curve, tuple):
            curve = curve[flame]
        return np.zeros(3) if curve is None else np.asarray(curve(self.sim.time), dtype=np.float64)

    def _drag_on(self, flame: int) -> None:
        """Turn on drag (:data:`CARRY_DRAG`) for ``flame`` if it has none and drag is not keyed."""
        drag = self.sim.params.drag
        if isinstance(drag, np.ndarray) and drag[flame] == 0.0:
            drag = drag.copy()
            drag[flame] = CARRY_DRAG
            try:
                self.sim.set_params(drag=drag)
            except ParamError as e:
                self.say(f"drag not turned on: {e}", error=True)

    def move_hand(self, centre, rotation=None) -> None:
        """Put the hand at ``centre`` (world metres) from the next display frame on: its sphere's centre, or,
        carrying a flame, where the flame's base goes, turned to ``rotation`` (a unit quaternion ``(x, y,
        z, w)``, the base's whole rotation, its rest orientation included; None keeps the last)."""
        with self.lock:
            if self._grip is not None:
                turn = self._grip[1] if rotation is None else np.asarray(rotation, dtype=np.float64)
                self._grip = (np.array(centre, dtype=np.float64), turn / np.linalg.norm(turn))
            elif self._hand_place is not None:
                self._hand_place = (np.array(centre, dtype=np.float64), self._hand_place[1])

    def set_hand_radius(self, radius: float) -> None:
        """Size the hand's sphere: its radius, metres."""
        with self.lock:
            if self._hand_place is not None:
                self._hand_place = (self._hand_place[0], float(radius))

    def _carry(self, frames: int) -> None:
        """Step ``frames`` frames, the carried base moving an equal step of the way to the hand's pose in each
        (a base already there holds it: its last key)."""
        f = self._carried
        orient = euler_xyz(self.sim.scene.orient[f])
        turn = quat_euler_xyz(quat_multiply(self._grip[1], quat_conjugate(orient)), near=self._sent[1])
        start = self._sent
        if np.array_equal(self._grip[0], start[0]) and np.allclose(turn, start[1], rtol=0.0, atol=1e-9):
            self.sim.step(frames)
            return
        for k in range(1, frames + 1):
            s = k / frames
            self._sent = (start[0] + s * (self._grip[0] - start[0]), start[1] + s * (turn - start[1]))
            self.sim.move_bases(self._sent[0], self._sent[1], flames=[f])
            self.sim.step(1)

    # --- the frame loop --------------------------------------------------------------------------

    def tick(self, elapsed: float) -> int:
        """One display frame, ``elapsed`` wall seconds after the last: while running, advance the
        simulation in real time (at most a tenth of a second per tick), the hand moved first.

        Returns:
            The frames stepped.
        """
        with self.lock:
            if not self.running:
                return 0
            frame_dt = self.sim.scene.frame_dt
            self._owed = min(self._owed + elapsed / frame_dt, max(1, round(0.1 / frame_dt)))
            stepped = int(self._owed)
            if stepped:
                self._owed -= stepped
                if self._hand is not None:
                    centre, radius = self._hand_place
                    self.sim.move_collider(self._hand, center=centre, radius=radius)
                if self._carried is not None:
                    self._carry(stepped)
                else:
                    self.sim.step(stepped)
            return stepped

    # --- export --------------------------------------------------------------------------------

    def export(self, path: str | os.PathLike, frames: int) -> bool:
        """Export ``frames`` frames from now to a USD file, on a thread, from a copy of the running
        simulation (which runs on). The path is checked first; False (and an error message) if
        it cannot be written or an export is already running."""
        if self.export_thread is not None and self.export_thread.is_alive():
            self.say("an export is already running", error=True)
            return False
        try:
            path = check_export_path(path, frames)
        except ParamError as e:
            self.say(f"not exported: {e}", error=True)
            return False
        with self.lock:
            copy = self.sim.copy()
        self._stop.clear()
        self.export_thread = threading.Thread(target=self._export, args=(copy, path, frames),
                                              name="silkflame-export", daemon=True)
        self.export_thread.start()
        return True

    def _export(self, copy: Simulator, path: Path, frames: int) -> None:
        from ..pipeline.export import simulate

        def progress(done: int, total: int) -> None:
            if self._stop.is_set():
                raise _Cancelled
            if done % 50 == 0:
                self.say(f"exporting {path}: {done}/{total} frames")

        start = copy.time
        try:
            stats = simulate(copy, frames, out=path, progress=progress)
        except _Cancelled:
            self.say(f"export to {path} cancelled: nothing was written", error=True)
            return
        except (ParamError, SimulationError, OSError) as e:
            self.say(f"not exported: {e}", error=True)
            return
        self.say(f"wrote {stats.path}: {frames + 1} frames from t = {start:g} s")

    def close(self, timeout: float | None = None) -> bool:
        """Finish the export that is running, if any, then return.

        Args:
            timeout: Seconds to wait for it (None: however long it takes). One still running then is
                cancelled, leaving nothing half-written and any previous file as it was, and the
                controller says so (``export to PATH cancelled: nothing was written``).

        Returns:
            False if an export was cancelled, else True.
        """
        thread, self.export_thread = self.export_thread, None
        if thread is None:
            return True
        thread.join(timeout=timeout)
        finished = not thread.is_alive()
        if not finished:
            self._stop.set()
            thread.join()  # the frame it is on, then it removes what it wrote
        return finished


class _Cancelled(Exception):
    """Raised in an export's progress callback when :meth:`ViewerController.close` cancels it."""


def hold_file(path: str | os.PathLike) -> AssetHold:
    """Keep the side files of an exported file while a viewer shows it: the textures and value clips of a
    ``.usda``/``.usdc``/``.usd`` file, the atlases and preview of a flipbook (its sidecar or atlas path).

    Later exports or bakes to ``path`` then leave them in place, as they leave a live export's,
    until :meth:`~silkflame_warp.io.publish.AssetHold.release` (or the end of a ``with`` block, or of
    the process). Take the hold before opening the file.

    Raises:
        ParamError: ``path`` is neither a USD file with side files nor a flipbook.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in (".usda", ".usdc", ".usd"):
        from ..io.usd import _export_ids

        return hold(path, _export_ids)
    if suffix in (".json", ".png"):
        from ..pipeline.flipbook.book import sidecar_path
        from ..pipeline.flipbook.commit import sidecar_bake_ids

        return hold(sidecar_path(path), sidecar_bake_ids)
    raise ParamError(f"hold {path}: unknown kind of file {suffix or '(no suffix)'!r}; a file with side files is "
                     ".usda, .usdc, .usd, or a flipbook's .json or .png")
