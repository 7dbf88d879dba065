"""What directing the fire costs: the seed workload still, against the same flames carried and turned along
keyed paths ("moving"), and also under a keyed wind with air drag ("directed"), on one device in one run.

For each flame count and variant (default: ``auto``'s choice, the tiled variant on CUDA and the fused one on
the CPU) the three scenes are built side by side and timed in alternation, run by run, so that all see the
same clocks and heat:

* ``step(1)``: frames/s of one frame a call;
* ``step(N)``: frames/s of ``--many`` frames a call;
* at the smallest flame count, also the calls/s of ``step(1)``, which is what the per-call cost is.

The moving scene gives every flame the same keyed motion (a smooth path of 9 keys and a rotation of 5):
every step of every flame evaluates two curves and the moving-base rule (:mod:`silkflame_warp.kernels.direct`).
The directed scene adds a smooth wind curve of 5 keys and ``drag = 1`` (three curves, and the drag on every
point). Each figure is the median of ``--runs`` timed runs of about ``--seconds`` each after warm-up (compile,
graph capture), with a device synchronise before every clock read; the ratios are over still, within the run.

    python -m bench.direct --device cuda:0 [--flames 144 1048576] [--runs 5] [--out bench_out]
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import sys
import time

import numpy as np
import warp as wp

import silkflame_warp as sf

from .runner import check_counts, device_name, device_or_exit, out_dir_or_exit, seed_scene, summary, versions

PROG = "python -m bench.direct"


def moving(scene: sf.Scene) -> sf.Scene:
    """``scene`` with every flame carried and turned."""
    t = np.linspace(0.0, 8.0, 9)
    path = np.column_stack([t, 3.0 * np.sin(t), 0.5 * np.sin(2.0 * t), 2.0 * np.cos(t) - 2.0])
    rotate = [[0.0, 0, 0, 0], [2.0, 10, 30, 0], [4.0, 0, 60, 10], [6.0, -10, 30, 0], [8.0, 0, 0, 0]]
    return dataclasses.replace(scene, motion=sf.Motion(path=path, rotate=rotate, interp="smooth"))


def directed(scene: sf.Scene) -> sf.Scene:
    """``scene`` with every flame carried and turned, a keyed wind and air drag."""
    wind = sf.Curve([0.0, 1.0, 2.0, 4.0, 6.0], [[0, 0, 0], [0, 0, -6.0], [2.0, 0, -10.0], [0, 0, -4.0], [0, 0, 0]],
                    "smooth")
    return dataclasses.replace(moving(scene), params=dataclasses.replace(scene.params, wind=wind, wind_on=1.0,
                                                                         wind_off=0.0, drag=1.0))


SCENES = {"still": lambda scene: scene, "moving": moving, "directed": directed}


def measure(n_flames: int, variant: str, many: int, device, seconds: float, runs: int) -> list[dict]:
    """Frames/s (and calls/s) of the still, moving and directed seed workload, timed in alternation."""
    still = seed_scene(n_flames)
    sims = {name: sf.Simulator(make(still), device=device, variant=variant) for name, make in SCENES.items()}
    assert [sim.control.direction for sim in sims.values()] == [0, 1, 2]
    rows = []
    for frames in (1, many):
        per_run = {}
        for name, sim in sims.items():  # warm up, then size each run from a short one
            for _ in range(3):
                sim.step(frames)
            wp.synchronize_device(device)
            start, calls = time.perf_counter(), 0
            while time.perf_counter() - start < seconds / 4:
                sim.step(frames)
                wp.synchronize_device(device)
                calls += 1
            per_run[name] = max(3, calls * 4)
        rates = {name: [] for name in sims}
        for _ in range(runs):
            for name, sim in sims.items():
                wp.synchronize_device(device)
                start = time.perf_counter()
                for _ in range(per_run[name]):
                    sim.step(frames)
                wp.synchronize_device(device)
                rates[name].append(per_run[name] / (time.perf_counter() - start))
        for name, sim in sims.items():
            calls = summary(rates[name])
            rows.append({"scene": name, "variant": sim.variant, "flames": n_flames, "frames_per_call": frames,
                         "calls_per_s": calls, "frames_per_s": calls["median"] * frames})
    return rows


def table(rows: list[dict]) -> str:
    out = ["| flames | variant | frames a call | still frames/s | moving frames/s | directed frames/s | "
           "moving / still | directed / still |", "|---:|---|---:|---:|---:|---:|---:|---:|"]
    for r in (r for r in rows if r["scene"] == "still"):
        m, d = (next(x for x in rows if x["scene"] == name and x["flames"] == r["flames"]
                     and x["frames_per_call"] == r["frames_per_call"]) for name in ("moving", "directed"))
        still = r["frames_per_s"]
        out.append(f"| {r['flames']:,} | {r['variant']} | {r['frames_per_call']} | {still:,.1f} | "
                   f"{m['frames_per_s']:,.1f} | {d['frames_per_s']:,.1f} | {m['frames_per_s'] / still:.3f} | "
                   f"{d['frames_per_s'] / still:.3f} |")
    return "\n".join(out)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("--device", default=None, help="cpu or cuda:N (default: CUDA if present, else cpu)")
    parser.add_argument("--flames", type=int, nargs="+", default=[144, 1048576])
    parser.add_argument("--variant", default="auto", help="a step variant, or auto (default)")
    parser.add_argument("--many", type=int, default=100, help="frames a call of the many-frames case (default 100)")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=0.5, help="length of each timed run (default 0.5)")
    parser.add_argument("--out", default="bench_out", help="folder for direct_<device>.json")
    args = parser.parse_args(argv)
    check_counts(parser, flames=min(args.flames), runs=args.runs, many=args.many)
    wp.config.log_level = wp.LOG_WARNING
    device = device_or_exit(args.device, PROG)
    out = out_dir_or_exit(args.out, PROG)
    rows = []
    for n_flames in args.flames:
        print(f"bench.direct: {n_flames} flames on {device.alias}", file=sys.stderr, flush=True)
        rows.extend(measure(n_flames, args.variant, args.many, device, args.seconds, args.runs))
    doc = {"schema": 1, "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
           "command": f"{PROG} " + " ".join(argv if argv is not None else sys.argv[1:]),
           "device": {"alias": device.alias, "name": device_name(device)}, "versions": versions(),
           "runs": args.runs, "seconds": args.seconds, "results": rows}
    path = out / f"direct_{device.alias.replace(':', '')}.json"
    path.write_text(json.dumps(doc, indent=1))
    print(f"{device_name(device)} ({device.alias}), median of {args.runs} runs, still and directed in alternation")
    print(table(rows))
    small = min(args.flames)
    for r in rows:
        if r["flames"] == small and r["frames_per_call"] == 1:
            print(f"{small} flames, step(1), {r['scene']}: {r['calls_per_s']['median']:,.0f} calls/s")
    print(f"wrote {path}")
    return doc


if __name__ == "__main__":
    main()
