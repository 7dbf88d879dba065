"""The model's physics, on every device: springs, external forces, integration, batching."""

import gc

import numpy as np
import pytest
import warp as wp

from silkflame_warp import Cloth, FlameParams, NumpySimulator, ParamError, Scene, Simulator, Topology
from silkflame_warp.core.stability import max_stable_dt
from silkflame_warp.kernels import launch_eval_spring_forces
from silkflame_warp.sim.simulator import VARIANTS

CALM = dict(buoyancy=0.0, wind=(0.0, 0.0, 0.0))
ALL_VARIANTS = pytest.mark.parametrize("variant", VARIANTS)


def top_row_oscillation(device, k, c, m, frames, dt=0.01, lift=0.3):
    """A 2 x 2 cloth whose free top row is lifted and let go: two masses on vertical springs.

    The top row moves as one, so its horizontal spring never stretches and each top point is a
    single mass on a single spring. Returns the lift of the top row after each frame.
    """
    scene = Scene.grid(1, FlameParams(stiffness=k, damping=c, mass=m, **CALM),
                       cloth=Cloth(width=2, height=2), frame_dt=dt)
    sim = Simulator(scene, device=device)
    x = sim.positions(local=True)
    x[0, 2:, 1] += lift
    sim.state.x.assign(x)
    heights = []
    for _ in range(frames):
        sim.step()
        heights.append(sim.positions(local=True)[0, 2:, 1] - 1.0)
    heights = np.array(heights)
    np.testing.assert_array_equal(heights[:, 0], heights[:, 1])  # the two sides move together
    return heights[:, 0]


def crossings(signal):
    """Fractional sample indices where ``signal`` crosses zero going down."""
    i = np.flatnonzero((signal[:-1] > 0) & (signal[1:] <= 0))
    return i + signal[i] / (signal[i] - signal[i + 1])


def test_spring_oscillates_at_analytic_period(device):
    k, m, dt = 100.0, 10.0, 0.01
    lift = top_row_oscillation(device, k, 0.0, m, frames=1500, dt=dt)
    period = np.diff(crossings(lift)).mean() * dt
    assert period == pytest.approx(2 * np.pi * np.sqrt(m / k), rel=1e-3)
    # undamped semi-implicit Euler keeps the amplitude
    assert np.abs(lift).max() == pytest.approx(0.3, rel=2e-3)
    assert np.abs(lift[-300:]).max() == pytest.approx(0.3, rel=2e-3)


def test_damped_spring_decays_at_analytic_rate(device):
    k, c, m, dt = 100.0, 2.0, 10.0, 0.01
    lift = top_row_oscillation(device, k, c, m, frames=1500, dt=dt)
    gamma = c / (2 * m)
    omega = np.sqrt(k / m - gamma**2)
    assert np.diff(crossings(lift)).mean() * dt == pytest.approx(2 * np.pi / omega, rel=1e-3)
    peaks = np.flatnonzero((lift[1:-1] > lift[:-2]) & (lift[1:-1] >= lift[2:])) + 1
    ratio = lift[peaks[4]] / lift[peaks[0]]
    expected = np.exp(-gamma * (peaks[4] - peaks[0]) * dt)
    assert ratio == pytest.approx(expected, rel=1e-2)


def test_internal_forces_sum_to_zero(device, rng):
    scene = Scene.grid(3, FlameParams(stiffness=[50.0, 100.0, 300.0], damping=[0.0, 0.5, 3.0]),
                       cloth=Cloth(width=6, height=5, shear=True, flexion=True))
    sim = Simulator(scene, device=device, variant="reference")  # the variant with the per-spring kernel
    x = sim.positions(local=True) + rng.normal(0.0, 0.3, (3, 30, 3)).astype(np.float32)
    v = rng.normal(0.0, 2.0, (3, 30, 3)).astype(np.float32)
    sim.state.x.assign(x)
    sim.state.v.assign(v)
    sim.state.f.zero_()
    launch_eval_spring_forces(sim.model, sim.state, sim.control)
    f = sim.state.f.numpy().astype(np.float64)
    scale = np.abs(f).sum(axis=(1, 2))
    assert (scale > 1.0).all()
    np.testing.assert_allclose(f.sum(axis=1) / scale[:, None], 0.0, atol=1e-6)
    torque = np.cross(x.astype(np.float64), f).sum(axis=1)  # central forces: no net torque either
    np.testing.assert_allclose(torque / scale[:, None], 0.0, atol=1e-5)




@ALL_VARIANTS
def test_pinned_row_never_moves(device, variant):
    scene = Scene.load("variety")
    sim = Simulator(scene, device=device, variant=variant)
    rest = sim.positions()
    pinned = sim.model.topology.pinned
    sim.step(400)
    after = sim.positions()
    np.testing.assert_array_equal(after[:, pinned], rest[:, pinned])
    np.testing.assert_array_equal(sim.velocities()[:, pinned], 0.0)
    assert np.abs(after[:, ~pinned] - rest[:, ~pinned]).max() > 1.0  # and the rest of it does


def test_wind_schedule_is_exact_at_boundaries(device, wind_gates):
    gates, _ = wind_gates(device, 1300)  # default: on 1 s, off 5 s, 10 ms frames
    expected = (np.arange(1300) % 600) < 100
    np.testing.assert_array_equal(gates, expected)
    # the same rule in the NumPy reference
    ref = NumpySimulator(Scene.grid(1))
    np.testing.assert_array_equal([ref.wind_on(s)[0] for s in range(1300)], expected)


def test_wind_phase_and_timings(device, wind_gates):
    gates, _ = wind_gates(device, 1000, wind_on=0.25, wind_off=0.5, phase=0.5)
    t = np.arange(1000) * 0.01 + 0.5
    expected = np.round(np.mod(t, 0.75), 6) < 0.25
    np.testing.assert_array_equal(gates, expected)
    assert not wind_gates(device, 50, wind_on=0.0)[0].any()
    assert wind_gates(device, 50, wind_off=0.0)[0].all()


@ALL_VARIANTS
def test_flames_are_independent_of_batch_and_position(device, variant):
    params = dict(stiffness=120.0, buoyancy=7.0, wind=(2.0, 0.0, -9.0), phase=0.7, mass=9.0, damping=0.2)
    alone = Simulator(Scene.grid(1, FlameParams(**params)), device=device, variant=variant)
    others = FlameParams(**{k: [v if not isinstance(v, tuple) else v] * 5 for k, v in params.items()})
    others.buoyancy = [3.0, 4.0, 7.0, 11.0, -2.0]
    others.stiffness = [60.0, 200.0, 120.0, 90.0, 150.0]
    offsets = np.array([[0, 0, 0], [12, 0, 0], [5.0e4, 0.0, -3.0e4], [24, 0, 0], [36, 0, 0]])
    batch = Simulator(Scene(offsets=offsets, params=others), device=device, variant=variant)
    alone.step(300)
    batch.step(300)
    mine = batch.positions(local=True)[2]
    np.testing.assert_allclose(mine, alone.positions(local=True)[0], rtol=0, atol=2e-5)
    if device == "cpu" or variant != "reference":  # no atomics in any order: bit for bit, however far away
        np.testing.assert_array_equal(mine, alone.positions(local=True)[0])
    world = batch.positions()[2]
    np.testing.assert_allclose(world - offsets[2], mine, atol=0.02)  # float32 output at 5e4 m: ~4 mm
    heights = batch.positions(local=True)[:, :, 1].max(axis=1)
    assert heights[3] > heights[2] > heights[0] and heights[4] < 9.0  # buoyancy per flame took effect


@pytest.mark.parametrize("scene_name,cloth", [
    ("torch", None),
    ("variety", None),
    ("grid144", Cloth(width=7, height=9, spacing=0.7, shear=True, flexion=True)),
])
def test_warp_matches_float64_numpy_reference(device, scene_name, cloth):
    scene = Scene.load(scene_name)
    if cloth is not None:
        scene = Scene(offsets=scene.offsets[:9], cloth=cloth,
                      params=FlameParams(shear_stiffness=40.0, flexion_stiffness=15.0, phase=np.linspace(0, 5, 9)))
    sim = Simulator(scene, device=device)
    ref = NumpySimulator(scene)
    for _ in range(4):
        sim.step(50)
        ref.step(50)
        x, x_ref = sim.positions(local=True), ref.positions(local=True)
        scale = np.abs(x_ref).max()
        np.testing.assert_allclose(x, x_ref, rtol=1e-4, atol=1e-4 * scale)
    v, v_ref = sim.velocities(), ref.v
    np.testing.assert_allclose(v, v_ref, rtol=1e-4, atol=1e-4 * np.abs(v_ref).max())
    assert np.abs(x_ref - ref.topology.rest_points).max() > 0.5  # it moved: the comparison means something


@ALL_VARIANTS
def test_set_params_takes_effect_next_frame_without_rebuild(device, variant):
    scene = Scene.grid(3, FlameParams(phase=[0.0, 2.0, 4.0]))
    sim = Simulator(scene, device=device, variant=variant)
    ref = NumpySimulator(scene)
    sim.step(80)
    ref.step(80)
    arrays = (sim.control.buoyancy.ptr, sim.state.x.ptr)
    sim.set_params(buoyancy=np.array([6.0, 12.0, 1.0]), wind=(5.0, 0.0, 0.0), stiffness=150.0)
    ref.set_params(buoyancy=np.array([6.0, 12.0, 1.0]), wind=(5.0, 0.0, 0.0), stiffness=150.0)
    sim.step(120)
    ref.step(120)
    assert (sim.control.buoyancy.ptr, sim.state.x.ptr) == arrays
    np.testing.assert_allclose(sim.positions(), ref.positions(), rtol=1e-4, atol=2e-3)
    np.testing.assert_array_equal(sim.params.buoyancy, [6.0, 12.0, 1.0])
    np.testing.assert_array_equal(sim.params.wind, [[5.0, 0.0, 0.0]] * 3)


def test_reset_restores_rest_and_repeats_the_run(device):
    sim = Simulator(Scene.load("variety"), device=device)
    rest = sim.positions()
    sim.step(150)
    first = sim.positions()
    sim.reset()
    assert sim.time == 0.0 and sim.frame == 0
    np.testing.assert_array_equal(sim.positions(), rest)
    sim.step(150)
    np.testing.assert_allclose(sim.positions(), first, rtol=0, atol=1e-5)
    assert sim.time == pytest.approx(1.5)


STIFF = FlameParams(stiffness=5000.0, shear_stiffness=2000.0, flexion_stiffness=1000.0, damping=5.0, mass=1.0,
                    **CALM)
STIFF_CLOTH = Cloth(width=6, height=6, shear=True, flexion=True)


def test_unstable_time_step_is_refused_with_the_substeps_needed():
    with pytest.raises(ParamError, match=r"unstable for flame 0 .*substeps >= 2") as err:
        Scene.grid(1, STIFF, cloth=STIFF_CLOTH)
    assert "stiffness=5000" in str(err.value)
    Scene.grid(1, STIFF, cloth=STIFF_CLOTH, substeps=2)  # the advice works
    sim = Simulator(Scene.grid(2), device="cpu")
    with pytest.raises(ParamError, match="unstable for flame 1"):
        sim.set_params(stiffness=[100.0, 1e6])
    np.testing.assert_array_equal(sim.params.stiffness, [100.0, 100.0])  # rejected: nothing changed


def test_stable_time_step_bound_holds(device, rng):
    """Just under the refused step, a strongly perturbed stiff cloth stays bounded."""
    topology = Topology.build(STIFF_CLOTH)
    limit = float(max_stable_dt(topology, STIFF.resolve(1, STIFF_CLOTH))[0])
    sim = Simulator(Scene.grid(1, STIFF, cloth=STIFF_CLOTH, frame_dt=0.97 * limit), device=device)
    x = sim.positions(local=True) + rng.normal(0, 0.2, (1, 36, 3)).astype(np.float32)
    x[:, topology.pinned] = topology.rest_points[topology.pinned]
    sim.state.x.assign(x)
    sim.step(3000)
    assert np.abs(sim.positions(local=True)).max() < 20.0


@ALL_VARIANTS
def test_nonfinite_positions_name_flame_and_frame(device, variant):
    from silkflame_warp import SimulationError

    sim = Simulator(Scene.grid(4), device=device, variant=variant)
    sim.step(10)
    x = sim.positions(local=True)
    x[2, 55] = np.nan
    sim.state.x.assign(x)
    with pytest.raises(SimulationError, match=r"flame 2 .*frame 11\b"):
        sim.step(5)  # on the CPU this call raises; on CUDA the read-back below (or the next call) does
        sim.positions()


@ALL_VARIANTS
def test_a_failure_is_carried_by_copy_and_cleared_by_reset(device, variant):
    from silkflame_warp import SimulationError

    sim = Simulator(Scene.grid(3), device=device, variant=variant)
    x = sim.positions(local=True)
    x[1, 40] = np.inf
    sim.state.x.assign(x)
    with pytest.raises(SimulationError, match=r"flame 1 .*frame 1\b"):
        sim.step(1)
        sim.positions()
    twin = sim.copy()
    with pytest.raises(SimulationError, match=r"flame 1 .*frame 1\b"):
        twin.step(1)  # on CUDA the copied flag is seen before stepping, on the CPU after
    sim.reset()
    sim.step(3)
    assert np.isfinite(sim.positions()).all() and sim.frame == 3


def test_cuda_graph_replays_the_same_frames():
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    scene = Scene.load("variety")
    gpu, cpu = Simulator(scene, device="cuda:0", variant="reference"), Simulator(scene, device="cpu")
    for _ in range(3):
        gpu.step(40)
        cpu.step(40)
        np.testing.assert_allclose(gpu.positions(), cpu.positions(), rtol=1e-4, atol=1e-3)
    assert gpu.stepper._graph is not None


def test_returned_arrays_are_snapshots(device):
    sim = Simulator(Scene.grid(1), device=device)
    x, v, world = sim.positions(local=True), sim.velocities(), sim.positions()
    sim.step(20)
    np.testing.assert_array_equal(x, sim.model.topology.rest_points[None])
    np.testing.assert_array_equal(v, 0.0)
    np.testing.assert_array_equal(world, sim.model.topology.rest_points[None])


@ALL_VARIANTS
def test_world_positions_are_local_plus_offset_rounded_once(device, variant):
    offsets = np.array([[0.0, 0.0, 0.0], [12345.678, -3.25, 1e6 + 0.1], [-7e4, 2.0, 0.5]])
    sim = Simulator(Scene(offsets=offsets), device=device, variant=variant)
    sim.step(37)
    local = sim.positions(local=True)
    expected = (local.astype(np.float64) + offsets[:, None, :]).astype(np.float32)
    np.testing.assert_array_equal(sim.positions(), expected)
    np.testing.assert_array_equal(sim.positions(local=True), local)  # the read-back buffer is not shared out


def test_a_read_back_larger_than_the_lending_bound_is_copied_alike(monkeypatch):
    """On CUDA a read-back of more than LEND_BYTES lends no buffer: every read is a copy of the one pinned buffer
    the device writes, the same numbers as a lent read, and a kept frame stays as it was read."""
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    from silkflame_warp.core import memory

    offsets = np.array([[float(i) * 1e4, -3.25 * i, 0.5] for i in range(8)])
    lent, copied = (Simulator(Scene(offsets=offsets), device="cuda:0") for _ in range(2))
    expected = []
    for _ in range(2):
        lent.step(37)
        expected.append(lent.positions().copy())
    monkeypatch.setattr(memory, "LEND_BYTES", lent.positions().nbytes - 1)
    kept = []
    for frame in expected:
        copied.step(37)
        kept.append(copied.positions())
        np.testing.assert_array_equal(kept[-1], frame)
        assert kept[-1].flags.owndata  # a copy
    np.testing.assert_array_equal(kept[0], expected[0])
    np.testing.assert_array_equal(expected[1], (copied.positions(local=True).astype(np.float64)
                                                + offsets[:, None, :]).astype(np.float32))


def test_a_small_read_back_lends_its_buffers_and_never_writes_one_an_array_holds():
    """On CUDA ``positions()`` returns the pinned memory the device wrote, not a copy; that memory is written
    again only once no array (nor any view or buffer of one) holds it, and with every lent buffer held a
    read is copied: each frame a caller keeps stays as it was read."""
    if not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    from silkflame_warp.core.memory import LENT_BUFFERS

    offsets = np.array([[0.0, 0.0, 0.0], [12345.678, -3.25, 0.5]])
    sim, twin = (Simulator(Scene(offsets=offsets), device="cuda:0") for _ in range(2))
    kept, as_read = [], []
    for _ in range(LENT_BUFFERS + 3):
        sim.step(3)
        twin.step(3)
        kept.append(sim.positions())
        as_read.append(twin.positions().copy())
        np.testing.assert_array_equal(kept[-1], as_read[-1])
    for a, b in zip(kept, as_read):
        np.testing.assert_array_equal(a, b)  # none written since
    starts = [a.__array_interface__["data"][0] for a in kept]
    assert len(set(starts)) == len(kept)
    lent = starts[:LENT_BUFFERS]
    view = kept[0][1]  # the first buffer stays held through a view of it
    memory_of_second = memoryview(kept[1])  # and the second through a buffer of its array
    kept.clear()
    seen = set()
    for _ in range(4):
        sim.step(1)
        twin.step(1)
        x = sim.positions()
        np.testing.assert_array_equal(x, twin.positions())
        seen.add(x.__array_interface__["data"][0])
        del x  # free again before the next read
    assert seen == {lent[2]}  # the one lent buffer no array holds, read into each time without a copy
    del sim
    gc.collect()  # the simulator and its read-backs gone, what the caller holds of them stays
    np.testing.assert_array_equal(view, as_read[0][1])
    np.testing.assert_array_equal(np.asarray(memory_of_second), as_read[1])
