"""The ``silkflame`` command line."""

from __future__ import annotations

import argparse
import logging
import sys
import time

from .params import ParamError

__all__ = ["main"]


class ProgressBar:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal."""

    def __init__(self, label: str, stream=sys.stderr):
        self.label, self.stream = label, stream
        self.enabled = stream.isatty()
        self._last = 0.0

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        if not self.enabled or (done < total and now - self._last < 0.1):
            return
        self._last = now
        width = 30
        filled = width * done // total
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()


def _cmd_run(args: argparse.Namespace) -> None:
    from .export import simulate
    from .scene import Scene
    from .simulator import Simulator

    scene = Scene.load(args.scene)
    frames = scene.frames if args.frames is None else args.frames
    sim = Simulator(scene, device=args.device)
    flames = f"{scene.n_flames} flame{'s' if scene.n_flames != 1 else ''}"
    print(f"{scene.name}: {flames}, {frames} frames of {scene.frame_dt:g} s on {sim.device.alias}")
    stats = simulate(sim, frames, out=args.out, progress=ProgressBar(scene.name), clip_frames=args.clip_frames)
    line = f"simulated {frames} frames in {stats.sim_seconds:.3f} s: {stats.sim_fps:,.0f} frames/s"
    if stats.path is not None:
        line += f"; with output {stats.total_fps:,.0f} frames/s; wrote {stats.path}"
    print(line)


def _parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(
        prog="silkflame",
        description="Mass-spring 'silk torch' flames simulated with NVIDIA Warp.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    run = commands.add_parser("run", help="simulate a scene, optionally writing every frame to a file",
                              description="Simulate a scene file (or a packaged scene by name).")
    run.add_argument("scene", help="scene .toml file, or the name of a packaged scene (e.g. torch)")
    run.add_argument("--frames", type=int, help="frames to simulate (default: the scene's frames)")
    run.add_argument("--device", help="cpu, cuda or cuda:N (default: CUDA if present, else cpu)")
    run.add_argument("--out", help="write all frames to this file: .usda, .usdc, .usd, .usdz or .npz")
    run.add_argument("--clip-frames", type=int, metavar="N",
                     help="USD: store frames in value clips of N frames each, so memory stays flat on long runs")
    run.set_defaults(func=_cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="silkflame: %(message)s")
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING  # no init banner or module-load lines
    from .simulator import SimulationError

    try:
        args.func(args)
    except (ParamError, SimulationError) as e:
        print(f"silkflame: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("silkflame: interrupted; nothing was written", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
