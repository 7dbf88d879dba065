"""Where a single writer's time goes, per flame-frame, in a simulate-and-write ``.usdc`` export.

Workload: ``bench.cache``'s scene (``--flames`` distinct flames on a grid, the default look: textures,
a light per flame), simulated on the CPU and written frame by frame by one
:class:`~silkflame_warp.io.usd.UsdWriter` in this thread (no writing thread, so every part is timed
where it runs), into a ``.usdc``: with every sample in the main layer (the default), and with value
clips of ``--clip-frames`` frames.

Each part is the wall time spent inside the functions that do it, exclusive of the parts they
call (wrappers are put around them for the run, then taken off):

* ``stage``: building the stage: every flame's mesh, light and material (:meth:`UsdWriter._create_stage`);
* ``simulate and read back``: ``sim.step(1)`` and the frame's host copies (:func:`read_frame`);
* ``frame checks and speed``: the shape checks and the mean point speed (:meth:`Samples.write`);
* ``extents and the mesh loop``: the per-flame extents and the loop over the flames that samples them
  (:meth:`Samples._write_meshes`), with the calls into the two parts below;
* ``Vt conversion``: ``Vt.Vec3fArray.FromNumpy`` of the points and extents;
* ``time samples``: ``Sdf.Layer.SetTimeSample`` of the meshes (and of moving bases, sequencing);
* ``light rule and keys``: the light rule and the key reduction (:meth:`Lights.write`, :class:`LinearKeys`);
* ``light samples``: authoring the keys that are due;
* ``clip layers``: making each clip layer, its declarations and manifest, and the clip metadata (:class:`Clips`);
* ``crate write``: ``Sdf.Layer.Save`` of the clips and ``Usd.Stage.Save`` of the main layer;
* ``commit``: moving the files into place (:meth:`StagingDir.commit`);
* ``other``: the wall clock's remainder.

The wrappers cost time of their own, which lands in the part that makes the calls (mostly
``extents and the mesh loop``, four calls a flame-frame): on the 2-core CPU machine, 346 s against
213 s without them at 4,096 flames x 601 frames. ``plain_wall_s`` is a run of the same export without
them. Each case runs ``--runs`` times (fresh folders, alternating cases); a part's figure is
the median over the runs, in microseconds per flame-frame (flames x frames written) and as a share of
the median wall time. The machine may be shared: the median, and CPU seconds, are the steadier figures.

    python -m bench.cache_profile [--flames 4096] [--frames 600] [--clip-frames 100] [--runs 3] [--wait-load L]
                                  [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import os
import shutil
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import warp as wp

import silkflame_warp as sf
from silkflame_warp.io import usd_clips
from silkflame_warp.io.publish import StagingDir
from silkflame_warp.io.usd import UsdWriter
from silkflame_warp.io.usd_frames import Samples
from silkflame_warp.io.usd_lights import Lights
from silkflame_warp.pipeline.export import open_writer, read_frame

from .cache import scene_toml, wait_for_load
from .runner import check_counts, cpu_name, out_dir_or_exit, versions

PROG = "python -m bench.cache_profile"
LIGHT_SAMPLES = "light samples"


def cache_scene(n_flames: int, frames: int) -> sf.Scene:
    """``bench.cache``'s scene file, loaded."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "cache.toml"
        path.write_text(scene_toml(n_flames, frames))
        return sf.Scene.load(path)


class Parts:
    """Exclusive wall time per part, from wrappers put around the functions that do each part."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._stack: list[list] = []  # per call in progress: [part, seconds spent in the parts it called]
        self._undo: list[tuple[object, str, object]] = []

    def wrap(self, owner, name: str, part: str | None) -> None:
        """Time ``owner.name`` as ``part`` (None: the part of the caller, or ``time samples`` outside one)."""
        raw = inspect.getattr_static(owner, name)
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            caller = self._stack[-1][0] if self._stack else None
            with self.time(part or (LIGHT_SAMPLES if caller == LIGHT_SAMPLES else "time samples")):
                return original(*args, **kwargs)

        setattr(owner, name, staticmethod(timed) if isinstance(raw, staticmethod) else timed)
        self._undo.append((owner, name, raw))

    @contextlib.contextmanager
    def time(self, part: str):
        """Time the block as ``part``."""
        self._stack.append([part, 0.0])
        start = time.perf_counter()
        try:
            yield
        finally:
            elapsed = time.perf_counter() - start
            _, inner = self._stack.pop()
            self.seconds[part] += elapsed - inner
            if self._stack:
                self._stack[-1][1] += elapsed

    def undo(self) -> None:
        """Take every wrapper off again."""
        for owner, name, raw in reversed(self._undo):
            setattr(owner, name, raw)
        self._undo.clear()


def instrument(parts: Parts) -> None:
    """Put the wrappers of every part in place."""
    from pxr import Sdf, Usd, Vt

    clips = usd_clips.Clips
    for owner, name, part in [
        (UsdWriter, "_create_stage", "stage"), (Samples, "write", "frame checks and speed"),
        (Samples, "_write_meshes", "extents and the mesh loop"), (Vt.Vec3fArray, "FromNumpy", "Vt conversion"),
        (Vt.FloatArray, "FromNumpy", "Vt conversion"), (Sdf.Layer, "SetTimeSample", None),
        (Lights, "write", "light rule and keys"), (Lights, "_set", LIGHT_SAMPLES),
        (clips, "start", "clip layers"), (clips, "close", "clip layers"), (clips, "compose", "clip layers"),
        (usd_clips, "keep_defaults", "clip layers"),
        (Sdf.Layer, "Save", "crate write"), (Usd.Stage, "Save", "crate write"), (StagingDir, "commit", "commit"),
    ]:
        parts.wrap(owner, name, part)


def export(sim: sf.Simulator, frames: int, clip_frames: int | None, path: Path, parts: Parts) -> None:
    """Step ``sim`` ``frames`` times and write every frame in this thread, the stepping timed in ``parts``."""
    writer = open_writer(path, sim, frames + 1, clip_frames)
    writer.write(**read_frame(sim))
    for _ in range(frames):
        with parts.time("simulate and read back"):
            sim.step(1)
            frame = read_frame(sim)
        writer.write(**frame)
    writer.close()


def profile_once(scene: sf.Scene, frames: int, clip_frames: int | None, folder: Path, plain: bool) -> dict:
    """One export of ``frames`` steps, profiled (``plain``: without the wrappers); returns wall and CPU
    seconds and every part's seconds."""
    parts = Parts()
    sim = sf.Simulator(scene, device="cpu")  # built before the clock starts: the writer is what is profiled
    wall, cpu = time.perf_counter(), time.process_time()
    if not plain:
        instrument(parts)
    try:
        export(sim, frames, clip_frames, folder / "fire.usdc", parts)
    finally:
        parts.undo()
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    seconds = dict(parts.seconds)
    seconds["other"] = max(0.0, wall - sum(seconds.values()))
    return {"wall_s": wall, "cpu_s": cpu, "parts_s": seconds, "bytes": _bytes(folder)}


def _bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def run_cases(scene: sf.Scene, frames: int, clip_frames: int, runs: int, wait_load: float | None) -> list[dict]:
    """Every case ``runs`` times, alternating (each run once the load average is below ``wait_load``, if given);
    one row per case with the medians."""
    cases = {"main layer": None, f"clips of {clip_frames}": clip_frames}
    samples: dict[str, list[dict]] = {name: [] for name in cases}
    plain: dict[str, list[float]] = {name: [] for name in cases}
    with tempfile.TemporaryDirectory(prefix="cache_profile.") as folder:  # warm-up: kernels, USD's plug-ins
        profile_once(scene, 1, None, Path(folder), plain=True)
    for run in range(runs + 1):  # the last round without the wrappers
        for name, clips in cases.items():
            folder = Path(tempfile.mkdtemp(prefix="cache_profile."))
            wait_for_load(wait_load)
            try:
                got = profile_once(scene, frames, clips, folder, plain=run == runs)
                (plain[name].append(got["wall_s"]) if run == runs else samples[name].append(got))
            finally:
                shutil.rmtree(folder)
    work = scene.n_flames * (frames + 1)
    rows = []
    for name, got in samples.items():
        wall = statistics.median(r["wall_s"] for r in got)
        names = sorted({p for r in got for p in r["parts_s"]})
        medians = {p: statistics.median(r["parts_s"].get(p, 0.0) for r in got) for p in names}
        rows.append({"case": name, "clip_frames": cases[name], "wall_s": wall, "walls_s": [r["wall_s"] for r in got],
                     "plain_wall_s": plain[name][0],
                     "cpu_s": statistics.median(r["cpu_s"] for r in got), "bytes": got[0]["bytes"],
                     "flame_frames_per_s": work / wall,
                     "parts": {p: {"seconds": s, "us_per_flame_frame": 1e6 * s / work, "share": s / wall}
                               for p, s in sorted(medians.items(), key=lambda kv: -kv[1])}})
    return rows


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--flames", type=int, default=4096)
    parser.add_argument("--frames", type=int, default=600, help="steps simulated; one more frame is written")
    parser.add_argument("--clip-frames", type=int, default=100, help="frames per value clip in the clips case")
    parser.add_argument("--runs", type=int, default=3, help="runs of each case (median)")
    parser.add_argument("--wait-load", type=float, metavar="L",
                        help="on a shared machine: before each run, wait (up to 15 minutes) for a load average below L")
    parser.add_argument("--out", default="bench_out", help="folder for cache_profile.json (default bench_out)")
    args = parser.parse_args(argv)
    check_counts(parser, flames=args.flames, frames=args.frames, clip_frames=args.clip_frames, runs=args.runs)
    wp.config.log_level = wp.LOG_WARNING
    out = out_dir_or_exit(args.out, PROG)
    scene = cache_scene(args.flames, args.frames)
    rows = run_cases(scene, args.frames, args.clip_frames, args.runs, args.wait_load)
    doc = {"cpu": cpu_name(), "cores": os.cpu_count(), "versions": versions(), "flames": args.flames,
           "frames_written": args.frames + 1,
           "runs": args.runs, "rows": rows}
    print(f"{cpu_name()}: {args.flames} flames x {args.frames + 1} frames to .usdc, one writer, "
          f"median of {args.runs} runs")
    for row in rows:
        print(f"  {row['case']}: {row['wall_s']:.2f} s wall ({row['plain_wall_s']:.2f} without the wrappers), "
              f"{row['cpu_s']:.2f} s CPU, "
              f"{row['flame_frames_per_s']:,.0f} flame-frames/s, {row['bytes'] / 2**20:,.1f} MiB")
        for part, p in row["parts"].items():
            print(f"    {part:<26} {p['us_per_flame_frame']:8.2f} us/flame-frame {100 * p['share']:5.1f} %")
    path = out / "cache_profile.json"
    path.write_text(json.dumps(doc, indent=1))
    print(f"wrote {path}")
    return doc


if __name__ == "__main__":
    main()
