"""Directing the fire: moving and turning bases, air drag and keyed parameters, against analytic results, in
every step variant that covers the case (CPU)."""

import dataclasses
import logging

import numpy as np
import pytest
import warp as wp

import silkflame_warp as sf
from silkflame_warp.core.transforms import euler_xyz, quat_rotate

VARIANTS = ("reference", "fused", "tiled")
STILL_AIR = dict(wind=(0.0, 0.0, 0.0))


def run(scene, variant, frames, setup=None):
    sim = sf.Simulator(scene, device="cpu", variant=variant)
    assert sim.variant == variant
    if setup:
        setup(sim)
    sim.step(frames)
    return sim


def line(t_end, velocity, start=(0.0, 0.0, 0.0)):
    """Keys of a uniform motion from ``start`` at ``velocity`` until ``t_end``."""
    start = np.asarray(start, dtype=np.float64)
    return [[0.0, *start], [t_end, *(start + t_end * np.asarray(velocity))]]


@pytest.mark.parametrize("variant", VARIANTS)
def test_uniform_translation_without_drag_keeps_the_still_flames_shape(variant):
    """Galilean invariance: a base at constant velocity u, every point starting at u, is the still flame."""
    u = np.array([3.0, 0.5, -2.0])
    params = sf.FlameParams(**STILL_AIR)
    still = run(sf.Scene.grid(2, params), variant, 150)
    moving_scene = sf.Scene.grid(2, params, motion=sf.Motion(path=line(10.0, u)))
    moving = run(moving_scene, variant, 150, lambda s: s.state.v.fill_(wp.vec3(*u)))
    np.testing.assert_allclose(moving.positions(local=True), still.positions(local=True), atol=2e-4)
    np.testing.assert_allclose(moving.velocities() - u.astype(np.float32), still.velocities(), atol=2e-4)
    np.testing.assert_allclose(moving.base_poses()[0] - moving_scene.offsets, np.tile(1.5 * u, (2, 1)), atol=1e-12)


@pytest.mark.parametrize("variant", VARIANTS)
def test_constant_acceleration_is_a_constant_force(variant):
    """The equivalence principle: a base accelerating at a from rest equals a still flame under -m a on each
    point. The path keys every step at the position semi-implicit Euler reaches, so the two agree to rounding."""
    h, n, a = 0.01, 200, np.array([2.0, 0.0, -1.0])
    steps = np.arange(n + 1)
    path = np.column_stack([steps * h, (h * h * steps * (steps + 1) / 2.0)[:, None] * a])
    mass = 10.0
    moving = run(sf.Scene.grid(1, sf.FlameParams(**STILL_AIR), motion=sf.Motion(path=path.tolist())), variant, n)
    pushed = sf.FlameParams(wind=tuple(-mass * a), wind_on=1.0, wind_off=0.0)
    still = run(sf.Scene.grid(1, pushed), variant, n)
    np.testing.assert_allclose(moving.positions(local=True), still.positions(local=True), atol=2e-4)
    assert np.abs(still.positions(local=True) - sf.Simulator(sf.Scene.grid(1, sf.FlameParams(**STILL_AIR)),
                                                            device="cpu").positions(local=True)).max() > 0.05


@pytest.mark.parametrize("variant", VARIANTS)
def test_drag_settles_a_point_at_force_over_drag_relative_to_the_air(variant):
    """Springs all but off: each free point rises under buoyancy B against drag c, drifting with the air."""
    cloth = sf.Cloth(width=2, height=2)
    air = np.array([1.0, 0.0, -0.5])
    params = sf.FlameParams(stiffness=1e-9, damping=0.0, buoyancy=6.0, drag=3.0, air=tuple(air), **STILL_AIR)
    sim = run(sf.Scene.grid(1, params, cloth=cloth), variant, 4000)  # 40 s: 12 time constants m / c
    free = sim.velocities()[0, 2:]
    np.testing.assert_allclose(free, np.tile(air + [0.0, 6.0 / 3.0, 0.0], (2, 1)), atol=1e-4)


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_base_carried_through_still_air_trails_as_a_still_flame_in_a_stream(variant):
    """Both settle to one shape (to the float32 steps' stagnation, about 1e-4 m for this cloth)."""
    u = np.array([2.0, 0.0, 0.0])
    params = dict(drag=6.0, wind=(0.0, 0.0, 0.0))
    carried = run(sf.Scene.grid(1, sf.FlameParams(**params), motion=sf.Motion(path=line(100.0, u))), variant, 4000)
    stream = run(sf.Scene.grid(1, sf.FlameParams(**params, air=tuple(-u))), variant, 4000)
    trail = carried.positions(local=True)
    np.testing.assert_allclose(trail, stream.positions(local=True), atol=1e-3)
    assert trail[0, -1, 0] < -2.0  # the tip trails behind the base, against its motion (+X)


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_flame_turned_about_y_is_the_still_flame_turned(variant):
    params = sf.FlameParams(**STILL_AIR)
    still = run(sf.Scene.grid(1, params), variant, 300)
    turned = run(sf.Scene.grid(1, params, orient=[0.0, 70.0, 0.0]), variant, 300)
    want = quat_rotate(euler_xyz([0.0, 70.0, 0.0]), still.positions(local=True))
    np.testing.assert_allclose(turned.positions(local=True), still.positions(local=True), atol=1e-4)
    np.testing.assert_allclose(turned.positions() - turned.scene.offsets[:, None], want, atol=1e-4)


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_tilted_turning_base_carries_its_pinned_row_at_every_step(variant):
    rotate = [[0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 90.0, 0.0], [2.0, 30.0, 90.0, 45.0]]
    motion = sf.Motion(path=[[0.0, 0, 0, 0], [2.0, 1.0, 2.0, 3.0]], rotate=rotate, interp="smooth")
    scene = sf.Scene.grid(1, sf.FlameParams(), orient=[20.0, 0.0, 10.0], motion=motion)
    sim = sf.Simulator(scene, device="cpu", variant=variant)
    pinned = sim.model.topology.pinned
    rest = sim.model.topology.rest_points[pinned]
    for _ in range(250):  # one step a frame: every substep is looked at
        sim.step(1)
        translation, rotation = sim.base_poses()
        np.testing.assert_allclose(sim.positions()[0, pinned], translation[0] + quat_rotate(rotation[0], rest),
                                   atol=1e-5)
    assert np.isfinite(sim.positions()).all()


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_step_curve_of_the_wind_is_the_on_off_schedule_exactly(variant):
    wind = (0.0, 0.0, -10.0)
    scheduled = run(sf.Scene.grid(2, sf.FlameParams(wind=wind, wind_on=1.0, wind_off=5.0)), variant, 800)
    keys = [[0.0, *wind], [1.0, 0, 0, 0], [6.0, *wind], [7.0, 0, 0, 0]]
    keyed = run(sf.Scene.grid(2, sf.FlameParams(wind=sf.Curve.parse("wind", {"keys": keys, "interp": "step"}, 3),
                                                wind_on=1.0, wind_off=0.0)), variant, 800)
    np.testing.assert_array_equal(keyed.positions(), scheduled.positions())
    np.testing.assert_array_equal(keyed.velocities(), scheduled.velocities())


def test_a_stiffness_ramp_changes_the_period_as_the_analytic_period_at_each_moment():
    """Two free points on vertical springs: each swings at sqrt(k(t) / m) as k ramps up slowly."""
    k0, k1, ramp, mass = 100.0, 400.0, 120.0, 10.0
    cloth = sf.Cloth(width=2, height=2)
    stiffness = sf.Curve([0.0, ramp], [k0, k1], "linear")
    params = sf.FlameParams(stiffness=stiffness, damping=0.0, mass=mass, buoyancy=6.0, **STILL_AIR)
    sim = sf.Simulator(sf.Scene.grid(1, params, cloth=cloth), device="cpu", variant="fused")
    heights = []
    for _ in range(12000):
        sim.step(1)
        heights.append(sim.positions(local=True)[0, 2, 1])
    y = np.array(heights)
    t = (np.arange(len(y)) + 1) * 0.01
    peaks = np.flatnonzero((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:])) + 1
    mid, period = (t[peaks[1:]] + t[peaks[:-1]]) / 2.0, np.diff(t[peaks])
    k = np.interp(mid, [0.0, ramp], [k0, k1])
    np.testing.assert_allclose(period, 2.0 * np.pi * np.sqrt(mass / k), rtol=0.02)
    assert period[0] > 1.8 * period[-1]  # the ramp is really seen: from 1.99 s to about 0.99 s


@pytest.mark.parametrize("variant", VARIANTS)
def test_flames_with_different_motions_in_one_batch_evolve_as_alone(variant):
    motions = (sf.Motion(path=line(3.0, [4.0, 0.0, 0.0]), rotate=[[0, 0, 0, 0], [3.0, 0, 90, 0]], interp="smooth"),
               None,
               sf.Motion(rotate=[[0, 0, 0, 0], [1.0, 45, 0, 0]]))
    drag = np.array([0.5, 0.0, 1.5])
    keyed = (sf.Curve([0.0, 2.0], [6.0, 9.0]), sf.Curve([0.0], [6.0]), sf.Curve([1.0, 2.0], [4.0, 6.0], "step"))
    scene = sf.Scene.grid(3, sf.FlameParams(drag=drag, buoyancy=keyed), motion=motions, orient=[[0, 0, 0], [0, 30, 0],
                                                                                            [10, 0, 0]])
    together = run(scene, variant, 250)
    for i in range(3):
        alone = run(scene.slice(i, i + 1), variant, 250)
        np.testing.assert_array_equal(alone.positions()[0], together.positions()[i])
        np.testing.assert_array_equal(alone.positions(local=True)[0], together.positions(local=True)[i])


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_flame_carried_10_km_moves_with_the_precision_of_one_at_the_origin(variant):
    u = [250.0, 0.0, 30.0]
    here = run(sf.Scene.grid(1, sf.FlameParams(drag=1.0), motion=sf.Motion(path=line(40.0, u))), variant, 4000)
    far = sf.Scene.grid(1, sf.FlameParams(drag=1.0), motion=sf.Motion(path=line(40.0, u, start=(1e4, 0.0, 0.0))))
    there = run(far, variant, 4000)
    assert there.base_poses()[0][0, 0] == pytest.approx(2e4)
    np.testing.assert_allclose(there.positions(local=True), here.positions(local=True), atol=1e-5)


@pytest.mark.parametrize("variant", ("reference", "fused"))
def test_live_moves_are_the_keyed_line_through_the_same_poses(variant):
    path = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.0], [0.9, 0.4, -0.2], [1.2, 0.4, -0.6], [1.0, 0.2, -1.0]])
    turns = np.array([[0.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 25.0, 5.0], [0.0, 40.0, 5.0], [0.0, 45.0, 0.0]])
    frames = 0.01 * np.arange(len(path))
    scene = sf.Scene.grid(1, sf.FlameParams(drag=1.0), motion=sf.Motion(path=np.column_stack([frames, path]),
                                                                          rotate=np.column_stack([frames, turns])))
    keyed = run(scene, variant, len(path) + 3)
    live = sf.Simulator(sf.Scene.grid(1, sf.FlameParams(drag=1.0)), device="cpu", variant=variant)
    for p, r in zip(path[1:], turns[1:]):
        live.move_bases(scene.offsets[0] + p, r)
        live.step(1)
    live.step(4)
    np.testing.assert_allclose(live.positions(), keyed.positions(), atol=1e-5)
    np.testing.assert_allclose(live.base_poses()[1], keyed.base_poses()[1], atol=1e-12)


def test_a_key_that_makes_the_step_unstable_is_refused_with_its_time():
    stiff = sf.Curve([0.0, 3.0, 4.0], [100.0, 1e7, 100.0])
    with pytest.raises(sf.ParamError, match=r"unstable for flame 0 at t = 3 s"):
        sf.Scene.grid(1, sf.FlameParams(stiffness=stiff))
    light = sf.Curve([0.0, 2.0], [10.0, 1e-4], "smooth")
    with pytest.raises(sf.ParamError, match=r"at t = 2 s"):
        sf.Scene.grid(1, sf.FlameParams(mass=light))
    with pytest.raises(sf.ParamError, match=r"mass.*t = 1 s"):
        sf.Scene.grid(1, sf.FlameParams(mass=sf.Curve([0.0, 1.0], [10.0, -1.0])))


def test_scene_files_key_motion_orientation_and_curves(tmp_path):
    path = tmp_path / "shot.toml"
    path.write_text("""
frames = 50
[layout]
flames = 3
orient = { min = [0, -30, 0], max = [0, 30, 0] }
[motion]
path = [[0.0, 0, 0, 0], [1.5, 8, 2, 0], [3.0, 0, 0, 0]]
rotate = [[0.0, 0, 0, 0], [3.0, 0, 180, 0]]
interp = "smooth"
[params]
drag = 0.5
air = [1.0, 0.0, 0.0]
wind = { keys = [[0, 0, 0, 0], [2, 0, 0, -10]], interp = "smooth" }
buoyancy = { keys = [[0, 6], [1, 8]] }
""")
    scene = sf.Scene.load(path)
    assert scene.directed and scene.motion.interp == "smooth" and scene.motion.rotate.values[-1, 1] == 180.0
    assert np.all(np.abs(scene.orient[:, 1]) <= 30.0) and len(np.unique(scene.orient[:, 1])) == 3
    assert set(scene.curves()) == {"wind", "buoyancy", "path", "rotate"}
    assert sf.Scene.load(path).orient.tolist() == scene.orient.tolist()  # drawn from the seed
    sim = sf.Simulator(scene, device="cpu")
    sim.step(50)
    translation, rotation = sim.base_poses()
    np.testing.assert_allclose(translation - scene.offsets, np.tile(scene.motion.path(0.5), (3, 1)))
    for text, message in (("[motion]\nspeed = 1", "unknown key 'motion.speed'"),
                          ("[motion]\ninterp = 'step'", "motion.interp = 'step'"),
                          ("[motion]\npath = [[0, 1, 2]]", r"motion.path: keys must be a list of \[t, x, y, z\]"),
                          ("[layout]\norient = [1, 2]", "layout.orient"),
                          ("[params]\nwind = { keys = [[0, 1]] }", r"params.wind: keys must be a list of \[t, x,"),
                          ("[params]\ndrag = -1", "drag = ")):
        path.write_text(text)
        with pytest.raises(sf.ParamError, match=message):
            sf.Scene.load(path)


def test_without_direction_the_plain_kernels_run():
    scene = sf.Scene.grid(2, sf.FlameParams(), orient=[0.0, 45.0, 0.0])
    assert not scene.directed
    assert not sf.Simulator(scene, device="cpu").control.directed
    assert sf.Scene.grid(2, sf.FlameParams(drag=0.1)).directed


@pytest.mark.parametrize("variant", VARIANTS)
def test_directed_steps_on_cuda_agree_with_the_cpu(variant):
    """Every directed feature at once, on CUDA (graph replay, many frames a call and one) against the CPU."""
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    motions = (sf.Motion(path=[[0, 0, 0, 0], [1.0, 3, 1, 0], [2.0, 0, 0, 2]], rotate=[[0, 0, 0, 0], [2.0, 0, 90, 20]],
                         interp="smooth"), None, sf.Motion(rotate=[[0.5, 0, 0, 0], [1.5, 30, 0, 0]]))
    wind = sf.Curve([0.0, 0.5, 1.5], [[0, 0, 0], [0, 0, -10], [3, 0, 0]], "smooth")
    scene = sf.Scene.grid(3, sf.FlameParams(drag=[0.5, 1.0, 2.0], wind=wind, wind_on=1.0, wind_off=0.0),
                          motion=motions, orient=[0.0, 20.0, 0.0], substeps=4, frame_dt=0.02)
    gpu, cpu = (sf.Simulator(scene, device=d, variant=variant) for d in ("cuda:0", "cpu"))
    assert gpu.variant == variant
    for frames in (1, 1, 30, 1, 60):
        gpu.step(frames)
        cpu.step(frames)
        np.testing.assert_allclose(gpu.positions(), cpu.positions(), atol=2e-3)
        np.testing.assert_allclose(gpu.positions(local=True), cpu.positions(local=True), atol=2e-3)
    gpu.move_bases([1.0, 2.0, 3.0], [0.0, 45.0, 0.0], flames=[1])
    cpu.move_bases([1.0, 2.0, 3.0], [0.0, 45.0, 0.0], flames=[1])
    gpu.step(10)
    cpu.step(10)
    np.testing.assert_allclose(gpu.positions(), cpu.positions(), atol=2e-3)


def test_live_parameter_curves_replace_and_are_replaced():
    scene = sf.Scene.grid(2, sf.FlameParams(**STILL_AIR))
    sim = sf.Simulator(scene, device="cpu", variant="fused")
    sim.step(10)
    assert not sim.control.directed
    ramp = sf.Curve([0.1, 0.3], [6.0, 12.0])  # from the simulator's time, 0.1 s now
    sim.set_params(buoyancy=ramp, damping=0.5)
    assert sim.control.directed and sim.params.buoyancy is ramp and sim.params.damping.tolist() == [0.5, 0.5]
    keyed = sim.copy()
    sim.step(40)
    keyed.step(40)
    np.testing.assert_array_equal(keyed.positions(), sim.positions())
    plain = sf.Simulator(scene, device="cpu", variant="fused")
    plain.step(10)
    plain.set_params(buoyancy=12.0, damping=0.5)
    plain.step(40)
    assert np.abs(plain.positions() - sim.positions()).max() > 1e-3  # the ramp took 0.2 s to get there
    sim.set_params(buoyancy=6.0)
    assert not sim.control.directed and isinstance(sim.params.buoyancy, np.ndarray)
    with pytest.raises(sf.ParamError, match=r"unstable .* at t = 0.5 s"):
        sim.set_params(stiffness=sf.Curve([0.0, 0.5], [100.0, 1e8]))
    assert sim.params.stiffness.tolist() == [100.0, 100.0]


def test_a_flame_too_large_for_the_directed_tiled_kernel_is_stepped_by_the_fused_one(caplog):
    """The directed tiled kernels keep a table of their steps' inputs in shared memory beside the flame: a
    cloth that fits the plain kernel but not that steps fused once it is directed, from the start or
    from a live edit, as the fused variant steps it."""
    from silkflame_warp.kernels.tiled import TiledStepper

    cpu = wp.get_device("cpu")
    assert TiledStepper.fits(845, cpu, directed=True) and not TiledStepper.fits(846, cpu, directed=True)
    assert TiledStepper.fits(942, cpu) and not TiledStepper.fits(943, cpu)
    scene = sf.Scene.grid(2, cloth=sf.Cloth(width=30, height=30))  # 900 points
    assert sf.Simulator(scene, device="cpu", variant="tiled").variant == "tiled"
    assert sf.Simulator(dataclasses.replace(scene, params=dataclasses.replace(scene.params, drag=0.5)), device="cpu",
                        variant="tiled").variant == "fused"
    live, fused = (sf.Simulator(scene, device="cpu", variant=v) for v in ("tiled", "fused"))
    for sim in (live, fused):
        sim.step(3)
        with caplog.at_level(logging.INFO, logger="silkflame_warp"):
            sim.set_params(drag=0.5)
            sim.step(5)
    assert live.variant == "fused" and any("does not fit" in r.getMessage() for r in caplog.records)
    np.testing.assert_array_equal(live.positions(local=True), fused.positions(local=True))
