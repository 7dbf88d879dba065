"""Parallel USD export: worker processes write the file, which reads back as the single writer's does."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pxr")

import silkflame_warp as sf  # noqa: E402
from silkflame_warp.io import usd_jobs  # noqa: E402
from silkflame_warp.pipeline.export import JOB_FLAME_FRAMES, open_writer, resolve_jobs, simulate, write_frame  # noqa: E402,E501

CLIP = 7
"""Frames a job's clip holds in the equality tests (so that clips end and start again within the run)."""


def still(n_flames: int = 16, frames: int = 30) -> sf.Scene:
    """Distinct flames with every kind of sample: lights, heat, texture sequencing, a moving collider."""
    rng = np.random.default_rng(5)
    params = sf.FlameParams(phase=rng.uniform(0.0, 6.0, n_flames), stiffness=rng.uniform(60.0, 140.0, n_flames))
    collider = sf.Collider(center=(0.0, 6.0, 1.0), radius=1.0, path=[[0.0, 0, 0, 0], [0.2, 2.0, 0, 0]])
    return sf.Scene.grid(n_flames, params, frames=frames, heat=True, sequencing=True, colliders=[collider])


def moving(n_flames: int = 8, frames: int = 24) -> sf.Scene:
    """Flames carried along a curve and turned, each at its own rest orientation, with drag and lights."""
    motion = sf.Motion(path=[[0.0, 0, 0, 0], [0.1, 3.0, 1.0, -2.0], [0.2, 0.5, 2.0, 1.0]],
                       rotate=[[0.0, 0, 0, 0], [0.2, 30.0, 300.0, -20.0]], interp="smooth")
    orient = np.linspace([0.0, 0.0, 0.0], [20.0, 45.0, -30.0], n_flames)
    return sf.Scene.grid(n_flames, sf.FlameParams(drag=0.5), cloth=sf.Cloth(width=4, height=5), motion=motion,
                         orient=orient, frames=frames)


def export(scene: sf.Scene, path: Path, jobs: int, **kwargs) -> Path:
    return simulate(sf.Simulator(scene, device="cpu"), scene.frames, out=path, jobs=jobs, **kwargs).path


@pytest.mark.parametrize("scene, clip_frames, suffix", [(still, None, ".usdc"), (moving, None, ".usdz"),
                                                       (moving, 5, ".usda")], ids=["still", "moving", "moving-clips"])
def test_a_parallel_export_reads_back_as_the_single_writers(tmp_path, monkeypatch, same_usd, usd_problems, scene,
                                                            clip_frames, suffix):
    """Two jobs against one writer, velocities on: every prim, relationship and attribute value at every
    time code alike; without clip_frames between frames too, across the jobs' clip boundaries."""
    scene = scene()
    points = scene.cloth.width * scene.cloth.height
    flames_a_job = -(-scene.n_flames // 2)
    by_bytes = scene.motion is None  # clips of CLIP frames by their bytes (still), or by the fewest frames (moving)
    monkeypatch.setattr(usd_jobs, "JOB_CLIP_BYTES", CLIP * flames_a_job * points * usd_jobs._BYTES_PER_POINT
                        if by_bytes else 1)
    monkeypatch.setattr(usd_jobs, "JOB_CLIP_MIN_FRAMES", 1 if by_bytes else CLIP)
    monkeypatch.setattr(usd_jobs, "COPY_CHUNK", 3)  # the main layer's copies in several goes, between frames
    single = export(scene, tmp_path / f"single{suffix}", 1, clip_frames=clip_frames, velocities=True)
    parallel = export(scene, tmp_path / f"parallel{suffix}", 2, clip_frames=clip_frames, velocities=True)
    if suffix == ".usdz":
        import zipfile

        names = zipfile.ZipFile(parallel).namelist()
    else:
        names = [str(p.relative_to(next((tmp_path / f"parallel{suffix}.assets").iterdir())))
                 for p in (tmp_path / f"parallel{suffix}.assets").rglob("*")]
    for job in ("job_00", "job_01"):  # each job's clips, as many as the frames fill
        clips = [name for name in names if name.startswith(f"clips/{job}/clip_")]
        assert len(clips) == -(-(scene.frames + 1) // (clip_frames or CLIP)), names
    between = [] if clip_frames else [CLIP - 0.5, CLIP - 0.25, 2 * CLIP - 0.75, 0.5]
    same_usd(parallel, single, times=[*range(scene.frames + 1), *between])
    assert usd_problems(parallel)[0] == []


def test_jobs_are_chosen_by_the_work_and_the_cores():
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert resolve_jobs(None, 1, 10**9) == 1  # one flame: one writer
    assert resolve_jobs(None, 4096, 601) == min(cores, 4096)
    assert resolve_jobs(None, 100, JOB_FLAME_FRAMES // 100 - 1) == 1  # too little work for a second job
    assert resolve_jobs(3, 2, 10) == 2 and resolve_jobs(1, 4096, 601) == 1


def test_jobs_apply_to_usd_only(tmp_path):
    with pytest.raises(sf.ParamError, match=r"jobs = 2 applies to USD output .* not to out = '.*x.npz'"):
        export(sf.Scene.grid(2, frames=2), tmp_path / "x.npz", 2)
    with pytest.raises(sf.ParamError, match="jobs = 0: must be an integer >= 1"):
        export(sf.Scene.grid(2, frames=2), tmp_path / "x.usdc", 0)
    assert not list(tmp_path.iterdir())


def test_memory_does_not_grow_with_the_frames(tmp_path):
    """Each job's peak resident memory is the same for a run four times as long: it saves and releases its
    clips as they fill."""
    peaks = []
    for frames in (20, 80):
        sim = sf.Simulator(sf.Scene.grid(64, sf.FlameParams(phase=np.linspace(0.0, 6.0, 64))), device="cpu")
        writer = open_writer(tmp_path / f"{frames}.usdc", sim, frames + 1, clip_frames=10, jobs=2)
        for _ in range(frames + 1):
            write_frame(writer, sim)
            sim.step(1)
        writer.close()
        peaks.append(max(writer.job_rss))
    kept = 60 * 32 * 100 * 12  # what a job would keep of 60 more frames of its 32 flames' points: 2.3 MB
    assert 0 < peaks[0] and peaks[1] - peaks[0] < kept / 2, peaks


def test_frames_in_flight_are_bounded(tmp_path):
    """While a job is stopped, the caller's writes return until SLOTS frames wait for it, then wait too."""
    import multiprocessing
    import signal
    import threading

    sim = sf.Simulator(sf.Scene.grid(4), device="cpu")
    writer = open_writer(tmp_path / "shot.usdc", sim, 20, jobs=2)
    write_frame(writer, sim)  # the jobs have their plans and the slots
    job = multiprocessing.active_children()[0].pid
    os.kill(job, signal.SIGSTOP)
    written = []
    thread = threading.Thread(target=lambda: [written.append(write_frame(writer, sim)) for _ in range(19)])
    try:
        thread.start()
        thread.join(1.0)
        assert usd_jobs.SLOTS - 1 <= len(written) <= usd_jobs.SLOTS and thread.is_alive()  # (the first, if not done)
    finally:
        os.kill(job, signal.SIGCONT)
    thread.join()
    assert len(written) == 19 and writer.close().exists()
