"""The farm on real Ray clusters: shards equal a single process, resume, faults, sweeps, the checks before work.

The module's cluster is two nodes from ``ray start`` (a head and a second node, 1 CPU each), in a Ray temp
folder and a home of their own, so that no cluster already running on the machine is ever joined. Where
mount namespaces can be made, the second node runs in one of its own with an empty file system over
``unshared/``: outputs under that folder are on the driver's disk only, as on a machine of its own, so their
shards come back through Ray's object store; outputs elsewhere are shared by both nodes and written in place.
Every process of the cluster is ended by its session's PID at the end.
"""

import dataclasses
import json
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import silkflame_warp as sf
from silkflame_warp.core.params import ParamError
from silkflame_warp.pipeline.export import simulate
from silkflame_warp.pipeline.farm import FarmError, load_npz
from silkflame_warp.pipeline.farm.sweep import plan_sweep

ROOT = Path(__file__).resolve().parents[1]
SUBPROCESS_ENV = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}
"""The environment of the subprocesses: this checkout first on the import path."""
RAY = Path(sys.executable).with_name("ray")
UNSHARE = (["unshare", "--mount", "--propagation", "private"],
           ["unshare", "--user", "--map-root-user", "--mount", "--propagation", "private"])


# --------------------------------------------------------------------------------- the cluster


def session_members(sid: int) -> list[int]:
    """Every live process of session ``sid`` (a ``ray start`` and all it started)."""
    members = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rpartition(")")[2].split()
            except OSError:
                continue
            if int(fields[3]) == sid and fields[0] != "Z":
                members.append(int(entry.name))
    return members


def hiding() -> list[str] | None:
    """A command prefix that runs its command in a mount namespace of its own, or None where none can be made."""
    for prefix in UNSHARE:
        try:
            if subprocess.run([*prefix, "sh", "-c", "mount -t tmpfs tmpfs /mnt"], capture_output=True,
                              timeout=30).returncode == 0:
                return prefix
        except (OSError, subprocess.TimeoutExpired):
            pass
    return None


class Nodes:
    """Ray nodes on this machine, each a ``ray start --block`` in a session of its own, in their own Ray
    temp folder and home, bound to 127.0.0.1, with no GPU."""

    def __init__(self, base: Path):
        import warp as wp

        wp.init()
        self.home, self.hidden = base / "home", base / "unshared"
        for folder in (self.home, self.hidden):
            folder.mkdir(parents=True)
        self.tmp = Path(tempfile.mkdtemp(prefix="sfray.", dir="/tmp"))  # short: Ray's socket paths must fit 107 bytes
        self.env = {**SUBPROCESS_ENV, "HOME": str(self.home), "RAY_TMPDIR": str(self.tmp),
                    "WARP_CACHE_PATH": str(Path(wp.config.kernel_cache_dir).parent)}
        self.env.pop("RAY_ADDRESS", None)
        self.logs = base
        self.procs: dict[int, subprocess.Popen] = {}
        self.address = self.client = None

    def _start(self, name: str, args: list[str], prefix: list[str] = ()) -> int:
        command = [*prefix, str(RAY), "start", *args, "--node-ip-address", "127.0.0.1", "--num-cpus", "1",
                   "--num-gpus", "0", "--disable-usage-stats", "--block"]
        with open(self.logs / f"{name}.log", "w") as log:
            proc = subprocess.Popen(command, env=self.env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        self.procs[proc.pid] = proc
        return proc.pid

    def check(self) -> None:
        """Fail with its log where a node's ``ray start`` ended."""
        for name, proc in zip(("head", "node"), self.procs.values()):
            assert proc.poll() is None, (self.logs / f"{name}.log").read_text()[-3000:]

    def start_head(self) -> str:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            client_port = s.getsockname()[1]
        self._start("head", ["--head", "--port", "0", "--include-dashboard", "false",
                             "--ray-client-server-port", str(client_port)])
        current = self.tmp / "ray" / "ray_current_cluster"
        deadline = time.monotonic() + 120
        while not (current.is_file() and current.read_text().strip()):
            assert time.monotonic() < deadline, (self.logs / "head.log").read_text()
            self.check()
            time.sleep(0.2)
        self.address, self.client = current.read_text().strip(), f"ray://127.0.0.1:{client_port}"
        return self.address

    def add(self, prefix: list[str] | None) -> int:
        """Start a node joining the head; with ``prefix``, in a mount namespace where ``hidden`` is empty."""
        if prefix is None:
            return self._start("node", ["--address", self.address])
        mounted = ["sh", "-c", 'mount -t tmpfs tmpfs "$0" && exec "$@"', str(self.hidden)]
        return self._start("node", ["--address", self.address], [*prefix, *mounted])

    def kill(self, pid: int) -> None:
        """End every process of the session ``pid`` leads."""
        for member in session_members(pid):
            try:
                os.kill(member, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        for pid, proc in self.procs.items():
            self.kill(pid)
            proc.wait()
        shutil.rmtree(self.tmp, ignore_errors=True)


def wait_for(condition, seconds: float, what: str):
    deadline = time.monotonic() + seconds
    while not (value := condition()):
        assert time.monotonic() < deadline, f"no {what} within {seconds} s"
        time.sleep(0.1)
    return value


@pytest.fixture(scope="module")
def nodes(tmp_path_factory):
    """The module's two-node cluster, and this process connected to it as a driver."""
    ray = pytest.importorskip("ray")
    cluster = Nodes(tmp_path_factory.mktemp("ray_nodes"))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("RAY_TMPDIR", cluster.env["RAY_TMPDIR"])
        patch.delenv("RAY_ADDRESS", raising=False)
        try:
            cluster.start_head()
            cluster.isolated = hiding()
            cluster.worker = cluster.add(cluster.isolated)
            ray.init(address=cluster.address, log_to_driver=False, logging_level=logging.ERROR)
            wait_for(lambda: cluster.check() or len([n for n in ray.nodes() if n["Alive"]]) == 2, 120, "second node")
            yield cluster
        finally:
            ray.shutdown()
            cluster.close()


@pytest.fixture
def unshared(nodes, tmp_path):
    """A fresh folder that only the driver's node sees (skipped where no mount namespace can be made)."""
    if nodes.isolated is None:
        pytest.skip("no mount namespace can be made here, so both nodes see every folder")
    folder = nodes.hidden / tmp_path.name
    folder.mkdir()
    return folder


# ------------------------------------------------------------------------------------ helpers


def varied_scene(n_flames: int, frames: int, **kwargs) -> sf.Scene:
    """Flames that differ from one another (phase, stiffness, buoyancy, texture), so a mix-up shows."""
    rng = np.random.default_rng(7)
    params = sf.FlameParams(phase=rng.uniform(0.0, 6.0, n_flames), stiffness=rng.uniform(60.0, 140.0, n_flames),
                            buoyancy=rng.uniform(4.0, 8.0, n_flames))
    return sf.Scene.grid(n_flames, params, frames=frames, seed=3, name="varied", **kwargs)


def single(scene: sf.Scene, path: Path, **kwargs) -> Path:
    """A single-process export of ``scene`` on the CPU."""
    return simulate(sf.Simulator(scene, device="cpu"), scene.frames, out=path, **kwargs).path


def no_leftovers(folder: Path) -> None:
    hidden = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert not hidden, hidden


def ran_on_both(report, nodes) -> None:
    """Both nodes simulated shards (so one of them was the node that does not share an unshared folder)."""
    import ray

    assert {s.node for s in report.ran} == {n["NodeID"] for n in ray.nodes() if n["Alive"]}


def farm_cli(nodes, *args, timeout=300) -> subprocess.CompletedProcess:
    """``silkflame farm ARGS`` in a subprocess, in the cluster's environment."""
    return subprocess.run([sys.executable, "-m", "silkflame_warp", "farm", *args], env=nodes.env,
                          capture_output=True, text=True, timeout=timeout)


def only_our_lines(done: subprocess.CompletedProcess) -> None:
    """Nothing of Ray's own reached the terminal: stdout holds the summary, stderr only our one-line messages."""
    assert all(line.startswith("wrote ") for line in done.stdout.splitlines()), done.stdout
    assert all(line.startswith("silkflame:") for line in done.stderr.splitlines()), done.stderr


# --------------------------------------------------------------------------------- equality


@pytest.mark.parametrize("suffix, clip_frames, extras", [(".usdc", None, False), (".usda", 4, True)])
def test_usd_shards_compose_to_the_single_process_stage(same_usd, nodes, tmp_path, suffix, clip_frames, extras,
                                                         usd_problems):
    # extras: heat primvars, a moving collider in every shard, per-flame sequenced materials
    more = {"heat": True, "sequencing": True,
            "colliders": [sf.Collider(center=(0.0, 6.0, 1.0), radius=1.0, path=[[0.0, 0, 0, 0], [0.1, 2.0, 0, 0]])]}
    scene = varied_scene(10, 9, **(more if extras else {}))
    reference = single(scene, tmp_path / f"single{suffix}", clip_frames=clip_frames)
    report = sf.farm.run(scene, tmp_path / f"farm{suffix}", shards=3, clip_frames=clip_frames)
    assert report.in_place  # both nodes see this folder: the shards are written where they are
    assert [(s.start, s.stop) for s in report.shards] == [(0, 3), (3, 7), (7, 10)]
    assert all(s.status == "done" and s.attempts == 1 for s in report.shards)
    assert report.flame_frames_per_s > 0
    # every prim, attribute value (points bit for bit), binding and texture image of the single process
    same_usd(report.path, reference)
    errors, _ = usd_problems(report.path)
    assert not errors
    no_leftovers(report.path.parent / f"farm{suffix}.shards")


@pytest.mark.parametrize("suffix, clip_frames", [(".usdc", None), (".usda", 3)])
def test_shards_come_back_through_ray_from_a_node_without_the_folder(same_usd, nodes, unshared, tmp_path, suffix,
                                                                     clip_frames):
    scene = varied_scene(6, 8, heat=True)
    reference = single(scene, tmp_path / f"single{suffix}", clip_frames=clip_frames)
    report = sf.farm.run(scene, unshared / f"shot{suffix}", shards=2, workers=2, clip_frames=clip_frames)
    assert not report.in_place
    ran_on_both(report, nodes)
    same_usd(report.path, reference)  # textures and clips of the far node's shard included
    no_leftovers(unshared / f"shot{suffix}.shards")


def test_npz_shards_load_as_the_single_process_array(nodes, unshared, tmp_path):
    scene = varied_scene(7, 12)
    reference = single(scene, tmp_path / "single.npz")
    report = sf.farm.run(scene, unshared / "farm.npz", shards=3)
    positions = load_npz(report.path)
    with np.load(reference) as ref, np.load(report.path) as top:
        assert positions.shape == (13, 7, 100, 3) and positions.dtype == np.float32
        assert np.array_equal(positions, ref["positions"])  # bit for bit
        for name in ("offsets", "faces", "uvs", "time"):
            assert np.array_equal(top[name], ref[name]), name
        manifest = json.loads(str(top["manifest"]))
    assert [(s["start"], s["stop"]) for s in manifest["shards"]] == [(0, 2), (2, 5), (5, 7)]
    assert np.array_equal(load_npz(reference), positions)  # the loader reads a single-process file too
    one = sf.farm.run(scene, unshared / "one.npz", shards=1)
    mapped = load_npz(one.path)
    assert isinstance(mapped, np.memmap) and np.array_equal(mapped, positions)


def test_shards_of_moving_flames_equal_the_single_process_run(same_usd, nodes, tmp_path):
    """Carried, turning, oriented flames with drag: every shard writes its flames' base poses as the
    single process does, in USD (value clips) and in .npz."""
    motion = sf.Motion(path=[[0.0, 0, 0, 0], [0.08, 2.0, 1.0, -1.0]], rotate=[[0.0, 0, 0, 0], [0.08, 10.0, 120.0, 0.0]],
                       interp="smooth")
    scene = varied_scene(5, 8, motion=motion, orient=np.linspace([0.0, 0.0, 0.0], [30.0, 60.0, 0.0], 5))
    scene = dataclasses.replace(scene, params=dataclasses.replace(scene.params, drag=0.3))
    reference = single(scene, tmp_path / "single.usda", clip_frames=3)
    report = sf.farm.run(scene, tmp_path / "farm.usda", shards=2, clip_frames=3)
    assert [(s.start, s.stop) for s in report.shards] == [(0, 2), (2, 5)]
    same_usd(report.path, reference)
    reference = single(scene, tmp_path / "single.npz")
    report = sf.farm.run(scene, tmp_path / "farm.npz", shards=2)
    for name in ("positions", "base_translation", "base_rotation"):
        assert np.array_equal(load_npz(report.path, name=name), load_npz(reference, name=name)), name  # bit for bit


# ---------------------------------------------------------------------------- resume, faults


def killer(state: dict):
    """A progress callback that kills, once, the worker process of the first shard seen mid-way."""
    def progress(shards):
        if "killed" in state:
            return
        for shard in shards:
            if shard.status == "running" and 0 < shard.frames_done < shard.frames and shard.pids:
                os.kill(shard.pids[-1], signal.SIGKILL)
                state.update(killed=shard.index, pid=shard.pids[-1], at=shard.frames_done)
                return
    return progress


@pytest.fixture(scope="module")
def long_scene(tmp_path_factory):
    """Shards that take a few seconds each, so that a worker can be killed in the middle of one."""
    scene = varied_scene(24, 1500)
    return scene, single(scene, tmp_path_factory.mktemp("single") / "single.usdc")


def test_a_killed_worker_is_retried_and_the_stage_is_complete(same_usd, nodes, tmp_path, long_scene):
    scene, reference = long_scene
    state = {}
    report = sf.farm.run(scene, tmp_path / "shot.usdc", shards=2, max_retries=2, progress=killer(state))
    assert "killed" in state, "no shard was seen mid-way"
    shard = report.shards[state["killed"]]
    assert shard.status == "done" and shard.attempts == 2 and shard.pids[0] == state["pid"]
    same_usd(report.path, reference)
    no_leftovers(tmp_path / "shot.usdc.shards")


def test_a_shard_out_of_retries_is_named_and_a_rerun_resumes(same_usd, nodes, unshared, long_scene):
    scene, reference = long_scene
    out = unshared / "shot.usdc"
    state = {}
    with pytest.raises(FarmError) as info:
        sf.farm.run(scene, out, shards=2, max_retries=0, progress=killer(state))
    k = state["killed"]
    bounds = [(0, 11), (12, 23)][k]
    message = str(info.value)
    assert f"shard {k} of 2 (flames {bounds[0]}..{bounds[1]})" in message and "\n" not in message
    assert not out.exists()  # nothing composed
    shards = out.parent / "shot.usdc.shards"
    no_leftovers(shards)  # no half-written shard: the other shard's file is complete, the killed one absent
    complete = sorted(p.name for p in shards.glob("shard_*.usdc"))
    assert len(complete) == 1 and f"shard_{12 * (1 - k):07d}" in complete[0]

    report = sf.farm.run(scene, out, shards=2)  # the driver's folder is the record, whichever node ran a shard
    assert [s.status for s in report.shards] == ["reused" if i != k else "done" for i in range(2)]
    same_usd(out, reference)


def test_a_changed_scene_reruns_only_the_changed_shards(nodes, unshared, tmp_path):
    scene = varied_scene(9, 10)
    out = unshared / "cache.npz"
    first = sf.farm.run(scene, out, shards=3)
    assert [s.status for s in first.shards] == ["done"] * 3
    again = sf.farm.run(scene, out, shards=3)
    assert [s.status for s in again.shards] == ["reused"] * 3
    stiffness = scene.params.resolve(9, scene.cloth)["stiffness"].copy()
    stiffness[4] = 150.0  # a flame of the middle shard
    changed = dataclasses.replace(scene, params=dataclasses.replace(scene.params, stiffness=stiffness))
    report = sf.farm.run(changed, out, shards=3)
    assert [s.status for s in report.shards] == ["reused", "done", "reused"]
    files = sorted(p.name for p in (unshared / "cache.npz.shards").iterdir())
    assert files == sorted(s.file.name for s in report.shards)  # the superseded shard file is gone
    with np.load(single(changed, tmp_path / "single.npz")) as ref:
        assert np.array_equal(load_npz(out), ref["positions"])


def test_a_shared_folder_said_wrongly_fails_in_one_line(nodes, unshared):
    out = unshared / "shot.npz"
    with pytest.raises(FarmError) as info:
        sf.farm.run(varied_scene(4, 5), out, shards=2, workers=2, shared_dir=True)
    message = str(info.value)
    assert "\n" not in message and "the output folder is not shared by every node" in message
    assert not out.exists()
    assert sf.farm.run(varied_scene(4, 5), out, shards=2, workers=2).shards[0].status in ("reused", "done")


def test_the_shard_hash_names_the_libraries(nodes, tmp_path):
    import warp as wp
    from pxr import Usd

    from silkflame_warp.pipeline.farm.shards import shard_key

    part = varied_scene(2, 3)
    versions = {"silkflame-warp": sf.__version__, "warp-lang": wp.config.version,
                "usd-core": ".".join(map(str, Usd.GetVersion()))}
    report = sf.farm.run(part, tmp_path / "a.npz", shards=1)
    settings = {"frames": 3, "format": ".npz", "variant": "auto", "clip_frames": None, "velocities": False}
    assert report.shards[0].key == shard_key(part, 0, 2, **settings, versions=versions)
    for name in versions:  # another version of any of them is another shard
        assert shard_key(part, 0, 2, **settings, versions={**versions, name: "0"}) != report.shards[0].key


def progress_actor_pids(nodes) -> list[int]:
    found = []
    for pid in (p for head in nodes.procs for p in session_members(head)):
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::SilkflameProgress"):
                found.append(pid)
        except OSError:
            pass
    return found


def test_a_killed_progress_actor_neither_stops_the_run_nor_its_progress(same_usd, nodes, tmp_path, long_scene):
    scene, reference = long_scene
    state = {"seen": []}

    def progress(shards):
        state["seen"].append(sum(s.frames_done for s in shards))
        # at the first report of a running shard: as much of the run as can be is left for the restarted actor
        if "killed" not in state and any(s.status == "running" and s.frames_done < s.frames for s in shards):
            state["killed"] = progress_actor_pids(nodes)
            for pid in state["killed"]:
                os.kill(pid, signal.SIGKILL)
            state["at"] = len(state["seen"])

    report = sf.farm.run(scene, tmp_path / "shot.usdc", shards=2, progress=progress)
    assert len(state["killed"]) == 1
    assert all(s.status == "done" and s.attempts == 1 for s in report.shards)  # no shard was stopped
    after = state["seen"][state["at"]:]
    assert max(after[:-1], default=0) > state["seen"][state["at"] - 1]  # reports came again from the new actor
    same_usd(report.path, reference)


# ------------------------------------------------------------------------------------ sweeps


def test_a_sweep_of_four_variants_and_its_resume(nodes, unshared, tmp_path):
    axes = {"stiffness": [60.0, 140.0], "buoyancy": [5.0, 8.0]}
    out = unshared / "sw"
    records = sf.farm.sweep("torch", axes, out=out, frames=40, format="npz", size=(96, 54))
    assert [r["id"] for r in records] == ["v0000", "v0001", "v0002", "v0003"]
    assert [r["parameters"] for r in records] == [{"stiffness": k, "buoyancy": b}
                                                  for k in (60.0, 140.0) for b in (5.0, 8.0)]
    index = json.loads((out / "index.json").read_text())
    assert index["variants"] == records and index["scene"] == "torch"
    import imageio.v3 as iio

    for r in records:
        scene = sf.Scene.load("torch", overrides={"stiffness": r["parameters"]["stiffness"],
                                                  "buoyancy": r["parameters"]["buoyancy"], "frames": 40})
        reference = single(scene, tmp_path / f"{r['id']}.npz")
        with np.load(out / r["files"]["output"]) as got, np.load(reference) as ref:
            assert np.array_equal(got["positions"], ref["positions"])  # the variant is that scene, exactly
            local = ref["positions"] - ref["offsets"][None, :, None, :].astype(np.float32)
        top = local[:, :, -10:, :].astype(np.float64).mean(axis=2)  # the 10 x 10 cloth's top row
        m = r["metrics"]
        assert m["finite"] and r["error"] is None and m["frames"] == 40
        assert m["tip_height_min"] == pytest.approx(top[..., 1].mean(axis=1).min(), rel=1e-6)
        assert m["tip_height_max"] == pytest.approx(top[..., 1].mean(axis=1).max(), rel=1e-6)
        assert m["sway_amplitude"] == pytest.approx(np.hypot(top[..., 0], top[..., 2]).max(axis=0).mean(), rel=1e-6)
        assert m["mean_speed"] > 0
        assert iio.imread(out / r["files"]["preview"]).shape[:2] == (54, 96)
    # more buoyancy stretches the cloth higher
    assert records[1]["metrics"]["tip_height_max"] > records[0]["metrics"]["tip_height_max"] > 9.0
    sheet = iio.imread(out / "contact_sheet.png")
    assert sheet.shape[0] > 2 * 54 and sheet.shape[1] > 2 * 96  # a 2 x 2 grid with labels
    page = (out / "index.html").read_text()
    assert all(f'src="variants/{r["id"]}.png"' in page for r in records) and "stiffness" in page
    no_leftovers(out / "variants")

    # a rerun resumes from the variants' records; a changed value reruns only the variants it changes
    outputs = {r["id"]: (out / r["files"]["output"]).stat().st_ino for r in records}
    statuses = []
    again = sf.farm.sweep("torch", axes, out=out, frames=40, format="npz", size=(96, 54),
                          progress=lambda vs: statuses.append([v.status for v in vs]))
    assert again == records and statuses == [["reused"] * 4]
    assert {r["id"]: (out / r["files"]["output"]).stat().st_ino for r in again} == outputs  # not rewritten
    statuses.clear()
    changed = sf.farm.sweep("torch", {**axes, "buoyancy": [5.0, 7.0]}, out=out, frames=40, format="npz",
                            size=(96, 54), progress=lambda vs: statuses.append([v.status for v in vs]))
    assert statuses[0] == ["reused", "pending", "reused", "pending"] and statuses[-1][1::2] == ["done", "done"]
    assert [r["metrics"] for r in changed[::2]] == [r["metrics"] for r in records[::2]]
    assert changed[1]["metrics"] != records[1]["metrics"]


def test_leftovers_of_a_live_writer_are_kept(tmp_path):
    """Only what killed attempts left is swept: a staging entry a live writer holds locked stays."""
    fcntl = pytest.importorskip("fcntl")
    from silkflame_warp.pipeline.farm.tasks import remove_leftovers

    dead, live = tmp_path / ".shard_0001.usdc.a1b2.tmp", tmp_path / ".shard_0002.usdc.c3d4.tmp"
    shard = tmp_path / "shard_0003.usdc"
    for path in (dead, live, shard):
        path.write_bytes(b"x")
    fd = os.open(live, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)  # as a writer that is still running holds its staging file
        remove_leftovers(tmp_path, "shard_")
        assert not dead.exists() and live.exists() and shard.exists()
    finally:
        os.close(fd)
    remove_leftovers(tmp_path, "shard_")  # the writer gone, its leftover goes too
    assert not live.exists() and shard.exists()


def test_random_draws_run_on_top_of_the_grid():
    variants = plan_sweep("torch", {"stiffness": [60.0, 100.0]}, {"count": 3, "seed": 1,
                                                                   "phase": {"min": 0.0, "max": 6.0},
                                                                   "cloth": {"width": {"min": 8, "max": 12}}})
    assert len(variants) == 6
    draws = [(v.parameters["phase"], v.parameters["cloth.width"]) for v in variants]
    assert draws[:3] == draws[3:] and len(set(draws)) == 3  # the same three draws for each grid value
    assert all(0.0 <= p <= 6.0 and w in range(8, 13) for p, w in draws)
    assert all(v.scene.cloth.width == v.parameters["cloth.width"] for v in variants)
    assert [v.parameters for v in plan_sweep("torch", {"stiffness": [60.0, 100.0]},
                                             {"count": 3, "seed": 1, "phase": {"min": 0.0, "max": 6.0},
                                              "cloth": {"width": {"min": 8, "max": 12}}})] == \
        [v.parameters for v in variants]  # reproducible from the seed


BAD_SWEEPS = {
    "unknown field": ("[axes]\nstifness = [60.0]\n", "axes.stifness"),
    "empty axes": ("[axes]\nstiffness = []\n", "axes.stiffness"),
    "no axes at all": ("[axes]\n", "axes"),
    "out of range": ("[axes]\nstiffness = [60.0, -5.0]\n", "axes.stiffness"),
    "random range": ("[random]\ncount = 2\nphase = { min = 6.0, max = 1.0 }\n", "random.phase"),
    "random count": ("[random]\ncount = 0\nphase = { min = 0.0, max = 1.0 }\n", "random.count"),
    "unknown key": ("[axis]\nstiffness = [60.0]\n", "'axis'"),
}


@pytest.mark.parametrize("case", sorted(BAD_SWEEPS))
def test_bad_sweep_files_are_refused_in_one_line_before_any_task(tmp_path, case, capsys):
    body, field = BAD_SWEEPS[case]
    path = tmp_path / "bad.toml"
    path.write_text('scene = "torch"\nframes = 20\n' + body)
    out = tmp_path / "out"
    with pytest.raises(ParamError) as info:
        sf.farm.sweep_file(path, out)
    assert field in str(info.value) and "\n" not in str(info.value)
    assert not out.exists()
    pytest.importorskip("ray")
    from silkflame_warp.app.cli import main

    assert main(["farm", "sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("silkflame: error: bad.toml:") and field in err and "\n" not in err
    assert not out.exists()


# ------------------------------------------------------------------- checks before any work


class Sizes:
    """Stands in for the ``ray`` module where only the nodes' sizes matter (:func:`plan_resources`)."""

    def __init__(self, *sizes):
        self.sizes = sizes

    def nodes(self):
        return [{"NodeID": f"n{i}", "NodeManagerAddress": "10.0.0.1", "Alive": True,
                 "Resources": {"CPU": cpus, "GPU": gpus}} for i, (cpus, gpus) in enumerate(self.sizes)]


def test_each_task_asks_for_what_one_node_can_give():
    from silkflame_warp.pipeline.farm.cluster import plan_resources

    def plan(sizes, device="auto", workers=None):
        r = plan_resources(Sizes(*sizes), device, workers)
        return [(k.device, k.options, k.capacity) for k in r.kinds], r.workers

    # one worker on two one-core nodes: one core of one node, not the cluster's two
    assert plan([(1, 0), (1, 0)], workers=1) == ([("cpu", {"num_cpus": 1}, 2)], 1)
    assert plan([(1, 0), (1, 0)]) == ([("cpu", {"num_cpus": 1}, 2)], 2)
    assert plan([(2, 0)], workers=1) == ([("cpu", {"num_cpus": 2}, 1)], 1)  # all the node's cores for one task
    assert plan([(8, 0), (2, 0)], workers=2) == ([("cpu", {"num_cpus": 4}, 2)], 2)  # both fit the big node
    # GPUs: one task each, or shares of them; a mixed cluster uses both kinds of node
    assert plan([(16, 1)]) == ([("cuda:0", {"num_gpus": 1.0, "num_cpus": 0}, 1)], 1)
    assert plan([(16, 1)], "cuda", 4) == ([("cuda:0", {"num_gpus": 0.25, "num_cpus": 0}, 4)], 4)
    assert plan([(16, 1)], "cuda", 3) == ([("cuda:0", {"num_gpus": 0.3333, "num_cpus": 0}, 3)], 3)
    assert plan([(16, 1)], "cpu") == ([("cpu", {"num_cpus": 1}, 16)], 16)
    assert plan([(4, 2), (2, 0)]) == ([("cuda:0", {"num_gpus": 1.0, "num_cpus": 0}, 2), ("cpu", {"num_cpus": 1}, 2)],
                                      4)
    for sizes, device, message in [([(0, 0)], "auto", "no node of the cluster has a CPU for a task (1 node: 0 CPUs)"),
                                   ([(1, 0), (1, 0)], "cuda",
                                    "device = 'cuda': no node of the cluster has a GPU (2 nodes: 1 CPU; 1 CPU)")]:
        with pytest.raises(ParamError) as info:
            plan(sizes, device)
        assert str(info.value) == message


def test_nodes_that_run_other_versions_are_refused_in_one_line():
    from silkflame_warp.pipeline.farm.cluster import _same_versions

    versions = {"silkflame-warp": "0.1.0", "warp-lang": "1.20.1", "usd-core": "0.26.11"}
    nodes = {"a" * 56: ("a" * 56, "10.0.0.1"), "b" * 56: ("b" * 56, "10.0.0.2")}
    answers = [{"node": "a" * 56, "versions": versions}, {"node": "b" * 56, "versions": versions}]
    assert _same_versions(answers, nodes) == versions
    answers[1]["versions"] = {**versions, "warp-lang": "1.19.0"}
    with pytest.raises(ParamError) as info:
        _same_versions(answers, nodes)
    assert str(info.value) == ("the nodes run different versions of warp-lang: 1.20.1 on node 10.0.0.1 (aaaaaaaa), "
                               "1.19.0 on node 10.0.0.2 (bbbbbbbb); install the same versions on every node")


def test_one_worker_on_two_nodes_runs_one_task_at_a_time(nodes, tmp_path):
    report = sf.farm.run(varied_scene(4, 5), tmp_path / "t.npz", shards=2, workers=1)
    assert [s.status for s in report.shards] == ["done", "done"]


def test_a_request_no_node_can_satisfy_is_refused_in_one_line(nodes, tmp_path):
    with pytest.raises(ParamError) as info:
        sf.farm.run("torch", tmp_path / "t.npz", frames=5, device="cuda")
    assert str(info.value) == "device = 'cuda': no node of the cluster has a GPU (2 nodes: 1 CPU; 1 CPU)"
    assert list(tmp_path.iterdir()) == []


def test_a_busy_cluster_is_said_so_and_waited_for(nodes, tmp_path, monkeypatch):
    import ray

    from silkflame_warp.pipeline.farm import tasks

    monkeypatch.setattr(tasks, "WAIT_NOTICE_S", 1.0)
    release = tmp_path / "release"

    @ray.remote(num_cpus=1)
    def hold(path):
        while not os.path.exists(path):
            time.sleep(0.05)

    holders = [hold.remote(str(release)) for _ in range(2)]
    wait_for(lambda: ray.available_resources().get("CPU", 0) == 0, 60, "busy cluster")
    said = []

    class Listen(logging.Handler):
        def emit(self, record):
            said.append(record.getMessage())
            release.touch()  # told, the other job ends

    logger, listen = logging.getLogger("silkflame_warp"), Listen()
    level, logger.level = logger.level, logging.INFO
    logger.addHandler(listen)
    timer = threading.Timer(120, release.touch)  # never told: the run ends, and the test fails
    timer.start()
    try:
        report = sf.farm.run("torch", tmp_path / "t.npz", frames=5)
    finally:
        timer.cancel()
        logger.removeHandler(listen)
        logger.level = level
    ray.get(holders)
    assert said and said[0].startswith("waiting for 1 CPU; the cluster has 0 free (")
    assert [s.status for s in report.shards] == ["done"]


def test_a_read_only_output_folder_is_refused_in_one_line_before_connecting(tmp_path, capsys):
    pytest.importorskip("ray")
    from silkflame_warp.app.cli import main

    folder = tmp_path / "ro"
    folder.mkdir()
    mounted = os.geteuid() == 0 and subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=1m", "tmpfs", str(folder)],
                                                   capture_output=True).returncode == 0
    if not mounted:
        if os.geteuid() == 0:
            pytest.skip("root writes anywhere, and no read-only file system can be mounted here")
        folder.chmod(0o555)
    try:
        for args in (["run", "torch", "--out", str(folder / "t.usdc")],
                     ["sweep", str(ROOT / "docs" / "torch_sweep.toml"), "--out", str(folder / "sweep")]):
            assert main(["farm", *args, "--address", "127.0.0.1:1"]) == 2  # refused before trying the address
            err = capsys.readouterr().err.strip()
            assert err.startswith("silkflame: error: ") and "cannot write in" in err and "\n" not in err, err
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(folder)], check=True)
        else:
            folder.chmod(0o755)


def test_an_address_where_nothing_answers_is_refused_in_one_line(tmp_path):
    started = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "silkflame_warp", "farm", "run", "torch", "--out",
                           str(tmp_path / "t.usdc"), "--address", "127.0.0.1:1", "--connect-timeout", "5"],
                          env=SUBPROCESS_ENV, capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and time.monotonic() - started < 60
    assert done.stderr.splitlines() == ["silkflame: error: --address 127.0.0.1:1: no Ray cluster answers there "
                                        "within 5 s (Connection refused)"], done.stderr
    assert done.stdout == "" and list(tmp_path.iterdir()) == []


# -------------------------------------------------------------------------- the command line


def test_cli_farm_run(nodes, tmp_path, capsys):
    from silkflame_warp.app.cli import main

    out = tmp_path / "torch.npz"
    assert main(["farm", "run", "torch", "--out", str(out), "--frames", "20"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith(f"wrote {out}: 1 flame x 20 frames in 1 shard (1 ran, 0 reused)")
    assert line.endswith("flame-frames/s")
    assert load_npz(out).shape == (21, 1, 100, 3)
    assert main(["farm", "run", "torch", "--out", str(out), "--frames", "20"]) == 0  # a rerun, as the docs say
    rerun = capsys.readouterr().out.strip().splitlines()[-1]
    said = re.search(r"a rerun prints `([^`]+)`", (ROOT / "docs" / "farm.md").read_text(encoding="utf-8")).group(1)
    assert said in rerun, rerun
    assert main(["farm", "run", "torch", "--out", str(tmp_path / "x.usdz")]) == 2
    assert "cannot be farmed" in capsys.readouterr().err


def test_sigint_says_what_was_kept_and_a_rerun_resumes(nodes, tmp_path):
    out = tmp_path / "variety.usdc"  # shared by both nodes: the tasks write the shards, the driver keeps count
    command = [sys.executable, "-m", "silkflame_warp", "farm", "run", "variety", "--out", str(out), "--frames", "900",
               "--shards", "4", "--address", nodes.address]
    proc = subprocess.Popen(command, env=nodes.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    shards = out.parent / "variety.usdc.shards"
    wait_for(lambda: shards.is_dir() and any(shards.glob("shard_*.usdc")), 180, "complete shard")
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    kept = len(list(shards.glob("shard_*.usdc")))
    assert proc.returncode == 130 and stdout == ""
    assert stderr.splitlines() == [f"silkflame: interrupted; kept {kept} of 4 shards, complete, in {shards} for a "
                                   f"rerun to resume; {out} was not written"], stderr
    # the same command, joining by "auto" (this machine's last `ray start`), reuses them
    done = farm_cli(nodes, "run", "variety", "--out", str(out), "--frames", "900", "--shards", "4", "--address", "auto")
    assert done.returncode == 0, done.stderr
    only_our_lines(done)
    assert f"in 4 shards ({4 - kept} ran, {kept} reused)" in done.stdout


def test_ray_client_address(nodes, tmp_path):
    sweep = tmp_path / "sweep.toml"
    sweep.write_text('scene = "torch"\nframes = 20\n[axes]\nstiffness = [60.0, 140.0]\n')
    for _ in range(2):  # Ray Client's server now and then fails to start the session's server on a loaded machine
        done = farm_cli(nodes, "sweep", str(sweep), "--out", str(tmp_path / "sw"), "--size", "32x18",
                        "--address", nodes.client)
        if "Initialization failure from server" not in done.stderr:
            break
    assert done.returncode == 0, done.stderr
    only_our_lines(done)
    assert "2 variants (2 ran, 0 reused; 0 diverged)" in done.stdout
    assert len(json.loads((tmp_path / "sw" / "index.json").read_text())["variants"]) == 2


def test_no_address_is_a_private_cluster_of_this_machine(nodes, tmp_path):
    """Even with a cluster running here and RAY_ADDRESS naming it, no address starts a cluster of its own."""
    import ray

    code = ("import silkflame_warp as sf\n"
            f"report = sf.farm.run('torch', {str(tmp_path / 't.npz')!r}, frames=5)\n"
            "print(report.shards[0].node)\n")
    done = subprocess.run([sys.executable, "-c", code], env={**nodes.env, "RAY_ADDRESS": nodes.address},
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    node = done.stdout.split()[-1]
    assert len(node) == 56 and node not in {n["NodeID"] for n in ray.nodes()}
    assert "WARNING" not in done.stderr and "Token authentication" not in done.stderr, done.stderr


def test_a_signal_in_a_ray_call_raises_what_its_handler_raises(nodes):
    """Ray turns a signal handler's exception into a plain KeyboardInterrupt; the farm gives back the handler's
    own (the command line's for SIGTERM, so that it says "terminated" and exits 143), with its notes."""
    import ray

    from silkflame_warp.pipeline.farm.cluster import _own_signals

    class Stop(KeyboardInterrupt):
        pass

    def stop(signum, frame):
        raise Stop

    @ray.remote(num_cpus=0)
    def slow():
        time.sleep(60)

    previous = signal.signal(signal.SIGTERM, stop)
    ref = slow.remote()
    try:
        with pytest.raises(Stop) as info, _own_signals():
            threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGTERM)).start()
            try:
                ray.get(ref)
            except KeyboardInterrupt as plain:
                assert type(plain) is KeyboardInterrupt
                plain.add_note("kept 1 of 2")
                raise
        assert info.value.__notes__ == ["kept 1 of 2"]
        assert signal.getsignal(signal.SIGTERM) is stop
    finally:
        signal.signal(signal.SIGTERM, previous)
        ray.cancel(ref, force=True)


def test_a_killed_node_is_retried_elsewhere_and_ray_stays_quiet(same_usd, nodes, tmp_path):
    """Last in the module: the second node is gone afterwards."""
    import ray

    out = tmp_path / "variety.usdc"
    command = [sys.executable, "-m", "silkflame_warp", "farm", "run", "variety", "--out", str(out), "--frames", "1600",
               "--shards", "2", "--address", nodes.address]
    proc = subprocess.Popen(command, env=nodes.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    wait_for(lambda: ray.available_resources().get("CPU", 0) == 0, 180, "shard running on both nodes")
    time.sleep(0.5)
    nodes.kill(nodes.worker)
    stdout, stderr = proc.communicate(timeout=600)
    done = subprocess.CompletedProcess(command, proc.returncode, stdout, stderr)
    assert done.returncode == 0, stderr
    only_our_lines(done)  # no raylet dump, no node-death notice
    assert "in 2 shards (2 ran, 0 reused)" in stdout
    scene = sf.Scene.load("variety")
    same_usd(out, single(dataclasses.replace(scene, frames=1600), tmp_path / "single.usdc"))


GPU_FARM = """
import sys
import silkflame_warp as sf
from test_farm import varied_scene

out, variant = sys.argv[1], sys.argv[2]
for workers in (1, 2, 4):  # a whole GPU per task, then 2 and 4 tasks sharing it
    report = sf.farm.run(varied_scene(8, 60), f"{out}/w{workers}.npz", shards=4, workers=workers, device="cuda",
                         variant=variant)
    assert all(s.status == "done" for s in report.shards), report.shards
sf.farm.sweep("torch", {"stiffness": [60.0, 140.0]}, out=f"{out}/sweep", frames=40, format="npz", workers=2,
              device="cuda", variant=variant)
"""


@pytest.mark.parametrize("variant", ["auto", "reference"])
def test_on_the_gpu_shards_and_variants_equal_one_process(tmp_path, variant):
    """On a private cluster that has the GPU: whole and shared GPUs, against one process on cuda:0; bit for bit
    with the tiled kernel (auto, each point's springs summed in one order), to 1e-5 with the reference's atomics."""
    import warp as wp

    if not wp.is_cuda_available():
        pytest.skip("no CUDA device here")
    env = {**SUBPROCESS_ENV, "PYTHONPATH": os.pathsep.join([str(ROOT / "tests"), SUBPROCESS_ENV["PYTHONPATH"]])}
    env.pop("RAY_ADDRESS", None)
    done = subprocess.run([sys.executable, "-c", GPU_FARM, str(tmp_path), variant], env=env, capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]

    def agree(a, b):
        if variant == "auto":
            np.testing.assert_array_equal(a, b)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5 * np.abs(b).max())

    scene = varied_scene(8, 60)
    with np.load(simulate(sf.Simulator(scene, device="cuda:0", variant=variant), 60, out=tmp_path / "one.npz").path) \
            as one:
        for workers in (1, 2, 4):
            agree(load_npz(tmp_path / f"w{workers}.npz"), one["positions"])
    for k, record in zip((60.0, 140.0), json.loads((tmp_path / "sweep" / "index.json").read_text())["variants"]):
        single_variant = sf.Scene.load("torch", overrides={"stiffness": k, "frames": 40})
        ref = simulate(sf.Simulator(single_variant, device="cuda:0", variant=variant), 40, out=tmp_path / "v.npz")
        with np.load(tmp_path / "sweep" / record["files"]["output"]) as got, np.load(ref.path) as want:
            agree(got["positions"], want["positions"])


def test_without_ray_the_farm_says_how_to_install_it(tmp_path):
    code = ("import sys; sys.modules['ray'] = None\n"
            "from silkflame_warp.app.cli import main\n"
            f"sys.exit(main(['farm', 'run', 'torch', '--out', {str(tmp_path / 'x.usdc')!r}]))\n")
    env = SUBPROCESS_ENV
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 2
    err = [line for line in done.stderr.splitlines() if line.startswith("silkflame:")]
    assert err == [("silkflame: error: silkflame farm needs Ray: pip install 'silkflame-warp[farm]' "
                    "(from a checkout: pip install '.[farm]')")]
    assert not (tmp_path / "x.usdc").exists()


def test_scene_slice_and_overrides():
    scene = varied_scene(5, 10)
    part = scene.slice(1, 4)
    whole = scene.params.resolve(5, scene.cloth)
    assert np.array_equal(part.offsets, scene.offsets[1:4]) and np.array_equal(part.textures, scene.textures[1:4])
    for name, values in part.params.resolve(3, part.cloth).items():
        assert np.array_equal(values, whole[name][1:4]), name
    for bad in ((3, 3), (-1, 2), (0, 6)):
        with pytest.raises(ParamError, match="flame range"):
            scene.slice(*bad)
    grid = sf.Scene.load("grid144", overrides={"width": 6, "params.stiffness": 80.0, "seed": 4})
    assert grid.cloth.width == 6 and grid.seed == 4
    assert np.all(grid.params.resolve(144, grid.cloth)["stiffness"] == 80.0)
    with pytest.raises(ParamError, match="unknown field 'stifness'"):
        sf.Scene.load("torch", overrides={"stifness": 1.0})
