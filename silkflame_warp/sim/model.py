"""Static device data of a batch of flames: :class:`Model`.

Batch layout: every flame shares one cloth topology, so per-point arrays are 2-D,
``(n_flames, n_points)``, and per-flame arrays are 1-D, ``(n_flames,)``. Positions are kept
relative to each flame's base, in world axes; the base's translation (its offset, plus its
motion's path) places it in the world only on output, so a flame's float32 precision does not
depend on where the layout puts it or how far it is carried.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..core.memory import host_visible
from ..core.scene import Scene
from ..core.topology import Topology
from ..kernels import launch_set_rest_pose
from .state import State

__all__ = ["Model"]


class Model:
    """Everything about a batch of flames that does not change while they run: static after build.

    Built once from a :class:`~silkflame_warp.Scene`. What changes over time (the parameters in
    effect, the colliders' poses) is the :class:`~silkflame_warp.sim.control.Control`'s, and the
    flames' motion the :class:`~silkflame_warp.sim.state.State`'s.

    Attributes:
        topology: The shared cloth grid.
        device: The Warp device holding the arrays.
        n_flames, n_points, n_springs: Batch size, points per flame, springs per flame.
        heat: Whether the scene's heat model is on (temperatures in the state, heat parameters in
            the control).
        substeps: Integration steps per frame.
        offsets: ``(n_flames, 3)`` float64 world position of each flame's local origin (host).
        springs: ``(n_springs,)`` vec2i spring endpoints (point indices within a flame).
        spring_kind: ``(n_springs,)`` int32 spring family.
        point_free: ``(n_points,)`` float32, 0 for pinned points, 1 otherwise.
        rest_points: ``(n_points,)`` vec3 rest pose in the flame's local frame, metres.
        offsets_device: ``(n_flames,)`` vec3d flame offsets on the device, for collider contact.
    """

    def __init__(self, scene: Scene, device: wp.context.Device):
        self.topology = topo = Topology.build(scene.cloth)
        self.device = device
        self.n_flames = scene.n_flames
        self.n_points = topo.n_points
        self.n_springs = topo.n_springs
        self.heat = bool(scene.heat)
        self.substeps = scene.substeps
        self.offsets = scene.offsets
        with wp.ScopedDevice(device):
            self.springs = wp.array(topo.springs, dtype=wp.vec2i)
            self.spring_kind = wp.array(topo.spring_kind, dtype=wp.int32)
            self.point_free = wp.array((~topo.pinned).astype(np.float32), dtype=float)
            self.rest_points = wp.array(topo.rest_points.astype(np.float32), dtype=wp.vec3)
            self.offsets_device = wp.array(self.offsets, dtype=wp.vec3d)

    def state(self, control, forces: bool = True) -> State:
        """Allocate a new state at rest (:meth:`reset_state`).

        Args:
            control: The flames' control (:class:`~silkflame_warp.sim.control.Control`): the
                temperatures at rest are its base temperatures.
            forces: Allocate the per-point force array, ``f`` (a step variant that needs none
                passes False: 12 bytes a point less).
        """
        n, p = self.n_flames, self.n_points
        failed, failed_host = host_visible(1, wp.int32, self.device)
        with wp.ScopedDevice(self.device):
            s = State(  # reset_state fills every array
                x=wp.empty((n, p), dtype=wp.vec3),
                v=wp.empty((n, p), dtype=wp.vec3),
                f=wp.empty((n if forces else 0, p), dtype=wp.vec3),
                temperature=wp.empty((n if self.heat else 0, p), dtype=float),
                clock=wp.empty(1, dtype=wp.int64),
                first_nonfinite=wp.empty(self.n_flames, dtype=wp.int64),
                failed=failed,
                failed_host=failed_host.numpy(),
            )
        self.reset_state(s, control)
        return s

    def reset_state(self, state: State, control) -> None:
        """Put ``state`` back at rest and its clock at zero, in place: every flame at the cloth's rest
        pose turned as ``control`` has its base now (:meth:`~.control.Control.reset_bases`), velocities
        zero, the base row at ``control``'s base temperature and the rest cold."""
        launch_set_rest_pose(self, state, control)
        state.v.zero_()
        state.f.zero_()
        if self.heat:
            t = np.zeros((self.n_flames, self.n_points), np.float32)
            t[:, self.topology.pinned] = control.values["heat_base"][:, None]
            state.temperature.assign(t)
        state.clock.zero_()
        state.first_nonfinite.fill_(State.NO_STEP)
        wp.synchronize_device(self.device)  # nothing still running may set the flag after it is cleared
        state.failed_host[0] = 0
