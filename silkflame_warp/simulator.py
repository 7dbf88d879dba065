"""The simulator: steps every flame of a scene at once on a Warp device."""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import warp as wp

from .kernels import launch_advance_clock, launch_eval_spring_forces, launch_integrate_points
from .model import Model, State
from .params import FlameParams, ParamError
from .scene import Scene

__all__ = ["SimulationError", "Simulator", "resolve_device"]

log = logging.getLogger("silkflame_warp")


class SimulationError(RuntimeError):
    """The simulation produced non-finite positions."""


def resolve_device(device: str | wp.context.Device | None = None) -> wp.context.Device:
    """The Warp device to run on.

    Args:
        device: ``"cpu"``, ``"cuda"``, ``"cuda:N"``, a Warp device, or ``None`` for the first CUDA
            device when one is present and the CPU otherwise (said once in the log).

    Raises:
        ParamError: The device does not exist here.
    """
    if device is None:
        if wp.is_cuda_available():
            return wp.get_device("cuda:0")
        log.info("no CUDA device available; running on the CPU")
        return wp.get_device("cpu")
    if not (str(device).startswith("cuda") and not wp.is_cuda_available()):
        try:
            return wp.get_device(device)
        except (RuntimeError, ValueError):
            pass
    names = ", ".join(d.alias for d in wp.get_devices())
    raise ParamError(f"device {str(device)!r} is not available; available devices: {names}")


def _host_copy(array: wp.array) -> np.ndarray:
    """A NumPy copy of ``array`` (on the CPU device, ``numpy()`` is a view of live memory)."""
    host = array.numpy()
    return host.copy() if array.device.is_cpu else host


class Simulator:
    """Simulates every flame of a scene together on one device.

    One step evaluates every spring of every flame in one launch (per edge, atomic adds) and
    integrates every point of every flame in another. On CUDA the substeps of a frame are captured
    once as a graph and replayed.

    Args:
        scene: The flames to simulate.
        device: Where to run; see :func:`resolve_device`.

    Example:
        >>> sim = Simulator(Scene.grid(4), device="cpu")
        >>> sim.step(100)
        >>> sim.positions().shape
        (4, 100, 3)
    """

    def __init__(self, scene: Scene, device: str | wp.context.Device | None = None):
        self.device = resolve_device(device)
        self.scene = scene
        self.model = Model(scene, self.device)
        self.state: State = self.model.state()
        self.frame = 0
        self._graph = None

    @property
    def n_flames(self) -> int:
        """Number of flames."""
        return self.model.n_flames

    @property
    def time(self) -> float:
        """Simulated time since the last reset, seconds."""
        return self.frame * self.scene.frame_dt

    @property
    def params(self) -> FlameParams:
        """The parameters in effect, each as a per-flame array (copies; edit through set_params)."""
        return FlameParams(**{name: value.copy() for name, value in self.model.params.items()})

    def set_params(self, **changes) -> None:
        """Change any :class:`FlameParams` fields; they take effect from the next frame.

        Each value is a scalar for every flame or an array with one entry per flame. Nothing is
        rebuilt: the device arrays are updated in place. Validation happens before anything is
        written, so a rejected change leaves the running parameters as they were.

        Raises:
            ParamError: An unknown field, an out-of-range value, or an unstable time step.
        """
        unknown = sorted(set(changes) - set(FlameParams.field_names()))
        if unknown:
            raise ParamError(f"unknown parameter {unknown[0]!r}; allowed: {', '.join(FlameParams.field_names())}")
        self.model.set_params(dataclasses.replace(self.params, **changes))

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames of ``scene.substeps`` integration steps each.

        Raises:
            SimulationError: A flame's positions stopped being finite; names the flame and frame.
        """
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 0:
            raise ParamError(f"frames = {frames!r}: must be an integer >= 0")
        for _ in range(frames):
            if self.device.is_cuda:
                if self._graph is None:
                    with wp.ScopedCapture(device=self.device) as capture:
                        self._simulate_frame()
                    self._graph = capture.graph
                wp.capture_launch(self._graph)
            else:
                self._simulate_frame()
        self.frame += frames
        self._check_finite()

    def reset(self) -> None:
        """Return every flame to its rest pose and the clock to zero. Parameters are kept."""
        self.model.reset_state(self.state)
        self.frame = 0

    def positions(self, local: bool = False) -> np.ndarray:
        """Point positions as a NumPy array of shape ``(n_flames, n_points, 3)``, float32, metres.

        Args:
            local: Return positions in each flame's local frame (exact float32 simulation values)
                instead of world space (local plus the flame's offset).
        """
        if local:
            return _host_copy(self.state.x)
        return (self.state.x.numpy() + self.model.offsets[:, None, :]).astype(np.float32)

    def velocities(self) -> np.ndarray:
        """Point velocities, ``(n_flames, n_points, 3)`` float32, m/s."""
        return _host_copy(self.state.v)

    def _simulate_frame(self) -> None:
        model, state = self.model, self.state
        for _ in range(self.scene.substeps):
            state.f.zero_()
            launch_eval_spring_forces(model, state)
            launch_integrate_points(model, state, self.scene.sim_dt)
            launch_advance_clock(model, state)

    def _check_finite(self) -> None:
        first = self.state.first_nonfinite.numpy()
        bad = np.flatnonzero(first != State.NO_STEP)
        if bad.size:
            flame = int(bad[np.argmin(first[bad])])
            frame = int(first[flame]) // self.scene.substeps + 1
            raise SimulationError(
                f"flame {flame} became non-finite in frame {frame} (t = {frame * self.scene.frame_dt:g} s); "
                "lower frame_dt or raise substeps"
            )
