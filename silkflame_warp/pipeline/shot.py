"""How a run's USD file relates to its shot: over it or stand-alone, at its rate or the simulation's, per flame or
merged (:class:`UsdOutput`), and the writer that follows from it (:func:`shot_writer`).

:func:`~silkflame_warp.pipeline.export.open_writer` asks :func:`shot_writer` first: with no
:class:`UsdOutput` and no ``[look] merge``, or for a stand-alone per-flame file at the simulation's rate, it
gives None and the plain :class:`~silkflame_warp.io.usd.UsdWriter` writes the file as it always has (time
code = frame). Otherwise a :class:`~silkflame_warp.io.usd_shot.ShotWriter` does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..core.params import ParamError
from ..io.publish import USD_SUFFIXES
from ..io.usd_clock import RATES
from ..sim.simulator import Simulator

__all__ = ["FLAGS", "UsdOutput", "check_usd_output", "laid_out", "shot_writer"]

FLAGS = {"over": "--over", "merge": "--merge", "rate": "--rate", "clip_frames": "--clip-frames",
         "compose": "--compose"}
"""The command line's flag for each of :class:`UsdOutput`'s fields (and ``clip_frames``), for its messages."""


@dataclass(frozen=True)
class UsdOutput:
    """How a USD output is laid out and timed.

    Attributes:
        over: A layer to sublayer onto the shot (:mod:`silkflame_warp.io.usd_over`) instead of a stand-alone
            stage.
        merge: One mesh per material (:mod:`silkflame_warp.io.usd_merge`); None: the scene's ``[look] merge``.
        rate: ``"shot"``: a frame at each of the shot's time codes, blended from the simulated frames around it;
            ``"sim"``: every simulated frame. None: ``"shot"`` when the scene has a shot, else ``"sim"``. Over
            a shot, or at its rate, the time codes are the shot's (:mod:`silkflame_warp.io.usd_clock`); a
            stand-alone file at the simulation's rate keeps time code = frame.
    """

    over: bool = False
    merge: bool | None = None
    rate: str | None = None

    def rate_of(self, scene) -> str:
        """The rate for ``scene``."""
        return self.rate if self.rate is not None else "shot" if scene.shot is not None else "sim"

    def merge_of(self, scene) -> bool:
        """Whether ``scene``'s file is merged."""
        return bool(scene.merge if self.merge is None else self.merge)

    def plain(self, scene) -> bool:
        """Whether ``scene``'s file is the plain stand-alone export (per flame, time code = frame)."""
        return self.rate_of(scene) == "sim" and not self.over and not self.merge_of(scene)

    def describe(self, scene) -> str:
        """`` (over the shot, merged, at the shot's 24 time codes a second)``: how ``scene``'s file is laid out
        and timed, for the line that says it was written; nothing for the plain export."""
        if self.plain(scene):
            return ""
        over = "over the shot" if scene.shot is not None else "a layer of /Fire alone"
        what = [over if self.over else "stand-alone"] + (["merged"] if self.merge_of(scene) else [])
        if self.rate_of(scene) == "shot":
            what.append(f"at the shot's {scene.shot.time_codes_per_second:g} time codes a second")
        else:
            what.append("every simulated frame" + (" on the shot's time codes" if self.over and scene.shot else ""))
        return f" ({', '.join(what)})"


def check_usd_output(usd: UsdOutput, scene, suffix: str, clip_frames: int | None = None,
                     names: dict[str, str] | None = None) -> None:
    """Refuse, before anything runs, a layout the output or the scene cannot have.

    Args:
        usd: The layout asked for.
        scene: The scene to run.
        suffix: The output file's suffix.
        clip_frames: Frames per value clip asked for, or None.
        names: How to name each field in the messages (default: the field's own name; the command line
            passes :data:`FLAGS`).

    Raises:
        ParamError: One line naming the field (or flag) and what is allowed.
    """
    name = {**{k: k for k in FLAGS}, **(names or {})}
    merge = usd.merge_of(scene)
    if suffix not in USD_SUFFIXES:
        asked = [name[k] for k in ("over", "merge", "rate") if getattr(usd, k)]
        if asked:
            raise ParamError(f"{asked[0]} applies to USD output ({', '.join(USD_SUFFIXES)}), not to {suffix}")
        return
    if usd.rate is not None and usd.rate not in RATES:
        raise ParamError(f"{name['rate']} {usd.rate!r}: must be one of {', '.join(RATES)}")
    if usd.rate == "shot" and scene.shot is None:
        raise ParamError(f"{name['rate']} shot: the scene has no shot (its flames come from no stage; give it [emit] "
                         "or place it with --emit-from); use sim")
    if clip_frames is not None and (usd.over or merge):
        what = name["over"] if usd.over else name["merge"] if usd.merge else "[look] merge"
        raise ParamError(f"{name['clip_frames']} applies to the per-flame stand-alone file, not with {what}: its "
                         "frames stay in one layer")
    if merge and scene.sequencing:
        what = name["merge"] if usd.merge else "[look] merge"
        raise ParamError(f"{what}: the scene's texture sequencing animates one material per flame, and a merged file "
                         "has one per texture; turn one of them off")


def laid_out(path: Path, scene, usd: UsdOutput | None) -> bool:
    """Whether ``scene``'s file at ``path`` is laid out as ``usd`` (and the scene's ``[look] merge``) says: over
    the shot, at its rate or merged, which :func:`shot_writer` writes, rather than the plain export."""
    if path.suffix.lower() not in USD_SUFFIXES:
        return False
    return bool(scene.merge) if usd is None else not usd.plain(scene)


def shot_writer(path: Path, sim: Simulator, usd: UsdOutput | None, *, clip_frames: int | None = None,
                names: list[str] | None = None, clip_set: str | None = None):
    """The writer of ``sim``'s frames into ``path`` as ``usd`` (and the scene's ``[look] merge``) lay it out, or
    None where the plain writers do (see the module docstring).

    Raises:
        ParamError: As :func:`check_usd_output`, or a shot that cannot be read.
        OutputError: Writing the file's first parts failed.
    """
    scene = sim.scene
    suffix = path.suffix.lower()
    if usd is None and not (scene.merge and suffix in USD_SUFFIXES):
        return None
    usd = usd or UsdOutput(rate="sim")  # merged by the scene alone: timed as the plain file is
    check_usd_output(usd, scene, suffix, clip_frames)
    if suffix not in USD_SUFFIXES or usd.plain(scene):
        return None
    rate = usd.rate_of(scene)
    from ..core.look import Look
    from ..io.usd_clock import Clock
    from ..io.usd_shot import ShotWriter

    look = Look.from_scene(scene, heat_base=sim.control.values["heat_base"] if scene.heat else None)
    clock = Clock.of(scene.frame_dt, scene.shot if usd.over or rate == "shot" else None, rate)
    return ShotWriter(path, sim.model.topology, sim.model.offsets, look, frame_dt=scene.frame_dt, clock=clock,
                      shot=scene.shot, over=usd.over, merge=usd.merge_of(scene), names=names, moving=sim.moving,
                      clip_frames=clip_frames, **({"clip_set": clip_set} if clip_set else {}))
