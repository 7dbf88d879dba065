"""Running a simulation into an output file: the writer for a path, and the one frame loop (:func:`simulate`)."""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import warp as wp

from ..core.params import ParamError, check_int
from ..io.npz import NpzWriter
from ..io.publish import USD_SUFFIXES, check_output_path
from ..sim.simulator import Simulator

__all__ = ["JOB_FLAME_FRAMES", "OUTPUT_SUFFIXES", "STEP_CALL_SECONDS", "FrameQueue", "RunStats", "Sink",
           "check_output", "check_jobs", "open_writer", "read_frame", "resolve_jobs", "simulate", "write_frame"]

OUTPUT_SUFFIXES = (*USD_SUFFIXES, ".npz")
STEP_CALL_SECONDS = 0.1
"""About how long one step call of :func:`simulate` lasts, waiting for the device included, when no
output or sink takes every frame: its calls take as many frames as fit. Python handles a signal
(Ctrl-C, SIGTERM) between two calls, so a run stops within about this long on any device."""


JOB_FLAME_FRAMES = 100_000
"""The fewest flame-frames (flames x frames) a USD export gives each of its writing jobs when their number
is chosen (``jobs=None``): starting the jobs and saving their last clips cost a second or two, about what
a second job saves on an export of this many flame-frames a job."""


def check_jobs(jobs: int | None, path: str | Path | None) -> int | None:
    """Refuse, before anything is simulated, a worker count that does not apply: ``jobs`` must be None (chosen)
    or >= 1, and above 1 only for USD output.

    Args:
        jobs: The count asked for.
        path: The output file, or None without one.

    Raises:
        ParamError: ``jobs`` below 1, or above 1 for output other than USD.
    """
    if jobs is None:
        return None
    jobs = check_int("jobs", jobs, 1)
    if jobs > 1 and (path is None or Path(path).suffix.lower() not in USD_SUFFIXES):
        raise ParamError(f"jobs = {jobs} applies to USD output (out with {', '.join(USD_SUFFIXES)}), "
                         f"not to {f'out = {str(path)!r}' if path is not None else 'a run without out'}")
    return jobs


def resolve_jobs(jobs: int | None, n_flames: int, frames: int) -> int:
    """The writing jobs of a USD export of ``frames`` frames of ``n_flames`` flames: ``jobs``, or for None one
    a core this process may use, at most one per :data:`JOB_FLAME_FRAMES` flame-frames; at most one a flame,
    and at least 1 (1: the single writer, in this process)."""
    if jobs is None:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
        jobs = min(cores, n_flames * frames // JOB_FLAME_FRAMES)
    return max(1, min(jobs, n_flames))


def check_output(path: str | Path, what: str = "output") -> Path:
    """Refuse, before anything is simulated, an output path no writer could publish.

    Args:
        path: The output file.
        what: How to name it in the message: ``"output"``, or the command-line flag.

    Raises:
        ParamError: Unknown suffix, an existing directory at ``path``, or a folder that cannot be
            written (:func:`~silkflame_warp.io.publish.check_output_path`).
    """
    return check_output_path(path, OUTPUT_SUFFIXES, what)


def open_writer(path: str | Path, sim: Simulator, frames: int, clip_frames: int | None = None,
                names: list[str] | None = None, clip_set: str | None = None, jobs: int | None = 1, usd=None):
    """A writer for ``frames`` frames of ``sim``, the first being its current frame.

    The format follows the suffix of ``path``: one of :data:`OUTPUT_SUFFIXES`. USD files take the
    scene's look (textures, textured, sequencing, lights, ground), its heat and its colliders and, with
    ``clip_frames``, store their time samples in value clips of that many frames
    (:class:`~silkflame_warp.io.usd.UsdWriter`); ``names`` and ``clip_set`` go to it too (a shard of
    a larger export keeps its flames' global names). With ``jobs`` above 1 (or None, where
    :func:`resolve_jobs` gives more than 1) that many worker processes write it at once
    (:class:`~silkflame_warp.io.usd_jobs.ParallelUsdWriter`): the same file, read back. They are
    spawned, and a spawned process imports the script that started it, so a script that asks for
    them does so under ``if __name__ == "__main__":``. Where the flames' bases move or turn
    (:func:`moving`) either writer takes every frame's base poses. Frames go in through
    :func:`write_frame`. A USD file over the scene's shot, at its rate or merged (``usd``, a
    :class:`~silkflame_warp.pipeline.shot.UsdOutput`, or the scene's ``[look] merge``) is written by
    :func:`~silkflame_warp.pipeline.shot.shot_writer`'s writer, in this process: ``jobs`` None writes it
    with one job, and ``jobs`` above 1 is refused.

    Raises:
        ParamError: Unknown suffix, a directory, the file cannot be written, or ``jobs`` does not apply
            (:func:`check_jobs`, or above 1 for a file over the shot, at its rate or merged).
        OutputError: Writing the file's first parts failed (a full disk).
    """
    path = check_output(path)
    jobs = check_jobs(jobs, path)
    suffix = path.suffix.lower()
    model, scene = sim.model, sim.scene
    from .shot import laid_out, shot_writer

    if jobs is not None and jobs > 1 and laid_out(path, scene, usd):
        raise ParamError(f"jobs = {jobs} writes the plain USD file only, not one over the shot, at its rate or "
                         "merged (usd, [look] merge): give jobs = 1 or None")
    shot_file = shot_writer(path, sim, usd, clip_frames=clip_frames, names=names, clip_set=clip_set)
    if shot_file is not None:
        return shot_file
    jobs = resolve_jobs(jobs, sim.n_flames, frames)
    if suffix in USD_SUFFIXES:
        from ..core.look import Look
        from ..io.usd import UsdWriter

        look = Look.from_scene(scene, heat_base=sim.control.values["heat_base"] if scene.heat else None)
        options = {"frame_dt": scene.frame_dt, "clip_frames": clip_frames, "names": names, "moving": sim.moving,
                   **({"clip_set": clip_set} if clip_set else {})}
        if jobs > 1:
            from ..io.usd_jobs import ParallelUsdWriter

            return ParallelUsdWriter(path, model.topology, model.offsets, look, jobs=jobs, **options)
        return UsdWriter(path, model.topology, model.offsets, look, **options)
    return NpzWriter(path, model.topology, model.offsets, frames=frames, frame_dt=scene.frame_dt,
                     start_frame=sim.frame, moving=sim.moving)


def read_frame(sim: Simulator, velocities: bool = False) -> dict:
    """``sim``'s current frame as the keyword arguments of a writer's ``write``: local positions, and
    its velocities, temperatures, colliders and base poses (``bases``:
    :meth:`~silkflame_warp.Simulator.base_poses`) where asked for or present (:func:`moving`), else
    None (host copies, its own)."""
    scene = sim.scene
    return {"positions": sim.positions(local=True), "velocities": sim.velocities() if velocities else None,
            "temperatures": sim.temperatures() if scene.heat else None,
            "colliders": sim.collider_geometry() if scene.colliders else None,
            "bases": sim.base_poses() if sim.moving else None}


def write_frame(writer, sim: Simulator, velocities: bool = False) -> np.ndarray:
    """Write ``sim``'s current frame: positions, and its temperatures, colliders and base poses where it
    has them.

    Returns:
        The local positions written, ``(n_flames, n_points, 3)`` float32.
    """
    frame = read_frame(sim, velocities)
    writer.write(**frame)
    return frame["positions"]


class FrameQueue:
    """Writes frames in a thread of its own, in order, while the caller simulates the next ones.

    :meth:`put` hands a frame (:func:`read_frame`) over and returns at once while fewer than
    ``depth`` frames wait; a write that failed is raised by the next :meth:`put` or by
    :meth:`finish`, and no later frame is written. Authoring holds Python's global interpreter
    lock for most of its time, while a Warp launch and the device's copies release it, so stepping
    overlaps writing.

    Args:
        writer: Anything with ``write(**frame)``; only this queue's thread calls it until
            :meth:`finish` or :meth:`stop` returns.
        depth: The most frames waiting to be written.
    """

    def __init__(self, writer, depth: int = 2):
        self._queue: queue.Queue = queue.Queue(depth)
        self._error: BaseException | None = None
        self._skip = False
        self._writer = writer
        self._thread = threading.Thread(target=self._run, name="silkflame-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self._error is None and not self._skip:
                try:
                    self._writer.write(**frame)
                except BaseException as e:  # handed to the caller's thread
                    self._error = e

    def put(self, frame: dict) -> None:
        """Queue ``frame`` for writing (waits while ``depth`` frames are waiting)."""
        self._raise()
        self._queue.put(frame)

    def finish(self) -> None:
        """Wait until every queued frame is written; raise the write's error if one failed."""
        self._queue.put(None)
        self._thread.join()
        self._raise()

    def stop(self) -> None:
        """Drop the frames not yet written and wait for the one being written, if any."""
        self._skip = True
        self._queue.put(None)
        self._thread.join()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error


@dataclass(frozen=True)
class RunStats:
    """What a :func:`simulate` call did.

    Attributes:
        frames: Frames simulated.
        n_flames: Flames in the scene.
        device: Device the simulation ran on.
        sim_seconds: Wall time spent stepping, synchronised with the device.
        output_seconds: Wall time the loop spent on output: reading frames back, handing them to the sinks and
            the writing thread (waiting while it is behind), then waiting for it to finish and saving.
        path: The file written, or None.
    """

    frames: int
    n_flames: int
    device: str
    sim_seconds: float
    output_seconds: float
    path: Path | None

    @property
    def sim_fps(self) -> float:
        """Simulated frames per second of stepping alone."""
        return self.frames / self.sim_seconds if self.sim_seconds > 0 else float("inf")

    @property
    def total_fps(self) -> float:
        """Frames per second including output."""
        total = self.sim_seconds + self.output_seconds
        return self.frames / total if total > 0 else float("inf")


Sink = Callable[[int, dict], None]
"""What :func:`simulate` hands every frame to besides its writer, as ``sink(index, frame)``.

``index`` counts the frames stepped since the call began: 0 for the frame it starts from, then
one more after every step. ``frame`` is :func:`read_frame`'s dict: host copies of the local
positions, and of the temperatures, colliders and base poses (``bases``, for flames that move or
turn: a point ``p`` of a flame is at ``translation + rotate(rotation, p)`` in the world) where the
scene has them; of the velocities too
where the run writes them or the sink has a true ``velocities`` attribute (the writer gets them
only when the run writes them). Sinks are called in the calling thread, in the order given, before
the next step. A sink may keep the arrays but not change them: the writer's thread reads them too.
"""


class _Outputs:
    """Where :func:`simulate` hands each frame, the sinks then the writer's thread, and the time that takes."""

    def __init__(self, sim: Simulator, writer, sinks: Sequence[Sink], velocities: bool):
        self.sim, self.writer, self.sinks, self.velocities = sim, writer, list(sinks), velocities
        self.read_velocities = velocities or any(getattr(sink, "velocities", False) for sink in self.sinks)
        self.queue = FrameQueue(writer) if writer is not None else None
        self.active = writer is not None or bool(self.sinks)
        self.seconds = 0.0

    def hand_on(self, index: int) -> None:
        """Read the current frame and hand it to every sink and to the writer (if there is one)."""
        if not self.active:
            return
        start = time.perf_counter()
        frame = read_frame(self.sim, self.read_velocities)
        for sink in self.sinks:
            sink(index, frame)
        if self.queue is not None:
            self.queue.put(frame if self.velocities else {**frame, "velocities": None})
        self.seconds += time.perf_counter() - start

    def finish(self) -> Path | None:
        """Wait for the writer's thread and publish the file; returns its path (None without a writer)."""
        if self.writer is None:
            return None
        start = time.perf_counter()
        self.queue.finish()
        path = self.writer.close()
        self.seconds += time.perf_counter() - start
        return path

    def abort(self) -> None:
        """Stop the writer's thread and discard the file."""
        if self.writer is not None:
            self.queue.stop()
            self.writer.abort()


class _Chunks:
    """How many frames each step call of :func:`simulate` takes: one while every frame is handed on,
    else a power of two (the last call: what remains), grown or shrunk after each call so that a
    call lasts about :data:`STEP_CALL_SECONDS`. Powers of two keep the step counts few, so that on
    CUDA the simulator replays the graphs it has captured for them."""

    GROWTH = 8
    """The most a chunk grows by from one call to the next."""

    def __init__(self, every_frame: bool):
        self.every_frame, self.frames = every_frame, 1

    def next(self, remaining: int) -> int:
        """Frames for the next call, at most ``remaining``."""
        return min(self.frames, remaining)

    def took(self, frames: int, seconds: float) -> None:
        """Learn from a call of ``frames`` frames that lasted ``seconds``."""
        if self.every_frame or frames < self.frames:  # a shortened last call: nothing to learn
            return
        if seconds > 2.0 * STEP_CALL_SECONDS:
            self.frames = max(1, self.frames >> max(1, int(seconds / STEP_CALL_SECONDS).bit_length() - 1))
        elif seconds * 2.0 < STEP_CALL_SECONDS:
            ratio = STEP_CALL_SECONDS / max(seconds, 1e-9)
            self.frames <<= min(self.GROWTH, int(ratio)).bit_length() - 1


def simulate(
    sim: Simulator,
    frames: int,
    out: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
    clip_frames: int | None = None,
    velocities: bool = False,
    names: list[str] | None = None,
    clip_set: str | None = None,
    sinks: Sequence[Sink] = (),
    jobs: int | None = 1,
    usd=None,
) -> RunStats:
    """Step ``sim`` by ``frames`` frames, handing every frame to ``out``'s writer and to ``sinks``.

    The package's one step-and-write loop: the command line's ``run`` and ``render``, the farm's
    shards and sweep variants and the viewer's export run through it. ``out`` holds ``frames + 1``
    frames: the current one, then one per step. It appears only once the whole run has succeeded.
    Frames are written by a thread of their own (:class:`FrameQueue`) while the next ones are
    simulated. Sinks (:data:`Sink`) take the same frames in this thread, as ``sink(index, frame)``.
    With ``out`` or a sink the loop steps one frame at a time, else in calls of as many frames as
    take about :data:`STEP_CALL_SECONDS` each, waiting for the device after each: so a signal, which
    Python handles between calls, stops any run within about that long (or one frame's steps, if
    longer), on CUDA too, and ``progress`` is called that often. A flipbook recorder, which keeps
    every frame's positions, is a sink::

        class Recorder:
            def __init__(self):
                self.positions = []

            def __call__(self, index, frame):
                self.positions.append(frame["positions"])

        recorder = Recorder()
        simulate(sim, 60, sinks=[recorder])  # np.stack(recorder.positions): (61, n_flames, n_points, 3)

    Args:
        sim: The simulator, at any frame.
        frames: Frames to simulate, >= 0.
        out: Output file; its suffix picks the format (:func:`open_writer`).
        progress: Called as ``progress(done, frames)`` now and then.
        clip_frames: For USD output, frames per value clip (bounds memory on long runs).
        velocities: Also write point velocities: in USD for motion blur, in .npz as a
            ``velocities`` array; about doubles the file and the memory it needs.
        names: For USD output, the flame prims' names (:func:`open_writer`).
        clip_set: For USD output, the value-clip set's name (:func:`open_writer`).
        sinks: Called with every frame (:data:`Sink`).
        jobs: For USD output, processes that write it at once (:func:`open_writer`), >= 1, or None: one
            a core as the work allows; 1 writes it here. Above 1, call it under ``if __name__ == "__main__":``.
        usd: For USD output, its layout (:class:`~silkflame_warp.pipeline.shot.UsdOutput`: over the shot, at
            its rate, merged).

    Raises:
        ParamError, OutputError: See :func:`open_writer`.
        SimulationError: A flame stopped being finite. Then, as for anything a sink or ``progress``
            raises, nothing is written.
    """
    frames = check_int("frames", frames, 0)
    check_jobs(jobs, out)
    writer = open_writer(out, sim, frames + 1, clip_frames, names, clip_set, jobs, usd) if out is not None else None
    outputs = _Outputs(sim, writer, sinks, velocities)
    try:
        sim_seconds = _step_frames(sim, frames, outputs, progress)
        path = outputs.finish()
    except BaseException:
        outputs.abort()
        raise
    return RunStats(frames, sim.n_flames, sim.device.alias, sim_seconds, outputs.seconds, path)


def _step_frames(sim: Simulator, frames: int, outputs: _Outputs, progress: Callable[[int, int], None] | None) -> float:
    """Step ``sim`` by ``frames`` frames in :class:`_Chunks`, handing the first frame and every call's last to
    ``outputs``; returns the seconds spent stepping (the device waited for)."""
    chunks = _Chunks(every_frame=outputs.active)
    sim_seconds, done = 0.0, 0
    outputs.hand_on(0)
    while done < frames:
        n = chunks.next(frames - done)
        start = time.perf_counter()
        sim.step(n)
        wp.synchronize_device(sim.device)  # the device's work in flight is this one call's
        seconds = time.perf_counter() - start
        chunks.took(n, seconds)
        sim_seconds += seconds
        done += n
        outputs.hand_on(done)
        if progress:
            progress(done, frames)
    return sim_seconds
