"""Writing files so that nothing half-written is ever left at the destination.

Every output has one commit point: the atomic rename (``os.replace``) of its main file onto the
destination, :func:`publish`. Everything else is written aside first, under names unique to that
write, so a crash, a signal or a full disk at any moment leaves either the previous file or the
complete new one:

* A single file (``.npz``, an image, a ``.usdz``) is written to a hidden temporary file beside
  the destination (:func:`atomic_path`) and renamed onto it.
* A main file with side files (``.usda``/``.usdc``/``.usd`` and their textures and clips) is
  written into a hidden staging folder beside the destination (:class:`StagingDir`). Its side
  files go into a folder unique to that write, ``<assets>/<export id>/``, that no earlier file
  refers to; it is moved under the assets folder (a new name, replacing nothing), then the main
  file is renamed into place, and only then are asset folders that the main file no longer
  refers to removed.

Writers in progress hold an exclusive ``flock`` on their staging file or folder; leftovers of
writers that were killed (no lock held) are swept by the next write to the same destination.
A program that shows a published file (a viewer) takes the same lock, shared, on that write's
staging entry (:func:`hold`), so later writes keep the side files it reads until it lets go.
Where ``fcntl`` is missing (Windows), nothing is swept.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["USD_SUFFIXES", "AssetHold", "FrameWriter", "OutputError", "StagingDir", "atomic_path", "check_bases",
           "check_output_path", "check_writable", "held", "hold", "output_errors", "publish", "published",
           "remove_if_dead", "remove_path", "short_name"]

USD_SUFFIXES = (".usda", ".usdc", ".usd", ".usdz")
"""File name suffixes of the USD files :class:`~silkflame_warp.io.usd.UsdWriter` writes."""

_TOKEN = re.compile(r"[a-z0-9_]{8}")  # what tempfile puts in the names it makes
_EXPORT_ID = re.compile(r"export_([a-z0-9_]{8})")  # an export's asset folder: its staging folder's token
_published: list[Path] = []


class OutputError(OSError):
    """Writing an output failed part-way (a full disk, a lost permission, a vanished folder).

    The message names the destination, what was being done and why it failed. Nothing was
    published: any previous file at the destination is intact.
    """


def published() -> list[Path]:
    """Every path this process has published (renamed into place), oldest first."""
    return list(_published)


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back over the block; one that arrives meanwhile is handled at its end.

    Python runs signal handlers in the main thread only, so there the handlers are swapped for
    ones that note the signal, and the old handler is run for it afterwards. Elsewhere no handler
    can interrupt the block.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []
    old = {sig: signal.signal(sig, lambda signum, frame: caught.append(signum))
           for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        for sig in caught:
            if callable(old[sig]):
                old[sig](sig, None)
            elif old[sig] == signal.SIG_DFL:
                signal.raise_signal(sig)


def publish(src: str | os.PathLike, dst: str | os.PathLike) -> None:
    """The commit point of a write: rename ``src`` onto ``dst`` atomically and record it in :func:`published`.

    SIGINT and SIGTERM are held back over the rename and the record, so a signal cannot fall
    between them: if the rename happened, :func:`published` says so.
    """
    with _signals_held():
        os.replace(src, dst)
        _published.append(Path(dst))


def _name_max(directory: Path) -> int:
    try:
        return os.pathconf(directory, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):  # pragma: no cover - unusual file systems
        return 255


def short_name(name: str, room: int, directory: str | os.PathLike) -> str:
    """``name``, or a shortened form of it, leaving ``room`` bytes within ``directory``'s file-name limit.

    A name that is too long keeps as much of its start as fits, followed by ``~`` and a hash of
    the whole name, so different long names stay different.
    """
    limit = _name_max(Path(directory))
    encoded = name.encode()
    if len(encoded) + room <= limit:
        return name
    digest = hashlib.sha1(encoded).hexdigest()[:10]
    return encoded[: max(0, limit - room - 11)].decode(errors="ignore") + "~" + digest


def _lock(fd: int, wait: bool) -> bool:
    """Take the exclusive lock on ``fd``; False when another holds it and ``wait`` is off."""
    if fcntl is None:  # pragma: no cover - Windows
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
    except BlockingIOError:
        return False
    return True


def _held(path: Path) -> bool:
    """Whether a live writer holds ``path`` (a staging file or folder) locked; False if it is gone."""
    if fcntl is None:  # pragma: no cover - Windows: assume every one is alive
        return True
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        return not _lock(fd, wait=False)
    finally:
        os.close(fd)


def remove_if_dead(path: Path) -> None:
    """Remove a staging file or folder unless a live writer holds it."""
    if fcntl is None:  # pragma: no cover - Windows
        return
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        if not _lock(fd, wait=False):
            return
        remove_path(path)
    finally:
        os.close(fd)


def remove_path(path: Path) -> None:
    """Remove a file or folder (a link itself, not what it points to), whatever is in it."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _staging_entries(directory: Path, prefix: str, suffix: str) -> Iterator[tuple[Path, str]]:
    """``(path, token)`` of every entry named ``prefix + token + suffix`` in ``directory``."""
    try:
        names = os.listdir(directory)
    except OSError:
        return
    for name in names:
        token = name[len(prefix): len(name) - len(suffix)]
        if name.startswith(prefix) and name.endswith(suffix) and _TOKEN.fullmatch(token):
            yield directory / name, token


def _claimed(make: Callable[[], tuple[int | None, str]]) -> tuple[int | None, Path]:
    """Make a unique staging entry and lock it; retried if a sweeper removed it before the lock.

    Returns the locked descriptor (None where there is no ``fcntl``) and the entry's path.
    """
    while True:
        fd, name = make()
        if fcntl is None:  # pragma: no cover - Windows: no locks, and an open file cannot be renamed
            if fd is not None:
                os.close(fd)
            return None, Path(name)
        if fd is None:
            try:
                fd = os.open(name, os.O_RDONLY)
            except FileNotFoundError:  # a sweeper took the folder before it could be opened: make another
                continue
        _lock(fd, wait=True)
        if os.fstat(fd).st_nlink:
            return fd, Path(name)
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; move it into place only if the block succeeds.

    The temporary file keeps ``path``'s suffix, so writers that pick a format from it still work,
    and it is held locked while the block runs. On any exception it is removed and ``path`` is left
    as it was. Temporary files of killed writers to ``path`` are removed first.

    Raises:
        OSError: The temporary file cannot be made (a missing permission, a full disk).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    prefix = f".{short_name(path.stem, 2 + 8 + len(path.suffix.encode()), path.parent)}."
    for leftover, _ in _staging_entries(path.parent, prefix, path.suffix):
        remove_if_dead(leftover)
    fd, tmp = _claimed(lambda: tempfile.mkstemp(prefix=prefix, suffix=path.suffix, dir=path.parent))
    done = False
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)  # mkstemp makes the file private; give it ordinary permissions
        yield tmp
        publish(tmp, path)
        done = True
    finally:
        if not done:
            tmp.unlink(missing_ok=True)
        if fd is not None:
            os.close(fd)


def check_output_path(path: str | os.PathLike, suffixes: tuple[str, ...], what: str = "output", *,
                      writable: bool = True) -> Path:
    """Refuse, before any work, a path that no writer of ``suffixes`` could publish; create nothing.

    The one check every output path goes through (frame writers, image files, the command line,
    the viewer's export): the suffix, in any case, is one of ``suffixes``, ``path`` is not a
    folder, and, with ``writable``, its folder can be written (:func:`check_writable`).

    Args:
        path: The file to be written.
        suffixes: The suffixes allowed, lower case with the dot (``(".npz",)``).
        what: How to name it in the message: ``"output"``, or the command-line flag or field.
        writable: Also probe the folder. A writer that creates its files at once leaves this off:
            its first write says why the folder cannot be written.

    Raises:
        ParamError: Another suffix, an existing directory at ``path``, or a folder that cannot be
            written.
    """
    from ..core.params import ParamError

    if not os.fspath(path):  # Path("") is ".": say what was given
        raise ParamError(f"{what} '': must be a file name ending in one of: {', '.join(suffixes)}")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in suffixes:
        raise ParamError(f"{what} {path}: unknown format {suffix or '(no suffix)'!r}; "
                         f"use one of: {', '.join(suffixes)}")
    return check_writable(path, what, probe=writable)


def check_writable(path: str | os.PathLike, what: str = "output", *, probe: bool = True) -> Path:
    """Check, before any work, that a file can be published at ``path``; create nothing.

    ``path`` must not be a folder, and (with ``probe``) the nearest folder above it that exists
    must let a temporary file (or, where folders are still to be made, a temporary folder) be made
    and removed again: the same operations an atomic write performs.

    Args:
        path: The file to be written.
        what: How to name it in the message: ``"output"``, or the command-line flag.
        probe: Probe the folder; without, only the directory check is made.

    Raises:
        ParamError: ``path`` is a directory, lies under a file, or its folder cannot be written.
    """
    from ..core.params import ParamError

    path = Path(path)
    if path.is_dir():
        raise ParamError(f"{what} {path} is a directory: must be a file name")
    if not probe:
        return path
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ParamError(f"{what} {path}: {parent} is not a folder")
    try:
        if parent == path.parent:
            fd, scratch = tempfile.mkstemp(prefix=f".{short_name(path.stem, 2 + 8, parent)}.", dir=parent)
            os.close(fd)
            os.unlink(scratch)
        else:
            os.rmdir(tempfile.mkdtemp(prefix=".silkflame.", dir=parent))
    except OSError as e:
        raise ParamError(f"{what} {path}: cannot write in {parent}: {e.strerror or e}") from None
    return path


def _entry(dest: Path, write_id: str) -> Path:
    """The staging entry of the write of ``dest`` with id ``write_id`` (``export_``/``bake_`` and a token):
    the file or folder its writer locks while it runs, ``.<destination name>.<token>``."""
    return dest.parent / f".{short_name(dest.name, 2 + 8, dest.parent)}.{write_id.partition('_')[2]}"


def held(dest: str | os.PathLike, write_id: str) -> bool:
    """Whether the write of ``dest`` with id ``write_id`` is still running, or a program holds its side
    files (:func:`hold`): then a sweep must keep them."""
    return _held(_entry(Path(dest), write_id))


class AssetHold:
    """A program's hold on the side files of a published file, taken by :func:`hold`; :meth:`release` (or
    leaving its ``with`` block) lets go. The lock goes with the process, as a writer's does.

    Attributes:
        dest: The main file.
        ids: The write ids held: those the main file referred to when the hold was taken.
    """

    def __init__(self, dest: str | os.PathLike, referenced: Callable[[Path], set[str] | None]) -> None:
        self.dest, self._fds = Path(dest), {}
        while True:  # the file may be replaced while its ids are locked: lock the ids of the file there then
            ids = referenced(self.dest) or set()
            for write_id in sorted(ids - set(self._fds)):
                self._fds[write_id] = _hold_entry(_entry(self.dest, write_id))
            for write_id in set(self._fds) - ids:
                self._let_go(write_id)
            if (referenced(self.dest) or set()) == ids:
                break
        self.ids = frozenset(ids)

    def release(self) -> None:
        """Let go of every id held; an entry no other program holds is removed."""
        for write_id in list(self._fds):
            self._let_go(write_id)
        self.ids = frozenset()

    def _let_go(self, write_id: str) -> None:
        fd = self._fds.pop(write_id)
        if fd is None:  # pragma: no cover - Windows
            return
        try:
            if _lock(fd, wait=False):  # nobody else holds it
                remove_path(_entry(self.dest, write_id))
        finally:
            os.close(fd)

    def __enter__(self) -> AssetHold:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def _hold_entry(path: Path) -> int | None:
    """Take a shared lock on the staging entry ``path``, made (an empty file) where it is gone; wait while
    its writer still holds it (that write has published and is finishing). Returns the descriptor."""
    if fcntl is None:  # pragma: no cover - Windows: nothing is swept
        return None
    while True:
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            try:
                fd = os.open(path, os.O_RDONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                continue
        fcntl.flock(fd, fcntl.LOCK_SH)
        if os.fstat(fd).st_nlink:  # not removed by a sweep or its writer before the lock
            return fd
        os.close(fd)


def hold(dest: str | os.PathLike, referenced: Callable[[Path], set[str] | None]) -> AssetHold:
    """Keep the side files of the file published at ``dest`` while a program shows it.

    The program holds, shared, the lock a live write holds on its staging entry, for each write id
    the file refers to, so every later write's sweep keeps those side files (as it keeps a live
    write's) until :meth:`AssetHold.release`. Take the hold before opening the file.

    Args:
        dest: The published main file (a USD layer, a flipbook's sidecar).
        referenced: The write ids a main file at ``dest`` refers to: the function its writer's sweep
            reads them with (:class:`StagingDir`'s ``referenced``).
    """
    return AssetHold(dest, referenced)


class StagingDir:
    """A locked, hidden folder beside a destination file, where a write with side files is prepared.

    Its name is ``.<destination name>.<export id>`` (the name shortened where the file-name limit
    needs it). The main file is written at ``path / main`` and the side files under
    ``path / assets / export_id``, so that relative asset paths from the main file resolve the
    same before and after :meth:`commit`.

    Args:
        dest: The destination file.
        assets: Name of the assets folder beside the destination, or None for a write without
            side files (a single packaged file).
        referenced: For asset sweeping: the export ids a main file at ``dest`` refers to (an
            empty set when there is no file), or None when that cannot be told (then nothing is
            removed).
        legacy: Names of folders under the assets folder that writes of an older layout shared
            (not one folder an export): swept as the export folders are, once the main file is
            known to refer to export folders alone (``referenced`` gives a set).

    Attributes:
        path: The staging folder.
        export_id: The id of this write, ``export_`` and its staging folder's token; unique among
            the writes to this destination, and the name of its asset folder.
    """

    def __init__(self, dest: str | os.PathLike, assets: str | None = None,
                 referenced: Callable[[Path], set[str] | None] | None = None, legacy: tuple[str, ...] = ()) -> None:
        self.dest = Path(dest)
        self.dest.parent.mkdir(parents=True, exist_ok=True)
        self.assets, self._referenced, self._legacy = assets, referenced, legacy
        self._fd, self._live = None, False
        self._prefix = f".{short_name(self.dest.name, 2 + 8, self.dest.parent)}."
        self.sweep(assets=False)
        self._fd, self.path = _claimed(lambda: (None, tempfile.mkdtemp(prefix=self._prefix, dir=self.dest.parent)))
        self._live = True
        self.export_id = "export_" + self.path.name[len(self._prefix):]

    @property
    def assets_dir(self) -> Path | None:
        """Where this write's side files go while it is staged (None without side files)."""
        return None if self.assets is None else self.path / self.assets / self.export_id

    def commit(self, main: str) -> None:
        """Publish: move this write's asset folder in beside the destination, then rename ``path / main``
        onto the destination (the commit point), then remove asset folders nothing refers to and the
        staging folder."""
        try:
            if self.assets is not None and self.assets_dir.is_dir():
                shared = self.dest.parent / self.assets
                shared.mkdir(exist_ok=True)
                os.rename(self.assets_dir, shared / self.export_id)  # a new, unique name: replaces nothing
            publish(self.path / main, self.dest)
            self.sweep()
        finally:
            self.discard()

    def sweep(self, assets: bool = True) -> None:
        """Remove staging folders of killed writes to this destination and, with ``assets``, asset
        folders under the assets folder that neither the destination's main file nor a live write
        refers to: export folders, and the older layout's shared folders (``legacy``)."""
        for leftover, _ in _staging_entries(self.dest.parent, self._prefix, ""):
            if leftover != getattr(self, "path", None):
                remove_if_dead(leftover)
        if not assets or self.assets is None or self._referenced is None:
            return
        shared = self.dest.parent / self.assets
        try:
            names = os.listdir(shared)
        except OSError:
            return
        ids = {name: m[1] for name in names if (m := _EXPORT_ID.fullmatch(name))}
        mine = self.export_id  # past its commit: not in progress, though still held
        unused = [i for i, token in ids.items()  # before reading the main file
                  if i == mine or not _held(self.dest.parent / f"{self._prefix}{token}")]
        unused += [name for name in names if name in self._legacy]
        keep = self._referenced(self.dest)
        if keep is None:
            return
        for export_id in unused:
            if export_id not in keep:
                shutil.rmtree(shared / export_id, ignore_errors=True)
        with contextlib.suppress(OSError):
            shared.rmdir()  # only if empty

    def discard(self) -> None:
        """Remove the staging folder and everything in it, and release it."""
        if self._live:
            shutil.rmtree(self.path, ignore_errors=True)
            if self._fd is not None:
                os.close(self._fd)
            self._fd, self._live = None, False


@contextlib.contextmanager
def output_errors(path: str | os.PathLike, doing: str) -> Iterator[None]:
    """Turn a failure to write (an ``OSError``, or a USD error about the file) into one :class:`OutputError`.

    Args:
        path: The destination the message names.
        doing: What was being done, e.g. ``"saving the stage"``.
    """
    try:
        yield
    except OutputError:
        raise
    except OSError as exc:
        where = f" ({exc.filename})" if exc.filename else ""
        error = OutputError(f"cannot write {path}: {doing} failed{where}: {exc.strerror or exc}")
        error.errno = exc.errno
        raise error from None
    except Exception as exc:
        if not type(exc).__module__.startswith("pxr"):
            raise
        raise OutputError(f"cannot write {path}: {doing} failed: {_usd_reason(exc, Path(path).parent)}") from None


def _usd_reason(exc: Exception, directory: Path) -> str:
    """The reason in a USD error message, without its C++ source location; USD does not pass the
    system's error on, so a full disk is told by asking for the free space."""
    text = " ".join(str(exc).split())
    reasons = re.findall(r" : '(.*?)'(?= Error in |$)", text) or [text]
    reason = reasons[-1].strip() or type(exc).__name__
    try:
        free = shutil.disk_usage(directory).free
    except OSError:
        return reason
    return f"No space left on device ({free:,} bytes free; {reason})" if free < 2**20 else reason


class FrameWriter:
    """Base of the writers that stream simulated frames into a file.

    Subclasses implement :meth:`write`, :meth:`close` (save atomically, return the path) and
    :meth:`abort` (discard, leaving any previous file untouched). As a context manager, leaving
    the block normally closes the writer and an exception aborts it.
    """

    def write(self, positions, velocities=None, *, temperatures=None, colliders=None, bases=None) -> None:
        """Append one frame: local positions ``(n_flames, n_points, 3)`` and, optionally, velocities
        of that shape, temperatures ``(n_flames, n_points)``, collider geometry and the flames' base
        poses (:func:`check_bases`); a format stores what it can hold."""
        raise NotImplementedError

    def close(self) -> Path:
        """Finish the file, move it into place and return its path."""
        raise NotImplementedError

    def abort(self) -> None:
        """Discard everything written."""
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


def check_bases(bases, n_flames: int, moving: bool):
    """One frame's base poses for a writer made with ``moving`` or without: ``(translation, rotation)``
    as float64 arrays, ``(n_flames, 3)`` world metres and ``(n_flames, 4)`` unit quaternions ``(x, y, z,
    w)`` (a point ``p`` of a flame's local positions is at ``translation + rotate(rotation, p)``), or
    None for flames that stand still.

    Raises:
        ParamError: Poses for still flames, none for moving ones, or of the wrong shapes.
    """
    import numpy as np

    from ..core.params import ParamError

    if not moving:
        if bases is not None:
            raise ParamError("bases: this writer's flames stand still (moving=False), so frames take no bases")
        return None
    try:
        translation, rotation = (np.asarray(b, dtype=np.float64) for b in bases)
    except (TypeError, ValueError):
        raise ParamError(f"bases: this writer's flames move (moving=True), so every frame needs "
                         f"(translation, rotation) of the {n_flames} bases") from None
    if translation.shape != (n_flames, 3) or rotation.shape != (n_flames, 4) \
            or not (np.isfinite(translation).all() and np.isfinite(rotation).all()):
        raise ParamError(f"bases: translation must be finite of shape {(n_flames, 3)} and rotation "
                         f"{(n_flames, 4)} (quaternions x, y, z, w)")
    return translation, rotation
