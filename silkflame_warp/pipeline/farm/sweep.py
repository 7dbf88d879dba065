"""Sweeps: variants of a scene as Ray tasks, with an index, a contact sheet and an HTML page.

A sweep file (``silkflame farm sweep SWEEP.toml --out DIR``)::

    scene = "torch"                       # base scene: a packaged name or a path
    frames = 300                          # optional: overrides the scene's
    [axes]
    stiffness = [60.0, 100.0, 140.0]      # lists: every combination
    buoyancy = [5.0, 8.0]
    [random]                              # optional: random draws, on top of the grid
    count = 8
    seed = 1
    phase = { min = 0.0, max = 6.0 }

Axes and random fields name any scene or :class:`~silkflame_warp.FlameParams` field, by its bare
name (``stiffness``, ``width``, ``seed``) or as ``table.field`` (``cloth.width``; see
:func:`silkflame_warp.core.scene.scene_key`). A value replaces the scene file's before the scene is
built, so ``seed`` redraws the scene's random per-flame values and ``cloth.width`` re-lays the
grid. ``[random]`` draws ``count`` sets of values (uniform in ``[min, max]``; integers for integer
fields, min and max included) from ``seed``, and every combination of the ``[axes]`` lists is run
with each set: ``len(grid) * count`` variants (``count`` alone without axes). A relative scene
path is relative to the sweep file.

Every variant is built and validated on the driver before any task starts; a bad sweep is refused
in one line that names the field. Each variant is then a Ray task on one device (as for
:func:`silkflame_warp.farm.run`, on the same cluster set-up) that simulates it, writes
``DIR/variants/vNNNN.<format>`` and a preview PNG of its last frame, ``DIR/variants/vNNNN.png``,
and returns its metrics. Where the nodes do not share ``DIR`` the files travel back through Ray
and the driver writes them. Once a variant's files are in place the driver writes its record,
``DIR/variants/vNNNN.json``: the hash of its resolved scene, frames, format, preview size, step
variant and library versions, and its metrics. A rerun reuses every variant whose record has the
same hash, so a sweep resumes, and after a change reruns only the variants that changed.

The metrics:

* ``tip_height_min``, ``tip_height_max``: range over the frames of the flames' tip height, the
  height of the centroid of the cloth's top row above the base, averaged over the flames, metres;
* ``sway_amplitude``: the largest horizontal distance of that centroid from the base's centre
  over the frames, averaged over the flames, metres;
* ``mean_speed``: mean point speed over the simulated frames and all points, m/s;
* ``finite``: whether the positions stayed finite (a variant that blew up has no output or
  preview, and ``error`` says where it diverged).

The driver then writes ``DIR/index.json`` (the sweep, then one record per variant: ``id``,
``parameters``, ``files`` relative to ``DIR``, ``metrics``, ``error``), ``DIR/contact_sheet.png``
(every preview in a grid, labelled with the variant's values) and ``DIR/index.html`` (the sheet's
images beside their parameters and metrics). Each file appears whole or not at all.
"""

from __future__ import annotations

import html
import itertools
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...core.params import ParamError, check_int
from ...core.scene import Scene, read_toml, scene_key
from ...io.layout import load_scene
from ...io.publish import atomic_path, check_writable, remove_path
from ...sim.simulator import SimulationError
from .cluster import CONNECT_TIMEOUT, FarmError, Options, Session, session
from .tasks import Job, Record, remove_leftovers, run_tasks, work_key

__all__ = ["SWEEP_FORMATS", "Variant", "plan_sweep", "run_variant", "sweep", "sweep_file", "write_contact_sheet"]

SWEEP_FORMATS = (".usdc", ".usda", ".usd", ".npz")
"""Output formats of a variant."""

_SWEEP_KEYS = {"scene", "frames", "axes", "random"}
_INTEGER_KEYS = {"cloth.width", "cloth.height", "substeps", "frames", "seed", "layout.flames", "look.textures"}
_BOOLEAN_KEYS = {"cloth.shear", "cloth.flexion", "heat", "look.textured", "look.sequencing", "look.lights",
                 "look.ground"}


@dataclass
class Variant(Record):
    """One variant of a sweep, as the driver sees it (and, from :class:`~.tasks.Record`, its
    ``index``, ``status``, ``frames_done``, ``pids``, ``node``, ``error`` and ``attempts``).

    Attributes:
        index: Variant number, from 0; its id is ``v0000``, ``v0001``, ...
        parameters: The values it sets, by the names the sweep gave them.
        scene: The variant's scene, built and validated on the driver.
        key: Hash of everything its result depends on (set once the cluster is known).
        result: The task's metrics once it has run (or its record's, when reused).
    """

    parameters: dict[str, Any]
    scene: Scene
    key: str | None = None
    result: dict[str, Any] | None = None

    @property
    def id(self) -> str:
        """``v0000``, ``v0001``, ..."""
        return f"v{self.index:04d}"

    @property
    def frames(self) -> int:
        """Frames it simulates."""
        return self.scene.frames

    def label(self) -> str:
        """``stiffness=60 buoyancy=5``: the variant's values, short."""
        return _label(self.parameters)


def _label(parameters: dict[str, Any]) -> str:
    """``name=value`` pairs of a variant's parameters, for labels."""
    return " ".join(f"{k}={_short(v)}" for k, v in parameters.items())


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_short(v) for v in value) + "]"
    return str(value).lower() if isinstance(value, bool) else str(value)


def _flatten(table: Any, where: str, leaf: Callable[[Any], bool]) -> dict[str, Any]:
    """``{"cloth": {"width": x}}`` -> ``{"cloth.width": x}``; ``leaf(value)`` stops the descent."""
    if not isinstance(table, dict):
        raise ParamError(f"{where} must be a table")
    out = {}
    for key, value in table.items():
        if isinstance(value, dict) and not leaf(value):
            out.update({f"{key}.{k}": v for k, v in _flatten(value, f"{where}.{key}", leaf).items()})
        else:
            out[key] = value
    return out


def _field(key: str, where: str, seen: dict[str, str]) -> str:
    try:
        target = scene_key(key)
    except ParamError as e:
        raise ParamError(f"{where}.{key}: {e}") from None
    if target in seen:
        raise ParamError(f"{where}.{key}: sets {target} again (already set by {seen[target]})")
    seen[target] = f"{where}.{key}"
    return target


def _plain(value: Any) -> Any:
    """``value`` as plain JSON-able Python (NumPy scalars and arrays become floats, ints, lists)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def _draw(key: str, where: str, spec: Any, rng: np.random.Generator) -> Any:
    """One uniform draw for ``spec = {min, max}``."""
    lo, hi = spec["min"], spec["max"]
    if key in _INTEGER_KEYS:
        return int(rng.integers(int(lo), int(hi) + 1))
    value = rng.uniform(np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64))
    return _plain(value)


def _check_range(key: str, target: str, where: str, spec: Any) -> None:
    if not isinstance(spec, dict) or set(spec) != {"min", "max"}:
        raise ParamError(f"{where}.{key}: must be a range {{ min = ..., max = ... }}")
    if target in _BOOLEAN_KEYS:
        raise ParamError(f"{where}.{key}: is true or false; vary it in [axes] as a list, not as a range")
    try:
        lo, hi = (np.asarray(spec[k], dtype=np.float64) for k in ("min", "max"))
    except (TypeError, ValueError):
        raise ParamError(f"{where}.{key}: min and max must be numbers (3-vectors for wind)") from None
    if lo.shape != hi.shape or not (np.isfinite(lo).all() and np.isfinite(hi).all() and (lo <= hi).all()):
        raise ParamError(f"{where}.{key}: min = {spec['min']!r}, max = {spec['max']!r} must be finite, "
                         "of one shape, with min <= max")
    if target in _INTEGER_KEYS and not all(isinstance(spec[k], int) and not isinstance(spec[k], bool)
                                           for k in ("min", "max")):
        raise ParamError(f"{where}.{key}: {target} is an integer; min and max must be integers")


def plan_sweep(base_scene: str | os.PathLike, axes: dict[str, list] | None = None,
               random: dict[str, Any] | None = None, frames: int | None = None) -> list[Variant]:
    """Every variant of a sweep, each scene built and validated (its ``frames`` are the frames it runs).

    Arguments as :func:`sweep`. Nothing runs; this is what :func:`sweep` checks before any task.

    Raises:
        ParamError: A bad sweep, in one line naming the field: an unknown field, an empty list,
            a bad range, or a value that makes a variant's scene invalid.
    """
    if not isinstance(base_scene, (str, os.PathLike)):
        raise ParamError(f"scene = {base_scene!r}: must be a packaged scene's name or a scene file's path")
    seen: dict[str, str] = {}
    fixed = []
    if frames is not None:
        frames = check_int("frames", frames, 1)
        seen["frames"] = "frames"
        fixed.append(("frames", "frames", frames))
    grid: dict[str, tuple[str, list]] = {}
    for key, values in _flatten(axes or {}, "axes", lambda v: False).items():
        target = _field(key, "axes", seen)
        if not isinstance(values, list):
            raise ParamError(f"axes.{key} = {values!r}: must be a list of values, e.g. [60.0, 100.0]")
        if not values:
            raise ParamError(f"axes.{key}: the list is empty; give at least one value")
        grid[key] = (target, values)
    draws: list[dict[str, tuple[str, Any]]] = [{}]
    if random is not None:
        table = _flatten(random, "random", lambda v: set(v) <= {"min", "max"})
        count, seed = table.pop("count", None), table.pop("seed", 0)
        count, seed = check_int("random.count", count, 1), check_int("random.seed", seed, 0)
        if not table:
            raise ParamError("random: give at least one field to draw, e.g. phase = { min = 0.0, max = 6.0 }")
        targets = {key: _field(key, "random", seen) for key in table}
        for key, spec in table.items():
            _check_range(key, targets[key], "random", spec)
        rng = np.random.default_rng(seed)
        draws = [{key: (targets[key], _draw(targets[key], "random", spec, rng)) for key, spec in table.items()}
                 for _ in range(count)]
    if not grid and draws == [{}]:
        raise ParamError("axes: nothing to vary; give [axes] lists or [random] ranges")

    variants = []
    combos = itertools.product(*[[(key, target, v) for v in values] for key, (target, values) in grid.items()])
    for combo, drawn in itertools.product(list(combos), draws):
        settings = [*combo, *((key, target, value) for key, (target, value) in drawn.items())]
        parameters = {key: _plain(value) for key, _, value in settings}
        try:
            scene = load_scene(base_scene, overrides={target: value for _, target, value in [*fixed, *settings]})
        except ParamError as e:
            if "not found" in str(e) or "TOML" in str(e):
                raise ParamError(f"scene: {e}") from None
            where = next((f"{'axes' if key in grid else 'random'}.{key}" for key, target, _ in settings
                          if target in str(e) or target.rpartition(".")[2] in str(e)), "scene")
            label = _label(parameters)
            raise ParamError(f"{where}: variant v{len(variants):04d} ({label}): {e}") from None
        variants.append(Variant(len(variants), parameters, scene))
    return variants


def sweep_file(path: str | os.PathLike, out: str | os.PathLike, **options: Any) -> list[dict[str, Any]]:
    """Run the sweep described by a TOML file (see the module docstring) into folder ``out``.

    Args:
        path: The sweep file.
        out: Output folder.
        **options: As for :func:`sweep` (format, size, address, workers, ...).

    Returns:
        The index records, as :func:`sweep`.

    Raises:
        ParamError: The file is missing, not TOML, or a bad sweep; before any task starts.
    """
    path = Path(path)
    data = read_toml(path, "sweep file")
    unknown = sorted(set(data) - _SWEEP_KEYS)
    try:
        if unknown:
            raise ParamError(f"unknown key {unknown[0]!r}; allowed: {', '.join(sorted(_SWEEP_KEYS))}")
        if "scene" not in data:
            raise ParamError('scene: missing; name the base scene, e.g. scene = "torch"')
        scene = data["scene"]
        if not isinstance(scene, str):
            raise ParamError(f"scene = {scene!r}: must be a packaged scene's name or a path")
        local = path.parent / scene
        if scene.endswith(".toml") and not Path(scene).is_absolute() and local.is_file():
            scene = str(local)
        return sweep(scene, data.get("axes"), random=data.get("random"), frames=data.get("frames"), out=out,
                     **options)
    except ParamError as e:
        raise ParamError(f"{path.name}: {e}") from None


def sweep(
    base_scene: str | os.PathLike,
    axes: dict[str, list] | None = None,
    *,
    out: str | os.PathLike,
    random: dict[str, Any] | None = None,
    frames: int | None = None,
    format: str = ".usdc",
    size: tuple[int, int] = (320, 180),
    address: str | None = None,
    workers: int | None = None,
    num_cpus: int | None = None,
    device: str = "auto",
    variant: str = "auto",
    max_retries: int = 3,
    connect_timeout: float = CONNECT_TIMEOUT,
    shared_dir: bool | None = None,
    verbose: bool = False,
    progress: Callable[[list[Variant]], None] | None = None,
) -> list[dict[str, Any]]:
    """Run every variant of ``base_scene`` as a Ray task and write the index, sheet and page.

    Args:
        base_scene: A packaged scene's name or a scene file's path.
        axes: Field name -> list of values; every combination is a variant.
        out: Output folder (see the module docstring for what goes in it).
        random: ``{"count": n, "seed": s, field: {"min": a, "max": b}, ...}``: ``n`` random draws,
            each run with every combination of ``axes``.
        frames: Frames each variant simulates; default the scene's.
        format: Each variant's output: .usdc, .usda, .usd or .npz.
        size: Preview images' ``(width, height)``, pixels.
        address, workers, num_cpus, device, max_retries, connect_timeout, shared_dir, verbose: The
            cluster, as for :func:`silkflame_warp.farm.run`.
        variant: Step implementation (:class:`~silkflame_warp.Simulator`).
        progress: Called now and then with the list of :class:`Variant` records.

    Returns:
        One record per variant, as in ``index.json``: ``{"id", "parameters", "files",
        "metrics", "error", "seconds"}``, file paths relative to ``out``, seconds the task's wall
        time.

    Raises:
        ParamError: A bad sweep or option, or an output folder that cannot be written, before
            any task starts; or a cluster that cannot run the tasks (as for ``run``).
        FarmError: A variant's task failed for good (its worker kept dying, or it raised
            something other than a divergence); the message names the variant.
    """
    variants = plan_sweep(base_scene, axes, random, frames)
    fmt, size = _check_files(format, size)
    options = Options(address=address, num_cpus=num_cpus, device=device, workers=workers, variant=variant,
                      max_retries=max_retries, connect_timeout=connect_timeout, shared_dir=shared_dir, verbose=verbose)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ParamError(f"--out {out}: is a file; a sweep writes a folder")
    folder = out / "variants"
    check_writable(folder / "v0000.png", "--out")
    with session(options, folder) as farm:
        for v in variants:
            v.key = work_key(v.scene, frames=v.frames, format=fmt, size=size, variant=variant, versions=farm.versions)
            _reuse(v, folder, fmt)
        if progress:
            progress(variants)
        try:
            todo = [v for v in variants if v.status != "reused"]
            if todo:
                _run_variants(farm, variants, todo, folder, (fmt, size, variant), progress)
            remove_leftovers(folder, "v")
        except KeyboardInterrupt as e:
            kept = sum(v.status in ("reused", "done") for v in variants)
            e.add_note(f"kept {kept} of {len(variants)} variants, complete, in {folder} for a rerun to resume; "
                       f"the index was not written" if kept else "no variant was complete; the index was not written")
            raise
    failed = [v for v in variants if v.status == "failed"]
    if failed:
        v = failed[0]
        raise FarmError(f"variant {v.id} ({v.label()}) failed after {max(1, v.attempts)} attempt"
                        f"{'s' if v.attempts > 1 else ''}: {v.error}"
                        + (f" (and {len(failed) - 1} more variants)" if len(failed) > 1 else ""))
    return _publish(out, folder, variants, fmt, size, {"scene": str(base_scene), "frames": frames,
                                                        "axes": _plain(axes or {}), "random": _plain(random)})


def _check_files(format: str, size: Any) -> tuple[str, tuple[int, int]]:
    """A variant's output suffix and preview size, checked."""
    fmt = format if str(format).startswith(".") else f".{format}"
    if fmt not in SWEEP_FORMATS:
        raise ParamError(f"format = {format!r}: must be one of {', '.join(SWEEP_FORMATS)}")
    if not (isinstance(size, (tuple, list)) and len(size) == 2):
        raise ParamError(f"size = {size!r}: must be (width, height), each 16..4096 pixels")
    return fmt, tuple(check_int(f"size[{i}]", v, 16, 4096) for i, v in enumerate(size))


def _reuse(v: Variant, folder: Path, fmt: str) -> None:
    """Mark ``v`` reused, with its record's metrics, where its record has its key and its files are there."""
    try:
        record = json.loads((folder / f"{v.id}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return
    if not isinstance(record, dict) or record.get("key") != v.key or not isinstance(record.get("result"), dict):
        return
    if record["result"].get("finite") and not all((folder / f"{v.id}{s}").is_file() for s in (fmt, ".png")):
        return
    v.status, v.result, v.frames_done = "reused", record["result"], v.frames


def _run_variants(farm: Session, variants: list[Variant], todo: list[Variant], folder: Path,
                  writing: tuple[str, tuple[int, int], str], progress: Callable | None) -> None:
    """Run the variants of ``todo`` as Ray tasks; each one's record is written once its files are in place.
    ``writing`` is ``(format, preview size, step variant)``."""
    fmt, size, variant = writing

    def args(v: Variant, device: str) -> tuple:
        return v.id, fmt, v.scene, v.frames, size, device, variant

    def finished(v: Variant, result: dict) -> None:
        v.result = result
        with atomic_path(folder / f"{v.id}.json") as tmp:
            tmp.write_text(json.dumps({"key": v.key, "result": result}, indent=2) + "\n", encoding="utf-8")

    job = Job(_variant_task, args, lambda v: f"silkflame variant {v.id}", variants, folder, finished, progress)
    run_tasks(farm, job, todo)


def _publish(out: Path, folder: Path, variants: list[Variant], fmt: str, size: tuple[int, int],
             sweep: dict[str, Any]) -> list[dict[str, Any]]:
    """Remove what an earlier, different sweep left in ``folder``, then write the index (``sweep``'s
    description, then the records), the contact sheet and the page; returns the records."""
    records = [_record(v, fmt) for v in variants]
    current = {f"{v.id}{suffix}" for v in variants for suffix in (fmt, ".png", f"{fmt}.assets", ".json")}
    for entry in folder.iterdir():
        if entry.name[:1] == "v" and entry.name[1:5].isdigit() and entry.name not in current:
            remove_path(entry)
    index = {**sweep, "format": fmt, "variants": records}
    with atomic_path(out / "index.json") as tmp:
        tmp.write_text(json.dumps(index, indent=2) + "\n", encoding="utf-8")
    write_contact_sheet(out / "contact_sheet.png", variants, folder, size)
    _write_html(out / "index.html", sweep["scene"], records)
    return records


def _record(v: Variant, fmt: str) -> dict[str, Any]:
    metrics = dict(v.result)
    error, seconds = metrics.pop("error"), metrics.pop("seconds")
    files = {"output": f"variants/{v.id}{fmt}", "preview": f"variants/{v.id}.png"} if metrics["finite"] else {}
    return {"id": v.id, "parameters": v.parameters, "files": files, "metrics": metrics, "error": error,
            "seconds": seconds}


# ------------------------------------------------------------------------------------ the task


class _Metrics:
    """A variant's metrics (see the module docstring), gathered frame by frame as a sink of
    :func:`~silkflame_warp.pipeline.export.simulate`: from each frame's positions, and from the
    velocities of every frame but the first (the mean speed is over the simulated frames)."""

    velocities = True  # simulate() hands this sink each frame's velocities

    def __init__(self, topology):
        rest_y = topology.rest_points[:, 1]
        self.top = np.flatnonzero(np.isclose(rest_y, rest_y.max()))
        self.heights: list[float] = []
        self.sways: list[np.ndarray] = []
        self.speed_sum, self.speed_frames = 0.0, 0

    def __call__(self, index: int, frame: dict) -> None:
        tip = frame["positions"][:, self.top, :].astype(np.float64).mean(axis=1)  # (n_flames, 3), local frame
        self.heights.append(float(tip[:, 1].mean()))
        self.sways.append(np.hypot(tip[:, 0], tip[:, 2]))
        if index:
            self.speed_sum += float(np.linalg.norm(frame["velocities"].astype(np.float64), axis=2).mean())
            self.speed_frames += 1

    def summary(self, finite: bool) -> dict[str, Any]:
        sway = np.max(self.sways, axis=0).mean() if self.sways else float("nan")
        return {
            "finite": finite,
            "tip_height_min": min(self.heights) if self.heights else None,
            "tip_height_max": max(self.heights) if self.heights else None,
            "sway_amplitude": float(sway) if self.sways else None,
            "mean_speed": self.speed_sum / self.speed_frames if self.speed_frames else None,
            "frames": len(self.heights) - 1,
        }


def _variant_task(folder: Path, vid: str, fmt: str, scene: Scene, frames: int, size: tuple[int, int], device: str,
                  variant: str, progress) -> tuple[dict[str, Any], list[str]]:
    """Run one variant into ``folder``: the body of a sweep's task (:func:`~.tasks.farm_task`). Returns its
    metrics and the names of the files it wrote."""
    output, preview = f"{vid}{fmt}", f"{vid}.png"
    result = run_variant(scene, frames, str(folder / output), str(folder / preview), size, device, variant, progress)
    return result, [output, preview] if result["finite"] else []


def run_variant(scene: Scene, frames: int, output: str, preview: str, size: tuple[int, int], device: str,
                variant: str, progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Simulate one variant and write its output and preview: what a sweep's task runs.

    Args:
        scene: The variant's scene.
        frames: Frames to simulate.
        output: Output file (.usdc, .usda, .usd or .npz).
        preview: PNG of the last frame.
        size: Preview ``(width, height)``.
        device, variant: Where and how to simulate (:class:`~silkflame_warp.Simulator`).
        progress: Called as ``progress(done, frames)`` now and then, or None.

    Returns:
        The metrics (see the module docstring), with ``error`` (None, or where it diverged) and
        ``seconds`` (the task's wall time).
    """
    import warp as wp

    from ...io.images import write_images
    from ...sim.simulator import Simulator
    from ..export import simulate
    from ..sim_render import SimulatorRenderer

    wp.config.log_level = wp.LOG_WARNING
    start = time.perf_counter()
    sim = Simulator(scene, device=device, variant=variant)
    metrics = _Metrics(sim.model.topology)
    try:
        simulate(sim, frames, out=output, progress=progress, sinks=[metrics])
    except SimulationError as e:
        return {**metrics.summary(False), "error": str(e), "seconds": time.perf_counter() - start}
    write_images(preview, [SimulatorRenderer(sim, *size).render()])
    return {**metrics.summary(True), "error": None, "seconds": time.perf_counter() - start}


# --------------------------------------------------------------------------- sheet and page


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: the fixed bitmap font
        return ImageFont.load_default()


def write_contact_sheet(path: Path, variants: list[Variant], folder: Path, size: tuple[int, int]) -> Path:
    """Every variant's preview in a grid, each labelled with its id and values; written atomically."""
    import imageio.v3 as iio
    from PIL import Image, ImageDraw

    from ...io.images import write_images

    width, height = size
    font = _font(max(10, min(16, width // 22)))
    line = font.getbbox("Ag")[3] + 4
    labels = [[v.id, *[f"{k} = {_short(p)}" for k, p in v.parameters.items()]] for v in variants]
    band = line * max(len(lab) for lab in labels) + 6
    columns = max(1, min(len(variants), math.ceil(math.sqrt(len(variants) * (height + band) / width))))
    rows = math.ceil(len(variants) / columns)
    gap = 6
    sheet = Image.new("RGB", (columns * (width + gap) + gap, rows * (height + band + gap) + gap), (24, 24, 28))
    draw = ImageDraw.Draw(sheet)
    for k, (v, label) in enumerate(zip(variants, labels)):
        x = gap + (k % columns) * (width + gap)
        y = gap + (k // columns) * (height + band + gap)
        if v.result and v.result["finite"]:
            image = iio.imread(folder / f"{v.id}.png")[..., :3]
            sheet.paste(Image.fromarray(image), (x, y))
        else:
            draw.rectangle([x, y, x + width - 1, y + height - 1], fill=(70, 30, 30))
            draw.text((x + 8, y + height // 2 - line // 2), "diverged: not finite", font=font, fill=(255, 190, 190))
        for i, text in enumerate(label):
            draw.text((x + 3, y + height + 3 + i * line), text, font=font,
                      fill=(255, 255, 255) if i == 0 else (200, 200, 210))
    return write_images(path, [np.asarray(sheet)])


def _write_html(path: Path, base_scene: Any, records: list[dict]) -> None:
    """The HTML page: the contact sheet, then each variant's preview beside its values and metrics."""
    def rows(table: dict) -> str:
        return "".join(f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(_short(v))}</td></tr>"
                       for k, v in table.items())

    cards = []
    for r in records:
        files = r["files"]
        image = (f'<a href="{html.escape(files["preview"])}"><img src="{html.escape(files["preview"])}" '
                 f'alt="{r["id"]}"></a>') if files else '<div class="bad">diverged: not finite</div>'
        output = f' &middot; <a href="{html.escape(files["output"])}">output</a>' if files else ""
        error = f'<p class="bad">{html.escape(r["error"])}</p>' if r["error"] else ""
        cards.append(f'<div class="card" id="{r["id"]}">{image}<div><h2>{r["id"]}{output}</h2>'
                     f'<table>{rows(r["parameters"])}</table><table class="m">{rows(r["metrics"])}</table>'
                     f'{error}</div></div>')
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>silkflame sweep: {html.escape(str(base_scene))}</title>
<style>
body {{ background: #18181c; color: #ddd; font: 14px system-ui, sans-serif; margin: 1.5em; }}
a {{ color: #fc8; }} h1 {{ font-size: 1.3em; }} h2 {{ font-size: 1em; margin: 0 0 .4em; }}
.sheet {{ max-width: 100%; }} .cards {{ display: flex; flex-wrap: wrap; gap: 1em; }}
.card {{ display: flex; gap: .8em; background: #24242a; padding: .6em; border-radius: 6px; }}
.card img {{ display: block; max-width: 320px; }} table {{ border-collapse: collapse; margin-bottom: .4em; }}
th {{ text-align: left; font-weight: normal; color: #aaa; padding-right: .8em; }} .m td {{ color: #9cf; }}
.bad {{ color: #f99; }}
</style></head><body>
<h1>Sweep of {html.escape(str(base_scene))}: {len(records)} variants</h1>
<p><a href="index.json">index.json</a></p>
<img class="sheet" src="contact_sheet.png" alt="contact sheet">
<div class="cards">
{chr(10).join(cards)}
</div></body></html>
"""
    with atomic_path(path) as tmp:
        tmp.write_text(page, encoding="utf-8")
