"""The interface every step variant implements, and the reference variant.

A stepper advances a model's flames in its state, in place, under its control (the inputs that
change over time: parameters, colliders): :meth:`Stepper.step` takes a number of integration
steps and runs them however the variant likes (one launch per kernel per step, one launch for all
of them...), advancing ``state.clock`` by as many. Before each frame (every ``model.substeps``
steps of a call) it calls the ``before_frame`` hook it was made with, which is where the
simulator places the colliders; a variant that does not cover colliders may skip it.
:meth:`Stepper.covers` says whether a variant can step a scene on a device, and
:meth:`Stepper.speed_rank` how ``variant="auto"`` ranks it there.

:data:`silkflame_warp.kernels.STEPPERS` lists every variant by name. To add one, write a
:class:`Stepper` subclass (in its own module beside this one) and add it to that table: the
simulator, ``auto``, the command line's ``--variant``, the bench and the tests read the table.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import ClassVar

import warp as wp

from .collide import collide_points, launch_collide_points
from .direct import apply_control, launch_apply_control
from .heat import launch_update_heat, update_heat
from .integrate import advance_clock, integrate_points, launch_advance_clock, launch_integrate_points
from .springs import eval_spring_forces, launch_eval_spring_forces


def _no_hook(frame: int) -> None:
    pass


class Stepper:
    """One way of advancing every flame of a model: the interface of every step variant.

    Args:
        model: The model (:class:`~silkflame_warp.sim.model.Model`).
        state: Its state, stepped in place (made with ``model.state(control, forces=cls.uses_forces)``).
        control: The inputs that change over time (:class:`~silkflame_warp.sim.control.Control`),
            read by every step; rewritten in place between calls, never reallocated.
        dt: Seconds per step.
        before_frame: Called as ``before_frame(k)`` before the k-th frame of a :meth:`step` call
            (frames of ``model.substeps`` steps), by the variants that cover colliders.
    """

    name: ClassVar[str]
    """The variant's name in :data:`~silkflame_warp.kernels.STEPPERS` (``Simulator(variant=...)``)."""
    uses_forces: ClassVar[bool] = True
    """Whether the variant needs the state's per-point force array (``State.f``)."""
    capturable: ClassVar[bool] = False
    """Whether a :meth:`step` call is device work alone, with nothing done on the host between its
    launches, so that on CUDA the simulator may capture a whole call in a graph and replay it."""

    def __init__(self, model, state, control, dt: float, before_frame: Callable[[int], None] | None = None):
        self.model, self.state, self.control, self.dt = model, state, control, float(dt)
        self.before_frame = before_frame or _no_hook

    @classmethod
    def limitation(cls, scene, device: wp.context.Device) -> str | None:
        """Why this variant cannot step ``scene`` on ``device`` (one line for the log), or None if it can."""
        return None

    @classmethod
    def control_limitation(cls, n_points: int, device: wp.context.Device, directed: bool) -> str | None:
        """Why this variant cannot step flames of ``n_points`` points on ``device`` once their control is
        ``directed`` or not (a live edit can make it so), or None if it can."""
        return None

    @classmethod
    def covers(cls, scene, device: wp.context.Device) -> bool:
        """Whether this variant can step ``scene`` on ``device``."""
        return cls.limitation(scene, device) is None

    @classmethod
    def speed_rank(cls, device: wp.context.Device) -> int:
        """How fast this variant is on ``device`` among the others: ``auto`` picks the highest-ranked
        variant that covers the scene."""
        return 0

    @classmethod
    def kernels(cls, topology, direction: int = 0) -> list[wp.Kernel]:
        """The kernels this variant launches for a cloth of ``topology`` (to compile them ahead), for a
        ``direction`` (:attr:`~silkflame_warp.sim.control.Control.direction`: 0 plain, 1 with moving bases or
        curves, 2 also with air drag; :mod:`.direct`)."""
        raise NotImplementedError

    def step(self, n_steps: int) -> None:
        """Advance every flame by ``n_steps`` steps, and the clock with them."""
        raise NotImplementedError


class RecordedStepper(Stepper):
    """Base of the variants that run every step of a call in launches recorded once, whose first
    input is the step count, followed by the clock's launch.

    A subclass records its launches with ``wp.launch(..., record_cmd=True)`` (inputs: the step
    count, 0 until a call sets it, first) and hands them to :meth:`_use`; several launches run at
    once, each from its own host thread (a CPU launch does not hold Python's global interpreter
    lock). Control and state arrays are rewritten in place elsewhere, so the launches stay valid.
    """

    capturable = True

    @classmethod
    def step_kernel(cls, topology, direction: int = 0) -> wp.Kernel:
        """The many-step kernel for a cloth of ``topology`` and a ``direction``."""
        raise NotImplementedError

    @classmethod
    def kernels(cls, topology, direction: int = 0) -> list[wp.Kernel]:
        return [cls.step_kernel(topology, direction), advance_clock]

    def _use(self, launches: list) -> None:
        self._launches = launches
        self._pool = ThreadPoolExecutor(len(launches)) if len(launches) > 1 else None

    def _launches_for(self, n_steps: int) -> list:
        """The recorded launches that run a call of ``n_steps`` steps (all of them, unless a variant chooses)."""
        return self._launches

    def step(self, n_steps: int) -> None:
        """Advance every flame by ``n_steps`` steps and the clock with them."""
        if n_steps <= 0:
            return
        launches = self._launches_for(n_steps)
        for launch in launches:
            launch.set_param_at_index(0, int(n_steps))
        if self._pool is None:
            launches[0].launch()
        else:
            for done in [self._pool.submit(launch.launch) for launch in launches]:
                done.result()
        launch_advance_clock(self.model, self.state, n_steps)


def covers_plain_model_only(name: str, scene) -> str | None:
    """The limitation of a variant that steps the plain model only: no colliders, no heat model."""
    if scene.heat or scene.colliders:
        return f"the {name} variant covers neither colliders nor the heat model"
    return None


class ReferenceStepper(Stepper):
    """The reference variant: every model feature, a few launches per step.

    A step (with moving bases, curves or drag, first :func:`~.direct.apply_control`) zeroes the forces,
    evaluates every spring of every flame in one launch (per edge, atomic adds), integrates every point of
    every flame in another, then (when the scene has them) resolves collider contact and updates temperatures,
    and advances the clock. On CUDA the steps of a frame are captured once as a graph and replayed. Colliders
    are placed by the ``before_frame`` hook, which rewrites only the control's device arrays, so the graph
    stays valid. A call of a step count that is not a whole number of frames runs the remainder without the
    hook.
    """

    name = "reference"

    def __init__(self, model, state, control, dt: float, before_frame: Callable[[int], None] | None = None):
        super().__init__(model, state, control, dt, before_frame)
        self._graph = None

    @classmethod
    def kernels(cls, topology, direction: int = 0) -> list[wp.Kernel]:
        return [eval_spring_forces, integrate_points, collide_points, update_heat, advance_clock,
                *([apply_control] if direction else [])]

    def step(self, n_steps: int) -> None:
        """Advance every flame by ``n_steps`` steps, frame by frame, and the clock with them."""
        frames, rest = divmod(int(n_steps), self.model.substeps)
        for k in range(frames):
            self.before_frame(k)
            if self.model.device.is_cuda:
                if self._graph is None:
                    with wp.ScopedCapture(device=self.model.device) as capture:
                        self._steps(self.model.substeps)
                    self._graph = capture.graph
                wp.capture_launch(self._graph)
            else:
                self._steps(self.model.substeps)
        self._steps(rest)

    def _steps(self, n: int) -> None:
        model, state, control = self.model, self.state, self.control
        for _ in range(n):
            if control.directed:
                launch_apply_control(model, state, control, self.dt)
            state.f.zero_()
            launch_eval_spring_forces(model, state, control)
            launch_integrate_points(model, state, control, self.dt)
            launch_collide_points(model, state, control)
            if model.heat:
                launch_update_heat(model, state, control, self.dt)
            launch_advance_clock(model, state)
