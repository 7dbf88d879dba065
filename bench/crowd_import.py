"""Crowds in Blender: the import time and file size of a grid of flames, one mesh and light per flame against
``--merge`` (one mesh per material, at most eight lights).

Workload: the packaged ``variety`` scene (flames that differ from one another: their stiffness, buoyancy, mass,
wind and phase drawn per flame; a 10 x 12 cloth; random textures; lights) with ``--flames`` flames (default 1,024
and 4,096), ``--frames`` steps (one more frame written), exported to ``.usdc`` per flame (the plain export) and merged
(:mod:`silkflame_warp.io.usd_merge`). Timed in Blender (``SILKFLAME_BLENDER``, or as
:func:`silkflame_warp.io.blender.find_blender` finds it): ``bpy.ops.wm.usd_import`` of each file into an empty
scene, ``--runs`` times (median, and the spread), in one Blender process after one warm-up import; and once, the
whole ``silkflame blender-import`` command (Blender's start, the import, the light keys, the save). Size: the file
and its assets folder, with and without the textures.

    python -m bench.crowd_import [--flames 1024 4096] [--frames 24] [--runs 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from bench.export_fps import disk_size
from bench.runner import cpu_name

MODES = ("per flame", "merged")


def export(folder: Path, flames: int, frames: int) -> dict[str, Path]:
    """The scene's per-flame and merged files in ``folder``."""
    import silkflame_warp as sf
    from silkflame_warp.pipeline.export import simulate
    from silkflame_warp.pipeline.shot import UsdOutput

    scene = sf.Scene.load("variety", {"layout.flames": flames})
    paths = {}
    for mode in MODES:
        sim = sf.Simulator(scene, device="cpu")
        usd = UsdOutput(merge=True) if mode == "merged" else None
        paths[mode] = simulate(sim, frames, out=folder / f"{mode.replace(' ', '_')}_{flames}.usdc", usd=usd).path
    return paths


def blender_times(blender: str, files: list[Path], runs: int, folder: Path) -> dict:
    """``bench/blender_import.py``'s figures for ``files`` (a warm-up import of the first, untimed, before)."""
    from silkflame_warp.io.blender import SCRIPT, blender_command

    out = folder / "blender.json"
    command = blender_command(blender, str(runs), str(out), str(files[0]), *map(str, files))
    command[command.index(str(SCRIPT))] = str(Path(__file__).with_name("blender_import.py"))
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"Blender failed: {(done.stderr + done.stdout)[-2000:]}")
    return json.loads(out.read_text())


def command_seconds(path: Path, blender: str) -> float:
    """Wall time of ``silkflame blender-import`` of ``path``, seconds."""
    from silkflame_warp.io.blender import import_into_blender

    start = time.perf_counter()
    import_into_blender(path, path.with_suffix(".blend"), blender)
    return time.perf_counter() - start


def main(argv=None) -> None:
    from silkflame_warp.io.blender import find_blender

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flames", type=int, nargs="+", default=[1024, 4096])
    parser.add_argument("--frames", type=int, default=24, help="steps simulated; one more frame is written")
    parser.add_argument("--runs", type=int, default=3, help="timed imports of each file")
    parser.add_argument("--out", default="crowd_import.json")
    args = parser.parse_args(argv)
    blender = find_blender()
    if blender is None:
        raise SystemExit("no Blender: set SILKFLAME_BLENDER to a blender executable or a Python with bpy")
    rows = []
    with tempfile.TemporaryDirectory(prefix="crowd_import.") as tmp:
        folder = Path(tmp)
        for flames in args.flames:
            paths = export(folder, flames, args.frames)
            seen = blender_times(blender, list(paths.values()), args.runs, folder)
            version = seen["blender"]
            for mode, path in paths.items():
                total, textures = disk_size(path)
                got = seen["files"][str(path)]
                rows.append({"flames": flames, "mode": mode, "import_s": got["seconds"],
                             "import_median_s": statistics.median(got["seconds"]), "objects": got["objects"],
                             "meshes": got["meshes"], "lights": got["lights"], "bytes": total,
                             "bytes_without_textures": total - textures,
                             "command_s": command_seconds(path, blender)})
    print(f"variety, {args.frames + 1} frames, Blender's USD import: median of {args.runs} after a warm-up")
    print(f"{'flames':>6} {'mode':<10} {'import s':>9} {'spread':>13} {'objects':>8} {'MiB':>7} {'MiB -tex':>9} "
          f"{'command s':>10}")
    for r in rows:
        spread = f"{min(r['import_s']):.2f}-{max(r['import_s']):.2f}"
        print(f"{r['flames']:>6} {r['mode']:<10} {r['import_median_s']:>9.2f} {spread:>13} {r['objects']:>8} "
              f"{r['bytes'] / 2**20:>7.1f} {r['bytes_without_textures'] / 2**20:>9.1f} {r['command_s']:>10.1f}")
    print(f"device: {cpu_name()}, {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}; Blender {version}")
    info = {"cpu": cpu_name(), "cpu_count": os.cpu_count(), "load_average": os.getloadavg(),
            "python": platform.python_version(), "blender": version, "frames": args.frames + 1, "runs": args.runs,
            "rows": rows}
    with open(args.out, "w") as f:
        json.dump(info, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
