"""The ``silkflame`` command line."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import argparse

__all__ = ["main"]
# Only built-in modules above: everything else is imported inside main(), where its signal handling
# covers it, so that Ctrl-C or SIGTERM at any moment of start-up gives one line, not a traceback.

DEFAULT_SIZE = "640x360"
"""Default picture size of ``run --preview`` and ``render``."""
VERBOSE_HELP = "also show Warp's start-up banner, CUDA driver messages and module loads"
FRAMES_HELP = "frames to simulate, >= 1 as a scene file's frames (default: the scene's frames)"
"""``--frames`` of ``run`` and ``render``: one rule for both."""


LONG_RUN_SECONDS = 86400.0
"""A ``run`` or ``render`` whose frames would take longer than this (a day) at the measured rate says
how long they would take."""
RATE_SECONDS = 1.0
"""How long ``run`` and ``render`` measure their rate before they estimate how long the rest takes."""


class ProgressBar:
    """A one-line progress bar on stderr, drawn only when stderr is a terminal.

    With ``estimate``, once the frames have run for :data:`RATE_SECONDS` (the first call, which
    may compile kernels, not counted), it also says, on a line of its own whether or not stderr is
    a terminal, how long the whole run would take if that is longer than :data:`LONG_RUN_SECONDS`.
    """

    def __init__(self, label: str, stream=sys.stderr, estimate: bool = False):
        self.label, self.stream = label, stream
        self.enabled = stream.isatty()
        self._last = 0.0
        self._estimating = estimate
        self._since: tuple[float, int] | None = None  # (time, frames done) at the first call

    def __call__(self, done: int, total: int) -> None:
        now = time.monotonic()
        self._estimate(now, done, total)
        if not self.enabled or (done < total and now - self._last < 0.1):
            return
        self._last = now
        width = 30
        filled = width * done // total
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {done}/{total}")
        if done >= total:
            self.stream.write("\n")
        self.stream.flush()

    def _estimate(self, now: float, done: int, total: int) -> None:
        """Say how long the run takes if longer than a day, once, from the rate since the first call."""
        if not self._estimating:
            return
        if self._since is None:
            self._since = (now, done)
            return
        start, start_done = self._since
        if now - start < RATE_SECONDS or done <= start_done:
            return
        self._estimating = False
        rate = (done - start_done) / (now - start)
        seconds = (total - done) / rate + (now - start)
        if seconds > LONG_RUN_SECONDS:
            below_bar = "\n" if self._last else ""  # a bar drawn on this line
            self.stream.write(f"{below_bar}silkflame: {self.label}: {total:,} frames at the measured {rate:,.0f} "
                              f"frames/s take about {_duration(seconds)}; Ctrl-C stops the run, --frames asks "
                              "for fewer\n")
            self.stream.flush()


def _duration(seconds: float) -> str:
    """``seconds`` in days, or in years beyond a year: ``1 day``, ``2.55 days``, ``2,740 years``."""
    days = seconds / 86400.0
    value, unit = (days, "day") if days < 365.25 else (days / 365.25, "year")
    text = f"{value:,.0f}" if value >= 100 else f"{value:.3g}"
    return f"{text} {unit}{'s' if text != '1' else ''}"


def _cmd_run(args: argparse.Namespace) -> None:
    from pathlib import Path

    from ..core.params import ParamError
    from ..io.layout import load_scene
    from ..pipeline.export import USD_SUFFIXES, check_output, simulate
    from ..sim.simulator import Simulator

    # every option is checked before any work, and before anything is printed
    _check_count("--frames", args.frames, 1)
    suffix = check_output(args.out, "--out").suffix.lower() if args.out is not None else None
    for flag, value in (("--clip-frames", args.clip_frames), ("--jobs", args.jobs)):
        _check_count(flag, value, 1)
        if value is not None and suffix not in USD_SUFFIXES:
            raise ParamError(f"{flag} applies to USD output (--out with {', '.join(USD_SUFFIXES)}), "
                             f"not to {'--out ' + args.out if args.out else 'a run without --out'}")
    if args.velocities and args.out is None:
        raise ParamError("--velocities applies to the frames written with --out, and no --out was given")
    _check_shot_flags(args)
    if args.size is not None and args.preview is None:
        raise ParamError(f"--size {args.size} applies to --preview, and no --preview was given")
    if args.preview is not None:
        from ..io.images import check_image_path, write_images
        from ..pipeline.sim_render import SimulatorRenderer

        if Path(args.preview).suffix.lower() != ".png":
            raise ParamError(f"--preview {args.preview}: must be a .png file (the last frame); "
                             "for an animation use: silkflame render SCENE -o FILE.gif")
        width, height = _parse_size(args.size or DEFAULT_SIZE)
        check_image_path(args.preview, 1, (width, height), what="--preview")
    scene = load_scene(args.scene, emit_from=args.emit_from)
    usd = _usd_output(args, scene, suffix)
    frames = scene.frames if args.frames is None else args.frames
    sim = Simulator(scene, device=args.device, variant=args.variant)
    flames = _count(scene.n_flames, "flame")
    print(f"{scene.name}: {flames}, {frames} frames of {scene.frame_dt:g} s on {sim.device.alias}, "
          f"{sim.variant} variant")
    stats = simulate(sim, frames, out=args.out, progress=ProgressBar(scene.name, estimate=True),
                     clip_frames=args.clip_frames, velocities=args.velocities, jobs=args.jobs, usd=usd)
    line = f"simulated {frames} frames in {stats.sim_seconds:.3f} s: {stats.sim_fps:,.0f} frames/s"
    if stats.path is not None:
        line += f"; with output {stats.total_fps:,.0f} frames/s; wrote {stats.path}{usd.describe(scene) if usd else ''}"
    print(line)
    if args.compose is not None:
        from ..io.usd_shot import write_composition

        print(f"wrote {write_composition(args.compose, stats.path, scene.shot, '--compose')}: the fire layer over "
              f"the shot {scene.shot.stage}")
    if args.preview is not None:
        path = write_images(args.preview, [SimulatorRenderer(sim, width, height).render()])
        print(f"wrote {path}: the last frame, {width}x{height}")


def _check_shot_flags(args: argparse.Namespace) -> None:
    """``--over``, ``--merge``, ``--rate`` and ``--compose``: what needs no scene to check."""
    from ..core.params import ParamError
    from ..io.publish import check_output_path
    from ..io.usd_shot import COMPOSE_SUFFIXES

    given = [flag for flag, value in (("--over", args.over), ("--merge", args.merge), ("--rate", args.rate),
                                      ("--compose", args.compose)) if value]
    if given and args.out is None:
        raise ParamError(f"{given[0]} applies to the file written with --out, and no --out was given")
    if args.compose is not None:
        if not args.over:
            raise ParamError(f"--compose {args.compose}: applies with --over (it sublayers the layer over the shot "
                             "onto the shot), and no --over was given")
        check_output_path(args.compose, COMPOSE_SUFFIXES, "--compose")


def _usd_output(args: argparse.Namespace, scene, suffix: str):
    """The layout of a USD ``--out`` (None for other files), checked against ``scene``."""
    from ..core.params import ParamError
    from ..pipeline.export import USD_SUFFIXES
    from ..pipeline.shot import FLAGS, UsdOutput, check_usd_output

    usd = UsdOutput(over=args.over, merge=args.merge or None, rate=args.rate)
    check_usd_output(usd, scene, suffix, args.clip_frames, FLAGS)
    if args.jobs is not None and args.jobs > 1 and suffix in USD_SUFFIXES and not usd.plain(scene):
        raise ParamError(f"--jobs {args.jobs} writes the plain file only: not with --over, --merge or the shot's "
                         "rate (--rate shot, a scene with a shot's default), nor a scene's [look] merge; give "
                         "--jobs 1, or --rate sim without --over and --merge")
    if args.compose is not None and scene.shot is None:
        raise ParamError("--compose needs the scene's shot: its flames come from no stage (give the scene [emit], or "
                         "--emit-from STAGE)")
    return usd if suffix in USD_SUFFIXES else None


def _check_count(flag: str, value: int | None, lower: int) -> None:
    """A whole-number option, if given, is at least ``lower`` (:func:`~silkflame_warp.core.params.check_int`)."""
    from ..core.params import check_int

    if value is not None:
        check_int(flag, value, lower)


def _parse_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT``, each 1..16384 pixels."""
    from ..core.params import ParamError, check_int

    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ParamError(f"--size {text!r}: must be WIDTHxHEIGHT, e.g. 640x360") from None
    return (check_int(f"--size {text!r}: width", width, 1, 16384),
            check_int(f"--size {text!r}: height", height, 1, 16384))


def _cmd_render(args: argparse.Namespace) -> None:
    from ..core.params import ParamError, check_real
    from ..io.images import check_image_path, gif_frame_rate, write_images
    from ..io.layout import load_scene
    from ..pipeline.export import simulate
    from ..pipeline.sim_render import SimulatorRenderer
    from ..render.camera import Camera
    from ..sim.simulator import Simulator

    # every option is checked before any work
    width, height = _parse_size(args.size)
    out = check_image_path(args.out, None, (width, height), what="-o")
    animated = out.suffix.lower() != ".png"
    if not animated:
        for flag, value in (("--every", args.every), ("--fps", args.fps)):
            if value is not None:
                raise ParamError(f"{flag} applies to animations (.gif, .mp4), not to -o {args.out}, "
                                 "which draws the last frame")
    if args.glow and (args.wireframe or args.no_texture):
        plain = "--wireframe" if args.wireframe else "--no-texture"
        raise ParamError(f"--glow applies to the textured flames, not to {plain}")
    _check_count("--frames", args.frames, 1)
    _check_count("--every", args.every, 1)
    if args.fps is not None:
        check_real("--fps", args.fps, 0.0, lower_open=True)
    try:
        camera = Camera.parse(args.camera) if args.camera else None
    except ParamError as e:
        raise ParamError(f"--camera: {e}") from None
    scene = load_scene(args.scene)
    frames = scene.frames if args.frames is None else args.frames
    every = args.every if args.every is not None else max(1, round(1.0 / (30.0 * scene.frame_dt)))
    real_time = 1.0 / (scene.frame_dt * every)
    fps = args.fps if args.fps is not None else real_time
    if out.suffix.lower() == ".gif":
        fps = gif_frame_rate(fps)  # the rate the file holds: whole centiseconds per image
    mode = "wireframe" if args.wireframe else "cloth" if args.no_texture else None
    sim = Simulator(scene, device=args.device, variant=args.variant)
    renderer = SimulatorRenderer(sim, width, height, camera=camera, mode=mode, glow=args.glow)
    images = []

    def draw(index: int, frame: dict) -> None:  # a sink of the frame loop: the frames the file shows
        if (index % every == 0) if animated else index == frames:
            images.append(renderer.render())

    simulate(sim, frames, progress=ProgressBar(scene.name, estimate=True), sinks=[draw])
    path = write_images(out, images, fps=fps)
    if animated:
        what = f"{_count(len(images), 'image')}, every {_count(every, 'frame')}, at {fps:.4g} images/s"
        if args.fps is not None and fps != args.fps:
            what += f" (a GIF's nearest rate to --fps {args.fps:g})"
        if abs(fps / real_time - 1.0) > 1e-9:
            what += f", {fps / real_time:.3g}x real time"
        else:
            what += ", real time"
    else:
        what = f"frame {frames}"
    print(f"wrote {path}: {width}x{height}, {renderer.mode}, {what} on {sim.device.alias}")


def _cmd_scenes(args: argparse.Namespace) -> None:
    from importlib import resources

    from ..core.params import ParamError
    from ..core.scene import builtin_scenes
    from ..io.layout import load_scene

    if args.keys:
        from ..core.scene_keys import scene_file_text

        if args.name is not None:
            raise ParamError(f"--keys lists every scene-file key; give it without a scene name, not {args.name!r}")
        print(scene_file_text(), end="")
        return
    if args.name is not None:
        if args.name not in builtin_scenes():
            raise ParamError(f"scene {args.name!r} is not packaged; packaged scenes: {', '.join(builtin_scenes())}")
        print((resources.files("silkflame_warp.scenes") / f"{args.name}.toml").read_text(encoding="utf-8"), end="")
        return
    scenes = [load_scene(name) for name in builtin_scenes()]
    width = max(len(s.name) for s in scenes)
    for s in scenes:
        flames = _count(s.n_flames, "flame")
        print(f"{s.name:<{width}}  {flames:>9}  {s.frames:>4} frames  {s.description}")
    print("run one with: silkflame run NAME; print its scene file with: silkflame scenes NAME; "
          "every key a scene file may hold: silkflame scenes --keys")


def _cmd_flipbook(args: argparse.Namespace) -> None:
    from ..io.layout import load_scene
    from ..pipeline.flipbook.bake import bake
    from ..pipeline.flipbook.options import check_options

    # every option checked before any work, and named by its flag (a loop's given without --loop refused)
    flags = {key: "--" + key.replace("_", "-") for key in vars(args)} | {"out": "-o", "all": "--all"}
    options = check_options(
        args.out, names=flags, flame="all" if args.all else args.flame, grid=args.grid, cell=args.cell,
        loop=args.loop, motion_vectors=args.motion_vectors, variants=args.variants, camera=args.camera,
        premultiplied=args.premultiplied, bits=args.bits, fps=args.fps, start=args.start, duration=args.duration,
        warmup=args.warmup, search=args.search, crossfade=args.crossfade, motion_y=args.motion_y,
        preview=args.preview, device=args.device, progress=ProgressBar("flipbook", sys.stderr))
    book = bake(options, load_scene(args.scene))
    info = book.info
    (w, h), (sw, sh) = info["cell"], info["sheet_size"]
    variants = f", {info['variants']} variants" if info["variants"] > 1 else ""
    print(f"wrote {book.paths['colour']}: {info['columns']}x{info['rows']} cells of {w}x{h} ({sw}x{sh}){variants}, "
          f"{info['frames']} frames at {info['fps']:g} frames/s, {info['alpha']} alpha, {info['bits']}-bit")
    for k, seam in enumerate(info["loop_seams"] or []):
        who = f"variant {k}: " if info["variants"] > 1 else ""
        line = (f"{who}loop of {seam['period_s']:g} s from t = {seam['start_s']:g} s; seam "
                f"{seam['seam_ratio']:.2f}x the median frame step")
        if seam["crossfade_frames"]:
            line += (f": the motion does not repeat, so the last {seam['crossfade_frames']} frames are cross-faded "
                     f"into the first (wrap step now {seam['wrap_ratio']:.2f}x)")
            if seam["wrap_ratio"] > 2.0:
                line += "; still a visible jump: bake more frames, or search longer (--search)"
        else:
            line += ": loops as simulated, no cross-fade"
        print(line)
    if "motion" in book.paths:
        print(f"wrote {book.paths['motion']}: motion vectors, scale {info['motion_vectors']['scale']:.5g} cell-UV "
              f"per frame, y {info['motion_vectors']['y']}")
    if "preview" in book.paths:
        print(f"wrote {book.paths['preview']}: the playback preview")
    print(f"wrote {book.paths['sidecar']}: the sidecar (engine settings in 'engines')")


def _cmd_view(args: argparse.Namespace) -> None:
    import logging

    from ..core.params import ParamError, check_int
    from ..io.layout import load_scene
    from .viewer import Viewer

    check_int("--port", args.port, 0, 65535)
    logging.getLogger("websockets").setLevel(logging.CRITICAL)  # not every opened or dropped connection
    scene = load_scene(args.scene)
    try:
        viewer = Viewer(scene, device=args.device, host=args.host, port=args.port)
    except ImportError as e:
        raise ParamError(str(e)) from None
    try:
        viewer.start()
        port = viewer.port
        if args.port and port != args.port:
            print(f"port {args.port} is in use; using port {port} instead")
        where = "localhost" if args.host in ("127.0.0.1", "localhost", "::1", "0.0.0.0", "::") else args.host
        print(f"silkflame viewer on {viewer.url}  (remote: ssh -L {port}:{where}:{port} user@host, "
              f"then open http://localhost:{port})")
        print("press Ctrl-C to stop")
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        print("silkflame viewer: stopped")
    finally:
        viewer.close()


def _cmd_farm(args: argparse.Namespace) -> None:
    from ..pipeline import farm

    farm.import_ray()  # before any work: say how to install the extra if Ray is missing
    options = {"address": args.address, "workers": args.workers, "max_retries": args.max_retries,
               "variant": args.variant, "device": args.device, "connect_timeout": args.connect_timeout,
               "shared_dir": args.shared_dir, "verbose": args.verbose}
    bar = ProgressBar(args.farm_command, sys.stderr)
    seen: list = []

    def progress(items) -> None:
        seen[:] = items
        bar(sum(i.frames_done for i in items), sum(i.frames for i in items))

    if args.farm_command == "run":
        from ..io.layout import load_scene

        scene = load_scene(args.scene)
        bar.label = f"{scene.name}: {scene.n_flames} flames"
        report = farm.run(scene, args.out, shards=args.shards, frames=args.frames, clip_frames=args.clip_frames,
                          velocities=args.velocities, progress=progress, **options)
        ran = report.ran
        if ran:
            rate = f"; {report.flame_frames_per_s:,.0f} flame-frames/s"
            what = f"{len(ran)} ran, {len(report.shards) - len(ran)} reused"
        else:
            rate, what = "", "all reused, already complete"
        print(f"wrote {report.path}: {_count(report.n_flames, 'flame')} x {_count(report.frames, 'frame')} in "
              f"{_count(len(report.shards), 'shard')} ({what}) in {report.seconds:.1f} s{rate}")
    else:
        bar.label = f"sweep {args.sweep}"
        records = farm.sweep_file(args.sweep, args.out, format=args.format, size=_parse_size(args.size),
                                  progress=progress, **options)
        bad = sum(not r["metrics"]["finite"] for r in records)
        reused = sum(v.status == "reused" for v in seen)
        print(f"wrote {args.out}: {_count(len(records), 'variant')} ({len(records) - reused} ran, {reused} reused; "
              f"{bad} diverged), index.json, contact_sheet.png, index.html")


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}{'s' if n != 1 else ''}"


def _add_farm(commands, variant) -> None:
    import argparse

    farm = commands.add_parser(
        "farm", help="shard a scene or run a parameter sweep on a Ray cluster (needs the farm extra)",
        description="Spread work over a Ray cluster: a private one on this machine by default, or the one "
                    "--address names. Ray's own messages are shown with --verbose.")
    sub = farm.add_subparsers(dest="farm_command", metavar="COMMAND", required=True)
    run = sub.add_parser("run", parents=[variant],
                         help="simulate a scene in shards of flames and write one USD stage or .npz",
                         description="Split a scene's flames into contiguous shards, simulate each as a Ray task "
                                     "into FILE.shards/, and write FILE composing them. A rerun reuses the "
                                     "shards already complete.")
    run.add_argument("scene", help="scene .toml file, or the name of a packaged scene (e.g. grid144)")
    run.add_argument("--out", required=True, metavar="FILE", help="output: .usda, .usdc, .usd or .npz")
    run.add_argument("--shards", type=int, metavar="K", help="number of shards (default: one per worker)")
    run.add_argument("--frames", type=int, help="frames to simulate (default: the scene's frames)")
    run.add_argument("--clip-frames", type=int, metavar="N", help="USD: value clips of N frames in every shard")
    run.add_argument("--velocities", action="store_true", help="USD: also write point velocities")
    sweep = sub.add_parser("sweep", parents=[variant],
                           help="run every variant of a sweep file; write an index and a contact sheet",
                           description="Run every variant a sweep file describes as a Ray task, then write "
                                       "DIR/index.json, DIR/contact_sheet.png and DIR/index.html.")
    sweep.add_argument("sweep", metavar="SWEEP.toml", help="the sweep file")
    sweep.add_argument("--out", required=True, metavar="DIR", help="output folder")
    sweep.add_argument("--format", default=".usdc", choices=(".usdc", ".usda", ".usd", ".npz"),
                       help="each variant's output file (default .usdc)")
    sweep.add_argument("--size", default="320x180", metavar="WxH", help="preview size in pixels (default 320x180)")
    for p in (run, sweep):
        p.add_argument("--address", help="the Ray cluster to join: auto (the one this machine belongs to), host:port "
                                         "or ray://host:port (default: a private one on this machine)")
        p.add_argument("--device", choices=("auto", "cuda", "cpu"), default="auto",
                       help="what tasks simulate on (default auto: the GPUs of the nodes that have them, the cores "
                            "of the others)")
        p.add_argument("--workers", type=int, metavar="W",
                       help="tasks at once (default: one per GPU, and one per core of the nodes without one); more "
                            "tasks than GPUs share them")
        p.add_argument("--max-retries", type=int, default=3, metavar="N",
                       help="times Ray reruns a task whose worker or node died (default 3)")
        p.add_argument("--connect-timeout", type=float, default=30.0, metavar="S",
                       help="seconds the address, and then every node, has to answer (default 30)")
        p.add_argument("--shared-dir", action=argparse.BooleanOptionalAction, default=None,
                       help="whether every node shares the output folder (default: find out; where they do not, "
                            "results travel back through Ray)")
        _add_verbose(p)
    farm.set_defaults(func=_cmd_farm)


def _cmd_blender_import(args: argparse.Namespace) -> None:
    from ..io.blender import import_into_blender

    path = import_into_blender(args.file, out=args.out, blender=args.blender)
    print(f"wrote {path}: {args.file} imported into Blender, with its lights keyed and its frame rate")


VARIANT_NAMES = ("reference", "fused", "tiled")
"""The step variants' names (:data:`silkflame_warp.sim.simulator.VARIANTS`, which a test holds them to),
spelt out so that parsing the command line, ``--help`` and ``--version`` included, imports no Warp."""


def _parser() -> argparse.ArgumentParser:
    import argparse

    from .. import __version__

    class OneLineErrors(argparse.ArgumentParser):
        """Usage errors in one line, as every other error of the command line (its subcommands too)."""

        def error(self, message: str):
            self.exit(2, f"silkflame: error: {message} (see {self.prog} --help)\n")

    parser = OneLineErrors(
        prog="silkflame",
        description="Mass-spring 'silk torch' flames simulated with NVIDIA Warp.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help=VERBOSE_HELP)
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    device = argparse.ArgumentParser(add_help=False)
    device.add_argument("--device", help="cpu, cuda or cuda:N (default: CUDA if present, else cpu)")
    variant = argparse.ArgumentParser(add_help=False)
    variant.add_argument("--variant", choices=("auto", *VARIANT_NAMES), default="auto",
                         help="step implementation (default auto: tiled on CUDA, fused on the CPU, reference for "
                              "scenes with heat or colliders)")
    _add_run(commands, [device, variant])
    _add_render(commands, [device, variant])
    _add_flipbook_parser(commands, device)
    _add_view(commands, device)
    _add_scenes(commands)
    _add_farm(commands, variant)
    _add_blender_import(commands)
    return parser


def _add_run(commands, parents: list) -> None:
    run = commands.add_parser("run", parents=parents,
                              help="simulate a scene, optionally writing every frame to a file",
                              description="Simulate a scene file (or a packaged scene by name).")
    run.add_argument("scene", help="scene .toml file, or the name of a packaged scene (e.g. torch)")
    run.add_argument("--frames", type=int, help=FRAMES_HELP)
    run.add_argument("--out", help="write all frames to this file: .usda, .usdc, .usd, .usdz or .npz")
    run.add_argument("--clip-frames", type=int, metavar="N",
                     help="USD: store frames in value clips of N frames each, so memory stays flat on long runs")
    run.add_argument("--jobs", type=int, metavar="N",
                     help="USD: processes that write the file at once while the simulation runs ahead (default: "
                          "one a core, as the work allows; 1: one writer, in this process); the file reads back "
                          "the same")
    run.add_argument("--velocities", action="store_true",
                     help="also write point velocities: for motion blur in USD, a 'velocities' array in .npz "
                          "(about doubles the file)")
    run.add_argument("--over", action="store_true",
                     help="USD: write a layer to sublayer onto the scene's shot (its [emit] stage): each flame under "
                          "the prim it came from, the rest under /Fire (docs/layout.md)")
    run.add_argument("--compose", metavar="STAGE",
                     help="with --over: also write this stage (.usda, .usdc, .usd), which sublayers the --out layer "
                          "over the shot")
    run.add_argument("--rate", choices=("shot", "sim"),
                     help="USD: a frame at each of the shot's time codes (shot), or every simulated frame (sim); "
                          "default: shot when the scene has a shot, else sim")
    run.add_argument("--merge", action="store_true",
                     help="USD: one mesh per material and a few representative lights, for crowds (as [look] "
                          "merge = true)")
    run.add_argument("--emit-from", metavar="STAGE",
                     help="place the flames from this USD stage instead of the scene's [layout] and [motion]: as "
                          "the scene's [emit] table says, or at the prims marked silkflame:emit = true")
    run.add_argument("--preview", metavar="FILE.png", help="also draw the last frame to this PNG")
    run.add_argument("--size", metavar="WxH", help=f"preview size in pixels (default {DEFAULT_SIZE})")
    _add_verbose(run)
    run.set_defaults(func=_cmd_run)


def _add_render(commands, parents: list) -> None:
    render = commands.add_parser(
        "render", parents=parents, help="draw a scene's flames to a PNG picture, a GIF or an MP4",
        description="Simulate a scene and draw it headless: .png draws the last frame, .gif and .mp4 every "
                    "K-th frame from the first.")
    render.add_argument("scene", help="scene .toml file, or the name of a packaged scene (e.g. torch)")
    render.add_argument("-o", "--out", required=True, help="output file: .png, .gif or .mp4 (needs imageio-ffmpeg)")
    render.add_argument("--frames", type=int, help=FRAMES_HELP)
    render.add_argument("--size", default=DEFAULT_SIZE, metavar="WxH",
                        help=f"image size in pixels (default {DEFAULT_SIZE}; even for .mp4)")
    look = render.add_mutually_exclusive_group()
    look.add_argument("--wireframe", action="store_true", help="draw the cloth's edges only")
    look.add_argument("--no-texture", action="store_true", help="draw the opaque cloth texture instead of flames")
    render.add_argument("--glow", action="store_true", help="add the flames' colour on top (additive glow)")
    render.add_argument("--camera", metavar="PX,PY,PZ:TX,TY,TZ[:FOV]",
                        help="camera position, target and vertical field of view in degrees "
                             "(default: frame all flames)")
    render.add_argument("--every", type=int, metavar="K",
                        help="animations: draw every K-th frame (default: about 30 images per simulated second)")
    render.add_argument("--fps", type=float, help="animations: images per second (default: real time); a GIF "
                                                  "holds 100/N images/s for a whole N >= 2, the nearest is used")
    _add_verbose(render)
    render.set_defaults(func=_cmd_render)


def _add_view(commands, device) -> None:
    view = commands.add_parser(
        "view", parents=[device], help="run a scene in an interactive web viewer (needs the viewer extra)",
        description="Serve a live, interactive view of a scene on a local web page: open the printed URL in a "
                    "browser, on this machine or through a forwarded port.")
    view.add_argument("scene", nargs="?", default="torch",
                      help="scene .toml file, or the name of a packaged scene (default: torch)")
    view.add_argument("--port", type=int, default=8080, help="port to serve on (default 8080; if it is taken, the "
                                                             "next free one is used and said)")
    view.add_argument("--host", default="127.0.0.1",
                      help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0: every interface)")
    _add_verbose(view)
    view.set_defaults(func=_cmd_view)


def _add_scenes(commands) -> None:
    scenes = commands.add_parser("scenes", help="list the packaged scenes, or print one's scene file",
                                 description="List the scenes shipped with the package, with their descriptions; "
                                             "with a NAME, print that scene's TOML file (a start for your own).")
    scenes.add_argument("name", nargs="?", help="a packaged scene whose file to print")
    scenes.add_argument("--keys", action="store_true",
                        help="list every key a scene file may hold, with its default and meaning")
    scenes.set_defaults(func=_cmd_scenes, warp=False)


def _add_blender_import(commands) -> None:
    blender = commands.add_parser(
        "blender-import", help="import an exported USD file into Blender and save a .blend",
        description="Import a USD file into a new Blender scene and add what Blender's USD importer does not "
                    "read: the frame rate, every light's intensity and colour over time, and the heat and "
                    "sequencing opacity in the flame materials. Needs Blender 4.5 (or the dcc extra).")
    blender.add_argument("file", help="the .usda, .usdc, .usd or .usdz file to import")
    blender.add_argument("-o", "--out", help="the .blend file to write (default: FILE with the suffix .blend)")
    blender.add_argument("--blender", help="a blender executable or a Python with bpy (default: $SILKFLAME_BLENDER, "
                                           "this Python if it has bpy, else blender on PATH)")
    _add_verbose(blender)
    blender.set_defaults(func=_cmd_blender_import, warp=False)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where Ctrl-C raises KeyboardInterrupt, so that it unwinds the same way."""


def _terminate(signum, frame) -> None:
    raise _Terminated


def _add_verbose(parser: argparse.ArgumentParser) -> None:
    """``--verbose`` after the command too; the top-level flag's value stands unless it is given."""
    import argparse

    parser.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=VERBOSE_HELP)


@contextlib.contextmanager
def _native_stderr_held():
    """Hold back what native code writes to stderr (Warp's CUDA driver lines); show it if the block fails."""
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as held:
        os.dup2(held.fileno(), 2)
        try:
            yield
        except BaseException:
            os.dup2(saved, 2)
            held.seek(0)
            sys.stderr.write(held.read().decode(errors="replace"))
            raise
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _start_warp(verbose: bool) -> None:
    """Initialise Warp: quietly (no banner, driver or module-load lines) unless ``verbose``."""
    import warp as wp

    if verbose:
        wp.init()
        return
    wp.config.log_level = wp.LOG_WARNING
    with _native_stderr_held():
        wp.init()


def _add_flipbook_parser(commands, device) -> None:
    book = commands.add_parser(
        "flipbook", parents=[device],
        help="bake a flame into a looping sprite sheet for game engines (alpha, motion vectors)",
        description="Simulate a flame and bake it into a flipbook atlas (RGBA PNG, one frame per cell, left to "
                    "right and top to bottom), with a sidecar JSON and optionally a motion-vector atlas and a "
                    "preview. See docs/flipbooks.md for Unreal, Unity and Godot.")
    book.add_argument("scene", help="scene .toml file, or the name of a packaged scene (e.g. torch)")
    book.add_argument("-o", "--out", required=True,
                      help="FIRE.png: the sidecar is FIRE.json, which names the atlases written beside it "
                           "(FIRE.<bake id>.png, FIRE_mv.<bake id>.png)")
    which = book.add_mutually_exclusive_group()
    which.add_argument("--flame", type=int, default=0, metavar="I", help="which flame of the scene (default 0)")
    which.add_argument("--all", action="store_true", help="every flame of the scene, one variant each")
    book.add_argument("--grid", default="8x8", metavar="CxR", help="columns x rows of frames (default 8x8)")
    book.add_argument("--cell", default="256x512", metavar="WxH", help="cell size in pixels (default 256x512)")
    book.add_argument("--loop", action="store_true",
                      help="one wind period after a warm-up, from the start that loops best; the seam is measured "
                           "and cross-faded where the motion does not repeat")
    book.add_argument("--motion-vectors", action="store_true",
                      help="also bake FIRE_mv.<bake id>.png, motion to the next frame")
    book.add_argument("--variants", type=int, default=1, metavar="K",
                      help="K variants of the flame (varied stiffness, mass, buoyancy, wind, texture), a block of "
                           "rows each")
    book.add_argument("--camera", metavar="PX,PY,PZ:TX,TY,TZ[:FOV]",
                      help="camera position and target relative to the flame's base, and vertical field of view "
                           "(default: framing every frame)")
    book.add_argument("--premultiplied", action="store_true", help="premultiplied alpha (default straight)")
    book.add_argument("--bits", type=int, default=8, help="bits per channel, 8 or 16 (default 8)")
    book.add_argument("--fps", type=float, help="playback rate for the sidecar (default: real time)")
    book.add_argument("--start", type=float, help="without --loop: seconds of the first frame (default 0)")
    book.add_argument("--duration", type=float, help="without --loop: seconds the frames span (default: a wind period)")
    book.add_argument("--warmup", type=float, metavar="PERIODS",
                      help="--loop: wind periods simulated before the search for a start (default 2)")
    book.add_argument("--search", type=float, metavar="PERIODS",
                      help="--loop: wind periods searched for the start that loops best (default 8)")
    book.add_argument("--crossfade", type=int, metavar="N",
                      help="--loop: cross-fade N frames (default: an eighth, where the seam needs it; 0: never)")
    # the engines as the sidecar's table has them (pipeline.flipbook.motion.ENGINE_V; a test holds them equal),
    # spelt out so that --help imports no Warp
    book.add_argument("--motion-y", choices=("down", "up"),
                      help="--motion-vectors: G grows downward (Unreal, Godot; the default) or upward (Unity)")
    book.add_argument("--preview", metavar="FILE",
                      help="also write a .gif or .mp4 of the playback (FILE with the bake id before its suffix)")
    _add_verbose(book)
    book.set_defaults(func=_cmd_flipbook)


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0 on success; 2 for a bad option, scene or parameter, or a simulation that blew up; 1 when
    writing an output failed (a full disk); 130 after Ctrl-C (SIGINT) and 143 after SIGTERM, which
    are handled alike over the whole run, imports and argument parsing included: each prints one
    line saying what, if anything, was written, and leaves no partial file.
    """
    before = 0
    try:
        previous = signal.getsignal(signal.SIGINT), signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread: leave signals alone
        previous = None
    try:
        from ..io.publish import published

        before = len(published())
        return _run(argv)
    except KeyboardInterrupt as e:
        if previous is not None:  # a second signal must not interrupt the message
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)
        from ..io.publish import published

        written = published()[before:]
        what = f"wrote {', '.join(map(str, written))}" if written else "nothing was written"
        what = "; ".join(getattr(e, "__notes__", None) or [what])  # a job's own account (the farm's kept shards)
        print(f"silkflame: {'terminated' if isinstance(e, _Terminated) else 'interrupted'}; {what}", file=sys.stderr)
        return 143 if isinstance(e, _Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous[0])
            signal.signal(signal.SIGTERM, previous[1])


def _run(argv: list[str] | None) -> int:
    import logging

    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="silkflame: %(message)s")
    from ..core.params import ParamError
    from ..io.publish import OutputError
    from ..sim.simulator import SimulationError

    try:
        if getattr(args, "warp", True):
            _start_warp(args.verbose)
        args.func(args)
    except (ParamError, SimulationError) as e:
        print(f"silkflame: error: {e}", file=sys.stderr)
        return 2
    except OutputError as e:
        print(f"silkflame: error: {e}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # the reader of our output stopped early (`silkflame scenes | head -1`): no traceback
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # nor another error as Python exits
        return 141  # as a program killed by SIGPIPE
    return 0


if __name__ == "__main__":
    sys.exit(main())
