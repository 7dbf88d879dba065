"""The simulator: steps every flame of a scene at once on a Warp device."""

from __future__ import annotations

import copy
import dataclasses
import logging
import re

import numpy as np
import warp as wp

from ..core.memory import check_memory
from ..core.params import FlameParams, ParamError, check_int
from ..core.scene import Scene
from ..core.transforms import quat_conjugate, quat_rotate
from ..kernels import STEPPERS, world_positions
from .control import Control
from .model import Model
from .readback import ReadBack, host_copy
from .state import State

__all__ = ["MAX_STEPS_PER_CALL", "VARIANTS", "SimulationError", "Simulator", "choose_variant", "resolve_device"]

VARIANTS = tuple(STEPPERS)
"""Step implementations a :class:`Simulator` can use (:data:`~silkflame_warp.kernels.STEPPERS`);
``variant="auto"`` picks one of them."""
GRAPHS_KEPT = 8
"""On CUDA, how many distinct step counts a simulator keeps a captured graph of (see :meth:`Simulator.step`)."""
MAX_STEPS_PER_CALL = 2**31 - 1
"""The most integration steps one stepper call is given: the kernels count them in 32 bits.
:meth:`Simulator.step` advances larger counts in calls of whole frames, at most this many steps each."""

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
    if not re.fullmatch(r"cpu|cuda(:\d+)?", str(device)):
        raise ParamError(f"device {str(device)!r} is unknown: use cpu, cuda or cuda:N (devices here: {names})")
    raise ParamError(f"device {str(device)!r} is not available; available devices: {names}")


def choose_variant(scene: Scene, device: wp.context.Device, variant: str = "auto", directed: bool | None = None) -> str:
    """The step variant that runs ``scene`` on ``device`` when ``variant`` is asked for.

    ``"auto"`` is the highest-ranked variant on the device (:meth:`~silkflame_warp.kernels.Stepper.
    speed_rank`) that covers the scene: tiled on CUDA, fused on the CPU, reference for colliders or
    heat. A named variant that does not cover the scene gives way to auto's choice, said once in
    the log. ``directed``: whether the flames' control is directed (None: whether the scene is), which
    a live edit can change (:meth:`~silkflame_warp.kernels.Stepper.control_limitation`).

    Raises:
        ParamError: An unknown variant.
    """
    if variant != "auto" and variant not in STEPPERS:
        raise ParamError(f"variant = {variant!r}: must be one of {', '.join(map(repr, ('auto', *STEPPERS)))}")
    directed = scene.directed if directed is None else directed

    def limitation(cls) -> str | None:
        return cls.limitation(scene, device) or cls.control_limitation(scene.cloth.n_points, device, directed)

    if variant != "auto":
        why = limitation(STEPPERS[variant])
        if why is None:
            return variant
    covering = [cls for cls in STEPPERS.values() if limitation(cls) is None]
    best = max(covering, key=lambda cls: cls.speed_rank(device)).name
    if variant != "auto":
        log.info("%s; using the %s variant", why, best)
    return best


class Simulator:
    """Simulates every flame of a scene together on one device.

    The simulator owns the model (static), the control (what changes over time: parameters,
    colliders), the state and the clock (:attr:`frame`), and hands the stepping to a
    :class:`~silkflame_warp.kernels.Stepper` of the chosen variant
    (:data:`~silkflame_warp.kernels.STEPPERS`):

    * ``"reference"`` (:class:`~silkflame_warp.kernels.ReferenceStepper`): every feature; per
      step, one launch evaluates every spring of every flame (per edge, atomic adds), another
      integrates every point, then collider contact and temperatures; on CUDA each frame's steps
      are a captured graph.
    * ``"fused"`` (:mod:`silkflame_warp.kernels.fused`): every step of a :meth:`step` call in one
      launch, one thread per flame, which adds its springs' forces into its own force row
      without atomics (on the CPU, one launch per core, each over a slice of the flames, from as
      many host threads). The fastest variant on the CPU.
    * ``"tiled"`` (:mod:`silkflame_warp.kernels.tiled`): every step of a call in one launch, one
      thread block per flame keeping its points in shared memory, so device memory is read and
      written once per call, not once per step. The fastest variant on CUDA.

    Results of the fused and tiled variants agree with the reference's to rounding. Both cover
    the plain model only: for a scene with colliders or the heat model the simulator uses the
    reference variant instead and says so once in the log (:attr:`variant` tells which one
    runs), and a cloth too large for one block's shared memory runs the fused variant instead of
    the tiled one. The default, ``"auto"``, picks the fastest variant that covers the scene
    (:func:`choose_variant`).

    Colliders are placed before each frame, at where they are at the frame's end: keyed ones
    from their path, others where :meth:`move_collider` last put them. Their end velocities over
    the frame (displacement / frame_dt) carry and drag the points they touch. Only the control's
    device arrays are rewritten, so a captured graph stays valid.

    Args:
        scene: The flames to simulate.
        device: Where to run; see :func:`resolve_device`.
        variant: ``"auto"`` (default) or one of :data:`VARIANTS`.

    Raises:
        ParamError: An unknown variant, or a scene the device's free memory cannot hold (says how
            much it needs and how much is free).

    Example:
        >>> sim = Simulator(Scene.grid(4), device="cpu")
        >>> sim.step(100)
        >>> sim.positions().shape
        (4, 100, 3)
    """

    def __init__(self, scene: Scene, device: str | wp.context.Device | None = None, variant: str = "auto"):
        self.device = resolve_device(device)
        self.variant = choose_variant(scene, self.device, variant)
        stepper = STEPPERS[self.variant]
        self.scene = scene
        check_memory(scene.n_flames, scene.cloth.n_points, self.device, forces=stepper.uses_forces, heat=scene.heat)
        self.model = Model(scene, self.device)
        self.control = Control(self.model, scene.colliders, scene.frame_dt, scene.validated_params(), scene.curves(),
                               scene.orient)
        self.state: State = self.model.state(self.control, forces=stepper.uses_forces)
        self.frame = 0
        self._readers: dict[str, ReadBack] = {}  # CUDA: each read-back by name
        self._record()

    def _record(self) -> None:
        """Make the stepper for the control as it is (directed or not, its curve table), and forget the graphs
        of the last one."""
        self._graphs: dict[int, wp.Graph] = {}  # CUDA, a capturable stepper: a call of n steps
        self._recorded = (self.control.layout, self.control.direction)
        directed = self.control.directed
        if STEPPERS[self.variant].control_limitation(self.model.n_points, self.device, directed) is not None:
            self.variant = choose_variant(self.scene, self.device, self.variant, directed)  # a live edit made it so
            if STEPPERS[self.variant].uses_forces and not len(self.state.f):  # its steps sum forces into the state
                self.state.f = wp.empty((self.model.n_flames, self.model.n_points), dtype=wp.vec3, device=self.device)
        self._stepper = STEPPERS[self.variant](self.model, self.state, self.control, self.scene.sim_dt,
                                               before_frame=lambda k: self.control.place_colliders(self.frame + k))

    variant: str
    """The step implementation in use: one of :data:`VARIANTS`."""
    model: Model
    """The flames' static data on the device."""
    control: Control
    """What changes over time: the parameters in effect and the colliders' poses, on the device."""
    state: State
    """The flames' positions, velocities (and temperatures) on the device, and their step clock."""

    @property
    def stepper(self):
        """The :class:`~silkflame_warp.kernels.Stepper` that advances the flames."""
        return self._stepper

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
        """The parameters in effect, each as a per-flame array (copies; edit through set_params), or as its
        curve(s) where it is keyed over time."""
        keyed = {name: c for name, c in self.control.keyed.items() if name in FlameParams.field_names()}
        return FlameParams(**{**{name: value.copy() for name, value in self.control.values.items()}, **keyed})

    def set_params(self, **changes) -> None:
        """Change any :class:`FlameParams` fields; they take effect from the next frame.

        Each value is a scalar for every flame or an array with one entry per flame, or keyed over time:
        a :class:`~silkflame_warp.Curve` or a list of one per flame, read at the simulation's time
        (:attr:`time`). Nothing is rebuilt for values: the device arrays are updated in place (a curve
        that needs other room for its keys, or drag turned on or off, records the steps again).
        Validation happens before anything is written, so a rejected change leaves the running
        parameters as they were.

        Raises:
            ParamError: An unknown field, an out-of-range value, or an unstable time step.
        """
        unknown = sorted(set(changes) - set(FlameParams.field_names()))
        if unknown:
            raise ParamError(f"unknown parameter {unknown[0]!r}; allowed: {', '.join(FlameParams.field_names())}")
        params = dataclasses.replace(self.params, **changes)
        values = self.scene.resolve_params(params)
        self.control.set_values(values)
        bases = {name: c for name, c in self.control.keyed.items() if name not in FlameParams.field_names()}
        self.control.set_curves({**params.curves(), **bases})

    def move_bases(self, translation, rotation=None, flames=None) -> None:
        """Carry the bases of ``flames`` (default: every flame) to a pose at the end of the next frame.

        Over that frame each base moves along a line from where it is, and turns evenly (its Euler
        angles one by one), so its pinned row moves kinematically at every substep and the free points
        follow through their springs; with :attr:`FlameParams.drag` on, they trail. The other flames
        hold their poses. The scene's keyed motion (:attr:`~silkflame_warp.Scene.motion`) gives way to
        these poses until :meth:`reset`.

        Args:
            translation: World position of each moved base, metres: a triple for all, or one per flame.
            rotation: Each moved base's motion rotation, Euler XYZ degrees, applied after its rest
                orientation as a :class:`~silkflame_warp.Motion`'s ``rotate`` is; None keeps each one's.
            flames: Indices of the flames to move, or None for all.

        Raises:
            ParamError: Indices out of range, or values not of their shape or not finite.
        """
        self.control.move_bases(self.time, self.scene.frame_dt, translation, rotation, flames)

    @property
    def moving(self) -> bool:
        """Whether the flames have base poses to place them: their bases move, turn or are keyed over time
        (the control is directed), or stand turned (the scene's ``orient``). Exactly then
        :meth:`positions` ``(local=True)`` gives each flame's points in its own, turned frame, and writers
        store the poses beside them."""
        return self.control.directed or bool(self.scene.orient.any())

    def base_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Every flame's base now (at :attr:`time`), world space: ``(translation, rotation)``, ``(n_flames, 3)``
        float64 metres and ``(n_flames, 4)`` float64 unit quaternions ``(x, y, z, w)``. A point of
        :meth:`positions` ``(local=True)`` ``p`` is at ``translation + rotate(rotation, p)`` in the world."""
        return self.control.base_poses(self.time)  # both at one time, whatever a stepping thread has done

    def step(self, frames: int = 1) -> None:
        """Advance ``frames`` frames of ``scene.substeps`` integration steps each.

        The fused and tiled variants advance them all in one launch (fused on the CPU: one per core),
        or in launches of at most :data:`MAX_STEPS_PER_CALL` steps each for counts beyond that. On
        CUDA the call returns without waiting for the device: a call of the fused or tiled variant
        is one replay of a graph captured for its step count, and a flame that goes non-finite sets
        a flag in host memory as the device gets there, so the failure is raised by a later
        :meth:`step` or by the next :meth:`positions` or :meth:`velocities`; on the CPU, by this
        call.

        Raises:
            SimulationError: A flame's positions stopped being finite; names the flame and frame.
        """
        frames = check_int("frames", frames, 0)
        if self._recorded != (self.control.layout, self.control.direction):
            self._record()
        if self.device.is_cuda:
            self._check_finite()  # earlier calls' failures, as far as the device has got
        per_frame = self.scene.substeps
        chunk = max(1, MAX_STEPS_PER_CALL // per_frame)  # whole frames, so before_frame counts frames right
        while frames:
            n = min(frames, chunk)
            self._advance(n * per_frame)
            self.frame += n
            frames -= n
        if self.device.is_cpu:
            self._check_finite()

    def _advance(self, n_steps: int) -> None:
        """Run ``n_steps`` steps.

        On CUDA a capturable stepper's call is captured once per step count (for up to
        :data:`GRAPHS_KEPT` counts) and replayed, so a call costs one graph launch.
        """
        graph = self._graphs.get(n_steps)
        if graph is None and self.device.is_cuda and self._stepper.capturable and len(self._graphs) < GRAPHS_KEPT:
            with wp.ScopedCapture(device=self.device) as capture:
                self._stepper.step(n_steps)
            graph = self._graphs[n_steps] = capture.graph
        if graph is not None:
            wp.capture_launch(graph)
        else:
            self._stepper.step(n_steps)

    def copy(self, scene: Scene | None = None) -> Simulator:
        """A new simulator in this one's exact state, on the same device.

        It has the same parameters, positions, velocities, temperatures and clock, and its
        colliders are where this one's are now and were a frame ago (so they move on at the same
        speed), moved ones included. Stepping either leaves the other as it was.

        Args:
            scene: Simulate this scene instead: the same flames (offsets, cloth, heat) with other
                colliders or another look. Colliders are matched by index: the copy's first ones
                continue this one's, any further ones start where the scene puts them. Default: a
                shallow copy of this one's scene (its look may be changed on one without the other).

        The copy runs this one's variant where that covers its scene, else ``auto``'s choice.

        Raises:
            ValueError: ``scene`` is not of the same flames.
        """
        scene = copy.copy(self.scene) if scene is None else scene
        variant = self.variant if STEPPERS[self.variant].covers(scene, self.device) else "auto"
        other = Simulator(scene, device=self.device, variant=variant)
        other.control.set_values(scene.resolve_params(self.params))
        other.control.set_curves(self.control.keyed)
        other.control.continue_bases(self.control)
        other.state.assign(self.state)
        other.frame = self.frame
        other.control.continue_colliders(self.control)
        return other

    def reset(self) -> None:
        """Return every flame to its rest pose and the clock to zero, and the bases to the scene's motion.
        Parameters are kept."""
        params = {name: c for name, c in self.control.keyed.items() if name in FlameParams.field_names()}
        motion = {name: c for name, c in self.scene.curves().items() if name in ("path", "rotate")}
        self.control.set_curves({**params, **motion})
        self.control.reset_bases()
        self.model.reset_state(self.state, self.control)
        self.frame = 0
        self.control.reset_colliders()

    def collider_geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the colliders are now (at :attr:`time`), world space.

        Returns:
            ``(a, b, radius)``: ``(n_colliders, 3)`` float64 segment ends (a = b = centre for a
            sphere) and ``(n_colliders,)`` float64 radii.
        """
        return self.control.collider_geometry()

    def move_collider(self, index: int, *, center=None, a=None, b=None, radius=None) -> None:
        """Move collider ``index`` (one without a path); it is there from the end of the next frame.

        Over that frame it sweeps from where it was, with the velocity that takes, so it pushes
        and drags the cloth it meets. Give ``center`` for a sphere, ``a`` and/or ``b`` for a
        capsule, and optionally a new ``radius``. :meth:`reset` puts it back.

        Raises:
            ParamError: No such collider, one that follows a path, or an invalid value.
        """
        self.control.move_collider(index, center=center, a=a, b=b, radius=radius)

    def temperatures(self) -> np.ndarray:
        """Point temperatures above the surrounding air, ``(n_flames, n_points)`` float32, kelvins.

        All zero when the scene's heat model is off.
        """
        if not self.scene.heat:
            return np.zeros((self.n_flames, self.model.n_points), np.float32)
        return self._read("temperature", self.state.temperature)

    def positions(self, local: bool = False) -> np.ndarray:
        """Point positions as a NumPy array of shape ``(n_flames, n_points, 3)``, float32, metres: the caller's
        own, which no later call changes (on CUDA, usually the pinned host memory the device wrote, lent
        until no array holds it, rather than a copy: :mod:`~silkflame_warp.sim.readback`).

        Args:
            local: Return positions in each flame's own frame (its base at the origin, turned with it: for a
                flame that never turns, the exact float32 simulation values) instead of world space (the
                base's translation added, in float64; see :meth:`base_poses`).
        """
        if local and not self.moving:
            return self._read("x", self.state.x)
        if local:
            _, rotation = self.base_poses()
            return quat_rotate(quat_conjugate(rotation)[:, None, :], self._read("x", self.state.x)).astype(np.float32)
        if self.device.is_cpu:
            return (self.state.x.numpy() + self.control.base.numpy()[:, None, :]).astype(np.float32)
        return self._read("world", self.state.x, fill=self._add_bases)  # on CUDA, added on the device

    def _add_bases(self, world: wp.array) -> None:
        """``world = x + base``, on the device, a number a lane."""
        flat = world.view(wp.float32).flatten()
        wp.launch(world_positions, dim=flat.shape, inputs=[self.control.base, 3 * self.model.n_points,
                  self.state.x.view(wp.float32).flatten()], outputs=[flat], device=self.device)

    def velocities(self) -> np.ndarray:
        """Point velocities, ``(n_flames, n_points, 3)`` float32, m/s."""
        return self._read("v", self.state.v)

    def _read(self, name: str, array: wp.array, fill=None) -> np.ndarray:
        """A host array of ``array``, or of what ``fill(out)`` writes into ``out`` (an array of its shape), that
        only the caller holds: on CUDA a read of the :class:`~.readback.ReadBack` made at the first read of
        ``name`` (the pinned memory the device wrote, lent, or a copy of it). The device having caught up,
        every earlier non-finite failure is raised here (:class:`SimulationError`).
        """
        if self.device.is_cpu:
            return host_copy(array)
        if name not in self._readers:
            self._readers[name] = ReadBack(array, fill)
        host = self._readers[name].read()
        self._check_finite()
        return host

    def _check_finite(self) -> None:
        """Raise :class:`SimulationError` if a flame has gone non-finite.

        The kernel that records a failure also sets the state's one host-visible flag
        (:attr:`~silkflame_warp.sim.state.State.failed`), so the host looks at one number without a
        copy or a wait: on CUDA :meth:`step` sees what the device has reached by then, a read-back
        (:meth:`positions`, :meth:`velocities`, :meth:`temperatures`) everything, having waited
        for the device anyway. Only a raised flag has the flames' own steps read (after the device
        has finished, so the earliest failure is named).
        """
        if not self.state.failed_host[0]:
            return
        first = self.state.first_nonfinite.numpy()
        bad = np.flatnonzero(first != State.NO_STEP)
        if bad.size:
            flame = int(bad[np.argmin(first[bad])])
            frame = int(first[flame]) // self.scene.substeps + 1
            raise SimulationError(
                f"flame {flame} became non-finite in frame {frame} (t = {frame * self.scene.frame_dt:g} s); "
                "lower frame_dt or raise substeps"
            )
