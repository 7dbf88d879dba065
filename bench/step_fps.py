"""Steady-state simulation frames/s of the seed workload, with the NumPy implementation as a peer.

Seed workload: the original program's flame (10 x 10 structural springs, its default forces),
10 ms frames, one step per frame. Times only ``Simulator.step`` (the NumPy peer: its ``step``),
after a warm-up that includes kernel compilation and CUDA graph capture, which are reported
separately. Every clock read follows ``wp.synchronize_device``. Prints a table and writes JSON.

    python -m bench.step_fps [--flames 1 144] [--devices cpu cuda:0] [--runs 5] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np
import warp as wp

import silkflame_warp as sf

wp.config.log_level = wp.LOG_WARNING


def time_runs(step, sync, frames: int, runs: int) -> list[float]:
    """Frames/s of ``runs`` timed calls of ``step(frames)``."""
    rates = []
    for _ in range(runs):
        sync()
        start = time.perf_counter()
        step(frames)
        sync()
        rates.append(frames / (time.perf_counter() - start))
    return rates


def measure(n_flames: int, device: str | None, runs: int, seconds: float) -> dict:
    """One row: frames/s of the Warp simulator on ``device``, or of NumPy when device is None."""
    scene = sf.Scene.grid(n_flames, sf.FlameParams())
    if device is None:
        sim, sync, name = sf.NumpySimulator(scene), (lambda: None), "numpy (cpu, float64)"
        setup = 0.0
    else:
        start = time.perf_counter()
        sim = sf.Simulator(scene, device=device)
        sim.step(1)  # compiles (or loads) the kernels and, on CUDA, captures the graph
        wp.synchronize_device(sim.device)
        setup = time.perf_counter() - start
        sync, name = (lambda: wp.synchronize_device(sim.device)), f"warp {sim.device.alias} ({sim.device.name})"
    # size the timed calls to about `seconds` each, from a short probe
    probe = time_runs(sim.step, sync, 10, 1)[0]
    frames = max(10, int(probe * seconds))
    time_runs(sim.step, sync, frames, 1)  # warm-up
    rates = time_runs(sim.step, sync, frames, runs)
    return {"flames": n_flames, "impl": name, "setup_s": setup, "frames_per_run": frames,
            "fps_median": statistics.median(rates), "fps_min": min(rates), "fps_max": max(rates)}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--flames", type=int, nargs="+", default=[1, 144])
    parser.add_argument("--devices", nargs="+", default=["cpu"] + (["cuda:0"] if wp.is_cuda_available() else []))
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=1.0, help="length of each timed run")
    parser.add_argument("--no-numpy", action="store_true", help="skip the NumPy peer")
    parser.add_argument("--out", default="step_fps.json")
    args = parser.parse_args(argv)

    rows = []
    for n in args.flames:
        impls = list(args.devices) + ([] if args.no_numpy else [None])
        group = [measure(n, d, args.runs, args.seconds) for d in impls]
        base = group[-1]["fps_median"] if not args.no_numpy else None
        for row in group:
            row["x_numpy"] = row["fps_median"] / base if base else None
        rows += group

    print(f"{'flames':>7}  {'implementation':<40} {'median fps':>12} {'min':>12} {'max':>12} {'x numpy':>8}")
    for r in rows:
        ratio = f"{r['x_numpy']:.1f}" if r["x_numpy"] else "-"
        print(f"{r['flames']:>7}  {r['impl']:<40} {r['fps_median']:>12,.0f} {r['fps_min']:>12,.0f} "
              f"{r['fps_max']:>12,.0f} {ratio:>8}")
    info = {"warp": wp.config.version, "numpy": np.__version__, "silkflame_warp": sf.__version__,
            "cpu": platform.processor() or platform.machine(), "runs": args.runs, "rows": rows}
    with open(args.out, "w") as f:
        json.dump(info, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
