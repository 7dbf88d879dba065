"""A USD export written by several processes at once: :class:`ParallelUsdWriter`.

The main process builds the stage as :class:`~silkflame_warp.io.usd.UsdWriter` does (but for the copies
of the flames after the first, which it makes while it waits for the jobs:
:meth:`ParallelUsdWriter._copy_flames`) and starts ``jobs`` worker processes (``spawn``), each owning a
contiguous range of the flames. Every frame is copied into shared memory (:data:`SLOTS` frames at most
in flight: the caller waits while the jobs are that far behind, so memory does not grow with the
frames), and each job writes its flames' samples from there
through the single writer's own code (:class:`~silkflame_warp.io.usd_frames.Samples`) into value clips of
its own, saving and releasing each clip as soon as it is full. On :meth:`~ParallelUsdWriter.close` the
jobs save their last clips, and the main layer composes them: one clip set a job on ``/Flames``
(``<clip_set>_00``, ``<clip_set>_01``, ...), its manifest declaring that job's flames only. What is
written beside a single writer's files (see :mod:`silkflame_warp.io.usd`)::

    <assets>/clips/job_00/clip_0000.usdc    job 0's flames, frames 0 .. F - 1, then F .. 2 F - 1, ...
    <assets>/clips/job_00/manifest.usda
    <assets>/clips/job_00/lights.usdc       without clip_frames: job 0's light keys over the whole run
    <assets>/clips/job_01/...
    <assets>/clips/defaults.usdc            the defaults of sampled attributes (:func:`keep_defaults`)

With ``clip_frames`` the clips are that long and the file reads back, at every time, as a single
writer's with the same ``clip_frames``. Without, ``F`` is chosen so that a job's open clip holds about
:data:`JOB_CLIP_BYTES` of samples (at least :data:`JOB_CLIP_MIN_FRAMES` frames), and each job's light
keys, over the whole run, are a sublayer of the main layer: the file reads back, at every time, as the
single writer's one layer does (value clips interpolate across their boundaries as one layer does; the
light keys are sparse, and a clip boundary between two keys would read a little differently). That layer
of keys is the one part that grows with the frames: a light has a key at least every 32 frames, each
about 40 bytes.

It is still one commit: the jobs write only into the export's staging folder, the main process publishes
it when every job has finished, as the single writer does, and a failure anywhere (a job's full disk, a
job that dies, a signal, an exception in the caller) stops every job and leaves nothing behind. A job
ignores SIGINT (the main process decides what a Ctrl-C does) and ends when the main process does.
"""

from __future__ import annotations

import contextlib
import dataclasses
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing import shared_memory
from pathlib import Path

import numpy as np
from pxr import Sdf

from ..core.look import Look
from ..core.params import ParamError, check_int
from ..core.topology import Topology
from .publish import OutputError, check_bases, output_errors
from .usd import ROOT, UsdWriter
from .usd_clips import CLIP_SET, Clips, add_sublayer, keep_defaults, new_layer
from .usd_frames import Assets, Parts, Samples, check_frame, check_temperatures
from .usd_lights import LIGHT_ATTRIBUTES
from .usd_looks import Atlas

__all__ = ["COPY_CHUNK", "JOB_CLIP_BYTES", "JOB_CLIP_MIN_FRAMES", "SLOTS", "ParallelUsdWriter"]

SLOTS = 6
"""Frames in flight at most: copied into shared memory and not yet written by every job."""
JOB_CLIP_BYTES = 16 * 2**20
"""Without ``clip_frames``, about how many bytes of samples a job's open clip holds (16 a point a frame): its
memory, and the save left at the end of the run. Sixteen jobs writing 16 MiB clips finish a 4,096-flame export
about a tenth sooner than with 64 MiB ones (bench/NOTES.md); a clip has at least :data:`JOB_CLIP_MIN_FRAMES`."""
JOB_CLIP_MIN_FRAMES = 20
"""Without ``clip_frames``, the fewest frames a job's clip holds: each clip declares its job's attributes anew,
a cost per clip that fewer frames would not spread (two jobs of 2,048 flames: 5-frame clips are slower than
20-frame ones)."""
COPY_CHUNK = 64
"""Flames the main layer's copies (:meth:`UsdWriter._copy_flames`) take at a time while the main process
waits for the jobs: about 30 ms of it."""
_BYTES_PER_POINT = 16  # points (12), and a share of the extents, velocities and heat primvars
_TIMEOUT = 10.0  # seconds a stopped job has to end before it is killed


class ParallelUsdWriter(UsdWriter):
    """A :class:`~silkflame_warp.io.usd.UsdWriter` whose frames ``jobs`` worker processes write at once
    (see the module docstring): the same file, read back, in about ``1 / jobs`` of the time where the
    cores are free.

    Every argument but ``jobs`` is :class:`~silkflame_warp.io.usd.UsdWriter`'s.

    Args:
        jobs: Worker processes, >= 1; at most one a flame is started.

    Attributes:
        job_rss: After :meth:`close`, each job's peak resident memory, bytes.

    Raises:
        ParamError: As for :class:`~silkflame_warp.io.usd.UsdWriter`, or a bad ``jobs``.
        OutputError: Copying the textures failed (a full disk), or a job could not start.
    """

    def __init__(self, path: str | os.PathLike, topology: Topology, offsets: np.ndarray, look: Look, *,
                 jobs: int, frame_dt: float, names: list[str] | None = None, clip_frames: int | None = None,
                 clip_set: str = CLIP_SET, moving: bool = False) -> None:
        self._n_jobs = check_int("jobs", jobs, 1)
        self._pool: _Pool | None = None
        self.job_rss: list[int] = []
        super().__init__(path, topology, offsets, look, frame_dt=frame_dt, names=names, clip_frames=clip_frames,
                         clip_set=clip_set, moving=moving)

    def _open(self) -> None:
        self._pool = _Pool(min(self._n_jobs, len(self._offsets)), self.path)  # starting while the stage is built
        try:
            super()._open()
        except BaseException:
            self._pool.stop()
            raise

    def _copy_flames(self, layer: Sdf.Layer, flames) -> None:
        """Put off the copies of ``flames``' specs (see :meth:`UsdWriter._copy_flames`): their prims are declared
        now, empty and in their order, and filled :data:`COPY_CHUNK` flames at a time while the main process
        waits for the jobs (:meth:`_copy_some`), the rest before the main layer is composed. The jobs' plans
        hold paths only, and every path is the first flame's moved, so the frames need not wait for them."""
        with Sdf.ChangeBlock():
            for flame in flames:
                for prim in self._flame_prims(flame):
                    Sdf.CreatePrimInLayer(layer, prim)
        self._uncopied = list(flames)

    def _copy_some(self) -> bool:
        """Copy the next :data:`COPY_CHUNK` of the flames put off; whether there were any."""
        if not self._uncopied:
            return False
        chunk, self._uncopied = self._uncopied[:COPY_CHUNK], self._uncopied[COPY_CHUNK:]
        super()._copy_flames(self._stage.GetRootLayer(), chunk)
        return True

    def _begin(self) -> None:
        """Tell every job its flames and what to write of them."""
        bounds = np.linspace(0, len(self._offsets), len(self._pool) + 1).round().astype(int)
        ranges = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
        largest = max(stop - start for start, stop in ranges)
        frames = self._clips.frames or max(JOB_CLIP_MIN_FRAMES,
                                           JOB_CLIP_BYTES // (largest * self._topology.n_points * _BYTES_PER_POINT))
        self._plans = [self._plan(k, start, stop, frames) for k, (start, stop) in enumerate(ranges)]
        self._pool.start(self._plans)

    def _plan(self, k: int, start: int, stop: int, clip_frames: int) -> _Plan:
        """What job ``k`` writes: flames ``start .. stop - 1`` (and the colliders, for job 0)."""
        animated, ops = self._animated[start:stop], self._bases.ops[start:stop]
        colliders = self._colliders.attrs if k == 0 else []
        declared = self._declare(animated, colliders, [path for flame in ops for pair in flame for path in pair])
        whole_run = self._clips.frames is None  # then the file reads as one layer would
        lights = {attrs[name] for attrs in animated for name in LIGHT_ATTRIBUTES if name in attrs} if whole_run \
            else set()
        heat_base = None if self._heat_base is None else self._heat_base[start:stop]
        look = dataclasses.replace(self._look, textures=self._looks.textures[start:stop], heat_base=heat_base,
                                   colliders=self._look.colliders if k == 0 else ())
        return _Plan(
            start=start, stop=stop, path=self.path, assets=self._asset, topology=self._topology, look=look,
            offsets=self._offsets[start:stop], frame_dt=self._frame_dt, moving=self._bases.moving,
            atlas=self._looks.atlas, colours=None if self._lights is None else self._lights.colours[start:stop],
            animated=[_strings(attrs) for attrs in animated],
            ops=[[(str(t), str(o)) for t, o in flame] for flame in ops],
            colliders=[_strings(attrs) for attrs in colliders],
            declared=_typed_strings([(a, t) for a, t in declared if a not in lights]),
            keys=_typed_strings([(a, t) for a, t in declared if a in lights]) if lights else None,
            clip_frames=clip_frames, clip_set=f"{self._clips.clip_set}_{k:02d}", folder=f"clips/job_{k:02d}")

    def write(self, positions: np.ndarray, velocities: np.ndarray | None = None, *,
              temperatures: np.ndarray | None = None, colliders=None, bases=None) -> None:
        """Hand one frame to the jobs (see :meth:`UsdWriter.write`); returns once it is in shared memory,
        waiting while :data:`SLOTS` frames are. Velocities go with every frame or with none.

        Raises:
            ParamError: An array of the wrong shape, a missing one, or velocities with some frames only.
            OutputError: A job failed (a full disk) or ended.
            RuntimeError: The writer is already closed.
        """
        if self._stage is None:
            raise RuntimeError("ParallelUsdWriter.write() after close() or abort()")
        shape = (len(self._offsets), self._topology.n_points, 3)
        arrays = {"positions": check_frame("positions", positions, shape)}
        if velocities is not None:
            arrays["velocities"] = check_frame("velocities", velocities, shape)
        if self._heat_base is not None:
            arrays["temperatures"] = check_temperatures(temperatures, shape[:2])
        poses = check_bases(bases, shape[0], self._bases.moving)
        if poses is not None:
            arrays["translation"], arrays["rotation"] = poses
        self._pool.put(arrays, self._colliders.check_frame(colliders), idle=self._copy_some)
        self._n_frames += 1

    def abort(self) -> None:
        """Stop every job, then discard everything written."""
        if self._pool is not None:
            self._pool.stop()
        super().abort()

    def _finish_samples(self) -> None:
        """Wait for every job to save its clips, then compose them: a clip set a job, and the light keys' layers."""
        finished = self._pool.finish(idle=self._copy_some)
        while self._copy_some():
            pass
        root, prim = self._stage.GetRootLayer(), self._stage.GetPrimAtPath(ROOT)
        manifest = []
        self.job_rss = [rss for _, _, rss in finished]
        with Sdf.ChangeBlock():  # the stage recomposes once, not for every edit
            for plan, (starts, declared, _) in zip(self._plans, finished):
                clips = Clips(plan.clip_frames, plan.clip_set, self._frame_dt, plan.folder)
                clips.starts = starts
                clips.compose(prim, self._n_frames, self._asset)
                if plan.keys is not None:
                    add_sublayer(root, self._asset(plan.folder, "lights.usdc")[1], ROOT)
                manifest += _typed_paths(declared)
            keep_defaults(root, manifest, self._asset, self._frame_dt)


@dataclass(frozen=True)
class _Plan:
    """What one job writes: its flames, their parts' settings, and their attributes as strings (Sdf paths
    and value types do not pickle)."""

    start: int
    stop: int
    path: Path
    assets: Assets
    topology: Topology
    look: Look
    offsets: np.ndarray
    frame_dt: float
    moving: bool
    atlas: Atlas | None
    colours: np.ndarray | None  # the lights' colours (so that a job need not load the textures); None: no lights
    animated: list[dict[str, str]]
    ops: list[list[tuple[str, str]]]
    colliders: list[dict[str, str]]
    declared: list[tuple[str, str]]
    keys: list[tuple[str, str]] | None  # the attributes of the whole run's light keys; None: in the clips
    clip_frames: int
    clip_set: str
    folder: str


def _strings(attrs: dict[str, Sdf.Path]) -> dict[str, str]:
    return {name: str(path) for name, path in attrs.items()}


def _typed_strings(declared: list[tuple[Sdf.Path, Sdf.ValueTypeName]]) -> list[tuple[str, str]]:
    return [(str(path), str(kind)) for path, kind in declared]


def _typed_paths(declared: list[tuple[str, str]]) -> list[tuple[Sdf.Path, Sdf.ValueTypeName]]:
    return [(Sdf.Path(path), Sdf.ValueTypeNames.Find(kind)) for path, kind in declared]


# ------------------------------------------------------------------------------ shared memory


class _Slots:
    """:data:`SLOTS` frames' arrays in one shared-memory block, made by the main process and read by the jobs.

    Args:
        layout: ``(name, shape, dtype)`` of each array of a frame.
        name: The block to attach to; None makes a new one.
    """

    def __init__(self, layout: tuple[tuple[str, tuple[int, ...], str], ...], name: str | None = None) -> None:
        self.layout = layout
        sizes = [-(-int(np.prod(shape)) * np.dtype(dtype).itemsize // 64) * 64 for _, shape, dtype in layout]
        per_slot = sum(sizes)
        self._block = shared_memory.SharedMemory(name=name, create=name is None, size=max(1, SLOTS * per_slot))
        self.name = self._block.name
        self._views: list[dict[str, np.ndarray]] = []
        for slot in range(SLOTS):
            offset, views = slot * per_slot, {}
            for (field, shape, dtype), size in zip(layout, sizes):
                views[field] = np.ndarray(shape, dtype, buffer=self._block.buf, offset=offset)
                offset += size
            self._views.append(views)

    @classmethod
    def like(cls, arrays: dict[str, np.ndarray]) -> _Slots:
        """A new block whose slots hold arrays like ``arrays``."""
        return cls(tuple((name, a.shape, a.dtype.str) for name, a in arrays.items()))

    def put(self, slot: int, arrays: dict[str, np.ndarray]) -> None:
        """Copy ``arrays`` (the names and shapes of the layout) into ``slot``."""
        for name, view in self._views[slot].items():
            np.copyto(view, arrays[name])

    def frame(self, slot: int, start: int, stop: int) -> dict[str, np.ndarray]:
        """Views of flames ``start .. stop - 1`` of the arrays in ``slot``."""
        return {name: view[start:stop] for name, view in self._views[slot].items()}

    def close(self, unlink: bool = False) -> None:
        """Let go of the block (and, with ``unlink``, remove it: the main process, once no job reads it)."""
        self._views.clear()
        self._block.close()
        if unlink:
            with contextlib.suppress(FileNotFoundError):
                self._block.unlink()


# ------------------------------------------------------------------------------ the main side


class _Pool:
    """The jobs of one export, seen from the main process: their processes, pipes and the frames in flight.

    Args:
        n: Jobs to start.
        path: The export's destination (what error messages name).
    """

    def __init__(self, n: int, path: Path) -> None:
        context = multiprocessing.get_context("spawn")  # safe beside threads (Warp's, the writing thread)
        self._path, self._conns, self._procs = path, [], []
        self._slots: _Slots | None = None
        self._free, self._pending = list(range(SLOTS)), {}
        self._finished: dict[int, tuple] = {}
        try:
            for k in range(n):
                mine, theirs = context.Pipe()
                proc = context.Process(target=_job_main, args=(theirs,), name=f"silkflame-usd-job-{k}", daemon=True)
                proc.start()
                theirs.close()
                self._conns.append(mine)
                self._procs.append(proc)
        except BaseException as exc:
            self.stop()
            if isinstance(exc, OSError):
                raise OutputError(f"cannot write {path}: starting its writing jobs failed: {exc}") from None
            raise

    def __len__(self) -> int:
        return len(self._procs)

    def start(self, plans: list[_Plan]) -> None:
        """Send every job its plan."""
        for conn, plan in zip(self._conns, plans):
            self._send(conn, ("plan", plan))

    def put(self, arrays: dict[str, np.ndarray], colliders, idle: Callable[[], bool] | None = None) -> None:
        """Copy one frame into a free slot (waiting for one) and tell every job; job 0 takes the colliders.
        While waiting, ``idle()`` is called for as long as it says it did some work."""
        if self._slots is None:
            self._slots = _Slots.like(arrays)
            for conn in self._conns:
                self._send(conn, ("slots", self._slots.layout, self._slots.name))
        elif tuple(arrays) != tuple(name for name, _, _ in self._slots.layout):
            raise ParamError("velocities: a parallel writer takes them with every frame or with none")
        self._receive(timeout=0.0)  # a job's failure, as soon as it is known
        while not self._free:
            self._wait(idle)
        slot = self._free.pop()
        self._slots.put(slot, arrays)
        for k, conn in enumerate(self._conns):
            self._send(conn, ("frame", slot, colliders if k == 0 else None))
        self._pending[slot] = len(self._conns)

    def finish(self, idle: Callable[[], bool] | None = None) -> list[tuple]:
        """Tell every job to save its last clips and wait until all have (calling ``idle`` as :meth:`put`
        does): what each one's :meth:`_Job.finish` gives."""
        for conn in self._conns:
            self._send(conn, ("finish",))
        while len(self._finished) < len(self._conns):
            self._wait(idle)
        finished = [self._finished[k] for k in range(len(self._conns))]
        self.stop()  # their files are saved: what is left of them is their interpreters' exit
        return finished

    def stop(self) -> None:
        """End every job still running (SIGTERM, then SIGKILL), and free the shared memory. Idempotent."""
        for proc in self._procs:
            if proc.is_alive():
                proc.terminate()
        for proc in self._procs:
            proc.join(_TIMEOUT)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self._conns:
            conn.close()
        self._procs, self._conns = [], []
        if self._slots is not None:
            self._slots.close(unlink=True)
            self._slots = None

    def _send(self, conn, message) -> None:
        try:
            conn.send(message)
        except OSError:  # the job has ended: say why, if it told
            self._receive(timeout=_TIMEOUT)
            raise self._ended(self._conns.index(conn)) from None

    def _wait(self, idle: Callable[[], bool] | None) -> None:
        """Take the jobs' messages: at once, if ``idle()`` did some work, else waiting for one."""
        self._receive(timeout=0.0 if idle is not None and idle() else None)

    def _receive(self, timeout: float | None = None) -> None:
        """Take the jobs' messages (waiting up to ``timeout`` seconds for one, None: as long as it takes)."""
        running = [conn for k, conn in enumerate(self._conns) if k not in self._finished]  # finished: then ended
        for conn in multiprocessing.connection.wait(running, timeout):
            k = self._conns.index(conn)
            try:
                message = conn.recv()
            except (EOFError, OSError):
                raise self._ended(k) from None
            if message[0] == "done":
                self._pending[message[1]] -= 1
                if not self._pending[message[1]]:
                    self._free.append(message[1])
            elif message[0] == "finished":
                self._finished[k] = message[1]
            else:
                raise _error(self._path, k, *message[1:])

    def _ended(self, k: int) -> OutputError:
        proc = self._procs[k]
        proc.join(_TIMEOUT)
        return OutputError(f"cannot write {self._path}: its writing job {k} ended (exit code {proc.exitcode})")


def _error(path: Path, k: int, kind: str, text: str, errno: int | None, where: str) -> BaseException:
    """The exception a job reported, rebuilt in the main process: its own kind for the package's errors."""
    if kind == "OutputError":
        error = OutputError(text)
        error.errno = errno
        return error
    if kind == "ParamError":
        return ParamError(text)
    error = RuntimeError(f"writing {path}: job {k} failed: {text}")
    error.add_note(where)
    return error


# ------------------------------------------------------------------------------ the jobs' side


def _job_main(conn) -> None:
    """A job's process: its plan, then the frames it is told of, until it is told to finish."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C is the main process's to handle: it stops the jobs
    slots = None
    try:
        job = _Job(conn.recv()[1])
        while (message := conn.recv())[0] != "finish":
            if message[0] == "slots":
                slots = _Slots(message[1], name=message[2])
            else:
                job.write(slots.frame(message[1], job.start, job.stop), message[2])
                conn.send(("done", message[1]))
        conn.send(("finished", job.finish()))
    except (EOFError, ConnectionError):
        return  # the main process has ended: nothing of this export will be published
    except BaseException as exc:  # told to the main process, which stops the export
        kind = type(exc).__name__ if isinstance(exc, (OutputError, ParamError)) else "other"
        with contextlib.suppress(OSError):
            conn.send(("error", kind, f"{type(exc).__name__}: {exc}" if kind == "other" else str(exc),
                       getattr(exc, "errno", None), traceback.format_exc()))
    finally:
        if slots is not None:
            with contextlib.suppress(BufferError):  # a view still held: the process's end frees it
                slots.close()


class _Job:
    """The samples of one job's flames, from its plan: what a single writer writes of them."""

    def __init__(self, plan: _Plan) -> None:
        self.start, self.stop, self._path = plan.start, plan.stop, plan.path
        ops = [[(Sdf.Path(t), Sdf.Path(o)) for t, o in flame] for flame in plan.ops]
        parts = Parts.build(plan.look, plan.topology, plan.offsets, plan.frame_dt, plan.moving, ops, plan.colours)
        if plan.atlas is not None:
            parts.looks.use_atlas(plan.atlas, plan.topology.uvs)
        parts.colliders.attrs = [{name: Sdf.Path(p) for name, p in attrs.items()} for attrs in plan.colliders]
        self._clips = Clips(plan.clip_frames, plan.clip_set, plan.frame_dt, plan.folder)
        self._keys = None
        if plan.keys is not None:
            with output_errors(plan.path, "saving a value clip"):
                self._keys = new_layer(plan.assets(plan.folder, "lights.usdc")[0], _typed_paths(plan.keys),
                                       plan.frame_dt)
        animated = [{name: Sdf.Path(p) for name, p in attrs.items()} for attrs in plan.animated]
        self._samples = Samples(plan.path, plan.topology.n_points, parts, frame_dt=plan.frame_dt, clips=self._clips,
                                animated=animated, declared=_typed_paths(plan.declared), assets=plan.assets,
                                keys=self._keys)

    def write(self, frame: dict[str, np.ndarray], colliders) -> None:
        """Write one frame of this job's flames from the views ``frame`` of a slot."""
        bases = None
        if "translation" in frame:  # copies: the writer keeps the last poses, and the slot is reused
            bases = (frame["translation"].copy(), frame["rotation"].copy())
        self._samples.write(frame["positions"], frame.get("velocities"), temperatures=frame.get("temperatures"),
                            colliders=colliders, bases=bases)

    def finish(self) -> tuple[list[int], list[tuple[str, str]], int]:
        """Save the last clip and the light keys; returns the clips' first frames, the manifest's attributes
        and this process's peak resident memory, bytes."""
        with output_errors(self._path, "saving a value clip"):
            self._samples.finish()
            if self._keys is not None:
                self._keys.Save()
        return list(self._clips.starts), _typed_strings(self._samples.manifest), _peak_rss()


def _peak_rss() -> int:
    """This process's peak resident memory, bytes (0 where it cannot be told).

    On Linux, ``VmHWM``: getrusage's ``ru_maxrss`` of a spawned process starts at its parent's.
    """
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    try:
        import resource
    except ImportError:  # pragma: no cover - Windows
        return 0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024  # kilobytes on Linux
