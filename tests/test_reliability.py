"""Reliability: one commit point per export, full disks, killed and racing exports, hostile inputs."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import zipfile
from pathlib import Path

import numpy as np
import pytest

from silkflame_warp import Cloth, FlameParams, OutputError, ParamError, Scene, Simulator
from silkflame_warp.app import cli
from silkflame_warp.core.stability import check_stability, max_stable_dt
from silkflame_warp.core.topology import Topology
from silkflame_warp.io import publish as _io
from silkflame_warp.pipeline.export import simulate

ROOT = Path(__file__).resolve().parent.parent
SUBPROCESS_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
"""The environment of the subprocesses: this checkout first on the import path."""
FORMATS = [(".usdc", 4), (".usda", None), (".usd", 3), (".usdz", None), (".npz", None)]  # suffix, clip_frames


def export(path, frames, clip_frames=None, flames=2, **kwargs):
    """Simulate ``frames`` frames of a small scene into ``path`` (``kwargs``: simulate's, e.g. ``jobs``);
    returns the last local positions."""
    sim = Simulator(Scene.grid(flames), device="cpu")
    simulate(sim, frames, out=path, clip_frames=clip_frames, **kwargs)
    return sim.positions(local=True)


def check_complete(path: Path, frames: int, last: np.ndarray) -> None:
    """``path`` is a whole export of ``frames`` frames ending at ``last``, every asset it names present."""
    if path.suffix == ".npz":
        with np.load(path) as data:
            world = data["positions"]
            assert world.shape[0] == frames + 1
            np.testing.assert_allclose(world[-1] - data["offsets"][:, None, :], last, atol=1e-5)
        return
    from pxr import Usd, UsdGeom, UsdUtils

    _, _, unresolved = UsdUtils.ComputeAllDependencies(str(path))
    assert unresolved == []
    stage = Usd.Stage.Open(str(path))
    assert stage.GetEndTimeCode() == frames
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == len(last)
    for mesh, expected in zip(meshes, last):
        np.testing.assert_allclose(np.array(mesh.GetPointsAttr().Get(frames)), expected, atol=1e-5)


def asset_folders(path: Path) -> list[Path]:
    """The export folders beside ``path``, alone in its directory: the folders in its assets folder."""
    tops = [d for d in path.parent.iterdir() if d.is_dir() and not d.name.startswith(".")]
    return sorted(d for top in tops for d in top.iterdir() if d.is_dir())


def leftovers(directory: Path) -> list[str]:
    """Hidden staging entries."""
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


# ------------------------------------------------------------------------- the commit point


class Fault(Exception):
    pass


@contextlib.contextmanager
def fault_at(k: int, mode: str):
    """Make the k-th (0-based) rename of the export fail before it happens ("raise") or be followed
    by SIGINT ("signal"), by patching os.replace and os.rename."""
    calls = [0]
    real = {"replace": os.replace, "rename": os.rename}

    def patched(name):
        def rename(src, dst, *args, **kwargs):
            n, calls[0] = calls[0], calls[0] + 1
            if n == k and mode == "raise":
                raise Fault(f"fault at rename {k}")
            real[name](src, dst, *args, **kwargs)
            if n == k and mode == "signal":
                os.kill(os.getpid(), signal.SIGINT)
        return rename

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(os, "replace", patched("replace"))
        mp.setattr(os, "rename", patched("rename"))
        yield calls


@pytest.mark.parametrize("suffix,clip_frames", FORMATS)
def test_a_fault_at_any_rename_leaves_the_old_export_or_the_new_one(tmp_path, suffix, clip_frames):
    path = tmp_path / f"shot{suffix}"
    old_last = export(path, 6, clip_frames)
    renames = 1 if suffix in (".usdz", ".npz") else 2  # the asset folder moved in, then the main file
    for mode in ("raise", "signal"):
        for k in range(renames):
            before = path.read_bytes()
            n_published = len(_io.published())
            with pytest.raises(Fault if mode == "raise" else KeyboardInterrupt), fault_at(k, mode):
                export(path, 9, clip_frames)
            if path.read_bytes() == before:
                assert mode == "raise" or k < renames - 1  # a main file renamed into place stays there
                assert len(_io.published()) == n_published
                check_complete(path, 6, old_last)
            else:
                assert mode == "signal" and k == renames - 1
                assert _io.published()[n_published:] == [path]  # the caller learns that it was written
                check_complete(path, 9, _last(Scene.grid(2), 9))
                old_last = export(path, 6, clip_frames)  # back to the old export for the next case
    old_last = export(path, 6, clip_frames)  # an export after all those faults sweeps their leftovers
    check_complete(path, 6, old_last)
    assert leftovers(tmp_path) == []
    assert len(asset_folders(path)) == (0 if suffix in (".usdz", ".npz") else 1)


def test_a_signal_after_the_final_rename_does_not_say_nothing_was_written(tmp_path, capsys):
    path = tmp_path / "shot.usdc"
    with fault_at(1, "signal"):  # after the main file's rename
        assert cli.main(["run", "torch", "--frames", "3", "--out", str(path)]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"silkflame: interrupted; wrote {path}"]
    check_complete(path, 3, _last("torch", 3))


def _last(scene: str | Scene, frames: int) -> np.ndarray:
    """Local positions after ``frames`` frames of ``scene`` (a Scene, or a name or file to load)."""
    sim = Simulator(scene if isinstance(scene, Scene) else Scene.load(scene), device="cpu")
    sim.step(frames)
    return sim.positions(local=True)


def test_leftovers_of_killed_exports_are_swept_and_live_ones_kept(tmp_path):
    """Exports SIGKILLed part-way leave staging entries; the next export to that destination removes
    them, but not those of an export still running beside it."""
    from silkflame_warp.pipeline.export import open_writer, write_frame

    for suffix in (".usdc", ".npz"):
        directory = tmp_path / suffix[1:]
        path = directory / f"shot{suffix}"
        script = textwrap.dedent(f"""
            import os, signal
            from silkflame_warp import Scene, Simulator
            from silkflame_warp.pipeline.export import simulate
            def kill(done, total):
                if done == 5:
                    os.kill(os.getpid(), signal.SIGKILL)
            simulate(Simulator(Scene.grid(2), device="cpu"), 10, out={str(path)!r}, clip_frames=2, progress=kill)
        """)
        run = subprocess.run([sys.executable, "-c", script], env=SUBPROCESS_ENV,
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == -signal.SIGKILL, run.stderr
        killed = leftovers(directory)
        assert len(killed) == 1 and not path.exists()
        live = Simulator(Scene.grid(1), device="cpu")
        with open_writer(path, live, 2) as writer:  # an export to the same destination, left open
            write_frame(writer, live)
            staged = leftovers(directory)
            assert len(staged) == 1 and staged != killed  # the killed one's entry is gone, this one's made
            last = export(path, 4)  # a second export: keeps the live one's entry
            assert leftovers(directory) == staged
            check_complete(path, 4, last)
            live.step(1)
            write_frame(writer, live)
        check_complete(path, 1, live.positions(local=True))  # the live one finishes, last, and wins
        assert leftovers(directory) == []
        assert len(asset_folders(path)) == (1 if suffix == ".usdc" else 0)


def test_concurrent_exports_to_one_destination(tmp_path):
    scene = tmp_path / "four.toml"
    scene.write_text('frames = 40\n[layout]\nflames = 4\n')
    path = tmp_path / "shot.usdc"
    command = [sys.executable, "-m", "silkflame_warp", "run", str(scene), "--out", str(path), "--clip-frames", "7"]
    env = SUBPROCESS_ENV
    runs = [subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            for _ in range(2)]
    for run in runs:
        out, err = run.communicate(timeout=300)
        assert run.returncode == 0 and "Traceback" not in err, err
    check_complete(path, 40, _last(str(scene), 40))
    assert leftovers(tmp_path) == []
    assert 1 <= len(asset_folders(path)) <= 2  # the loser's folder goes at once, or with the next export
    check_complete(path, 3, export(path, 3, flames=4))
    assert len(asset_folders(path)) == 1


def test_long_file_names(tmp_path):
    for suffix, clip_frames in FORMATS:
        path = tmp_path / suffix[1:] / ("f" * (250 - len(suffix)) + suffix)
        assert len(path.name) == 250
        last = export(path, 5, clip_frames)
        check_complete(path, 5, last)
        last = export(path, 3, clip_frames)  # again: the old export's folder is found and removed
        check_complete(path, 3, last)
        assert len(asset_folders(path)) == (0 if suffix in (".usdz", ".npz") else 1)
        assert leftovers(path.parent) == []


# ------------------------------------------------------------------------------ full disks


@pytest.fixture
def small_disk(tmp_path):
    """A 3 MiB tmpfs where one can be mounted (root on Linux), else None."""
    mount = tmp_path / "disk"
    mount.mkdir()
    ok = os.geteuid() == 0 and subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)],
                                              capture_output=True).returncode == 0 if hasattr(os, "geteuid") else False
    yield mount if ok else None
    if ok:
        subprocess.run(["umount", "-l", str(mount)], check=True)  # -l: USD may still map a file


def fill(directory: Path, leave: int) -> None:
    """Fill the file system of ``directory`` so that ``leave`` bytes are free."""
    import shutil

    free = shutil.disk_usage(directory).free
    with open(directory / "filler", "wb") as f:
        f.write(b"\0" * max(0, free - leave))


# what fails, how much room to leave on the disk, the export (suffix, clip_frames, frames, flames)
DISK_CASES = [
    ("copying the textures", 8 * 1024, (".usdc", None, 2, 2)),
    ("saving the stage", 160 * 1024, (".usda", None, 100, 4)),
    ("saving a value clip", 160 * 1024, (".usdc", 50, 300, 4)),
    ("packaging", 160 * 1024, (".usdz", None, 100, 4)),
    ("writing the archive", 16 * 1024, (".npz", None, 300, 9)),
]


@pytest.mark.parametrize("what,leave,case", DISK_CASES, ids=[c[0] for c in DISK_CASES])
def test_a_full_disk_gives_one_line_and_keeps_the_previous_file(small_disk, tmp_path, capsys, monkeypatch,
                                                                 what, leave, case):
    suffix, clip_frames, frames, flames = case
    disk = small_disk or tmp_path
    path = disk / f"shot{suffix}"
    last = export(path, 2, clip_frames)
    before = path.read_bytes()
    if small_disk is not None:
        fill(disk, leave)
    else:  # no tmpfs here: the same failure from a patched write
        import errno
        import shutil

        from pxr import Sdf, Usd, UsdUtils

        def full(*args, **kwargs):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        target = {"copying the textures": (shutil, "copyfile"), "saving the stage": (Usd.Stage, "Save"),
                  "saving a value clip": (Sdf.Layer, "Save"), "packaging": (UsdUtils, "CreateNewUsdzPackage"),
                  "writing the archive": (zipfile.ZipFile, "writestr")}[what]
        monkeypatch.setattr(*target, full)
    with pytest.raises(OutputError, match="No space left on device") as info:
        simulate(Simulator(Scene.grid(flames), device="cpu"), frames, out=path, clip_frames=clip_frames)
    assert str(info.value).startswith(f"cannot write {path}: ") and "\n" not in str(info.value)
    assert path.read_bytes() == before
    check_complete(path, 2, last)
    assert [p.name for p in disk.iterdir() if p.name.startswith(".")] == []

    scene = tmp_path / "scene.toml"
    scene.write_text(f"frames = {frames}\n[layout]\nflames = {flames}\n")
    argv = ["run", str(scene), "--out", str(path)] + (["--clip-frames", str(clip_frames)] if clip_frames else [])
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"silkflame: error: cannot write {path}: ") and "No space" in err[0]
    assert path.read_bytes() == before
    assert [p.name for p in disk.iterdir() if p.name.startswith(".")] == []


# ----------------------------------------------------------------- a parallel writer's jobs


def shared_memory_blocks() -> set[str]:
    """The shared-memory blocks that exist (Python's are named psm_*)."""
    return {p.name for p in Path("/dev/shm").glob("psm_*")} if Path("/dev/shm").is_dir() else set()


def no_jobs_left(pids) -> None:
    """Every process of ``pids`` has ended (within a few seconds)."""
    import time

    deadline = time.monotonic() + 20
    while (alive := [pid for pid in pids if _alive(pid)]) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive, alive


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.parametrize("k,mode", [(0, "raise"), (1, "signal")])
def test_a_parallel_export_has_the_one_commit_point(tmp_path, k, mode):
    """A fault before the asset folder's move keeps the old file; a signal after the main file's rename
    keeps the new one; either way every job has ended and nothing is left but the file."""
    import multiprocessing

    path = tmp_path / "shot.usdc"
    old_last = export(path, 6)
    blocks = shared_memory_blocks()
    with pytest.raises(Fault if mode == "raise" else KeyboardInterrupt), fault_at(k, mode):
        export(path, 9, jobs=2)
    if mode == "raise":
        check_complete(path, 6, old_last)
    else:
        check_complete(path, 9, _last(Scene.grid(2), 9))
    assert multiprocessing.active_children() == [] and shared_memory_blocks() == blocks
    check_complete(path, 3, export(path, 3))  # and the next export sweeps what the interrupted one left
    assert leftovers(tmp_path) == [] and len(asset_folders(path)) == 1


def test_an_interrupted_or_failed_job_leaves_nothing(tmp_path):
    """Ctrl-C in the main process, and a job killed mid-run: the previous file stays, the jobs end, the
    shared memory goes, and the failure is said in one line."""
    import multiprocessing

    path = tmp_path / "shot.usdc"
    path.write_bytes(b"previous")
    blocks = shared_memory_blocks()

    def interrupt(done, total):
        if done == 5:
            raise KeyboardInterrupt

    def kill_a_job(done, total):
        if done == 5:
            os.kill(multiprocessing.active_children()[0].pid, signal.SIGKILL)

    with pytest.raises(KeyboardInterrupt):
        export(path, 30, flames=4, jobs=2, progress=interrupt)
    with pytest.raises(OutputError, match=r"^cannot write .*shot.usdc: its writing job \d ended \(exit code -9\)$"):
        export(path, 60, flames=4, jobs=2, progress=kill_a_job)
    assert path.read_bytes() == b"previous" and leftovers(tmp_path) == [] and not asset_folders(path)
    assert multiprocessing.active_children() == [] and shared_memory_blocks() == blocks


def test_a_killed_parallel_export_takes_its_jobs_with_it(tmp_path):
    """SIGKILLed, the main process's jobs end too, and the next export sweeps the staging folder left."""
    path = tmp_path / "shot.usdc"
    script = textwrap.dedent(f"""
        import multiprocessing, os, signal
        import numpy as np
        from silkflame_warp import Cloth, Look, Topology
        from silkflame_warp.io.usd_jobs import ParallelUsdWriter
        if __name__ == "__main__":  # frames of the rest pose: no simulator, so no Warp to start
            topology = Topology.build(Cloth())
            writer = ParallelUsdWriter({str(path)!r}, topology, np.zeros((4, 3)), Look(textures=np.zeros(4, int)),
                                       jobs=2, frame_dt=0.01)
            for frame in range(5):
                writer.write(np.broadcast_to(topology.rest_points, (4, topology.n_points, 3)))
            print("jobs:", *(p.pid for p in multiprocessing.active_children()), flush=True)
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    (tmp_path / "killed.py").write_text(script)
    run = subprocess.run([sys.executable, str(tmp_path / "killed.py")], env=SUBPROCESS_ENV,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == -signal.SIGKILL, run.stderr
    (line,) = [line for line in run.stdout.splitlines() if line.startswith("jobs:")]
    pids = [int(pid) for pid in line.split()[1:]]
    assert len(pids) == 2
    no_jobs_left(pids)
    assert len(leftovers(tmp_path)) == 1 and not path.exists()
    check_complete(path, 3, export(path, 3))
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_a_full_disk_in_a_job_gives_one_line_and_keeps_the_previous_file(small_disk, tmp_path):
    if small_disk is None:
        pytest.skip("no tmpfs can be mounted here, and a job's writes cannot be patched from this process")
    path = small_disk / "shot.usdc"
    last = export(path, 2)
    before = path.read_bytes()
    fill(small_disk, 160 * 1024)
    with pytest.raises(OutputError, match="No space left on device") as info:
        export(path, 300, 50, flames=4, jobs=2)
    assert str(info.value).startswith(f"cannot write {path}: saving a value clip failed")
    assert "\n" not in str(info.value)
    assert path.read_bytes() == before
    check_complete(path, 2, last)
    assert [p.name for p in small_disk.iterdir() if p.name.startswith(".")] == []


def test_a_directory_is_refused_as_npz_destination_before_simulating(tmp_path, capsys):
    target = tmp_path / "out.npz"
    target.mkdir()
    assert cli.main(["run", "torch", "--out", str(target)]) == 2
    err = capsys.readouterr()
    assert err.err.strip().splitlines() == [f"silkflame: error: --out {target} is a directory: must be a file name"]
    assert "simulated" not in err.out and "torch:" not in err.out
    with pytest.raises(ParamError, match="is a directory"):
        simulate(Simulator(Scene.grid(1), device="cpu"), 2, out=target)


# ------------------------------------------------------------------------------- signals


def _cli_with_signal_at(module: str, sig: int) -> subprocess.CompletedProcess:
    """Run ``silkflame run torch`` in a subprocess that sends itself ``sig`` while importing ``module``."""
    script = textwrap.dedent(f"""
        import importlib.abc, os, sys
        class Kill(importlib.abc.MetaPathFinder):
            def find_spec(self, name, *args):
                if name == {module!r}:
                    os.kill(os.getpid(), {int(sig)})
        sys.meta_path.insert(0, Kill())
        from silkflame_warp.app.cli import main
        sys.exit(main(["run", "torch", "--frames", "5"]))
    """)
    return subprocess.run([sys.executable, "-c", script], env=SUBPROCESS_ENV,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("sig,code,word", [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")])
@pytest.mark.parametrize("module", ["argparse", "numpy", "warp"])  # in that order, inside main()
def test_a_signal_during_start_up_gives_one_line(module, sig, code, word):
    run = _cli_with_signal_at(module, sig)
    assert run.returncode == code, run.stderr
    assert run.stderr.strip().splitlines() == [f"silkflame: {word}; nothing was written"]


def test_sigterm_during_an_export_is_handled_like_sigint(tmp_path):
    path = tmp_path / "shot.usdc"
    path.write_bytes(b"previous")
    script = textwrap.dedent(f"""
        import os, signal, sys
        import silkflame_warp.pipeline.export as export
        real = export.read_frame
        def read_frame(sim, velocities=False):
            if sim.frame == 5:
                os.kill(os.getpid(), signal.SIGTERM)
            return real(sim, velocities)
        export.read_frame = read_frame
        from silkflame_warp.app.cli import main
        sys.exit(main(["run", "torch", "--frames", "50", "--out", {str(path)!r}]))
    """)
    run = subprocess.run([sys.executable, "-c", script], env=SUBPROCESS_ENV,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 143, run.stderr
    assert run.stderr.strip().splitlines()[-1] == "silkflame: terminated; nothing was written"
    assert "Traceback" not in run.stderr
    assert path.read_bytes() == b"previous" and sorted(p.name for p in tmp_path.iterdir()) == [path.name]


# -------------------------------------------------------------------------------- step counts


@pytest.mark.parametrize("variant", ["fused", "tiled"])
@pytest.mark.parametrize("substeps", [1, 3])
def test_step_counts_beyond_32_bits_are_run_in_full(variant, substeps, monkeypatch):
    """Each launch gets at most 2**31 - 1 steps, and together exactly the steps asked for."""
    from silkflame_warp.sim.simulator import MAX_STEPS_PER_CALL

    sim = Simulator(Scene.grid(2, substeps=substeps), device="cpu", variant=variant)
    calls = []
    monkeypatch.setattr(sim._stepper, "step", calls.append)  # record, don't run 2**32 steps
    for frames in (2**31 + 7, 2**32 + 5, 2**31 - 1):
        calls.clear()
        start = sim.frame
        sim.step(frames)
        assert sum(calls) == frames * substeps and max(calls) <= MAX_STEPS_PER_CALL and min(calls) > 0
        assert sim.frame == start + frames


@pytest.mark.parametrize("variant", ["fused", "tiled"])
def test_chunked_steps_equal_one_launch(variant, monkeypatch):
    import silkflame_warp.sim.simulator as simulator

    whole = Simulator(Scene.grid(3, substeps=2), device="cpu", variant=variant)
    whole.step(25)
    monkeypatch.setattr(simulator, "MAX_STEPS_PER_CALL", 7)
    chunked = Simulator(Scene.grid(3, substeps=2), device="cpu", variant=variant)
    chunked.step(25)
    assert chunked.frame == whole.frame == 25 and chunked.variant == variant
    np.testing.assert_allclose(chunked.positions(), whole.positions(), rtol=0, atol=1e-6)


@pytest.mark.parametrize("variant", ["reference", "fused", "tiled"])
def test_every_variant_runs_past_step_2_to_the_32(variant):
    """With the step clock past 2**32, every variant follows the wind schedule of that time."""
    start = 2**32 + 5
    sim = Simulator(Scene.grid(2, FlameParams(phase=[0.0, 3.0])), device="cpu", variant=variant)
    sim.state.clock.assign(np.array([start], dtype=np.int64))
    sim.frame = start
    sim.step(120)
    # the same schedule from step 0: shift the phase by the time the clock stands at
    shift = (start * 0.01) % 6.0
    fresh = Simulator(Scene.grid(2, FlameParams(phase=[shift, 3.0 + shift])), device="cpu", variant="reference")
    fresh.step(120)
    np.testing.assert_allclose(sim.positions(local=True), fresh.positions(local=True), atol=2e-3)


# --------------------------------------------------------------------------------- API inputs


@pytest.mark.parametrize("changes", [
    dict(stiffness="100"), dict(wind=["1", "2", "3"]), dict(stiffness=True), dict(wind=[True, False, True]),
    dict(mass=[True, False]), dict(damping=None), dict(phase=b"1"), dict(buoyancy=1e39), dict(mass=1e-300),
    dict(damping=1e30), dict(damping=1e39), dict(mass=1e-30),
])
def test_bad_flame_params_are_refused_naming_the_field(changes):
    (name,) = changes
    with pytest.raises(ParamError, match=name):
        Scene.grid(2, FlameParams(**changes))
    sim = Simulator(Scene.grid(2), device="cpu")
    before = sim.params
    with pytest.raises(ParamError, match=name if name != "damping" or changes[name] is None else "damping"):
        sim.set_params(**changes)
    for field in FlameParams.field_names():
        np.testing.assert_array_equal(getattr(sim.params, field), getattr(before, field))


def test_the_stability_limit_does_not_overflow():
    topo = Topology.build(Cloth())
    base = {k: np.array([v if np.isscalar(v) else 0.0]) for k, v in vars(FlameParams()).items() if k != "wind"}
    for change in ({"mass": 1e-300}, {"damping": 1e300}, {"mass": 1e-300, "damping": 1e300}):
        params = {**base, **{k: np.array([v]) for k, v in change.items()}}
        limit = max_stable_dt(topo, params)
        assert np.isfinite(limit).all() and (limit < 1e-100).all(), (change, limit)
        with pytest.raises(ParamError, match="no practical number of substeps"):
            check_stability(topo, params, 0.01, 1)
    # a vanishing stiffness leaves the damping's own limit, 2 / g with g = 2 * 4 dampers * c / m
    limit = max_stable_dt(topo, {**base, "stiffness": np.array([1e-300])})
    np.testing.assert_allclose(limit, 2.0 / (2 * 4 * 0.1 / 10.0), rtol=1e-9)
    # ordinary values: the root of dt^2 w^2 + 2 dt g = 4
    limit = max_stable_dt(topo, base)[0]
    w2, g = 2 * 4 * 100.0 / 10.0, 2 * 4 * 0.1 / 10.0
    assert limit**2 * w2 + 2 * limit * g == pytest.approx(4.0, rel=1e-12)
    sim = Simulator(Scene.grid(1, FlameParams(stiffness=1e-300)), device="cpu")  # accepted, and it runs
    sim.step(50)
    assert np.isfinite(sim.positions()).all()


@pytest.mark.parametrize("make,field", [
    (lambda: Scene(offsets="abc"), "offsets"),
    (lambda: Scene(offsets=[[1e39, 0, 0]]), "offsets"),
    (lambda: Scene(offsets=[[0, 0, 0], [0, np.inf, 0]]), "offsets"),
    (lambda: Scene(offsets=[["1", "2", "3"]]), "offsets"),
    (lambda: Scene(offsets=[[True, False, True]]), "offsets"),
    (lambda: Scene.grid(4, separation=True), "separation"),
    (lambda: Scene.grid(4, separation="12"), "separation"),
    (lambda: Scene.grid(4, separation=1e38), "separation"),
    (lambda: Scene.grid(2, frame_dt=True), "frame_dt"),
    (lambda: Scene.grid(2, frame_dt="0.01"), "frame_dt"),
    (lambda: Scene.grid(2, substeps=np.bool_(True)), "substeps"),
    (lambda: Scene.grid(2, light_intensity=True), "light_intensity"),
    (lambda: Scene.grid(10**9), "layout.flames"),
    (lambda: Cloth(10**5, 10**5), "cloth.width"),
    (lambda: Cloth(2, 10**9), "cloth.width"),
])
def test_bad_scenes_are_refused_naming_the_field(make, field):
    with pytest.raises(ParamError, match=field.replace(".", r"\.")) as info:
        make()
    assert "\n" not in str(info.value)


def test_numpy_scalars_are_accepted():
    scene = Scene.grid(np.int64(4), FlameParams(stiffness=np.float32(120.0), wind=np.array([1, 0, -5], np.int32)),
                       separation=np.float32(12.0), frame_dt=np.float32(0.01), substeps=np.int64(2),
                       frames=np.int32(10), seed=np.uint8(3), light_intensity=np.float32(5.0))
    assert scene.substeps == 2 and type(scene.substeps) is int and scene.frame_dt == pytest.approx(0.01)
    sim = Simulator(scene, device="cpu")
    sim.step(np.int64(3))
    assert sim.frame == 3 and np.isfinite(sim.positions()).all()


def test_a_scene_too_large_for_memory_is_refused_before_allocating(monkeypatch):
    import silkflame_warp.core.memory as memory

    big = Scene.grid(10**6, cloth=Cloth(256, 256))  # 6.6e10 points of 72 B (fused: x, v, f; host copies)
    with pytest.raises(ParamError, match=r"needs about 4\.3 TiB of host memory, but only [\d.,]+ \w+ is free"):
        Simulator(big, device="cpu")
    monkeypatch.setattr(memory, "available_bytes", lambda device=None: 10**6)  # a device with 1 MB free
    scene = Scene.grid(1000)  # 10**5 points: 7.3 MB
    with pytest.raises(ParamError, match=r"1,000 flames of 100 points needs about 7\.0 MiB of host memory, "
                                         r"but only 976\.6 KiB is free"):
        Simulator(scene, device="cpu")
    monkeypatch.setattr(memory, "available_bytes", lambda device=None: 10**8)
    Simulator(scene, device="cpu").step(1)


def test_the_cuda_memory_checks_refuse_one_byte_short(monkeypatch):
    """On CUDA the device needs the simulator's arrays only (a read-back is written straight into host memory),
    the host its read-back buffers too, the positions' lent ones included (three of 0.5 MB, two of 120 MB, none
    of 1.2 GB: memory.LEND_BYTES together): exactly enough free is taken, one byte less refused."""
    import types

    import silkflame_warp.core.memory as memory

    gpu = types.SimpleNamespace(is_cuda=True, alias="cuda:0")
    for flames, lent in ((400, 3), (10**5, 2), (10**6, 0)):
        read = flames * 100 * 12
        assert memory.lendable(read) == lent
        on_device, on_host = memory.simulator_bytes(flames, 100, forces=False, heat=False)
        free = {"device": on_device, "host": on_host + lent * read}
        monkeypatch.setattr(memory, "available_bytes", lambda device=None: free["device" if device else "host"])
        memory.check_memory(flames, 100, gpu, forces=False, heat=False)  # exactly enough
        for where, message in (("device", "of cuda:0 device memory"), ("host", "of host memory")):
            free[where] -= 1
            with pytest.raises(ParamError, match=message):
                memory.check_memory(flames, 100, gpu, forces=False, heat=False)
            free[where] += 1


# ------------------------------------------------------------------------ long runs stop when asked

STOP_SECONDS = 1.0
"""How soon ``silkflame run`` exits after SIGINT or SIGTERM, whatever it was asked to run (docs/reliability.md)."""
YEARS_OF_FRAMES = "999999999999999"  # 31 years at a million frames a second


def _start_a_run_of_years(tmp_path: Path, flames: int) -> tuple[subprocess.Popen, str]:
    """``silkflame run`` of :data:`YEARS_OF_FRAMES` frames of ``flames`` flames, once it says how long
    that takes, which it does after stepping for a while; returns the process and that line."""
    scene = tmp_path / f"flames_{flames}.toml"
    scene.write_text(f"[layout]\nflames = {flames}\n")
    run = subprocess.Popen([sys.executable, "-m", "silkflame_warp", "run", str(scene), "--frames", YEARS_OF_FRAMES,
                            "--device", "cpu"], env={**SUBPROCESS_ENV, "PYTHONUNBUFFERED": "1"},
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    guard = threading.Timer(60, run.kill)  # a run that never says it: fail, don't hang
    guard.start()
    try:
        estimate = run.stderr.readline().rstrip("\n")
    finally:
        guard.cancel()
    return run, estimate


@pytest.mark.parametrize("flames,sig,code,word", [
    (1, signal.SIGINT, 130, "interrupted"), (144, signal.SIGTERM, 143, "terminated"),
    (10000, signal.SIGINT, 130, "interrupted"),
])
def test_a_run_of_years_says_so_and_stops_within_a_second_of_a_signal(tmp_path, flames, sig, code, word):
    """Stepping goes in calls of about a tenth of a second, between which Python handles the signal:
    the run exits within STOP_SECONDS with the documented status and line, at every size."""
    run, estimate = _start_a_run_of_years(tmp_path, flames)
    said = (rf"silkflame: flames_{flames}: 999,999,999,999,999 frames at the measured [\d,]+ frames/s take "
            r"about [\d.,]+ (days?|years?); Ctrl-C stops the run, --frames asks for fewer")
    assert re.fullmatch(said, estimate), estimate
    run.send_signal(sig)
    try:
        run.wait(timeout=STOP_SECONDS)
    except subprocess.TimeoutExpired:
        run.kill()
        pytest.fail(f"{flames} flames: still running {STOP_SECONDS} s after the signal")
    out, err = run.communicate()
    assert run.returncode == code, err
    assert err.splitlines() == [f"silkflame: {word}; nothing was written"]
    assert out.startswith(f"flames_{flames}: ") and "simulated" not in out


# --------------------------------------------------------------- flipbooks: one commit point

FLIPBOOK = dict(grid=(2, 1), cell=(16, 32), duration=0.2, motion_vectors=True, device="cpu")
"""A small flipbook with a motion-vector atlas: two frames of 16 x 32 pixels."""


def bake(out: Path, preview: Path | None = None, **options):
    """Bake :data:`FLIPBOOK` (with ``options`` changed) at ``out``; returns the Flipbook."""
    from silkflame_warp import bake_flipbook

    return bake_flipbook("torch", out, preview=preview, **{**FLIPBOOK, **options})


def check_flipbook(sidecar: Path, book) -> None:
    """The flipbook whose sidecar is at ``sidecar`` is ``book``: every file the sidecar names is there, whole."""
    import imageio.v3 as iio

    from silkflame_warp import read_flipbook

    back = read_flipbook(sidecar)
    assert back.info == book.info
    np.testing.assert_array_equal(back.colour, book.colour)
    np.testing.assert_array_equal(back.motion, book.motion)
    if book.info["preview"] is not None:
        assert len(iio.imread(sidecar.parent / book.info["preview"], index=None)) == 4 * book.info["frames"]


def names(folder: Path) -> list[str]:
    """Every entry of ``folder``, hidden ones too."""
    return sorted(p.name for p in folder.iterdir())


def files_of(book) -> list[str]:
    """The names of ``book``'s files in its sidecar's folder."""
    return sorted(p.name for p in book.paths.values() if p.parent == book.paths["sidecar"].parent)


def read_flipbook_info(sidecar: Path) -> dict:
    """The sidecar at ``sidecar``, as written."""
    import json

    return json.loads(sidecar.read_text())


def test_a_fault_at_any_rename_of_a_flipbook_leaves_the_old_one_or_the_new_one(tmp_path):
    out, preview, sidecar = tmp_path / "fire.png", tmp_path / "previews" / "fire.gif", tmp_path / "fire.json"
    old = bake(out, preview)
    with fault_at(-1, "raise") as calls:  # counts them
        bake(out, preview)
    renames = calls[0]
    assert renames == 4  # the motion-vector atlas, the colour atlas and the preview renamed in; then the sidecar
    old = bake(out, preview)
    for mode in ("raise", "signal"):
        for k in range(renames):
            n_published = len(_io.published())
            with pytest.raises(Fault if mode == "raise" else KeyboardInterrupt), fault_at(k, mode):
                bake(out, preview, premultiplied=True)  # another flipbook, over the old one
            now = read_flipbook_info(sidecar)
            if now["bake_id"] == old.info["bake_id"]:
                assert mode == "raise" or k < renames - 1  # a sidecar renamed into place stays there
                assert sidecar not in _io.published()[n_published:]
                check_flipbook(sidecar, old)
            else:
                assert mode == "signal" and k == renames - 1
                assert _io.published()[-1] == sidecar  # the caller learns that it was written
                from silkflame_warp import read_flipbook

                new = read_flipbook(sidecar)
                assert new.info["alpha"] == "premultiplied"
                check_flipbook(sidecar, new)
                old = bake(out, preview)  # back to the old kind for the next case
    final = bake(out, preview)  # a bake after all those faults sweeps what they left
    check_flipbook(sidecar, final)
    assert names(tmp_path) == sorted([*files_of(final), "previews"])
    assert names(tmp_path / "previews") == [final.paths["preview"].name]


def test_a_signal_in_a_flipbooks_commit_window_gives_one_line(tmp_path, capsys):
    """Through the command line: a signal before the sidecar's rename leaves the previous flipbook and
    says what was renamed into place; one after it says the sidecar was written."""
    out, sidecar = tmp_path / "fire.png", tmp_path / "fire.json"
    old = bake(out)
    argv = ["flipbook", "torch", "-o", str(out), "--grid", "2x1", "--cell", "16x32", "--duration", "0.2",
            "--motion-vectors", "--device", "cpu"]
    with fault_at(1, "signal"):  # after the colour atlas's rename: no file of this bake is published
        assert cli.main(argv) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["silkflame: interrupted; nothing was written"]
    check_flipbook(sidecar, old)
    assert names(tmp_path) == files_of(old)  # what the interrupted bake wrote is gone
    with fault_at(2, "signal"):  # after the sidecar's rename
        assert cli.main(argv) == 130
    assert capsys.readouterr().err.strip().splitlines() == [f"silkflame: interrupted; wrote {sidecar}"]
    from silkflame_warp import read_flipbook

    new = read_flipbook(sidecar)
    assert new.info["bake_id"] != old.info["bake_id"]
    check_flipbook(sidecar, new)


def test_files_of_killed_and_superseded_bakes_are_swept_and_live_ones_kept(tmp_path):
    from silkflame_warp.pipeline.flipbook.commit import Bake

    out = tmp_path / "fire.png"
    script = textwrap.dedent(f"""
        import os, signal
        real = os.replace
        def replace(src, dst):
            if str(dst).endswith(".json"):  # killed just before its commit
                os.kill(os.getpid(), signal.SIGKILL)
            real(src, dst)
        os.replace = replace
        from silkflame_warp import bake_flipbook
        bake_flipbook("torch", {str(out)!r}, preview={str(tmp_path / "fire.gif")!r}, **{FLIPBOOK!r})
    """)
    run = subprocess.run([sys.executable, "-c", script], env=SUBPROCESS_ENV, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == -signal.SIGKILL, run.stderr
    killed = names(tmp_path)
    assert "fire.json" not in killed and len(killed) == 5  # three files, the sidecar aside, the staging entry
    book = bake(out)  # without a preview: the killed bake's is found from its staging entry
    assert names(tmp_path) == files_of(book)
    with Bake(out, motion=False, preview=None) as live:  # a bake still running beside the next
        live.write_file(live.files.colour, "writing", lambda tmp: tmp.write_bytes(b"in progress"))
        book = bake(out)
        running = sorted([live.files.colour.name, f".fire.json.{live.files.bake_id[5:]}"])
        assert names(tmp_path) == sorted([*files_of(book), *running])  # the superseded bake's files are gone
    assert names(tmp_path) == files_of(book)  # the live one went without committing: its files went too
    elsewhere = bake(out, tmp_path / "previews" / "fire.gif")
    assert (tmp_path / "previews" / elsewhere.paths["preview"].name).is_file()
    latest = bake(out)  # supersedes a flipbook whose preview was elsewhere: that preview goes too
    assert names(tmp_path) == sorted([*files_of(latest), "previews"]) and names(tmp_path / "previews") == []
    check_flipbook(tmp_path / "fire.json", latest)


def test_a_full_disk_keeps_the_previous_flipbook(small_disk, tmp_path, capsys, monkeypatch):
    disk = small_disk or tmp_path
    out, sidecar = disk / "fire.png", disk / "fire.json"
    old = bake(out)
    before = names(disk)
    if small_disk is not None:
        fill(disk, 8 * 1024)
        before = sorted([*before, "filler"])
    else:  # no tmpfs here: the same failure from a patched write
        import errno

        import silkflame_warp.pipeline.flipbook.commit as commit

        def full(path, image):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        monkeypatch.setattr(commit, "write_png", full)
    large = dict(grid=(4, 2), cell=(128, 256))
    with pytest.raises(OutputError, match="No space left on device") as info:
        bake(out, **large)
    message = str(info.value)
    assert message.startswith(f"cannot write {disk}/fire_mv.bake_") and "\n" not in message
    assert names(disk) == before  # nothing of the failed bake is left
    check_flipbook(sidecar, old)

    argv = ["flipbook", "torch", "-o", str(out), "--grid", "4x2", "--cell", "128x256", "--duration", "0.2",
            "--motion-vectors", "--device", "cpu"]
    assert cli.main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"silkflame: error: cannot write {disk}/") and "No space" in err[0]
    assert names(disk) == before
    check_flipbook(sidecar, old)


# ------------------------------------------------------------ a viewer holds what it shows


def test_a_viewer_holding_a_file_keeps_its_side_files(tmp_path):
    """A program showing an exported file holds the lock a live export holds: the next exports keep
    that file's asset folder (or flipbook atlases) until it lets go."""
    from silkflame_warp.app.controller import hold_file

    path = tmp_path / "shot.usda"
    export(path, 3)
    (shown,) = asset_folders(path)
    textures = sorted(shown.rglob("*.png"))
    assert textures
    with hold_file(path) as held:
        assert held.ids == {shown.name}
        for frames in (4, 5):  # two more exports: the one shown is kept, the one between them is not
            last = export(path, frames)
            check_complete(path, frames, last)
            assert shown in asset_folders(path) and len(asset_folders(path)) == 2
        assert all(t.is_file() for t in textures)
    assert leftovers(tmp_path) == []  # letting go removes its lock entry
    check_complete(path, 2, export(path, 2))
    assert len(asset_folders(path)) == 1 and not shown.exists()

    out = tmp_path / "fire.png"
    old = bake(out)
    with hold_file(out):
        new = bake(out)
        assert all(p.is_file() for p in old.paths.values() if p.name != "fire.json")
        check_flipbook(tmp_path / "fire.json", new)
    latest = bake(out)  # let go: the next bake sweeps the old one's files
    assert not any(p.exists() for p in old.paths.values() if p.name != "fire.json")
    check_flipbook(tmp_path / "fire.json", latest)


def test_a_killed_viewer_lets_go(tmp_path):
    """The hold's lock goes with its process: once it is killed, the next export sweeps what it held."""
    path = tmp_path / "shot.usdc"
    export(path, 3)
    (shown,) = asset_folders(path)
    script = textwrap.dedent(f"""
        import sys, time
        from silkflame_warp.app.controller import hold_file
        hold = hold_file({str(path)!r})
        print(sorted(hold.ids), flush=True)
        time.sleep(120)
    """)
    viewer = subprocess.Popen([sys.executable, "-c", script], env=SUBPROCESS_ENV, stdout=subprocess.PIPE, text=True)
    try:
        assert viewer.stdout.readline().strip() == repr([shown.name])
        export(path, 4)
        assert shown in asset_folders(path)
    finally:
        viewer.kill()
        viewer.wait(timeout=60)
    check_complete(path, 5, export(path, 5))
    assert asset_folders(path) != [shown] and len(asset_folders(path)) == 1 and leftovers(tmp_path) == []
