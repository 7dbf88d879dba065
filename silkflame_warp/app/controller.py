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
from one place to the next over the frame and pushes the cloth it meets.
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
from ..io.publish import USD_SUFFIXES, AssetHold, check_output_path, hold
from ..sim.simulator import SimulationError, Simulator

__all__ = ["ViewerController", "flame_counts", "hold_file"]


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


def _per_flame(value: np.ndarray, n_flames: int) -> np.ndarray:
    """A per-flame array repeated (or cut) cyclically to ``n_flames`` entries."""
    return value[np.arange(n_flames) % len(value)]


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
        """Every flame at rest, the clock at zero; parameters are kept (and the hand where it is)."""
        with self.lock:
            self.sim.reset()
            self._owed = 0.0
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
            params = FlameParams(**{k: _per_flame(v, n) for k, v in self.sim.control.values.items()})
            # everything else of the scene (time step, look, heat, colliders, a motion or orientation common to
            # every flame) carries over
            orient = old.orient[0] if (old.orient == old.orient[0]).all() else None
            motion = None if isinstance(old.motion, tuple) else old.motion
            return self._rebuild(lambda: dataclasses.replace(
                old, offsets=grid_offsets(n, _separation(old.offsets), old.cloth), params=params, textures=None,
                orient=orient, motion=motion), reframe=True)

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
            self._hand = self._hand_place = None
        if self._on_rebuild is not None:
            self._on_rebuild(reframe)
        flames = f"{scene.n_flames} flame{'s' if scene.n_flames != 1 else ''}"
        self.say(f"{scene.name}: {flames}, t = 0")
        return True

    # --- the hand ------------------------------------------------------------------------------

    @property
    def hand(self) -> tuple[np.ndarray, float] | None:
        """``(centre, radius)`` of the hand, world metres, or None while it is off."""
        with self.lock:
            return None if self._hand_place is None else (self._hand_place[0].copy(), self._hand_place[1])

    def default_hand(self) -> tuple[np.ndarray, float]:
        """Where the hand appears: in front of the flames (+Z), half-way up, a fifth of a flame tall."""
        cloth, offsets = self.sim.scene.cloth, self.sim.scene.offsets
        height = (cloth.height - 1) * float(cloth.spacing)
        radius = 0.2 * height
        centre = np.array([offsets[:, 0].mean(), offsets[:, 1].mean() + 0.5 * height,
                           offsets[:, 2].max() + 0.2 * height + 1.5 * radius])
        return centre, radius

    def set_hand(self, on: bool) -> None:
        """Put the hand (a sphere collider) into the running scene, or take it out; the flames keep
        their state, and the scene's own colliders theirs."""
        with self.lock:
            if bool(on) == (self._hand is not None):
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
        self.say("hand: drag the sphere to push the flames" if on else "hand: off")

    def move_hand(self, centre) -> None:
        """Put the hand's centre at ``centre`` (world metres) from the next display frame on."""
        with self.lock:
            if self._hand_place is not None:
                self._hand_place = (np.array(centre, dtype=np.float64), self._hand_place[1])

    def set_hand_radius(self, radius: float) -> None:
        """Size the hand: its radius, metres."""
        with self.lock:
            if self._hand_place is not None:
                self._hand_place = (self._hand_place[0], float(radius))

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
