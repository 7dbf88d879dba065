"""What changes over time while a batch of flames runs: :class:`Control`.

Beside the static :class:`~.model.Model` and the :class:`~.state.State` the steps advance (as
Newton keeps ``Model``, ``State`` and ``Control``), the control holds every input set from
outside the physics as time goes on, on the device.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from ..core.params import Collider, Curve, ParamError, check_int, check_real
from ..core.transforms import IDENTITY, euler_xyz, quat_multiply
from ..kernels import flame_inputs
from ..kernels.direct import INTERP_CODES, SLOT, Curves

__all__ = ["Control"]

HEAT_FIELDS = ("heat_base", "heat_rise", "cooling", "cooling_height", "heat_gain")
"""The heat model's per-flame parameters (:class:`~silkflame_warp.FlameParams`), arrays of the control's."""
COLLIDER_ARRAYS = ("collider_a", "collider_b", "collider_radius", "collider_va", "collider_vb")
"""The control's per-collider device arrays."""


def _stack(geometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``[(a, b, radius), ...]`` as ``(a, b, radius)`` arrays, ``(n, 3)``, ``(n, 3)`` and ``(n,)``."""
    if not geometry:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return tuple(np.array([g[k] for g in geometry]) for k in range(3))


class Control:
    """Every input of a batch of flames that changes while they run, on the device.

    Three kinds:

    * the per-flame parameter values in effect (:attr:`values`, live edits through
      :meth:`set_values`) and their device arrays, which every step reads (through :attr:`flames`
      and the arrays themselves);
    * everything keyed over time (:attr:`curves`): parameter curves and the flames' base motion,
      with each flame's rest orientation. The steps evaluate them on the device at every step's
      time (:mod:`silkflame_warp.kernels.direct`), so a call of many frames is still one launch and a
      captured graph keeps replaying; :meth:`move_bases` keys the next frame's pose live;
    * the colliders' poses: before each frame :meth:`place_colliders` puts every collider where it
      is at the frame's end (a keyed one from its path, another where :meth:`move_collider` last
      put it) and gives its ends the velocity that takes over the frame.

    Every device array is written in place, so the launches the steppers record and the CUDA graphs
    the simulator captures stay valid, except the curve table when a change needs other room for its
    keys: :attr:`layout` then counts up, and the simulator records its steps again.

    Args:
        model: The flames' :class:`~.model.Model` (its device, batch, cloth and heat switch).
        colliders: The scene's colliders, world space; their number is fixed for the control's life.
        frame_dt: Seconds per frame: a collider's end velocity is its displacement over a frame
            divided by it.
        values: The per-flame parameter values to start with, validated and resolved by the scene
            (:meth:`~silkflame_warp.Scene.validated_params`).
        curves: What is keyed over time, by what it drives (:meth:`~silkflame_warp.Scene.curves`).
        orient: ``(n_flames, 3)`` rest orientation of each base, Euler XYZ degrees (None: upright).

    Attributes:
        device: The Warp device holding the arrays.
        values: The parameter values in effect, each an ``(n_flames,)`` array (``(n_flames, 3)``
            for wind), as :meth:`~silkflame_warp.FlameParams.resolve` gives them. Read-only: write
            through :meth:`set_values`.
        stiffness: ``(n_flames,)`` vec3 spring constants (structural, shear, flexion), N/m.
        rest_length: ``(n_flames,)`` vec3 rest lengths (structural, shear, flexion), metres.
        damping: ``(n_flames,)`` float32 spring damping, N s/m.
        inv_mass: ``(n_flames,)`` float32 inverse point mass, 1/kg.
        buoyancy: ``(n_flames,)`` float32 upward force per point, N.
        wind: ``(n_flames,)`` vec3 wind force per point while on, N.
        wind_on, wind_off, phase: ``(n_flames,)`` float32 wind schedule, seconds.
        friction: ``(n_flames,)`` float32 collider friction coefficient.
        heat_base, heat_rise, cooling, cooling_height, heat_gain: ``(n_flames,)`` float32 heat
            model parameters; ``(0,)`` without the heat model.
        flames: The per-flame arrays every step variant reads, as one
            :class:`~silkflame_warp.kernels.FlameInputs` struct (views of the arrays above).
        n_colliders: Number of colliders.
        collider_a, collider_b: ``(n_colliders,)`` vec3d world segment ends (a = b: a sphere).
        collider_radius: ``(n_colliders,)`` float32 radii, metres.
        collider_va, collider_vb: ``(n_colliders,)`` vec3 world velocities of the ends over the
            coming frame, m/s.
        drag: ``(n_flames,)`` float32 air drag, N s/m; air: ``(n_flames,)`` vec3 air velocity, m/s.
        curves: The curve table the directed steps read (:class:`~silkflame_warp.kernels.direct.Curves`).
        turn: ``(n_flames,)`` quat, each base's rotation (after a reset, and for the reference variant
            at the end of each step: it writes this, ``shift`` and ``base`` as it goes).
        shift: ``(n_flames,)`` vec3, each base's move over the last step, metres.
        base: ``(n_flames,)`` vec3d, each base's world translation now: its offset plus its motion's path,
            kept by the directed steps (each call starts from it and leaves it at its end).
        directed: Whether the steps must evaluate curves, moving bases or drag.
        layout: Counts the curve table's reallocations.
    """

    def __init__(self, model, colliders: tuple[Collider, ...], frame_dt: float, values: dict[str, np.ndarray],
                 curves: dict | None = None, orient: np.ndarray | None = None):
        self.device = model.device
        self._topology, self._heat = model.topology, model.heat
        n = model.n_flames
        with wp.ScopedDevice(self.device):
            self.stiffness = wp.empty(n, dtype=wp.vec3)
            self.rest_length = wp.empty(n, dtype=wp.vec3)
            for name in ("damping", "inv_mass", "buoyancy", "wind_on", "wind_off", "phase", "friction", "drag"):
                setattr(self, name, wp.empty(n, dtype=float))
            self.wind = wp.empty(n, dtype=wp.vec3)
            self.air = wp.empty(n, dtype=wp.vec3)
            self.turn = wp.empty(n, dtype=wp.quat)
            self.shift = wp.zeros(n, dtype=wp.vec3)
            self.base = wp.array(model.offsets, dtype=wp.vec3d)
            for name in HEAT_FIELDS:
                setattr(self, name, wp.empty(n if model.heat else 0, dtype=float))
            self.n_colliders = c = len(colliders)
            self.collider_a = wp.zeros(c, dtype=wp.vec3d)
            self.collider_b = wp.zeros(c, dtype=wp.vec3d)
            self.collider_radius = wp.zeros(c, dtype=float)
            self.collider_va = wp.zeros(c, dtype=wp.vec3)
            self.collider_vb = wp.zeros(c, dtype=wp.vec3)
        self.flames = flame_inputs(self)
        self.values: dict[str, np.ndarray] = {}
        self.set_values(values)
        self.n_flames, self.offsets = n, model.offsets
        self._turned = orient is not None and bool(np.any(orient))  # else every rest orientation is the identity
        self._orient = euler_xyz(orient) if self._turned else np.broadcast_to(IDENTITY, (n, 4))
        self.layout, self.curves, self._packed = 0, Curves(), None
        self.set_curves(curves or {})
        self.reset_bases()
        self._colliders, self._frame_dt = tuple(colliders), float(frame_dt)
        self._collider_base = [(*(np.array(e) for e in c.ends), float(c.radius)) for c in self._colliders]
        self.reset_colliders()

    # --- parameters ----------------------------------------------------------------------------

    def set_values(self, values: dict[str, np.ndarray]) -> None:
        """Write per-flame parameter values, validated and resolved by the scene
        (:meth:`~silkflame_warp.Scene.resolve_params`), into the device arrays in place."""
        self.stiffness.assign(np.stack([values["stiffness"], values["shear_stiffness"], values["flexion_stiffness"]],
                                       axis=1))
        self.rest_length.assign(self._topology.rest_lengths(values["rest_length"]))
        self.inv_mass.assign(1.0 / values["mass"])
        for name in ("damping", "buoyancy", "wind", "wind_on", "wind_off", "phase", "friction", "drag", "air"):
            getattr(self, name).assign(values[name])
        for name in HEAT_FIELDS if self._heat else ():
            getattr(self, name).assign(values[name])
        self.values = values

    @property
    def keyed(self) -> dict:
        """What is keyed over time now, by what it drives (as :meth:`set_curves` takes it; a copy)."""
        return dict(self._curves)

    @property
    def direction(self) -> int:
        """What the steps must evaluate (:mod:`~silkflame_warp.kernels.direct`): 0 nothing beyond the plain
        model, 1 curves or moving bases, 2 air drag too. Each has step kernels of its own."""
        dragged = bool(self.values["drag"].any()) or "drag" in self._curves
        return 2 if dragged else int(bool(self._curves))

    @property
    def directed(self) -> bool:
        """Whether the steps must evaluate curves, moving bases or drag (:attr:`direction` > 0)."""
        return self.direction > 0

    # --- curves and bases ----------------------------------------------------------------------

    def set_curves(self, curves: dict) -> None:
        """Key these over time, by what they drive (:data:`~silkflame_warp.kernels.direct.SLOTS`): each a
        :class:`~silkflame_warp.Curve` for every flame or a tuple of one (or None) per flame. What is not
        named is not keyed. The bases take their pose at the current time (:meth:`reset_bases`)."""
        self._curves = {name: curves[name] for name in SLOT if name in curves}
        self._pack()

    def _curve_lists(self) -> list[list[tuple[int, Curve]]] | list[tuple[int, Curve]]:
        """The curves of each flame as ``(slot, curve)``: one list for every flame when none is per flame."""
        shared = [(SLOT[n], c) for n, c in self._curves.items() if isinstance(c, Curve)]
        own = [(SLOT[n], c) for n, c in self._curves.items() if isinstance(c, tuple)]
        if not own:
            return shared
        return [shared + [(slot, c[f]) for slot, c in own if c[f] is not None] for f in range(self.n_flames)]

    def _pack(self) -> None:
        """The curve table on the device, from :attr:`_curves`: written in place when its shape is the same,
        else reallocated (and :attr:`layout` counts up)."""
        lists = self._curve_lists()
        per_flame = bool(lists) and isinstance(lists[0], list)
        table: dict[int, int] = {}  # id(curve) -> its row: flames that share a curve share its keys
        rows: list[tuple[int, Curve]] = []
        for slot, curve in (item for items in (lists if per_flame else [lists]) for item in items):
            if id(curve) not in table:
                table[id(curve)] = len(rows)
                rows.append((slot, curve))
        if per_flame:
            counts = np.array([len(items) for items in lists], dtype=np.int32)
            first = (np.cumsum(counts) - counts).astype(np.int32)
            order = np.array([table[id(c)] for items in lists for _, c in items], dtype=np.int64)
        else:
            counts = np.full(self.n_flames, len(rows), np.int32)
            first = np.zeros(self.n_flames, np.int32)
            order = np.arange(len(rows), dtype=np.int64)
        n_keys = np.array([len(c.times) for _, c in rows], dtype=np.int32)
        key_first = (np.cumsum(n_keys) - n_keys).astype(np.int32)
        values, slopes = [], []
        for slot, curve in rows:
            scale = np.pi / 180.0 if slot == SLOT["rotate"] else 1.0
            for array, out in ((curve.values, values), (curve.slopes(), slopes)):
                wide = np.zeros((len(curve.times), 3))
                wide[:, : (array.shape[1] if array.ndim == 2 else 1)] = array.reshape(len(curve.times), -1) * scale
                out.append(wide)
        host = dict(
            flame_range=(np.stack([first, counts], axis=1), wp.vec2i),
            slot=(np.array([rows[i][0] for i in order], np.int32), wp.int32),
            interp=(np.array([INTERP_CODES[rows[i][1].interp] for i in order], np.int32), wp.int32),
            key_range=(np.stack([key_first, n_keys], axis=1)[order], wp.vec2i),
            key_t=(np.concatenate([c.times for _, c in rows]) if rows else np.zeros(0), wp.float64),
            key_v=(np.concatenate(values) if rows else np.zeros((0, 3)), wp.vec3d),
            key_m=(np.concatenate(slopes) if rows else np.zeros((0, 3)), wp.vec3d),
            orient=(self._orient.astype(np.float32), wp.quat),
        )
        shapes = {name: a.shape for name, (a, _) in host.items()}
        if self._packed != shapes:
            for name, (array, dtype) in host.items():
                setattr(self.curves, name, wp.array(array, dtype=dtype, device=self.device))
            self._packed = shapes
            self.layout += 1
        else:
            for name, (array, _) in host.items():
                getattr(self.curves, name).assign(array)

    def curves_slice(self, lo: int, hi: int) -> Curves:
        """The curve table of flames ``lo`` to ``hi``: views of the per-flame arrays, the rest shared."""
        out = Curves()
        for name in Curves.vars:
            array = getattr(self.curves, name)
            setattr(out, name, array[lo:hi] if name in ("flame_range", "orient") else array)
        return out

    def base_poses(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Every flame's base at time ``t``, world space: ``(translation, rotation)``, ``(n_flames, 3)`` float64
        metres (its offset plus its motion's path) and ``(n_flames, 4)`` float64 unit quaternions ``(x, y, z,
        w)`` (its motion's rotation after its rest orientation), evaluated on the host as the steps do."""
        if "rotate" not in self._curves and not self._turned:  # the identity, without a million products of it
            return self.base_translation(t), self._orient
        return self.base_translation(t), quat_multiply(euler_xyz(self._at("rotate", t)), self._orient)

    def base_translation(self, t: float) -> np.ndarray:
        """Every base's world translation at time ``t``: ``(n_flames, 3)`` float64, its offset plus its path."""
        return self.offsets + self._at("path", t)

    def _at(self, name: str, t: float) -> np.ndarray:
        """``(n_flames, 3)`` float64 value at ``t`` of the curve(s) keying ``name`` (zeros where none)."""
        curve = self._curves.get(name)
        if isinstance(curve, Curve):
            return np.broadcast_to(curve(t), (self.n_flames, 3))
        out = np.zeros((self.n_flames, 3))
        for f, c in enumerate(curve or ()):
            if c is not None:
                out[f] = c(t)
        return out

    def reset_bases(self, t: float = 0.0) -> None:
        """Write every base's pose at time ``t`` into :attr:`turn` and :attr:`base` (and no move into
        :attr:`shift`): where the rest pose is laid out (:meth:`~.model.Model.reset_state`)."""
        translation, rotation = self.base_poses(t)
        self.turn.assign(rotation.astype(np.float32))
        self.base.assign(translation)
        self.shift.zero_()

    def continue_bases(self, other: Control) -> None:
        """Take the bases' poses where ``other``'s are now (the same flames), to step on from there."""
        for name in ("base", "turn", "shift"):
            wp.copy(getattr(self, name), getattr(other, name))

    def move_bases(self, t: float, frame_dt: float, translation, rotation=None, flames=None) -> None:
        """Key the bases of ``flames`` (default: all) to reach ``translation`` (world, metres) and ``rotation``
        (Euler XYZ degrees; None keeps each one's) at ``t + frame_dt``, from where they are at ``t``, along a
        line; every other base holds its pose. The keyed motion of every base is then replaced by these keys.

        Raises:
            ParamError: Flames out of range, or values not of their shape or not finite.
        """
        n = self.n_flames
        chosen = np.arange(n) if flames is None else np.asarray(flames)
        if chosen.dtype.kind not in "iu" or chosen.ndim != 1 or (chosen.size and not 0 <= chosen.min()
                                                                   <= chosen.max() < n):
            raise ParamError(f"flames = {flames!r}: must be flame indices 0..{n - 1}")
        path_now, rotate_now = self._at("path", t), self._at("rotate", t)
        path_next, rotate_next = path_now.copy(), rotate_now.copy()
        for name, value, out, base in (("translation", translation, path_next, self.offsets),
                                       ("rotation", rotation, rotate_next, None)):
            if value is None:
                continue
            arr = np.asarray(value, dtype=np.float64) if np.asarray(value).dtype.kind in "iuf" else None
            if arr is None or arr.shape not in ((3,), (len(chosen), 3)) or not np.isfinite(arr).all():
                raise ParamError(f"{name} = {value!r}: must be three finite numbers, or one triple per flame moved "
                                 f"({len(chosen)})")
            out[chosen] = arr - (base[chosen] if base is not None else 0.0)
        times = (t, t + check_real("frame_dt", frame_dt, 0.0, lower_open=True))
        self._curves["path"], self._curves["rotate"] = (
            tuple(Curve(times, np.stack([now[f], nxt[f]])) for f in range(n))
            for now, nxt in ((path_now, path_next), (rotate_now, rotate_next)))
        self._pack()

    # --- colliders -----------------------------------------------------------------------------

    def reset_colliders(self) -> None:
        """Every collider back where it starts (t = 0, moved ones included), at rest."""
        self._target = [self._collider_at(i, 0.0) for i in range(self.n_colliders)]
        self._now = _stack(self._target)
        self._moving = True
        self.place_colliders(None)

    def _collider_at(self, index: int, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        a, b, r = self._collider_base[index]
        shift = self._colliders[index].translation(t)
        return a + shift, b + shift, r

    def place_colliders(self, frame: int | None) -> None:
        """Put the colliders where they are at the end of frame ``frame`` (None: where they are now, at
        rest), with their ends' velocities over that frame. Device arrays are written only when
        something moved or stopped."""
        if not self.n_colliders:
            return
        if frame is not None:
            t = (frame + 1) * self._frame_dt
            for i, collider in enumerate(self._colliders):
                if collider.path is not None:
                    self._target[i] = self._collider_at(i, t)
        a, b, r = _stack(self._target)
        old_a, old_b, old_r = self._now
        dt = self._frame_dt
        va, vb = ((a - old_a) / dt, (b - old_b) / dt) if frame is not None else (np.zeros_like(a),) * 2
        moving = bool(va.any() or vb.any())
        if moving or self._moving or not np.array_equal(r, old_r):
            self.collider_a.assign(a)
            self.collider_b.assign(b)
            self.collider_radius.assign(r)
            self.collider_va.assign(va.astype(np.float32))
            self.collider_vb.assign(vb.astype(np.float32))
        self._moving = moving
        self._now = (a, b, r)

    def move_collider(self, index: int, *, center=None, a=None, b=None, radius=None) -> None:
        """Put collider ``index`` (one without a path) there from the end of the next frame; see
        :meth:`~silkflame_warp.Simulator.move_collider`.

        Raises:
            ParamError: No such collider, one that follows a path, or an invalid value.
        """
        if not self.n_colliders:
            raise ParamError("collider index: this scene has no colliders")
        index = check_int("collider index", index, 0, self.n_colliders - 1)
        collider = self._colliders[index]
        if collider.path is not None:
            raise ParamError(f"collider {index} follows its path keys; only colliders without a path can be moved")
        ends = dict(center=center) if collider.type == "sphere" else dict(a=a, b=b)
        if collider.type == "sphere" and (a is not None or b is not None):
            raise ParamError(f"collider {index} is a sphere: move it with center, not a or b")
        if collider.type == "capsule" and center is not None:
            raise ParamError(f"collider {index} is a capsule: move it with a and b, not center")
        old_a, old_b, old_r = self._target[index]
        current = dict(center=old_a, a=old_a, b=old_b)
        moved = Collider(type=collider.type, radius=old_r if radius is None else radius,
                         **{k: current[k] if v is None else v for k, v in ends.items()})
        self._target[index] = (*(np.array(e) for e in moved.ends), float(moved.radius))

    def collider_geometry(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where the colliders are now, world space: ``(a, b, radius)``, copies, as
        :meth:`~silkflame_warp.Simulator.collider_geometry` returns them."""
        return tuple(g.copy() for g in self._now)

    def continue_colliders(self, other: Control) -> None:
        """Continue ``other``'s colliders, matched by index: the first ones are where ``other``'s are now
        and were a frame ago (so they move on at the same speed), moved ones included; any further
        ones stay where they start."""
        k = min(self.n_colliders, other.n_colliders)
        self._target[:k] = other._target[:k]
        self._now = tuple(np.concatenate([theirs[:k], mine[k:]]) for theirs, mine in zip(other._now, self._now))
        self._moving = other._moving or self.n_colliders > k
        for name in COLLIDER_ARRAYS if k else ():
            wp.copy(getattr(self, name), getattr(other, name), count=k)
