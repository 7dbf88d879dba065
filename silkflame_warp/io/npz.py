"""Writing simulated frames to a NumPy ``.npz`` archive, streamed frame by frame.

Arrays in the archive:

* ``positions``: ``(frames, n_flames, n_points, 3)`` float32 world-space positions, metres.
* ``offsets``: ``(n_flames, 3)`` float64 world position of each flame's local origin.
* ``faces``: ``(n_quads, 4)`` int32 quad corners; ``uvs``: ``(n_points, 2)`` float32.
* ``time``: ``(frames,)`` float64 simulated time of each frame, seconds.
* ``velocities`` (only when frames are written with velocities, ``silkflame run --velocities``):
  ``(frames, n_flames, n_points, 3)`` float32 point velocities, metres per second.
* ``base_translation`` and ``base_rotation`` (only for flames whose bases move or turn: a scene
  with direction, :attr:`Scene.directed <silkflame_warp.Scene.directed>`, or a rest orientation,
  ``orient``): ``(frames, n_flames, 3)`` float64 world position of each flame's base, metres, and
  ``(frames, n_flames, 4)`` float64 unit quaternions ``(x, y, z, w)``, its rotation about that
  point, as :meth:`Simulator.base_poses <silkflame_warp.Simulator.base_poses>` gives them. A
  point ``p`` in the flame's own frame is at ``base_translation + rotate(base_rotation, p)``, and
  that is what ``positions`` holds. An archive of still, upright flames has neither array, and is
  the same file as before they existed: ``positions`` is then its points plus ``offsets``.

A run of N frames writes ``frames = N + 1``: the frame it starts from, then one per step.

A sharded archive (:func:`silkflame_warp.farm.run`) is a folder of ordinary archives, each of a
contiguous range of flames, and a small top-level ``.npz`` (:func:`write_npz_index`) holding what a
single archive holds except the per-frame arrays (``offsets``, ``faces``, ``uvs``, ``time``), plus
``manifest``, a JSON string: ``{"format": "silkflame farm npz", "version": 1, "n_flames", "frames",
"shards": [{"start", "stop", "file", "key"}, ...]}``, each shard's file relative to the top-level
file's folder. :func:`load_npz` reads any per-frame array (``positions`` by default) of either
kind as one array.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from ..core.params import ParamError
from ..core.topology import Topology
from ..core.transforms import quat_rotate
from .publish import FrameWriter, atomic_path, check_bases, check_output_path, output_errors

__all__ = ["MANIFEST_FORMAT", "NpzWriter", "check_npz_path", "load_npz", "write_npz_index"]

MANIFEST_FORMAT = "silkflame farm npz"
"""The ``format`` of a sharded archive's manifest."""


class NpzWriter(FrameWriter):
    """Streams frames into a ``.npz`` file without holding past frames in memory.

    The archive appears at ``path`` only when :meth:`close` succeeds; until then it is written to
    a temporary file beside it, which :meth:`abort` (or an exception in a ``with`` block) removes.

    Args:
        path: Output file, ending in ``.npz``.
        topology: The cloth grid shared by all flames.
        offsets: ``(n_flames, 3)`` world offsets of the flames.
        frames: Number of frames that will be written.
        frame_dt: Seconds per frame.
        start_frame: Frame number of the first frame written; frame k is at ``k * frame_dt`` s.
        moving: Whether the flames' bases move or turn: every frame then comes with its base poses
            (:meth:`write`'s ``bases``), which place the points in the world and are stored as
            ``base_translation`` and ``base_rotation``.

    Raises:
        ParamError: The path does not end in ``.npz``, is a directory or cannot be written.
        OutputError: (here, from :meth:`write` or :meth:`close`) writing failed part-way, e.g. on a
            full disk; the writer is aborted and any earlier file is left as it was.
    """

    def __init__(self, path, topology: Topology, offsets: np.ndarray, *, frames: int, frame_dt: float,
                 start_frame: int = 0, moving: bool = False):
        self.path = check_npz_path(path)
        self._offsets = np.asarray(offsets, dtype=np.float64)
        self._frames, self._written, self._moving = frames, 0, bool(moving)
        self._times = (start_frame + np.arange(frames)) * frame_dt
        self._atomic = atomic_path(self.path)
        try:
            self._tmp = self._atomic.__enter__()
        except OSError as e:
            raise ParamError(f"output {self.path}: cannot write there: {e.strerror}") from None
        self._zip = self._stream = None
        # The arrays after positions, each streamed into a scratch file until close (a zip takes one entry at
        # a time): velocities from the first frame that has them, the base poses with moving flames.
        self._scratch: dict[str, tuple] = {}  # name: (scratch file, shape in all, dtype)
        self._shape = (frames, len(self._offsets), topology.n_points, 3)
        with self._failing("starting the archive"):
            self._zip = zipfile.ZipFile(self._tmp, "w", allowZip64=True)
            for name, array in (("offsets", self._offsets), ("faces", topology.faces), ("uvs", topology.uvs),
                                ("time", self._times)):
                self._zip.writestr(f"{name}.npy", _npy_bytes(array))
            self._stream = self._zip.open("positions.npy", "w", force_zip64=True)
            np.lib.format.write_array_header_2_0(
                self._stream, {"descr": "<f4", "fortran_order": False, "shape": self._shape}
            )

    @contextlib.contextmanager
    def _failing(self, doing: str):
        """Abort, and raise one OutputError naming the file, if writing fails inside the block."""
        try:
            with output_errors(self.path, doing):
                yield
        except BaseException:
            self.abort()
            raise

    def write(self, positions: np.ndarray, velocities: np.ndarray | None = None, *, temperatures=None,
              colliders=None, bases=None) -> None:
        """Append one frame of local-frame positions ``(n_flames, n_points, 3)``, velocities of that shape
        if given (every frame or none), and the base poses ``(translation, rotation)`` of moving flames
        (:func:`~silkflame_warp.io.publish.check_bases`); temperatures and colliders are not stored.

        Raises:
            ParamError: Base poses missing for moving flames, given for still ones, or of the wrong shapes.
        """
        if self._written >= self._frames:
            raise ValueError(f"all {self._frames} frames have already been written")
        if (velocities is not None) != ("velocities" in self._scratch) and self._written:
            raise ValueError("velocities must be given with every frame or with none")
        poses = check_bases(bases, len(self._offsets), self._moving)
        if poses is None:
            world = positions + self._offsets[:, None, :]
        else:
            world = poses[0][:, None, :] + quat_rotate(poses[1][:, None, :], positions)
        with self._failing(f"writing frame {self._written}"):
            self._stream.write(world.astype("<f4").tobytes())
            if velocities is not None:
                self._append("velocities", velocities, self._shape, "<f4")
            if poses is not None:
                self._append("base_translation", poses[0], self._shape[:2] + (3,), "<f8")
                self._append("base_rotation", poses[1], self._shape[:2] + (4,), "<f8")
        self._written += 1

    def _append(self, name: str, frame: np.ndarray, shape: tuple, descr: str) -> None:
        """Add one frame of the array ``name`` (of ``shape`` and ``descr`` in all) to its scratch file."""
        if name not in self._scratch:
            self._scratch[name] = (tempfile.TemporaryFile(), shape, descr)
        self._scratch[name][0].write(np.asarray(frame, dtype=descr).tobytes())

    def close(self) -> Path:
        """Finish the archive and move it into place. Returns the path written."""
        if self._atomic is None:
            raise RuntimeError("NpzWriter.close() after close() or abort()")
        if self._written != self._frames:
            self.abort()
            raise ValueError(f"{self._written} of {self._frames} frames were written; nothing saved")
        with self._failing("finishing the archive"):
            self._stream.close()
            for name, (scratch, shape, descr) in self._scratch.items():
                with self._zip.open(f"{name}.npy", "w", force_zip64=True) as stream:
                    np.lib.format.write_array_header_2_0(stream, {"descr": descr, "fortran_order": False,
                                                                  "shape": shape})
                    scratch.seek(0)
                    shutil.copyfileobj(scratch, stream, 1 << 20)
                scratch.close()
            self._scratch = {}
            self._zip.close()
            self._atomic.__exit__(None, None, None)
        self._atomic = None
        return self.path

    def abort(self) -> None:
        """Discard the archive; any earlier file at ``path`` is left untouched. Safe to call again."""
        for part in (*(scratch for scratch, _, _ in self._scratch.values()), self._stream, self._zip):
            with contextlib.suppress(Exception):  # a full disk may fail these again; the file goes anyway
                if part is not None:
                    part.close()
        self._stream = self._zip = None
        self._scratch = {}
        if self._atomic is not None:
            atomic, self._atomic = self._atomic, None
            atomic.__exit__(RuntimeError, RuntimeError("aborted"), None)


def check_npz_path(path) -> Path:
    """Refuse, before anything is simulated, an ``.npz`` destination that cannot be a file
    (:func:`~silkflame_warp.io.publish.check_output_path`; the writer's first write tells an
    unwritable folder).

    Raises:
        ParamError: The path does not end in ``.npz`` or is an existing directory.
    """
    return check_output_path(path, (".npz",), writable=False)


def write_npz_index(path: str | os.PathLike, offsets: np.ndarray, shards: list[dict]) -> Path:
    """Write the top-level file of a sharded archive (see the module docstring), atomically.

    Args:
        path: The top-level .npz.
        offsets: ``(n_flames, 3)`` world offsets of all the flames.
        shards: Per shard, in flame order: ``{"start", "stop", "file", "key"}``, its flames
            ``start .. stop - 1``, its archive relative to the folder of ``path`` (the first one's
            ``faces``, ``uvs`` and ``time`` are copied) and the hash it was made from.

    Raises:
        ParamError: ``path`` cannot be written.
    """
    path = Path(path)
    with np.load(path.parent / shards[0]["file"]) as first:
        shared = {name: first[name] for name in ("faces", "uvs", "time")}
    manifest = {"format": MANIFEST_FORMAT, "version": 1, "n_flames": len(offsets), "frames": int(len(shared["time"])),
                "shards": shards}
    try:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, manifest=np.array(json.dumps(manifest)), offsets=offsets, **shared)
    except OSError as e:
        raise ParamError(f"output {path}: cannot write: {e}") from None
    return path


def load_npz(path: str | os.PathLike, mmap: bool = True, name: str = "positions") -> np.ndarray:
    """Positions (or another per-frame array) of an .npz written by :func:`silkflame_warp.farm.run` (or by a
    single process) as one array.

    Args:
        path: The top-level .npz.
        mmap: Memory-map each shard's array instead of reading it (archives are stored
            uncompressed). A farmed file of one shard, or a single-process file, is then returned
            as the map itself; several shards are copied from their maps into one array.
        name: The array: ``positions``, ``velocities``, ``base_translation`` or ``base_rotation``
            (see the module docstring), each ``(frames, n_flames, ...)``.

    Returns:
        By default ``(frames, n_flames, n_points, 3)`` float32 world-space positions, metres.

    Raises:
        ParamError: The file is missing, is not a silkflame .npz, or has no such array.
    """
    path = Path(path)
    try:
        with np.load(path) as archive:
            manifest = json.loads(str(archive["manifest"])) if "manifest" in archive.files else None
    except (OSError, ValueError) as e:
        raise ParamError(f"{path}: cannot read as .npz: {e}") from None
    if manifest is None:
        return _array(path, name, mmap)
    parts = [(s["start"], s["stop"], _array(path.parent / s["file"], name, mmap)) for s in manifest["shards"]]
    if len(parts) == 1:
        return parts[0][2]
    shape = list(parts[0][2].shape)
    shape[1] = manifest["n_flames"]
    whole = np.empty(shape, dtype=parts[0][2].dtype)
    for start, stop, part in parts:
        whole[:, start:stop] = part
    return whole


def _array(path: Path, name: str, mmap: bool) -> np.ndarray:
    """The array ``name`` of one .npz, memory-mapped when stored uncompressed."""
    try:
        with zipfile.ZipFile(path) as archive:
            held = [entry.removesuffix(".npy") for entry in archive.namelist()]
            info = archive.getinfo(f"{name}.npy") if name in held else None
    except (OSError, zipfile.BadZipFile) as e:
        raise ParamError(f"{path}: cannot read {name}: {e}") from None
    if info is None:
        raise ParamError(f"{path}: no array {name!r}: this archive holds {', '.join(held)}")
    try:
        if not mmap or info.compress_type != zipfile.ZIP_STORED:
            with np.load(path) as data:
                return data[name]
        with open(path, "rb") as f:
            f.seek(info.header_offset)
            local = f.read(30)
            start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") \
                + int.from_bytes(local[28:30], "little")
            f.seek(start)
            version = np.lib.format.read_magic(f)
            read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) \
                else np.lib.format.read_array_header_2_0
            shape, fortran, dtype = read_header(f)
            offset = f.tell()
        return np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")
    except (OSError, KeyError, ValueError) as e:
        raise ParamError(f"{path}: cannot read {name}: {e}") from None


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array))
    return buffer.getvalue()
