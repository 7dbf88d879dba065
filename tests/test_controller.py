"""The viewer's controller, without a browser or viser: run, pause, reset, parameters, rebuilds, hand, export."""

import numpy as np
import pytest

from silkflame_warp import Scene, Simulator
from silkflame_warp.app.controller import ViewerController


@pytest.fixture
def torch():
    messages = []
    control = ViewerController(Scene.load("torch"), device="cpu", say=lambda text, error: messages.append(text))
    control.messages = messages
    yield control
    control.close()


def test_run_pause_reset_and_real_time_ticks(torch):
    rest = torch.sim.positions()
    assert torch.tick(0.5) == 0 and torch.sim.frame == 0  # paused: nothing moves
    torch.run()
    assert torch.tick(0.1) == 10 and torch.sim.frame == 10  # 10 ms frames in real time
    assert torch.tick(5.0) == 10  # at most a tenth of a second per tick
    assert torch.tick(0.004) == 0 and torch.tick(0.007) == 1  # what is owed carries over
    torch.pause()
    assert torch.tick(0.1) == 0 and torch.sim.frame == 21
    assert not np.array_equal(torch.sim.positions(), rest)
    torch.reset()
    assert torch.sim.frame == 0 and torch.message.startswith("reset")
    np.testing.assert_array_equal(torch.sim.positions(), rest)


def test_parameters_are_set_or_refused(torch):
    assert torch.set_param("stiffness", 150.0, "Spring constant (N/m)")
    np.testing.assert_allclose(torch.sim.params.stiffness, [150.0])
    assert torch.message == "Spring constant (N/m): 150.0"
    torch.set_param("mass", 0.1)
    assert not torch.set_param("stiffness", 2000.0)  # unstable at 10 ms with 0.1 kg points
    assert "unstable" in torch.message and torch.sim.params.stiffness[0] == 150.0


def test_flame_count_seed_and_scene_files_rebuild(torch):
    rebuilt = []
    control = ViewerController(Scene.load("hearth"), device="cpu", on_rebuild=rebuilt.append)
    control.set_param("buoyancy", 4.5)
    assert control.set_flames(4) and rebuilt == [True]
    assert control.sim.n_flames == 4 and control.sim.scene.heat and control.sim.scene.name == "hearth"
    np.testing.assert_allclose(control.sim.params.buoyancy, 4.5)  # the controls are kept
    textures = control.sim.scene.textures.copy()
    assert control.set_seed(5) and rebuilt == [True, False]
    assert control.sim.scene.seed == 5 and not np.array_equal(control.sim.scene.textures, textures)
    old = control.sim
    assert not control.load("no-such-scene") and "not found" in control.message and control.sim is old
    assert control.load("variety") and control.sim.n_flames == 16


def test_a_moved_hand_pushes_the_cloth(torch):
    torch.run()
    for _ in range(5):
        torch.tick(0.1)
    before = torch.sim.copy()  # the same run without the hand
    x = torch.sim.positions()
    torch.set_hand(True)
    assert torch.sim.frame == 50 and torch.sim.variant == "reference" and len(torch.sim.scene.colliders) == 1
    np.testing.assert_array_equal(torch.sim.positions(), x)  # the flames keep their state
    centre, radius = torch.hand
    assert centre[2] - radius > x[0, :, 2].max()  # it appears clear of the cloth, in front of it
    torch.set_hand_radius(1.5)
    for k in range(1, 31):  # sweep it back through the flame's plane, 2 frames a tick
        torch.move_hand(centre + np.array([0.0, 0.0, -6.0 * k / 30]))
        torch.tick(0.02)
        before.step(2)
    a, b, r = torch.sim.collider_geometry()
    np.testing.assert_allclose(a[0], centre + [0.0, 0.0, -6.0]) and np.testing.assert_array_equal(r, [1.5])
    pushed, free = torch.sim.positions()[0], ~torch.sim.model.topology.pinned
    assert (np.linalg.norm(pushed[free] - a[0], axis=1) >= 1.5 - 1e-4).all()  # none inside it
    behind = before.positions()[0]
    back = pushed[free, 2] - behind[free, 2]
    assert back.min() < -2.0 and back.mean() < -0.1  # the cloth it met went back, away from the hand
    torch.set_hand(False)
    assert torch.hand is None and not torch.sim.scene.colliders and torch.sim.frame == 110
    np.testing.assert_array_equal(torch.sim.positions()[0], pushed)


def test_export_checks_its_path_first_and_starts_where_the_run_is(torch, tmp_path):
    from pxr import Usd, UsdGeom

    for path, frames in ((tmp_path / "x.abc", 5), (tmp_path / "x.usda", 0), ("/proc/no/x.usda", 5),
                         (tmp_path, 5)):
        assert not torch.export(path, frames) and torch.export_thread is None
        assert torch.message.startswith("not exported")
    control = ViewerController(Scene.load("torch_sphere"), device="cpu")
    control.sim.step(230)  # the sphere mid-way through the flame
    assert control.export(tmp_path / "deep" / "mid.usda", 10)
    control.export_thread.join(60.0)
    assert control.message.startswith("wrote") and "t = 2.3 s" in control.message, control.message
    stage = Usd.Stage.Open(str(tmp_path / "deep" / "mid.usda"))
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    expected = Simulator(Scene.load("torch_sphere"), device="cpu")
    expected.step(230)
    for frame in range(11):
        np.testing.assert_array_equal(np.array(mesh.GetPointsAttr().Get(frame)), expected.positions(local=True)[0])
        expected.step()
    assert control.sim.frame == 230  # the running simulation was not touched


def test_close_finishes_the_export_or_says_it_cancelled_it(torch, tmp_path):
    path = tmp_path / "torch.usda"
    assert torch.export(path, 200)
    assert torch.close()  # waits for the export: the file is written
    assert path.is_file() and torch.messages[-1] == f"wrote {path}: 201 frames from t = 0 s"
    before = path.read_bytes()
    assert torch.export(path, 10**6)
    assert not torch.close(timeout=0.0)  # cancelled at once
    assert torch.messages[-1] == f"export to {path} cancelled: nothing was written"
    assert path.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [path.name, f"{path.name}.assets"])
    assert torch.close()  # nothing running


def test_hold_file_refuses_a_file_without_side_files(tmp_path):
    from silkflame_warp import ParamError
    from silkflame_warp.app.controller import hold_file

    with pytest.raises(ParamError, match=r"hold .*x\.npz: unknown kind of file '\.npz'"):
        hold_file(tmp_path / "x.npz")


def test_the_hand_carries_the_chosen_flame_which_trails():
    """Carrying flame 1 to the right at 3 m/s: its base goes where the hand goes, the other bases stay, drag
    comes on for it alone, and its tip lags behind, as a still flame's does not; then the hand turns it."""
    from silkflame_warp import Cloth, FlameParams
    from silkflame_warp.app.controller import CARRY_DRAG
    from silkflame_warp.core.transforms import euler_xyz

    control = ViewerController(Scene.grid(4, FlameParams(wind=(0.0, 0.0, 0.0)), cloth=Cloth(width=4, height=6)),
                               device="cpu")
    bases = control.sim.base_poses()[0].copy()
    assert not control.set_hand(True, carry=4) and "carry = 4: must be a flame index 0..3" in control.message
    assert control.set_hand(True, carry=1) and control.carried == 1 and control.hand is None
    np.testing.assert_array_equal(control.grip[0], bases[1])
    np.testing.assert_array_equal(control.sim.params.drag, [0.0, CARRY_DRAG, 0.0, 0.0])
    control.run()
    for k in range(1, 21):  # 5 frames a tick
        control.move_hand(bases[1] + [0.15 * k, 0.0, 0.0])
        control.tick(0.05)
    moved = control.sim.base_poses()[0]
    np.testing.assert_allclose(moved[1], bases[1] + [3.0, 0.0, 0.0], rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(np.delete(moved, 1, axis=0), np.delete(bases, 1, axis=0))
    world = control.sim.positions()
    tip = control.sim.model.topology.n_points - 1  # a corner of the top row
    lag = (world[:, tip, 0] - moved[:, 0]) - (world[0, tip, 0] - moved[0, 0])  # against flame 0's, still
    assert lag[1] < -0.5 and np.abs(lag[[2, 3]]).max() < 1e-5
    turn = euler_xyz([0.0, 0.0, 20.0])
    control.move_hand(bases[1] + [3.0, 0.0, 0.0], rotation=turn)
    control.tick(0.05)
    rotation = control.sim.base_poses()[1][1]
    np.testing.assert_allclose(rotation * np.sign(rotation[3]), turn, atol=1e-12)
    control.set_hand(False)
    assert control.carried is None and control.grip is None
    control.tick(0.05)
    np.testing.assert_allclose(control.sim.base_poses()[0][1], bases[1] + [3.0, 0.0, 0.0], atol=1e-12)  # it stays


def test_reset_grips_the_carried_flame_where_the_scene_puts_it(torch):
    torch.set_hand(True, carry=0)
    torch.run()
    torch.move_hand([2.0, 1.0, 0.0])
    torch.tick(0.05)
    torch.reset()
    np.testing.assert_array_equal(torch.sim.base_poses()[0], torch.sim.scene.offsets)
    np.testing.assert_array_equal(torch.grip[0], torch.sim.scene.offsets[0])
    torch.tick(0.05)
    np.testing.assert_array_equal(torch.sim.base_poses()[0], torch.sim.scene.offsets)  # the hand holds it there
