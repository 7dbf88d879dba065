"""Frames at another rate: a writer that takes the simulation's frames and hands another writer the frames
at other times, interpolated between the two simulated frames around each.

A shot's time codes (24 a second, say) fall between the simulation's frames (100 a second): the frame
written at a time code is the blend of the simulated frames before and after it, a fraction ``s`` of the
way from the first (``s = 0`` on a simulated frame: that frame exactly). Each value is blended as USD
interpolates the samples of a stage written at the simulation's rate, so a file written at the shot's
rate shows at each of its time codes what the simulation's file shows at that instant:

- points (in each flame's own frame), velocities, temperatures and collider geometry linearly;
- a flame's base translation linearly and its rotation by slerp (as USD interpolates a quaternion
  orient op).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.params import check_real
from ..core.transforms import slerp
from .publish import FrameWriter

__all__ = ["Resampled", "blend_frames"]


def _blend(a, b, s: float, dtype=np.float64):
    """``(1 - s) a + s b`` in float64, as ``dtype`` (exactly ``a`` at ``s = 0`` and ``b`` at ``s = 1``)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return ((1.0 - s) * a + s * b).astype(dtype)


def blend_frames(before: dict, after: dict, s: float) -> dict:
    """The frame a fraction ``s`` (0..1) of the way from frame ``before`` to frame ``after``.

    Args:
        before, after: A writer's ``write`` keyword arguments (``positions``, ``velocities``,
            ``temperatures``, ``colliders``, ``bases``), the values that are None in one None in both.
        s: The fraction of the way, 0 .. 1.

    Returns:
        The blended frame: positions float32, the rest float64; a base's rotation by slerp.
    """
    out = {"positions": _blend(before["positions"], after["positions"], s, np.float32)}
    for name in ("velocities", "temperatures"):
        value = before.get(name)
        out[name] = None if value is None else _blend(value, after[name], s, np.asarray(value).dtype)
    colliders = before.get("colliders")
    out["colliders"] = None if colliders is None else tuple(_blend(a, b, s) for a, b in zip(colliders,
                                                                                            after["colliders"]))
    bases = before.get("bases")
    if bases is not None:
        (t0, r0), (t1, r1) = bases, after["bases"]
        bases = (_blend(t0, t1, s), slerp(r0, r1, np.full(len(r0), s)))
    out["bases"] = bases
    return out


class Resampled(FrameWriter):
    """Takes frames ``frame_dt`` apart from time 0 and writes, into ``writer``, the frames ``out_dt`` apart.

    Frame ``f`` given to :meth:`write` is at ``f * frame_dt`` seconds, and frame ``k`` written at ``k * out_dt``.
    Each is written once, in order, as soon as the simulated frame at or after it has come: the blend
    (:func:`blend_frames`) of the frames around it. Times after the last frame given are not written.

    Args:
        writer: Where the frames go (a :class:`~silkflame_warp.io.publish.FrameWriter`).
        frame_dt: Seconds between the frames given, > 0.
        out_dt: Seconds between the frames written, > 0.

    Attributes:
        written: How many frames went into ``writer``.
    """

    def __init__(self, writer: FrameWriter, frame_dt: float, out_dt: float) -> None:
        self._writer = writer
        self._dt = check_real("frame_dt", frame_dt, 0.0, lower_open=True, unit="seconds")
        self._ratio = check_real("out_dt", out_dt, 0.0, lower_open=True, unit="seconds") / self._dt
        self._given, self.written = 0, 0
        self._previous: dict | None = None

    def write(self, positions, velocities=None, *, temperatures=None, colliders=None, bases=None) -> None:
        """Take the next simulated frame; write the frames of every time up to it."""
        frame = {"positions": positions, "velocities": velocities, "temperatures": temperatures,
                 "colliders": colliders, "bases": bases}
        while (at := self.written * self._ratio) <= self._given + 1e-9:  # in frames given
            s = float(np.clip(at - (self._given - 1), 0.0, 1.0))
            self._writer.write(**(frame if self._previous is None or s == 1.0
                                  else blend_frames(self._previous, frame, s)))
            self.written += 1
        self._previous = frame
        self._given += 1

    def close(self) -> Path:
        """Close ``writer`` and return its path."""
        return self._writer.close()

    def abort(self) -> None:
        """Abort ``writer``."""
        self._writer.abort()
