"""When the frames of a USD output are: at the simulation's rate or at a shot's, on the shot's time codes.

A scene placed from a layout stage keeps the stage's clock (:class:`~silkflame_warp.core.emit.Shot`): its
``timeCodesPerSecond`` and start time code, the scene's time 0. An output over that shot speaks the shot's
time codes, so that sublayered onto the shot, time code ``c`` of the composed stage shows the flames at
scene time ``(c - start) / timeCodesPerSecond``. :class:`Clock` says which frames are written and where
they land:

- ``"sim"``: every simulated frame, ``frame_dt`` apart. With a shot, frame ``f`` lands on the shot's time
  code ``start + f * frame_dt * timeCodesPerSecond`` (between the shot's whole codes); without one, on
  time code ``f``, as the stand-alone export has it.
- ``"shot"``: one frame at each of the shot's time codes from its start, ``1 / timeCodesPerSecond``
  seconds apart, each blended from the two simulated frames around it
  (:class:`~silkflame_warp.io.resample.Resampled`): the simulation is not stepped at the shot's codes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Sdf

from ..core.emit import Shot
from ..core.params import ParamError

__all__ = ["RATES", "Clock", "set_clock"]

RATES = ("shot", "sim")
"""The rates an output can be written at."""


def set_clock(layer: Sdf.Layer, time_codes_per_second: float, start: float, end: float, up_axis: str = "Y",
              meters_per_unit: float = 1.0) -> None:
    """Give ``layer`` the stage metadata of a stage at ``time_codes_per_second`` (frames per second alike) from
    time code ``start`` to ``end``: Y up and metres unless said otherwise."""
    layer.timeCodesPerSecond = layer.framesPerSecond = time_codes_per_second
    layer.startTimeCode, layer.endTimeCode = start, end
    layer.pseudoRoot.SetInfo("upAxis", up_axis)
    layer.pseudoRoot.SetInfo("metersPerUnit", meters_per_unit)


@dataclass(frozen=True)
class Clock:
    """Which frames an output holds and on which time codes (see the module docstring).

    Attributes:
        rate: ``"shot"`` or ``"sim"``.
        frame_dt: Seconds between the frames written.
        time_codes_per_second: The output's time codes per second: the shot's, else ``1 / frame_dt``.
        start: The time code of the first frame written: the shot's start, else 0.
        data_rate: Time codes per second of the layer that holds the frames, one code a frame
            (``1 / frame_dt``).
    """

    rate: str
    frame_dt: float
    time_codes_per_second: float
    start: float
    data_rate: float

    @classmethod
    def of(cls, frame_dt: float, shot: Shot | None, rate: str | None = None) -> Clock:
        """The clock of an output of a scene of ``frame_dt`` seconds a frame placed from ``shot`` (or None).

        Args:
            frame_dt: The scene's seconds per frame.
            shot: The scene's shot, or None.
            rate: One of :data:`RATES`; None: ``"shot"`` with a shot, else ``"sim"``.

        Raises:
            ParamError: An unknown rate, or ``"shot"`` without a shot.
        """
        rate = rate if rate is not None else "shot" if shot is not None else "sim"
        if rate not in RATES:
            raise ParamError(f"rate = {rate!r}: must be one of {', '.join(map(repr, RATES))}")
        if shot is None:
            if rate == "shot":
                raise ParamError("rate = 'shot': the scene has no shot (its flames come from no stage: give it [emit] "
                                 "or place it with --emit-from), so its output is at the simulation's rate ('sim')")
            return cls("sim", frame_dt, 1.0 / frame_dt, 0.0, 1.0 / frame_dt)
        tcps = shot.time_codes_per_second
        dt = 1.0 / tcps if rate == "shot" else frame_dt
        return cls(rate, dt, tcps, shot.start, 1.0 / dt)

    @property
    def step(self) -> float:
        """Time codes between two frames written."""
        return self.frame_dt * self.time_codes_per_second

    def codes(self, n_frames: int) -> np.ndarray:
        """The time codes of the first ``n_frames`` frames written."""
        return self.start + np.arange(n_frames) * self.step

    def frames(self, sim_frames: int, sim_dt: float) -> int:
        """How many frames are written of ``sim_frames`` simulated frames ``sim_dt`` apart (the first at 0)."""
        return int(np.floor((sim_frames - 1) * sim_dt / self.frame_dt + 1e-9)) + 1

    def offset(self) -> Sdf.LayerOffset:
        """The offset of the layer holding the frames, sublayered in the output: its code ``k`` is frame ``k``, and
        USD scales its ``data_rate`` time codes per second into the output's."""
        return Sdf.LayerOffset(self.start, 1.0)
