"""Baking a flipbook (:func:`bake_flipbook`): the steps of the other modules of the package, in order."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence

import numpy as np

from ...core.scene import Scene
from ...core.topology import Topology
from ...render.camera import Camera
from ...sim.simulator import Simulator
from ...textures import N_FLAME_TEXTURES, load_texture
from .book import Flipbook, pack
from .commit import Bake
from .draw import Progress, draw_variant, variant_renderer
from .framing import fit_camera, visible_samples
from .loop import loop_starts
from .motion import encode_motion
from .options import Options, check_options, check_sheet, flame_indices
from .record import bake_scene, frame_span, record
from .sidecar import sidecar_info

__all__ = ["bake", "bake_flipbook"]


def bake_flipbook(scene: Scene | str | os.PathLike, out: str | os.PathLike, *, flame: int | str | Sequence[int] = 0,
                  grid: tuple[int, int] = (8, 8), cell: tuple[int, int] = (256, 512), loop: bool = False,
                  motion_vectors: bool = False, variants: int = 1, camera: Camera | str | None = None,
                  premultiplied: bool = False, bits: int = 8, fps: float | None = None, start: float | None = None,
                  duration: float | None = None, warmup: float | None = None, search: float | None = None,
                  crossfade: int | None = None, motion_y: str | None = None, preview: str | os.PathLike | None = None,
                  device: str | None = None, progress: Callable[[int, int], None] | None = None) -> Flipbook:
    """Bake a flame into a flipbook atlas (and its motion vectors, sidecar and preview).

    Args:
        scene: A :class:`~silkflame_warp.Scene`, a scene file or a packaged scene's name.
        out: The colour atlas, a ``.png``: the flipbook's sidecar is written at ``out`` with the suffix
            ``.json`` (:func:`~.book.sidecar_path`), and its atlases beside it under names that carry the
            bake's id (``fire.bake_XXXXXXXX.png``, ``fire_mv.bake_XXXXXXXX.png``), which the sidecar gives
            (:mod:`.commit`).
        flame: Index of the flame to bake; ``"all"``, every flame of the scene (one variant each); or a list.
        grid: ``(columns, rows)`` of each variant's frames; ``columns * rows`` frames, >= 2.
        cell: ``(width, height)`` of a cell, pixels, each 1..16384 (the renderer's limit).
        loop: Sample exactly one wind period after a warm-up, from the start that loops best, and cross-fade
            the seam where the motion does not repeat (see the package docstring).
        motion_vectors: Also bake the motion-vector atlas.
        variants: Bake this many variants of ``flame``: variant 0 is the flame itself, the others draw their
            stiffness, mass, buoyancy and wind (about +-20 %, from the scene's seed) and take the following
            textures, keeping the wind period.
        camera: A :class:`~silkflame_warp.render.camera.Camera` or ``"px,py,pz:tx,ty,tz[:fov]"``, relative to
            the flame's base (its local frame; for a flame whose base moves or turns, its offset, in world
            axes, and the flame is drawn where its motion takes it); default: looking along
            :data:`~.framing.FLIPBOOK_VIEW`, the nearest that frames the visible flame in every frame of every
            variant, with :data:`~.framing.CELL_PADDING` clear around it.
        premultiplied: Store premultiplied colour instead of straight.
        bits: 8 or 16 bits per channel, for both atlases.
        fps: Playback rate written to the sidecar; default real time (frames / duration).
        start: Seconds at which the first frame is sampled; without ``loop`` default 0 (the flame rising from
            rest). With ``loop`` it is chosen by the search.
        duration: Seconds the frames span without ``loop``; default one wind period. With ``loop`` it is one.
        warmup: Loops: wind periods simulated before the search, >= 0; default 2.
        search: Loops: wind periods searched for the best start, > 0; default 8.
        crossfade: Loops: frames to cross-fade. Default: none where the seam is within the median frame step,
            else the fewest of ``frames / 8``, ``/ 4``, ``/ 2`` that bring the wrap-around step within
            :data:`~.crossfade.LOOP_TARGET` medians. ``0`` never cross-fades.
        motion_y: With motion vectors: ``"down"`` (default): G grows as motion goes down the image, as V does
            in Unreal and Godot; ``"up"``: as in Unity (:data:`~.motion.ENGINE_V`). The sidecar gives each
            engine its signed scale either way.
        preview: Also write a ``.gif`` or ``.mp4`` preview of the playback (named, as the atlases, with the
            bake's id).
        device: Warp device; see :func:`~silkflame_warp.resolve_device`.
        progress: Called as ``progress(done, total)`` while frames are drawn.

    Returns:
        The :class:`~.book.Flipbook`.

    Raises:
        ParamError: An option out of range, or one that does not apply (a loop's without ``loop``,
            ``motion_y`` without ``motion_vectors``), named with what is allowed; nothing is written.
        OutputError: A file cannot be written (a full disk); the previous flipbook at ``out`` is intact.
    """
    opts = check_options(out, flame=flame, grid=grid, cell=cell, loop=loop, motion_vectors=motion_vectors,
                         variants=variants, camera=camera, premultiplied=premultiplied, bits=bits, fps=fps,
                         start=start, duration=duration, warmup=warmup, search=search, crossfade=crossfade,
                         motion_y=motion_y, preview=preview, device=device, progress=progress)
    return bake(opts, scene)


def bake(opts: Options, scene: Scene | str | os.PathLike) -> Flipbook:
    """:func:`bake_flipbook` with its options checked (:func:`~.options.check_options`, which names them as
    its caller does: the command line by its flags)."""
    scene = scene if isinstance(scene, Scene) else Scene.load(scene)
    indices = flame_indices(scene, opts)
    check_sheet(opts, len(indices) if opts.variants == 1 else opts.variants)
    baked, params = bake_scene(scene, indices, opts.variants)
    periods, dt = params["wind_on"] + params["wind_off"], scene.frame_dt
    span = frame_span(opts, periods, scene)
    sim = Simulator(baked, device=opts.device)
    recording = record(sim, span.first, span.last, scene.heat)  # the frames of the bake, step by step
    starts, mismatches = (loop_starts(recording, span, periods / dt, opts.warmup, opts.search, opts.name("search"))
                          if opts.loop else (np.full(baked.n_flames, span.start / dt), None))

    def sample(k: int, j: float) -> tuple[np.ndarray, np.ndarray | None]:  # variant k at flipbook frame j
        return recording.at(k, starts[k] + j * span.steps[k])

    topology, images = Topology.build(scene.cloth), [load_texture(k) for k in range(N_FLAME_TEXTURES)]
    camera = opts.camera or fit_camera(visible_samples(topology, baked.textures, images), [
        (k, sample(k, j)[0]) for k in range(baked.n_flames) for j in range(-span.pre, opts.frames + 1)], opts.cell)
    tick = Progress(opts.progress, baked.n_flames * (opts.frames + (1 if opts.loop else 0)))
    drawn = [draw_variant(variant_renderer(topology, baked, params, k, opts, camera, images, sim.device),
                          lambda j, k=k: sample(k, j), opts, tick) for k in range(baked.n_flames)]
    motion, motion_entry = encode_motion([d.motion for d in drawn], opts) if opts.motion_vectors else (None, None)
    colour, seams = pack([d.cells for d in drawn], *opts.grid), [d.seam for d in drawn]
    del drawn  # the cells are in the atlas now: not kept twice while the preview is drawn
    with Bake(opts.out, opts.motion_vectors, opts.preview) as claim:
        info = sidecar_info(opts, scene, baked, params, indices, span, starts, mismatches, camera, seams,
                            motion_entry, claim.files)
        book = Flipbook(colour=colour, motion=motion, info=info)
        claim.commit(book)
    return book
