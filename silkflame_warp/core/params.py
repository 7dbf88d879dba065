"""The model's parameters, with units, defaults from the original program, and validation.

Units throughout: metres, seconds, kilograms, newtons. Y is up.

Two kinds of parameters:

* :class:`Cloth` fixes the topology every flame of a scene shares (grid size, point spacing, which
  spring families exist). Changing it means building a new scene.
* :class:`FlameParams` holds the dynamics. Each field is a scalar, applied to every flame, or an
  array with one entry per flame (for ``wind``, shape ``(n_flames, 3)``), or keyed over time: a
  :class:`Curve` for every flame or a list of one per flame. These can change between frames of a
  running simulation (:meth:`silkflame_warp.Simulator.set_params`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["COLLIDER_TYPES", "INTERPOLATIONS", "MAX_CLOTH_POINTS", "Cloth", "Collider", "Curve", "FlameParams",
           "Motion", "ParamError", "broadcast_params", "check_int", "check_real"]


MAX_CLOTH_POINTS = 2**22
"""The most points one flame's cloth may have (a 2048 x 2048 grid)."""
MAX_CLOTH_SIZE = 1e30
"""The cloth's width and height must stay below this many metres: positions and the spring
forces computed from them are float32."""
FLOAT32_MAX = float(np.finfo(np.float32).max)
"""The device computes in float32: every parameter's magnitude must stay below this."""


class ParamError(ValueError):
    """A parameter, scene value or option outside its allowed range.

    The message names the field, the offending value and what is allowed.
    """


def _named(name: str, value: Any) -> str:
    """How a message shows a value: ``--flag value`` for a command-line flag, ``field = value`` otherwise."""
    return f"{name} {value!r}" if name.startswith("--") else f"{name} = {value!r}"


def check_int(name: str, value: Any, lower: int, upper: int | None = None) -> int:
    """``value`` as an int, or a :class:`ParamError` naming ``name`` unless ``lower <= value (<= upper)``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lower \
            or (upper is not None and value > upper):
        allowed = f">= {lower} and <= {upper:,}" if upper is not None else f">= {lower}"
        raise ParamError(f"{_named(name, value)}: must be an integer {allowed}")
    return int(value)


def check_real(name: str, value: Any, lower: float = -math.inf, upper: float = math.inf, *,
               lower_open: bool = False, upper_open: bool = True, unit: str = "") -> float:
    """``value`` as a float, or a :class:`ParamError` naming ``name`` unless it is a finite real number
    within the bounds.

    Args:
        name: The field or flag the message names.
        value: The value to check: an int or float (not a boolean, not a string).
        lower, upper: The bounds; infinite bounds only require the value to be finite.
        lower_open, upper_open: Whether a bound itself is excluded (``> lower``, ``< upper``).
        unit: Said after the range, e.g. ``"metres"``.
    """
    ok = _is_real(value) and math.isfinite(float(value))
    if ok:
        v = float(value)
        ok = (v > lower if lower_open else v >= lower) and (v < upper if upper_open else v <= upper)
    if not ok:
        bounds = [f"{'>' if lower_open else '>='} {lower:g}"] if math.isfinite(lower) else []
        bounds += [f"{'<' if upper_open else '<='} {upper:g}"] if math.isfinite(upper) else []
        allowed = " and ".join(bounds) + (f" ({unit})" if unit else "")
        raise ParamError(f"{_named(name, value)}: must be a finite number {allowed}".rstrip())
    return float(value)


@dataclass(frozen=True)
class Cloth:
    """The grid of point masses that makes one flame; shared by all flames of a scene.

    Points lie in the flame's local XY plane, ``width`` across (X) and ``height`` up (Y), centred
    on X = 0 with the bottom row at Y = 0. The bottom row is pinned.

    Attributes:
        width: Points across, at least 2.
        height: Points up, at least 2; ``width * height`` at most 4,194,304 (:data:`MAX_CLOTH_POINTS`).
        spacing: Distance between neighbouring points at rest, metres.
        shear: Add diagonal (shear) springs between the corners of each grid cell (Provot 1995).
        flexion: Add flexion springs joining points two apart along rows and columns.
    """

    width: int = 10
    height: int = 10
    spacing: float = 1.0
    shear: bool = False
    flexion: bool = False

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            object.__setattr__(self, name, check_int(f"cloth.{name}", getattr(self, name), 2))
        if self.width * self.height > MAX_CLOTH_POINTS:
            raise ParamError(f"cloth.width x cloth.height = {self.width} x {self.height} = "
                             f"{self.width * self.height:,} points: at most {MAX_CLOTH_POINTS:,} points a flame")
        check_real("cloth.spacing", self.spacing, 0.0, lower_open=True, unit="metres")
        if float(self.spacing) * max(self.width, self.height) >= MAX_CLOTH_SIZE:
            raise ParamError(f"cloth.spacing = {self.spacing!r}: a {self.width} x {self.height} cloth must be smaller "
                             f"than {MAX_CLOTH_SIZE:g} m, as positions are float32")
        for name in ("shear", "flexion"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ParamError(f"cloth.{name} = {getattr(self, name)!r}: must be true or false")

    @property
    def n_points(self) -> int:
        """Point masses per flame."""
        return self.width * self.height


@dataclass
class FlameParams:
    """Dynamics of a flame. Each field: a scalar for all flames, or one value per flame.

    Defaults reproduce the original program (10 ms step, k = 100, damping 0.1, mass 10, wind
    impulse (0, 0, -10) on for 1 s and off for 5 s). The default buoyancy, 6 N per point, is ours:
    under it the default 9 m cloth keeps rising and falling, its tip between about 7 and 13.5 m
    high, while each wind impulse sways it up to about 6 m back before it swings upright again.
    Damping is light (as in the original), so the motion lasts.

    Attributes:
        stiffness: Structural spring constant k, N/m, > 0.
        shear_stiffness: Shear (diagonal) spring constant, N/m, >= 0. Used when ``Cloth.shear``.
        flexion_stiffness: Flexion spring constant, N/m, >= 0. Used when ``Cloth.flexion``.
        damping: Damper along each spring on the endpoints' relative velocity, N s/m, >= 0.
        mass: Mass of each point, kg, > 0.
        rest_length: Rest length of structural springs, metres, > 0. ``None`` uses the cloth's
            point spacing. Shear and flexion springs always rest at their geometric length.
        buoyancy: Upward force on every point, N, along +Y. It replaces gravity: the pinned
            base holds the cloth down and it "falls upward". Negative values hang the cloth.
        wind: Wind force on every point while the impulse is on, N, a 3-vector.
        wind_on: Seconds the wind impulse stays on, >= 0.
        wind_off: Seconds it then stays off, >= 0. ``wind_on + wind_off`` must be > 0.
        phase: Offset of this flame's wind schedule, seconds; desynchronises flames.
        friction: Coulomb friction coefficient between the cloth and colliders, >= 0.
        heat_base: Heat model (``Scene.heat``): temperature held at the base row, kelvins above
            the surrounding air, > 0.
        heat_rise: Rate at which each point relaxes toward the temperature of the point below it
            (heat carried up the cloth's columns), 1/s, >= 0.
        cooling: Cooling rate with time, 1/s, >= 0. ``(heat_rise + cooling) * dt`` must be <= 1.
        cooling_height: Extra cooling per metre of height above the base, 1/(s m), >= 0.
        heat_gain: How much heat adds to buoyancy: a point at the base temperature feels
            ``buoyancy * (1 + heat_gain)``, a cold one ``buoyancy``; >= 0.
        drag: Air drag on every point, N s/m, >= 0: a force ``-drag (v - air)``, v the point's world
            velocity. What makes a carried flame trail; 0 (the default) is exactly the model without it.
        air: The air's velocity, world m/s, a 3-vector: what drag pulls toward.

    Any field can also be a :class:`Curve` (keyed over time, the same for every flame) or a list of
    one curve per flame. Its value at time 0 is the field's value where a single number is read
    (the heat model's starting temperatures, :attr:`silkflame_warp.Simulator.params`); the steps
    read it at every step's time, on the device. Every key is checked as a value of the field.
    """

    stiffness: Any = 100.0
    shear_stiffness: Any = 100.0
    flexion_stiffness: Any = 100.0
    damping: Any = 0.1
    mass: Any = 10.0
    rest_length: Any = None
    buoyancy: Any = 6.0
    wind: Any = (0.0, 0.0, -10.0)
    wind_on: Any = 1.0
    wind_off: Any = 5.0
    phase: Any = 0.0
    friction: Any = 0.5
    heat_base: Any = 1500.0
    heat_rise: Any = 8.0
    cooling: Any = 0.6
    cooling_height: Any = 0.05
    heat_gain: Any = 0.5
    drag: Any = 0.0
    air: Any = (0.0, 0.0, 0.0)

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of all fields, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def resolve(self, n_flames: int, cloth: Cloth, broadcast: bool = True) -> dict[str, np.ndarray]:
        """Validate every field and broadcast it to one value per flame.

        A field given as one value for every flame is checked as that one value, before it is
        broadcast, so validating scalar parameters costs next to nothing per flame.

        Args:
            n_flames: Number of flames in the batch.
            cloth: The scene's cloth; supplies the default structural rest length.
            broadcast: False leaves each field given as one value for every flame as that value
                alone, shape ``(1,)`` (``(1, 3)`` for wind), to be broadcast later by
                :func:`broadcast_params`: how a scene keeps its parameters until a simulator,
                having checked its memory, needs the per-flame arrays.

        Returns:
            Field name to float64 array of shape ``(n_flames,)``, or ``(n_flames, 3)`` for wind
            (with ``broadcast=False``, of one row where the field is one value).

        Raises:
            ParamError: A value is missing, non-finite, of the wrong shape or out of range.
        """
        out = {name: _resolve_field(name, _at_start(getattr(self, name), name, n_flames, cloth), n_flames, cloth)
               for name in self.field_names()}
        bad = np.flatnonzero(out["wind_on"] + out["wind_off"] <= 0.0)
        if bad.size:
            raise ParamError(
                f"wind_on + wind_off = 0 for flame {bad[0]}: the wind period must be > 0 seconds"
            )
        return broadcast_params(out, n_flames) if broadcast else out

    def curves(self) -> dict[str, Curve | tuple[Curve, ...]]:
        """The fields keyed over time: name to its :class:`Curve`, or to a tuple of one per flame."""
        return {name: value for name in self.field_names()
                if isinstance(value := _as_curves(getattr(self, name)), Curve)
                or isinstance(value, tuple) and value and isinstance(value[0], Curve)}


def _as_curves(value: Any) -> Any:
    """A field's value, with a list of curves (one per flame) as a tuple; other values as given."""
    if isinstance(value, (list, tuple)) and value and all(isinstance(c, Curve) for c in value):
        return tuple(value)
    return value


def _at_start(value: Any, name: str, n_flames: int, cloth: Cloth) -> Any:
    """A field's value at time 0: a curve's (or each flame's curve's) first value, every key of it checked
    as a value of the field; other values as given."""
    value = _as_curves(value)
    keyed = isinstance(value, Curve) or isinstance(value, tuple) and bool(value) and isinstance(value[0], Curve)
    if not keyed:
        return value
    curves = (value,) if isinstance(value, Curve) else value
    if isinstance(value, tuple) and len(value) != n_flames:
        raise ParamError(f"{name}: {len(value)} curves; give one curve for every flame or one per flame ({n_flames})")
    width = 3 if name in VECTOR_FIELDS else None
    for curve in dict.fromkeys(curves):
        if (curve.values.shape[1:] or None) != ((width,) if width else None):
            raise ParamError(f"{name}: a curve of {'3-vectors' if width else 'numbers'}, not of values shaped "
                             f"{curve.values.shape[1:]}")
        for t, key in zip(curve.times, curve.values):
            try:
                _resolve_field(name, key, 1, cloth)
            except ParamError as e:
                raise ParamError(f"{e} (the key at t = {t:g} s)") from None
    start = np.array([c(0.0) for c in curves])
    return start[0] if isinstance(value, Curve) else start


def broadcast_params(values: dict[str, np.ndarray], n_flames: int) -> dict[str, np.ndarray]:
    """Per-flame arrays of parameters resolved with ``broadcast=False`` (:meth:`FlameParams.resolve`).

    Args:
        values: Field name to float64 array of one row or of ``n_flames`` rows.
        n_flames: Number of flames.

    Returns:
        Field name to a C-contiguous float64 array of ``n_flames`` rows, ``(n_flames,)`` or
        ``(n_flames, 3)``: an array of ``n_flames`` rows as given, one of one row repeated.
    """
    return {name: value if len(value) == n_flames else np.repeat(value, n_flames, axis=0)
            for name, value in values.items()}


# Allowed range per field: (lower bound, lower bound inclusive). Upper bound is always +inf.
_RANGES: dict[str, tuple[float, bool]] = {
    "stiffness": (0.0, False),
    "shear_stiffness": (0.0, True),
    "flexion_stiffness": (0.0, True),
    "damping": (0.0, True),
    "mass": (0.0, False),
    "rest_length": (0.0, False),
    "buoyancy": (-math.inf, True),
    "wind": (-math.inf, True),
    "wind_on": (0.0, True),
    "wind_off": (0.0, True),
    "phase": (-math.inf, True),
    "friction": (0.0, True),
    "heat_base": (0.0, False),
    "heat_rise": (0.0, True),
    "cooling": (0.0, True),
    "cooling_height": (0.0, True),
    "heat_gain": (0.0, True),
    "drag": (0.0, True),
    "air": (-math.inf, True),
}
VECTOR_FIELDS = frozenset({"wind", "air"})


def _is_real(value: Any) -> bool:
    """A real number as a float64 holds it: not a boolean, not an integer beyond float64's range."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return False
    return not isinstance(value, int) or abs(value) < 2**1023


def _int_to_float(x: int) -> float:
    try:
        return float(x)
    except OverflowError:
        return math.inf if x > 0 else -math.inf


def _resolve_field(name: str, value: Any, n_flames: int, cloth: Cloth) -> np.ndarray:
    """Field ``name``'s value checked, as float64: one row for a value for every flame, else ``n_flames`` rows."""
    if name == "rest_length" and value is None:
        value = cloth.spacing
    shape = (3,) if name in VECTOR_FIELDS else ()
    what = "a 3-vector" if shape else "a number"
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.dtype.kind == "O" and all(type(x) is int for x in arr.ravel().tolist()):
        # integers beyond int64 are numbers all the same; beyond float64 they count as infinite
        arr = np.array([_int_to_float(x) for x in arr.ravel().tolist()]).reshape(arr.shape)
    if arr.dtype.kind not in "iuf":  # strings, booleans, None, objects
        raise ParamError(f"{name} = {value!r}: must be {what} or one per flame (numbers: not strings or booleans)")
    arr = arr.astype(np.float64)
    if arr.shape == shape:
        arr = arr[None]  # one value for every flame: checked alone, broadcast by broadcast_params
    elif arr.shape != (n_flames, *shape):
        raise ParamError(
            f"{name} has shape {arr.shape}: must be {what} for all flames or shape {(n_flames, *shape)}"
        )
    lower, inclusive = _RANGES[name]
    finite = np.isfinite(arr)
    ok = finite & ((arr >= lower) if inclusive else (arr > lower))
    if not ok.all():
        flame = np.argwhere(~ok)[0]
        index = int(flame[0])
        bad = arr[index].tolist()
        allowed = "a finite number" if lower == -math.inf else f"{'>=' if inclusive else '>'} {lower:g}"
        raise ParamError(f"{name} = {bad} for flame {index}: must be {allowed}")
    least = 1.0 / FLOAT32_MAX if name == "mass" else 0.0  # the device stores 1 / mass
    ok = (np.abs(arr) <= FLOAT32_MAX) & ((arr >= least) | (least == 0.0))
    if not ok.all():
        index = int(np.argwhere(~ok)[0][0])
        span = f"{least:.3g} .. {FLOAT32_MAX:.3g}" if least else f"at most {FLOAT32_MAX:.3g} in magnitude"
        raise ParamError(f"{name} = {arr[index].tolist()} for flame {index}: must be {span}, "
                         "the float32 range the device computes in")
    return np.ascontiguousarray(arr, dtype=np.float64)


INTERPOLATIONS = ("linear", "step", "smooth")
"""How a :class:`Curve` runs between its keys: ``"step"`` holds each key's value until the next key,
``"linear"`` draws straight lines, ``"smooth"`` a monotone cubic through the keys (Fritsch and Carlson
1980) whose slope is continuous and which never leaves the range of the two keys around it. Each
keeps a curve within its keys' values, so its extremes are at its keys."""


@dataclass(frozen=True, eq=False)
class Curve:
    """A number or vector keyed over time: keys ``(t_i, v_i)``, times in seconds strictly increasing,
    joined as :data:`INTERPOLATIONS` says, the first value held before the first key and the last
    after the last. A vector's components are interpolated one by one. Scene files write one as
    ``{ keys = [[t0, v0], [t1, v1], ...], interp = "linear" }``, a vector's key as ``[t, x, y, z]``
    (or ``[t, [x, y, z]]``), as in a collider's ``path``.

    Attributes:
        times: ``(k,)`` float64 key times, seconds, strictly increasing, k >= 1.
        values: ``(k,)`` or ``(k, n)`` float64 key values.
        interp: One of :data:`INTERPOLATIONS`.
    """

    times: np.ndarray
    values: np.ndarray
    interp: str = "linear"

    def __post_init__(self) -> None:
        times = np.array(self.times, dtype=np.float64)
        values = np.array(self.values, dtype=np.float64)
        if times.ndim != 1 or len(times) == 0 or len(values) != len(times) or values.ndim not in (1, 2):
            raise ParamError(f"curve keys: {len(times)} times and values of shape {values.shape}; need one value "
                             "(a number or a vector) for each of at least one time")
        if not (np.isfinite(times).all() and np.isfinite(values).all()):
            raise ParamError("curve keys: every time and value must be a finite number")
        if (np.diff(times) <= 0.0).any():
            raise ParamError(f"curve keys: times {times.tolist()} must increase")
        if self.interp not in INTERPOLATIONS:
            raise ParamError(f"interp = {self.interp!r}: must be one of {', '.join(map(repr, INTERPOLATIONS))}")
        for array in (times, values):
            array.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    @classmethod
    def parse(cls, name: str, value: Any, width: int | None = None, interp: str = "linear") -> Curve:
        """A curve from keys as a scene file writes them.

        Args:
            name: The key the messages name, e.g. ``"params.wind"``.
            value: ``{keys = [...], interp = ...}``, or the list of keys alone.
            width: Components of each value: None for a number, else a vector of ``width``.
            interp: The interpolation when ``value`` names none.

        Raises:
            ParamError: Not keys of that shape, unknown fields, times that do not increase; the
                message names ``name``.
        """
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if isinstance(value, dict):
            unknown = sorted(set(value) - {"keys", "interp"})
            if unknown or "keys" not in value:
                raise ParamError(f"{name}: a curve is {{ keys = [[t, value], ...], interp = ... }}"
                                 + (f"; unknown key {unknown[0]!r}" if unknown else ""))
            interp = value.get("interp", interp)
            value = value["keys"]
        shape = "[t, value]" if width is None else f"[t, {', '.join('xyz'[:width]) if width <= 3 else '...'}]"
        keys = []
        for key in value if isinstance(value, (list, tuple)) else [None]:
            flat = _flat_numbers(key)
            if flat is None or len(flat) != 1 + (width or 1):
                raise ParamError(f"{name}: keys must be a list of {shape} of numbers, not {value!r}")
            keys.append(flat)
        try:
            array = np.array(keys, dtype=np.float64).reshape(len(keys), 1 + (width or 1))
            values = array[:, 1] if width is None else array[:, 1:]
            return cls(array[:, 0], values, interp)
        except ParamError as e:
            raise ParamError(f"{name}: {e}") from None

    @property
    def constant(self) -> bool:
        """Whether the curve has one value at every time."""
        return bool((self.values == self.values[0]).all())

    def extremes(self) -> tuple[np.ndarray, np.ndarray]:
        """The smallest and largest value the curve takes (per component), over all time."""
        return self.values.min(axis=0), self.values.max(axis=0)

    def slopes(self) -> np.ndarray:
        """The curve's slope at each key, per second, shaped like :attr:`values`: the Hermite tangents of a
        smooth curve (zero for a step or a single key; the secants' for a linear one are not needed)."""
        k = len(self.times)
        m = np.zeros_like(self.values)
        if self.interp != "smooth" or k < 2:
            return m
        h = np.diff(self.times).reshape(-1, *([1] * (self.values.ndim - 1)))
        delta = np.diff(self.values, axis=0) / h
        m[0], m[-1] = delta[0], delta[-1]  # at most 3 x the neighbouring tangent's share: still monotone
        if k > 2:  # Fritsch-Carlson: a weighted harmonic mean of the neighbouring secants, zero at an extreme
            h0, h1, d0, d1 = h[:-1], h[1:], delta[:-1], delta[1:]
            w0, w1 = 2.0 * h1 + h0, h1 + 2.0 * h0
            same = d0 * d1 > 0.0
            with np.errstate(divide="ignore", invalid="ignore"):
                inner = (w0 + w1) / (w0 / np.where(same, d0, 1.0) + w1 / np.where(same, d1, 1.0))
            m[1:-1] = np.where(same, inner, 0.0)
        return m

    def __call__(self, t: Any) -> np.ndarray:
        """The value at time(s) ``t``, seconds: shape ``np.shape(t) + values.shape[1:]``, float64. A linear
        curve's values are NumPy's ``np.interp``, to the bit."""
        t = np.asarray(t, dtype=np.float64)
        times, values = self.times, self.values
        i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
        if len(times) == 1 or self.interp == "step":
            return values[i]
        j = np.minimum(i + 1, len(times) - 1)
        h = (times[j] - times[i]).reshape(i.shape + (1,) * (values.ndim - 1))
        dt = np.clip(t - times[i], 0.0, None).reshape(h.shape)
        v0, v1 = values[i], values[j]
        last = h == 0.0  # at or after the last key: held
        h = np.where(last, 1.0, h)
        if self.interp == "linear":
            return np.where(last, v0, (v1 - v0) / h * dt + v0)
        m = self.slopes()
        s = np.where(last, 0.0, dt / h)
        s2, s3 = s * s, s * s * s
        return ((2 * s3 - 3 * s2 + 1) * v0 + (s3 - 2 * s2 + s) * h * m[i] + (3 * s2 - 2 * s3) * v1
                + (s3 - s2) * h * m[j])


def _flat_numbers(key: Any) -> list[float] | None:
    """A key's numbers, ``[t, v]``, ``[t, x, y, z]`` or ``[t, [x, y, z]]`` flattened; None if it is not one."""
    if not isinstance(key, (list, tuple)) or not key:
        return None
    out = []
    for item in key:
        for x in item if isinstance(item, (list, tuple)) else [item]:
            if not _is_real(x):
                return None
            out.append(float(x))
    return out


MOTION_INTERPOLATIONS = ("linear", "smooth")
"""How a :class:`Motion` runs between its keys: ``"smooth"`` is C1 through them."""


@dataclass(frozen=True, eq=False)
class Motion:
    """A flame base's motion over time, on top of its offset and rest orientation: a translation and a
    rotation about the base's centre, each keyed as a collider's path is.

    Attributes:
        path: ``[t, dx, dy, dz]`` keys (seconds, metres) or a :class:`Curve` of 3-vectors: the base's
            translation from the flame's offset. None: it stays at its offset.
        rotate: ``[t, rx, ry, rz]`` keys (seconds, degrees: Euler XYZ, about world X, then Y, then Z,
            as USD's ``rotateXYZ``) or such a :class:`Curve`: the base's rotation, applied after its rest
            orientation. The angles are interpolated one by one, so a key of 180 after one of 0 turns
            half round. None: it keeps its rest orientation.
        interp: ``"linear"`` or ``"smooth"`` (:data:`INTERPOLATIONS`), for keys given as lists.
    """

    path: Any = None
    rotate: Any = None
    interp: str = "linear"

    def __post_init__(self) -> None:
        if self.interp not in MOTION_INTERPOLATIONS:
            raise ParamError(f"interp = {self.interp!r}: must be one of {', '.join(map(repr, MOTION_INTERPOLATIONS))}")
        for name in ("path", "rotate"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, Curve):
                object.__setattr__(self, name, Curve.parse(name, value, width=3, interp=self.interp))
            elif value is not None and value.values.shape[1:] != (3,):
                raise ParamError(f"{name}: a curve of 3-vectors, not of values shaped {value.values.shape[1:]}")


COLLIDER_TYPES = ("sphere", "capsule")
"""Shapes a :class:`Collider` can take."""


@dataclass(frozen=True, eq=False)
class Collider:
    """A sphere or capsule, in world space, that the cloth of every flame stays out of.

    A capsule is every point within ``radius`` of the segment ``a``..``b``; a sphere is the
    capsule with ``a == b == center``. ``path`` animates it: keys ``[t, dx, dy, dz]`` (seconds,
    metres) with increasing ``t`` give a translation added to the geometry, linearly
    interpolated and held before the first key and after the last. Colliders without a path
    stay where they are unless moved with :meth:`silkflame_warp.Simulator.move_collider`.

    Attributes:
        type: ``"sphere"`` or ``"capsule"``.
        radius: Metres, > 0.
        center: Sphere centre, a 3-vector (spheres only).
        a, b: Capsule segment ends, 3-vectors (capsules only).
        path: Optional ``[t, dx, dy, dz]`` keys (seconds, metres), ``t`` increasing: a translation
            added to the geometry, linearly interpolated, held before the first key and after the last
            (kept as a linear :class:`Curve`).
    """

    type: str = "sphere"
    radius: float = 1.0
    center: Any = None
    a: Any = None
    b: Any = None
    path: Any = None

    def __post_init__(self) -> None:
        if self.type not in COLLIDER_TYPES:
            raise ParamError(f"type = {self.type!r}: must be one of {', '.join(COLLIDER_TYPES)}")
        check_real("radius", self.radius, 0.0, lower_open=True, unit="metres")
        need, other = (("center",), ("a", "b")) if self.type == "sphere" else (("a", "b"), ("center",))
        for name in other:
            if getattr(self, name) is not None:
                raise ParamError(f"{name}: a {self.type} takes {' and '.join(need)}, not {name}")
        for name in need:
            object.__setattr__(self, name, _point(name, getattr(self, name)))
        if self.path is not None and not isinstance(self.path, Curve):
            object.__setattr__(self, "path", Curve.parse("path", self.path, width=3))

    @property
    def ends(self) -> tuple[np.ndarray, np.ndarray]:
        """The segment ``(a, b)`` without the path's translation; ``(center, center)`` for a sphere."""
        if self.type == "sphere":
            return self.center, self.center
        return self.a, self.b

    def translation(self, t: float) -> np.ndarray:
        """The path's translation at time ``t`` seconds, float64 metres (zero without a path)."""
        if self.path is None:
            return np.zeros(3)
        return self.path(t)


def _numbers(value: Any) -> np.ndarray:
    """``value`` as a float64 array if it holds only numbers (not strings or booleans), else an empty one."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        return np.zeros(0)
    return arr.astype(np.float64) if arr.dtype.kind in "iuf" else np.zeros(0)


def _point(name: str, value: Any) -> np.ndarray:
    if value is None:
        raise ParamError(f"{name} is missing: must be three finite numbers (metres)")
    arr = _numbers(value)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ParamError(f"{name} = {value!r}: must be three finite numbers (metres)")
    arr.setflags(write=False)
    return arr
