"""The finished cache: a scene file to the renamed, complete ``.usdc``, one writer against the parallel writer.

Workload: ``--flames`` distinct flames on a grid (each its own wind phase and stiffness, drawn from seeded
ranges, so no two share a frame's points and the crate file cannot store one copy for many), the scene's
default look (textures, a light per flame), ``--frames`` frames, written to one ``.usdc`` by the command
line a user runs, ``silkflame run SCENE.toml --out fire.usdc --jobs J``, in a subprocess: ``J = 1``, the
single writer, and ``J = --jobs`` (default: one a core; each row also says what ``run`` chooses by itself,
which is 1 where the work is too small to gain from more). Timed: the
subprocess's wall clock, from its start (the interpreter, the imports, reading the scene file) to its
exit, once the file is renamed into place. The cases alternate, each ``--runs`` times into a fresh
folder under ``--work`` (default: the system's temporary folder), and their medians are compared.

Each row also gives each round's ratio (its two runs follow each other, so a machine shared with other work
loads them alike) and their median, the CPU time of each run's processes, and the load average before it;
``--wait-load L`` waits before each run for the machine's 1-minute load average to fall below ``L``.

Raw write: the bytes of the finished file and its assets, written sequentially by NumPy ``tofile``
(64 MiB at a time from one buffer) to one file in the same folder, once without and once with an
``fsync`` at the end: the disk's sequential write rate, the physical limit for writing those bytes (the
export itself does not fsync).

Cores: a machine's cores may not each do a core's work (two of them one physical core's threads, or a
virtual machine's share), and the parallel writer can gain no more than the machine's cores can do at
once. So the bench first runs a pure-Python loop alone, then in half as many and as many processes as
there are cores at once, and reports each count's *effective cores*: the processes times the loop's time
alone over their median time. That bounds the parallel case's ratio.

Read back: both files' values at up to ``--check-frames`` frames (every frame of a short run) are hashed,
every attribute of every prim; the JSON says whether they are the same. Peak memory is the largest
resident set of the command's processes (``wait4``).

    python -m bench.cache [--flames 144 1024 4096] [--frames 600] [--runs 3] [--jobs N] [--device cpu]
                          [--wait-load L] [--out DIR] [--work DIR]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PROG = "python -m bench.cache"
CHUNK = 64 * 2**20
"""Bytes each ``tofile`` call of the raw write writes."""


def scene_toml(n_flames: int, frames: int) -> str:
    """The workload as a scene file: distinct flames on a grid, the default look."""
    return (f'name = "cache"\nframes = {frames}\nseed = 7\n[layout]\nflames = {n_flames}\nseparation = 12.0\n'
            "[params]\nphase = { min = 0.0, max = 6.0 }\nstiffness = { min = 90.0, max = 110.0 }\n")


def wait_for_load(limit: float | None, timeout: float = 900.0) -> None:
    """Wait, up to ``timeout`` seconds, until the machine's 1-minute load average is below ``limit`` (None: not)."""
    deadline = time.monotonic() + timeout
    while limit is not None and os.getloadavg()[0] >= limit and time.monotonic() < deadline:
        time.sleep(5.0)


def run_export(scene: Path, out: Path, jobs: int | None, device: str | None) -> dict:
    """One ``silkflame run`` in a subprocess: its wall time, the CPU time and largest resident set of its
    processes, the line it printed last, and the machine's load average (1 minute) before it started."""
    command = [sys.executable, "-m", "silkflame_warp", "run", str(scene), "--out", str(out)]
    command += (["--jobs", str(jobs)] if jobs else []) + (["--device", device] if device else [])
    out.parent.mkdir(parents=True)
    load = os.getloadavg()[0]
    with open(out.parent / "stdout.txt", "w+") as stdout, open(out.parent / "stderr.txt", "w+") as stderr:
        start = time.perf_counter()
        proc = subprocess.Popen(command, stdout=stdout, stderr=stderr, text=True)
        _, status, usage = os.wait4(proc.pid, 0)  # its rusage: itself and the jobs it waited for
        seconds = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        stdout.seek(0)
        stderr.seek(0)
        printed, errors = stdout.read().strip().splitlines(), stderr.read().strip().splitlines()
    if proc.returncode:
        sys.exit(f"{PROG}: error: {' '.join(command)} failed: {errors[-1] if errors else proc.returncode}")
    return {"seconds": seconds, "cpu_s": usage.ru_utime + usage.ru_stime, "printed": printed[-1] if printed else "",
            "peak_rss": usage.ru_maxrss * 1024, "load_before": load}


SPIN = "import time\nstart = time.perf_counter()\nx = 0\nfor i in range({}):\n    x += i\n" \
    "print(time.perf_counter() - start)"
"""The effective cores' probe: a pure-Python loop of a given length that prints its own seconds."""


def core_scaling(cores: int, loops: int = 20_000_000) -> dict:
    """What the machine's cores do at once: :data:`SPIN` run alone, then in ``cores // 2`` and ``cores`` processes
    started together; for each count, the processes' median seconds and its effective cores (the count times
    the loop's seconds alone over that median)."""
    counts = sorted({1, max(1, cores // 2), cores})
    rows = []
    for n in counts:
        procs = [subprocess.Popen([sys.executable, "-c", SPIN.format(loops)], stdout=subprocess.PIPE, text=True)
                 for _ in range(n)]
        seconds = statistics.median(float(proc.communicate()[0]) for proc in procs)
        rows.append({"processes": n, "median_s": seconds})
    for row in rows:
        row["effective_cores"] = row["processes"] * rows[0]["median_s"] / row["median_s"]
    return {"loops": loops, "counts": rows}


def export_bytes(path: Path) -> int:
    """Bytes of a finished export: the file and its assets folder."""
    assets = path.with_name(path.name + ".assets")
    return path.stat().st_size + sum(p.stat().st_size for p in assets.rglob("*") if p.is_file())


def raw_write(folder: Path, nbytes: int, fsync: bool) -> float:
    """Seconds to write ``nbytes`` sequentially with NumPy ``tofile`` into a new file in ``folder``."""
    buffer = np.ones(CHUNK // 4, dtype=np.float32)
    path = folder / "raw.bin"
    start = time.perf_counter()
    with open(path, "wb") as f:
        for offset in range(0, nbytes, CHUNK):
            (buffer if nbytes - offset >= CHUNK else buffer[: (nbytes - offset) // 4]).tofile(f)
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    seconds = time.perf_counter() - start
    path.unlink()
    return seconds


def read_back_digest(path: Path, frames: int, check_frames: int) -> str:
    """A hash of every attribute's value of every prim at up to ``check_frames`` frames (its default where
    it has no samples), in the order of the stage; an asset path's value is its file's bytes."""
    from pxr import Ar, Sdf, Usd

    stage = Usd.Stage.Open(str(path))
    times = sorted({int(t) for t in np.linspace(0, frames, min(frames + 1, check_frames)).round()})
    digest = hashlib.sha256()
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            for t in times if attr.GetNumTimeSamples() else [Usd.TimeCode.Default()]:
                value = attr.Get(t)
                if isinstance(value, Sdf.AssetPath):
                    data = bytes(Ar.GetResolver().OpenAsset(Ar.ResolvedPath(value.resolvedPath)).GetBuffer())
                elif hasattr(value, "__len__") and not isinstance(value, str):
                    data = np.asarray(value).tobytes()
                else:
                    data = repr(value).encode()
                digest.update(f"{attr.GetPath()}@{t}:".encode() + data)
    return digest.hexdigest()


def measure(n_flames: int, args: argparse.Namespace, work: Path) -> dict:
    """Every run of both cases at ``n_flames`` flames, alternating; the row of medians and the raw write."""
    folder = Path(tempfile.mkdtemp(prefix="cache.", dir=work))
    try:
        scene = folder / "scene.toml"
        scene.write_text(scene_toml(n_flames, args.frames))
        cases = {"single": 1, "parallel": args.jobs}  # --jobs 1 and --jobs N
        runs: dict[str, list[dict]] = {name: [] for name in cases}
        digests = {}
        for run in range(args.runs):
            for name, jobs in cases.items():
                out = folder / f"{name}_{run}" / "fire.usdc"
                wait_for_load(args.wait_load)
                runs[name].append(run_export(scene, out, jobs, args.device))
                if run == 0:
                    runs[name][0]["bytes"] = export_bytes(out)
                    digests[name] = read_back_digest(out, args.frames, args.check_frames)
                shutil.rmtree(out.parent)
        nbytes = runs["single"][0]["bytes"]
        raw = {"bytes": nbytes, "seconds": raw_write(folder, nbytes, False),
               "seconds_fsync": raw_write(folder, nbytes, True)}
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return _row(n_flames, args.frames, runs, raw, digests)


def _row(n_flames: int, frames: int, runs: dict[str, list[dict]], raw: dict, digests: dict[str, str]) -> dict:
    """One size's figures: each case's median, min and max seconds, rates and peak memory; the ratio; the raw write."""
    work = n_flames * (frames + 1)
    from silkflame_warp.pipeline.export import resolve_jobs

    row = {"flames": n_flames, "frames_written": frames + 1, "flame_frames": work, "bytes": raw["bytes"],
           "run_chooses_jobs": resolve_jobs(None, n_flames, frames + 1),
           "same_read_back": digests["single"] == digests["parallel"], "cases": {}}
    for name, got in runs.items():
        seconds = [r["seconds"] for r in got]
        median = statistics.median(seconds)
        row["cases"][name] = {"seconds": seconds, "median_s": median, "min_s": min(seconds), "max_s": max(seconds),
                              "cpu_s": [r["cpu_s"] for r in got], "load_before": [r["load_before"] for r in got],
                              "flame_frames_per_s": work / median, "write_MBps": raw["bytes"] / median / 1e6,
                              "peak_rss": max(r["peak_rss"] for r in got), "printed": got[0]["printed"]}
    row["parallel_over_single"] = row["cases"]["single"]["median_s"] / row["cases"]["parallel"]["median_s"]
    rounds = [a["seconds"] / b["seconds"] for a, b in zip(runs["single"], runs["parallel"])]
    row["round_ratios"] = rounds  # each round's two runs follow each other: steadier on a shared machine
    row["round_ratio_median"] = statistics.median(rounds)
    row["raw_write"] = {**raw, "MBps": raw["bytes"] / raw["seconds"] / 1e6,
                        "MBps_fsync": raw["bytes"] / raw["seconds_fsync"] / 1e6}
    return row


def plot(doc: dict, path: Path) -> str | None:
    """Flame-frames/s against flames for both writers, with the raw write rate of the same bytes. Returns a
    note if skipped."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "matplotlib not installed: no plot (install the bench extra: pip install .[bench])"
    rows = doc["rows"]
    flames = [r["flames"] for r in rows]
    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    for name, label in (("single", "one writer (--jobs 1)"), ("parallel", f"parallel (--jobs {doc['jobs']})")):
        ax.plot(flames, [r["cases"][name]["flame_frames_per_s"] for r in rows], marker="o", label=label)
    raw = [r["flame_frames"] * r["raw_write"]["MBps"] * 1e6 / r["bytes"] for r in rows]
    ax.plot(flames, raw, "--", marker=".", label="raw write of the same bytes (NumPy tofile)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("flames (10 x 10 points each)")
    ax.set_ylabel("flame-frames / s, scene file to finished .usdc")
    ax.set_title(f"{doc['cpu']} ({doc['cores']} cores), {doc['frames_written']} frames", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return None


def main(argv=None) -> dict:
    from .runner import check_counts, cpu_name, out_dir_or_exit, versions

    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--flames", type=int, nargs="+", default=[144, 1024, 4096])
    parser.add_argument("--frames", type=int, default=600, help="frames simulated; one more is written")
    parser.add_argument("--runs", type=int, default=3, help="runs of each case (median)")
    parser.add_argument("--jobs", type=int, help="the parallel case's --jobs (default: one a core)")
    parser.add_argument("--device", help="cpu or cuda:N for the simulation (default: run's own)")
    parser.add_argument("--check-frames", type=int, default=16, help="frames the read-back hash covers")
    parser.add_argument("--wait-load", type=float, metavar="L",
                        help="on a shared machine: before each run, wait (up to 15 minutes) for a load average below L")
    parser.add_argument("--out", default="bench_out", help="folder for cache.json and cache.png (default bench_out)")
    parser.add_argument("--work", default=None, help="folder the exports are written in (default: the temp folder)")
    args = parser.parse_args(argv)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    args.jobs = args.jobs or cores
    check_counts(parser, flames=min(args.flames), frames=args.frames, runs=args.runs, check_frames=args.check_frames,
                 jobs=args.jobs)
    out = out_dir_or_exit(args.out, PROG)
    work = out_dir_or_exit(args.work or tempfile.gettempdir(), PROG)
    scaling = core_scaling(cores)
    rows = [measure(n, args, work) for n in args.flames]
    doc = {"cpu": cpu_name(), "cores": cores, "core_scaling": scaling, "versions": versions(),
           "device": args.device or "run's default", "jobs": args.jobs, "frames_written": args.frames + 1,
           "runs": args.runs,
           "load_average": os.getloadavg() if hasattr(os, "getloadavg") else None, "rows": rows}
    doc["plot"] = None if (note := plot(doc, out / "cache.png")) else "cache.png"
    doc["notes"] = [note] if note else []
    print(f"{doc['cpu']} ({cores} cores): scene file to finished .usdc, {args.frames + 1} frames, "
          f"median of {args.runs} runs (min - max)")
    print("  effective cores (a Python loop in " + ", ".join(f"{c['processes']}" for c in scaling["counts"]) +
          " processes at once): " + ", ".join(f"{c['effective_cores']:.1f}" for c in scaling["counts"]))
    for r in rows:
        s, p, raw = r["cases"]["single"], r["cases"]["parallel"], r["raw_write"]
        print(f"  {r['flames']:>6} flames: one writer {s['median_s']:8.2f} s ({s['min_s']:.2f} - {s['max_s']:.2f}), "
              f"parallel {p['median_s']:8.2f} s ({p['min_s']:.2f} - {p['max_s']:.2f}): "
              f"{r['parallel_over_single']:.2f}x, rounds {r['round_ratio_median']:.2f}x (run chooses "
              f"{r['run_chooses_jobs']}); {r['bytes'] / 2**20:,.0f} MiB, "
              f"parallel {p['write_MBps']:,.0f} MB/s "
              f"against raw {raw['MBps']:,.0f} MB/s ({raw['MBps_fsync']:,.0f} with fsync); "
              f"read back {'the same' if r['same_read_back'] else 'DIFFERENT'}")
    path = out / "cache.json"
    path.write_text(json.dumps(doc, indent=1))
    print(f"wrote {path}" + (f" and {out / 'cache.png'}" if doc["plot"] else f" ({note})"))
    return doc


if __name__ == "__main__":
    main()
