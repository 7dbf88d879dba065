"""The web viewer: its server, its controls acting on the live simulation, a real browser, shutdown."""

import contextlib
import logging
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
import urllib.request

import numpy as np
import pytest

pytest.importorskip("viser")

from silkflame_warp import Scene
from silkflame_warp.app.viewer import Viewer


def wait_for(condition, timeout=10.0):
    """Poll ``condition`` until it is true or ``timeout`` seconds have passed; return its last value."""
    end = time.monotonic() + timeout
    while not (result := condition()) and time.monotonic() < end:
        time.sleep(0.05)
    return result


@pytest.fixture
def viewer():
    """A started viewer of one flame on the CPU, on a free loopback port."""
    with Viewer(Scene.load("torch"), device="cpu", port=0, resolution=180) as v:
        yield v


def test_serves_its_page(viewer):
    assert viewer.url == f"http://127.0.0.1:{viewer.port}" and viewer.port > 0
    with urllib.request.urlopen(viewer.url, timeout=10) as response:
        assert response.status == 200
        assert b"<html" in response.read().lower()
    assert viewer.device_text.value == "cpu"


def test_sliders_set_the_simulation_parameters(viewer):
    changes = {"stiffness": 150.0, "damping": 0.5, "mass": 12.0, "rest_length": 1.2, "buoyancy": 8.0,
               "wind_on": 2.0, "wind_off": 3.0}
    for name, value in changes.items():
        getattr(viewer, name).value = value
    viewer.wind.value = (1.0, 0.0, -5.0)
    params = viewer.sim.params
    for name, value in changes.items():
        np.testing.assert_allclose(getattr(params, name), [value], err_msg=name)
    np.testing.assert_allclose(params.wind, [[1.0, 0.0, -5.0]])
    assert viewer.stiffness.value == 150.0


def test_an_unstable_value_is_refused_and_the_loop_goes_on(viewer):
    viewer.mass.value = 0.1
    viewer.stiffness.value = 2000.0  # explicit Euler at 10 ms needs k < about 500 N/m with 0.1 kg points
    assert "unstable" in viewer.message.content
    assert viewer.stiffness.value == 100.0 and viewer.sim.params.stiffness[0] == 100.0
    viewer.wind_on.value, viewer.wind_off.value = 0.0, 0.0  # a wind period of zero
    assert "wind period" in viewer.message.content and viewer.wind_off.value == 5.0
    viewer.run_button.value = True
    assert wait_for(lambda: viewer.sim.frame > 5)
    assert viewer._thread.is_alive()


def test_run_pause_reset(viewer):
    rest = viewer.sim.positions()
    time.sleep(0.3)
    assert viewer.sim.frame == 0 and viewer.sim_fps.value == 0 and viewer.display_fps.value == 0
    viewer.run_button.value = True
    assert viewer.running and wait_for(lambda: viewer.sim.frame >= 20)
    assert wait_for(lambda: viewer.sim_fps.value > 0, timeout=5.0)
    viewer.pause_button.value = True
    time.sleep(0.2)  # a tick in flight finishes
    frame = viewer.sim.frame
    time.sleep(0.3)
    assert viewer.sim.frame == frame and not np.array_equal(viewer.sim.positions(), rest)
    assert viewer.sim_fps.value == 0
    viewer.reset_button.value = True
    assert viewer.sim.frame == 0 and viewer.sim.time == 0.0
    np.testing.assert_array_equal(viewer.sim.positions(), rest)


def test_flame_count_and_seed_rebuild_the_scene(viewer):
    viewer.stiffness.value = 120.0
    viewer.run_button.value = True
    assert wait_for(lambda: viewer.sim.frame > 0)
    old = viewer.sim
    viewer.flames.value = "9"
    assert viewer.sim is not old and viewer.sim.n_flames == 9 and viewer.sim.frame <= 10
    np.testing.assert_allclose(viewer.sim.params.stiffness, np.full(9, 120.0))  # the controls are kept
    assert viewer.sim.scene.cloth == old.scene.cloth
    textures = viewer.sim.scene.textures.copy()
    viewer.seed.value = 5
    assert viewer.sim.scene.seed == 5 and viewer.sim.n_flames == 9
    assert not np.array_equal(viewer.sim.scene.textures, textures)


def test_flame_count_keeps_the_rest_of_the_scene(viewer):
    viewer.scene_path.value = "hearth"
    viewer.load_button.value = True
    assert viewer.sim.scene.heat
    viewer.flames.value = "4"
    assert viewer.sim.n_flames == 4 and viewer.sim.scene.heat and viewer.sim.scene.name == "hearth"


def test_load_scene_and_export(viewer, tmp_path):
    viewer.scene_path.value = "variety"
    viewer.load_button.value = True
    assert viewer.sim.n_flames == 16 and viewer.flames.value == "16"
    assert np.ptp(viewer.sim.params.stiffness) > 0  # per-flame values survive loading
    viewer.scene_path.value = "no-such-scene"
    viewer.load_button.value = True
    assert "not found" in viewer.message.content and viewer.sim.n_flames == 16
    viewer.export_path.value = str(tmp_path / "run.usda")
    viewer.export_frames.value = 5
    viewer.export_button.value = True
    assert wait_for(lambda: "wrote" in viewer.message.content, timeout=60.0), viewer.message.content
    assert (tmp_path / "run.usda").is_file()


def test_the_hand_toggle_drags_a_sphere_through_the_flames(viewer):
    viewer.hand.value = True
    assert len(viewer.sim.scene.colliders) == 1 and viewer._hand_control is not None
    span = viewer.hand_radius.min, viewer.hand_radius.max
    viewer.hand_radius.value = 2.0
    assert (viewer.hand_radius.min, viewer.hand_radius.max) == span  # the range stays while the value moves
    viewer._hand_control.position = (0.0, 5.0, -1.0)
    viewer.controller.move_hand(viewer._hand_control.position)  # what the control's on_update does on a drag
    viewer.run_button.value = True
    assert wait_for(lambda: np.allclose(viewer.sim.collider_geometry()[0], [[0.0, 5.0, -1.0]])
                    and viewer.sim.collider_geometry()[2][0] == 2.0)
    viewer.hand.value = False
    assert not viewer.sim.scene.colliders and viewer._hand_control is None


def test_carry_drags_the_chosen_flame_with_the_hands_control(viewer):
    viewer.scene_path.value = "variety"
    viewer.load_button.value = True
    bases = viewer.sim.base_poses()[0].copy()
    viewer.drag.value = 0.0
    viewer.carried_flame.value = 5
    viewer.carry.value = True
    viewer.hand.value = True
    assert viewer.controller.carried == 5 and not viewer.sim.scene.colliders and viewer._hand_control is not None
    np.testing.assert_allclose(viewer._hand_control.position, bases[5])
    assert viewer.sim.params.drag[5] > 0.0 and viewer.drag.value > 0.0  # drag came on for it, and shows
    target = bases[5] + [2.0, 1.0, 0.0]
    viewer._hand_control.position, viewer._hand_control.wxyz = tuple(target), (np.cos(0.2), 0.0, np.sin(0.2), 0.0)
    viewer.controller.move_hand(target, rotation=np.roll(viewer._hand_control.wxyz, -1))  # what a drag's on_update does
    viewer.run_button.value = True
    assert wait_for(lambda: np.allclose(viewer.sim.base_poses()[0][5], target))
    np.testing.assert_array_equal(np.delete(viewer.sim.base_poses()[0], 5, axis=0), np.delete(bases, 5, axis=0))
    np.testing.assert_allclose(np.abs(viewer.sim.base_poses()[1][5]), [0.0, np.sin(0.2), 0.0, np.cos(0.2)],
                               atol=1e-9)  # turned 0.4 rad about Y
    viewer.carry.value = False  # the hand pushes with its sphere again
    assert viewer.controller.carried is None and len(viewer.sim.scene.colliders) == 1


def find_chromium():
    return next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)


def flame_pixels(png: bytes) -> int:
    """Flame-coloured pixels of a screenshot, outside the browser's notices and the control panel."""
    import imageio.v3 as iio

    image = iio.imread(png)[..., :3].astype(int)
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    flame = (r > 180) & (g > 60) & (g < 230) & (b < 120) & (r - b > 100)
    flame[:160, :330] = False  # notices, top left
    flame[:, -340:] = False  # the controls, on the right
    return int(flame.sum())


def browser_screenshots(url, profile, size=(800, 450), timeout=60.0):
    """Open ``url`` in headless chromium and yield PNG screenshots of it, taken through its DevTools port."""
    import base64
    import json
    import re

    from websockets.sync.client import connect

    browser = subprocess.Popen(
        [find_chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--use-angle=swiftshader", "--hide-scrollbars", "--no-first-run", f"--user-data-dir={profile}",
         f"--window-size={size[0]},{size[1]}", "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0",
         url], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        end = time.monotonic() + timeout
        while (line := browser.stderr.readline()) and not (found := re.search(r"ws://127\.0\.0\.1:(\d+)/", line)):
            assert time.monotonic() < end, "chromium did not open its DevTools port"
        assert line, "chromium exited before opening its DevTools port"
        with urllib.request.urlopen(f"http://127.0.0.1:{found.group(1)}/json/list", timeout=10) as response:
            page = next(t for t in json.load(response) if t["type"] == "page")
        with connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10) as devtools:
            for n in range(1_000_000):
                assert time.monotonic() < end, "timed out"
                devtools.send(json.dumps({"id": n, "method": "Page.captureScreenshot", "params": {"format": "png"}}))
                while (reply := json.loads(devtools.recv(timeout=30))).get("id") != n:
                    pass
                yield base64.b64decode(reply["result"]["data"])
                time.sleep(0.5)
    finally:  # stop the browser and its helper processes (its own process group)
        os.killpg(browser.pid, signal.SIGTERM)
        try:
            browser.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(browser.pid, signal.SIGKILL)
            browser.wait()
        browser.stderr.close()


@pytest.mark.skipif(find_chromium() is None, reason="no chromium browser installed")
def test_a_headless_browser_shows_flames(viewer, tmp_path):
    viewer.run_button.value = True
    best = 0
    with contextlib.closing(browser_screenshots(viewer.url, tmp_path / "profile", size=(800, 600))) as shots:
        for png in shots:
            best = max(best, flame_pixels(png))
            if best > 1500:
                break
    (tmp_path / "viewer.png").write_bytes(png)
    assert best > 1500
    assert wait_for(lambda: viewer.display_fps.value > 0, timeout=5.0)
    assert wait_for(lambda: not viewer.server.get_clients(), timeout=10.0)  # the browser has gone


def test_close_leaves_no_thread_or_port_behind():
    before = set(threading.enumerate())
    v = Viewer(Scene.load("torch"), device="cpu", port=0).start()
    port = v.port
    v.run_button.value = True
    with urllib.request.urlopen(v.url, timeout=10):
        pass
    v.close()
    assert wait_for(lambda: set(threading.enumerate()) <= before), set(threading.enumerate()) - before
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))  # free again


def test_closing_cancels_a_running_export_and_says_so(tmp_path, caplog):
    """Shutting the viewer down does not wait for a long export: it is cancelled, nothing is left, and
    the log (which ``silkflame view`` prints) says so."""
    caplog.set_level(logging.WARNING, logger="silkflame_warp")
    path = tmp_path / "long.usda"
    with Viewer(Scene.load("torch"), device="cpu", port=0, resolution=180) as v:
        assert v.controller.export(path, 10**6)
    said = f"export to {path} cancelled: nothing was written"
    assert [r.getMessage() for r in caplog.records] == [said] and v.controller.message == said
    assert list(tmp_path.iterdir()) == []
