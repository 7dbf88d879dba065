"""Sharded runs: one scene's flames cut into shards, each simulated as a Ray task, composed into one file.

The cluster is set up as for every farm job (:mod:`silkflame_warp.pipeline.farm.cluster`): a
private local cluster unless ``address`` names a running one, the nodes probed first.

Sharding (:func:`run`): the driver resolves the scene once, so every random per-flame value is
decided there, and cuts its flames into contiguous shards (:meth:`Scene.slice`). Each shard is one
Ray task on one device (a share of a GPU, or cores of one node) that runs the ordinary
single-process path (:func:`silkflame_warp.pipeline.export.simulate`) and writes its shard with
the ordinary writers. Where every node shares the output folder the task writes it into
``<out>.shards/`` itself; elsewhere it writes it on its own node and the shard travels back
through Ray's object store, and the driver writes it into ``<out>.shards/`` with the same commit
point (:mod:`silkflame_warp.pipeline.farm.tasks`). No shared disk is needed.

* USD: each shard is a complete stage of its flames, their prims keeping their global names
  (``flame_0250`` is ``flame_0250`` in every shard count) and their value clips (``clip_frames``)
  in a clip set of their own. The driver then writes ``out``: one layer whose sublayers are the
  shards, last shard first so that the flames compose in index order, with the first shard's stage
  metadata (up axis, units, time codes, default prim). The composed stage has the prim paths,
  materials and texture images of a single-process export; each shard carries its own copy of
  the textures it uses.
* .npz: each shard is an ordinary ``.npz`` archive of its flames, and ``out`` is a small ``.npz``
  holding what a single-process archive holds except ``positions`` (``offsets``, ``faces``,
  ``uvs``, ``time``) plus ``manifest``, a JSON string listing the shards
  (:func:`silkflame_warp.io.npz.write_npz_index`). :func:`silkflame_warp.io.npz.load_npz` reads
  either kind of file as one ``(frames, flames, points, 3)`` array.

A shard's file name carries a hash of everything it depends on (:func:`shard_key`): the resolved
scene slice, its flame range, the frames, the format, the writer options, the step variant and
the versions of silkflame-warp, warp-lang and usd-core on the nodes. The complete shards in the
driver's ``<out>.shards/`` are the record a rerun resumes from: it finds them by that name and
skips them, so it resumes a run that stopped, and after a change to the scene reruns only the
shards whose flames changed. Shards that ``out`` no longer uses are removed once ``out`` is
written.

A worker process that dies mid-shard, or its node, is retried by Ray (``max_retries``); shards
are published only when complete, so a shard is either whole or absent. When a shard still
fails, the other shards finish, nothing is composed, and :class:`FarmError` names the failed
shard. Interrupted (Ctrl-C), the run says in its ``KeyboardInterrupt``'s note which shards it kept.

Sweeps are in :mod:`silkflame_warp.pipeline.farm.sweep`; they run on the same cluster set-up.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ...core.params import ParamError, check_int
from ...core.scene import Scene
from ...io.layout import load_scene
from ...io.npz import write_npz_index
from ...io.publish import atomic_path, check_writable, remove_path
from .cluster import CONNECT_TIMEOUT, FarmError, Options, Session, session
from .tasks import Job, Record, remove_leftovers, run_tasks, work_key

__all__ = ["FARM_SUFFIXES", "FarmReport", "Shard", "run", "shard_key"]

FARM_SUFFIXES = (".usda", ".usdc", ".usd", ".npz")
"""Output formats :func:`run` writes (a .usdz package cannot compose shard files)."""


@dataclass
class Shard(Record):
    """One shard of a :func:`run`, as the driver sees it (and, from :class:`~.tasks.Record`, its
    ``index``, ``status``, ``frames_done``, ``pids``, ``node``, ``error`` and ``attempts``).

    Attributes:
        start, stop: Its flames, ``start .. stop - 1`` of the scene.
        file: The shard's file, in ``<out>.shards/``.
        key: Hash of everything the shard depends on (part of the file name).
        frames: Frames it simulates.
        seconds: Wall time of its successful attempt, as the task measured it.
    """

    start: int
    stop: int
    file: Path
    key: str
    frames: int
    seconds: float = 0.0

    @property
    def n_flames(self) -> int:
        """Flames in the shard."""
        return self.stop - self.start


@dataclass(frozen=True)
class FarmReport:
    """What a :func:`run` did.

    Attributes:
        path: The top-level file written.
        n_flames, frames: The scene's flames, and the frames simulated (the file holds one more).
        shards: Every shard, in flame order.
        seconds: Wall time from the first task submitted to ``path`` written.
        compose_seconds: The part of it the driver spent writing ``path`` and cleaning up.
        in_place: Whether the tasks wrote their shards into the shared output folder themselves
            (else the shards travelled back through Ray and the driver wrote them).
    """

    path: Path
    n_flames: int
    frames: int
    shards: list[Shard]
    seconds: float
    compose_seconds: float = 0.0
    in_place: bool = True

    @property
    def ran(self) -> list[Shard]:
        """The shards simulated by this run (the others were reused)."""
        return [s for s in self.shards if s.status != "reused"]

    @property
    def flame_frames_per_s(self) -> float:
        """Flame-frames simulated and written per second of wall time, over the shards that ran."""
        work = sum(s.n_flames for s in self.ran) * self.frames
        return work / self.seconds if self.seconds > 0 else float("inf")


# ----------------------------------------------------------------------------------- the shards


def _shard_task(folder: Path, name: str, scene: Scene, frames: int, device: str, variant: str,
                clip_frames: int | None, velocities: bool, names: list[str] | None, clip_set: str | None,
                progress) -> tuple[float, list[str]]:
    """Simulate one shard and write it as ``folder / name``; the body of a shard's task
    (:func:`~.tasks.farm_task`). Returns its wall time, seconds, and the file's name."""
    import warp as wp

    from ...sim.simulator import Simulator
    from ..export import simulate

    wp.config.log_level = wp.LOG_WARNING
    start = time.perf_counter()
    sim = Simulator(scene, device=device, variant=variant)
    simulate(sim, frames, out=folder / name, progress=progress, clip_frames=clip_frames, velocities=velocities,
             names=names, clip_set=clip_set)
    return time.perf_counter() - start, [name]


def shard_key(part: Scene, start: int, stop: int, **settings: Any) -> str:
    """Hex hash of a shard's resolved scene slice, its flame range and the run ``settings``."""
    return work_key(part, range=(start, stop), **settings)


def run(
    scene: Scene | str | os.PathLike,
    out: str | os.PathLike,
    *,
    shards: int | None = None,
    frames: int | None = None,
    address: str | None = None,
    workers: int | None = None,
    num_cpus: int | None = None,
    device: str = "auto",
    variant: str = "auto",
    clip_frames: int | None = None,
    velocities: bool = False,
    max_retries: int = 3,
    connect_timeout: float = CONNECT_TIMEOUT,
    shared_dir: bool | None = None,
    verbose: bool = False,
    progress: Callable[[list[Shard]], None] | None = None,
) -> FarmReport:
    """Simulate ``scene`` in shards of contiguous flames on a Ray cluster and write one ``out``.

    See the module docstring for the files written. The result equals a single-process
    :func:`~silkflame_warp.pipeline.export.simulate` of the same scene with the same variant on the
    same device; on the CPU, bit for bit.

    Args:
        scene: A :class:`Scene`, a scene file or a packaged scene's name.
        out: The top-level file: .usda, .usdc, .usd or .npz; shards go to ``<out>.shards/``.
        shards: Number of shards, 1..n_flames; default one per worker.
        frames: Frames to simulate; default the scene's.
        address: A running cluster (``"auto"``, ``"host:port"``, ``"ray://host:port"``); default:
            Ray as already initialised in this process, else a private local cluster started here.
        workers: Tasks at once; default one per GPU and per core of the nodes running CPU tasks
            (see :func:`~.cluster.plan_resources`: more tasks than GPUs share them).
        num_cpus: CPUs of a private local cluster started here; default all.
        device: ``"auto"`` (the GPUs of the nodes that have them, the cores of the others),
            ``"cuda"`` or ``"cpu"``.
        variant: Step implementation (:class:`~silkflame_warp.Simulator`).
        clip_frames, velocities: USD: frames per value clip in each shard; point velocities too.
        max_retries: Times Ray reruns a shard whose worker process or node died, >= 0.
        connect_timeout: Seconds the address has to answer, and every node the probe, > 0.
        shared_dir: Whether every node shares the output folder: None finds out (a probe), True
            says so (tasks write there; a shard this machine then does not see fails), False
            sends every shard back through Ray.
        verbose: Let Ray's own log lines (its loggers, the workers' output) through.
        progress: Called now and then with the list of :class:`Shard` records.

    Returns:
        A :class:`FarmReport`.

    Raises:
        ParamError: A bad argument or scene, an output folder that cannot be written, no cluster
            at the address, no node able to run a task, or Ray not installed; before any task.
        FarmError: A shard failed for good; the complete shards stay for a rerun to reuse.
    """
    scene, out, frames = _checked(scene, out, frames)
    if shards is not None:
        shards = check_int("shards", shards, 1, scene.n_flames)
    options = Options(address=address, num_cpus=num_cpus, device=device, workers=workers, variant=variant,
                      max_retries=max_retries, connect_timeout=connect_timeout, shared_dir=shared_dir, verbose=verbose)
    check_writable(out)
    shard_dir = out.parent / f"{out.name}.shards"
    usd = out.suffix.lower() != ".npz"
    writing = {"variant": variant, "clip_frames": clip_frames if usd else None,
               "velocities": bool(velocities) if usd else False, "usd": usd}
    with session(options, out.parent) as farm:
        k = shards or min(farm.resources.workers, scene.n_flames)
        settings = {"frames": frames, "format": out.suffix.lower(), "versions": farm.versions,
                    **{name: writing[name] for name in ("variant", "clip_frames", "velocities")}}
        plan, parts = _plan(scene, shard_dir, k, settings)
        if progress:
            progress(plan)
        try:
            return _farm(farm, scene, out, (plan, parts), writing, progress)
        except KeyboardInterrupt as e:
            e.add_note(_kept(plan, shard_dir, out))
            raise
        finally:
            with contextlib.suppress(OSError):
                shard_dir.rmdir()  # only if nothing was kept there


def _checked(scene: Scene | str | os.PathLike, out: str | os.PathLike, frames: int | None) -> tuple[Scene, Path, int]:
    """The scene (loaded), the output path (a format that can be farmed) and the frames, checked."""
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FARM_SUFFIXES:
        raise ParamError(f"output {out}: format {suffix or '(no suffix)'!r} cannot be farmed; use one of: "
                         f"{', '.join(FARM_SUFFIXES)}")
    return scene, out, scene.frames if frames is None else check_int("frames", frames, 1)


def _farm(farm: Session, scene: Scene, out: Path, planned: tuple[list[Shard], list[Scene]], writing: dict[str, Any],
          progress: Callable | None) -> FarmReport:
    """Run the shards not reused, then compose ``out``; ``planned`` is ``_plan``'s shards and scene slices."""
    plan, parts = planned
    shard_dir = out.parent / f"{out.name}.shards"
    started = time.perf_counter()
    todo = [s for s in plan if s.status != "reused"]
    if todo:
        _run_shards(farm, plan, todo, parts, shard_dir, writing, progress)
    remove_leftovers(shard_dir, "shard_")
    _raise_failed(plan, shard_dir)
    composing = time.perf_counter()
    (_compose_usd if writing["usd"] else _compose_npz)(out, scene, plan)
    _remove_superseded(shard_dir, plan)
    end = time.perf_counter()
    return FarmReport(out, scene.n_flames, plan[0].frames, plan, end - started, end - composing, farm.in_place)


def _kept(plan: list[Shard], shard_dir: Path, out: Path) -> str:
    """What an interrupted run leaves for a rerun, in words."""
    kept = sum(s.file.is_file() for s in plan)
    if not kept:
        return f"no shard was complete; {out} was not written"
    return (f"kept {kept} of {len(plan)} shards, complete, in {shard_dir} for a rerun to resume; "
            f"{out} was not written")


def _plan(scene: Scene, shard_dir: Path, k: int, settings: dict[str, Any]) -> tuple[list[Shard], list[Scene]]:
    """The ``k`` shards of ``scene`` (those already complete marked reused), and their scene slices."""
    bounds = [round(i * scene.n_flames / k) for i in range(k + 1)]
    parts = [scene.slice(a, b) for a, b in zip(bounds, bounds[1:])]  # validates every slice here
    plan = []
    for i, (a, b) in enumerate(zip(bounds, bounds[1:])):
        key = shard_key(parts[i], a, b, **settings)
        plan.append(Shard(i, a, b, shard_dir / f"shard_{a:07d}_{b:07d}.{key[:16]}{settings['format']}", key,
                          settings["frames"]))
    for shard in plan:
        if shard.file.is_file():
            shard.status, shard.frames_done = "reused", settings["frames"]
    return plan, parts


def _run_shards(farm: Session, plan: list[Shard], todo: list[Shard], parts: list[Scene], shard_dir: Path,
                writing: dict[str, Any], progress: Callable | None) -> None:
    """Run the shards of ``todo`` as Ray tasks and wait for them all, keeping every record of ``plan``.

    ``writing`` holds what every task takes: the step ``variant``, ``clip_frames`` and
    ``velocities`` (None and False for .npz), and whether the output is ``usd`` (then each shard's
    prims keep their global names and their value clips a clip set of their own).
    """
    usd = writing["usd"]
    if usd:
        from ...io.usd import flame_names

    def args(s: Shard, device: str) -> tuple:
        return (s.file.name, parts[s.index], s.frames, device, writing["variant"], writing["clip_frames"],
                writing["velocities"], flame_names(s.start, s.stop) if usd else None,
                f"silkflame_{s.start:07d}" if usd else None)

    def finished(shard: Shard, seconds: float) -> None:
        shard.seconds = seconds

    job = Job(_shard_task, args, lambda s: f"silkflame shard {s.index}", plan, shard_dir, finished, progress)
    run_tasks(farm, job, todo)


def _raise_failed(plan: list[Shard], shard_dir: Path) -> None:
    """Raise :class:`FarmError` naming the first shard that failed, if one did."""
    failed = [s for s in plan if s.status == "failed"]
    if not failed:
        return
    s, kept = failed[0], len(plan) - len(failed)
    more = f" (and {len(failed) - 1} more shards)" if len(failed) > 1 else ""
    raise FarmError(
        f"shard {s.index} of {len(plan)} (flames {s.start}..{s.stop - 1}) failed after {max(1, s.attempts)} "
        f"attempt{'s' if s.attempts > 1 else ''}: {s.error.rstrip('.')}{more}; a rerun reuses the "
        f"{kept} complete shard{'s' if kept != 1 else ''} in {shard_dir}")


def _remove_superseded(shard_dir: Path, plan: list[Shard]) -> None:
    """Remove shard files (and their asset folders) that the published file no longer uses."""
    if not shard_dir.is_dir():
        return
    keep = [s.file.name for s in plan]
    for entry in shard_dir.iterdir():
        if entry.name.startswith("shard_") and not any(entry.name == n or entry.name.startswith(n + ".")
                                                       for n in keep):
            remove_path(entry)


# ----------------------------------------------------------------------------------- composing


def _compose_usd(out: Path, scene: Scene, plan: list[Shard]) -> None:
    """Write ``out``: a layer whose sublayers are the shards, with the first shard's stage metadata.

    Where several shards define children of one prim (the root's flames, the materials under its
    looks), the layer also orders them as one export would: the merge of the shards' orders, ties
    broken by name.
    """
    from pxr import Sdf

    shards = [Sdf.Layer.OpenAsAnonymous(str(s.file)) for s in plan]
    layer = Sdf.Layer.CreateAnonymous(out.suffix)
    for key in shards[0].pseudoRoot.ListInfoKeys():
        if key not in ("subLayers", "subLayerOffsets"):
            layer.pseudoRoot.SetInfo(key, shards[0].pseudoRoot.GetInfo(key))
    layer.subLayerPaths = [f"./{s.file.parent.name}/{s.file.name}" for s in reversed(plan)]
    for root in {name for shard in shards for name in shard.pseudoRoot.nameChildren.keys()}:
        for path, order in _child_orders(shards, Sdf.Path.absoluteRootPath.AppendChild(root)):
            Sdf.CreatePrimInLayer(layer, path).nameChildrenOrder = order
    try:
        with atomic_path(out) as tmp:
            if not layer.Export(str(tmp)):
                raise OSError(f"USD could not write {tmp}")
    except OSError as e:
        raise ParamError(f"output {out}: cannot write: {e}") from None


def _child_orders(layers: list, path) -> Iterator[tuple[Any, list[str]]]:
    """``(path, merged child order)`` for ``path`` and its descendants that several layers define
    with different children."""
    import heapq

    lists = [list(spec.nameChildren.keys()) for spec in (layer.GetPrimAtPath(path) for layer in layers) if spec]
    if len(lists) < 2:
        return
    if any(children != lists[0] for children in lists):
        after = {name: set() for children in lists for name in children}
        waiting = dict.fromkeys(after, 0)
        for children in lists:
            for a, b in zip(children, children[1:]):
                if b not in after[a]:
                    after[a].add(b)
                    waiting[b] += 1
        ready = [name for name, n in waiting.items() if n == 0]
        heapq.heapify(ready)
        order = []
        while ready:
            name = heapq.heappop(ready)
            order.append(name)
            for b in after[name]:
                waiting[b] -= 1
                if waiting[b] == 0:
                    heapq.heappush(ready, b)
        yield path, order + sorted(set(after) - set(order))
    for name in {name for children in lists for name in children}:
        yield from _child_orders(layers, path.AppendChild(name))


def _compose_npz(out: Path, scene: Scene, plan: list[Shard]) -> None:
    """Write ``out``: the arrays a single-process archive holds but positions, and the shard manifest."""
    write_npz_index(out, scene.offsets, [{"start": s.start, "stop": s.stop,
                                          "file": f"{s.file.parent.name}/{s.file.name}", "key": s.key} for s in plan])
