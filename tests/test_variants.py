"""The fused and tiled step variants against the reference kernels and the float64 NumPy reference."""

import logging

import numpy as np
import pytest
from silkflame_warp.kernels import FusedStepper, TiledStepper

from silkflame_warp import Cloth, FlameParams, NumpySimulator, ParamError, Scene, Simulator


def close(x, x_ref, rtol=1e-4):
    """Agreement within ``rtol`` of the values and of their largest magnitude."""
    np.testing.assert_allclose(x, x_ref, rtol=rtol, atol=rtol * np.abs(x_ref).max())


def same(a, b):
    """The variants sum each point's springs in different orders: within 1e-5."""
    close(a, b, rtol=1e-5)


FAST = pytest.mark.parametrize("variant", ["fused", "tiled"])


def shear_flexion_scene():
    """Nine flames of a shear + flexion cloth, every parameter that matters different per flame."""
    n = 9
    params = FlameParams(stiffness=np.linspace(60.0, 140.0, n), shear_stiffness=40.0, flexion_stiffness=15.0,
                         damping=np.linspace(0.0, 0.4, n), buoyancy=np.linspace(2.0, 8.0, n),
                         wind=(3.0, 0.0, -6.0), phase=np.linspace(0.0, 5.0, n), rest_length=np.linspace(0.6, 0.8, n))
    return Scene(offsets=Scene.load("grid144").offsets[:n], params=params, substeps=2,
                 cloth=Cloth(width=7, height=9, spacing=0.7, shear=True, flexion=True))


SCENES = {"torch": lambda: Scene.load("torch"), "variety": lambda: Scene.load("variety"),
          "shear_flexion": shear_flexion_scene}


@FAST
@pytest.mark.parametrize("name", sorted(SCENES))
def test_variant_matches_reference_kernels_and_float64_numpy(device, variant, name):
    scene = SCENES[name]()
    fast = Simulator(scene, device=device, variant=variant)
    reference = Simulator(scene, device=device, variant="reference")
    numpy_ref = NumpySimulator(scene)
    assert fast.variant == variant
    for frames in (50, 1, 49, 100):  # 200 frames, in calls of several sizes, odd and even step counts
        fast.step(frames)
        reference.step(frames)
        numpy_ref.step(frames)
        x = fast.positions(local=True)
        same(x, reference.positions(local=True))
        close(x, numpy_ref.positions(local=True))
    same(fast.velocities(), reference.velocities())
    close(fast.velocities(), numpy_ref.v)
    assert int(fast.state.clock.numpy()[0]) == 200 * scene.substeps
    assert fast.frame == 200 and fast.time == pytest.approx(200 * scene.frame_dt)
    assert np.abs(numpy_ref.x - numpy_ref.topology.rest_points).max() > 0.5  # it moved


@FAST
def test_wind_schedule_is_exact_at_boundaries(device, variant):
    """Frame by frame the wind is wholly on or off, on the same frames as the reference path."""
    wind, frames = 20.0, 1300
    scene = Scene.grid(1, FlameParams(stiffness=1e-9, damping=0.0, buoyancy=0.0, wind=(0.0, 0.0, wind), mass=2.0),
                       cloth=Cloth(width=2, height=2))
    sim = Simulator(scene, device=device, variant=variant)
    vz = []
    for _ in range(frames):
        sim.step()
        vz.append(sim.velocities()[0, 3, 2])
    dv = np.diff(np.concatenate([[0.0], vz])) / (wind / 2.0 * scene.frame_dt)
    np.testing.assert_allclose(dv, np.round(dv), atol=1e-3)
    np.testing.assert_array_equal(np.round(dv).astype(bool), (np.arange(frames) % 600) < 100)
    # all the frames in one call: the steps' clock readings inside the launch are the same
    once = Simulator(scene, device=device, variant=variant)
    reference = Simulator(scene, device=device, variant="reference")
    once.step(frames)
    reference.step(frames)
    same(once.velocities(), reference.velocities())
    np.testing.assert_array_equal(once.velocities(), sim.velocities())


def test_slices_of_flames_step_alike(device):
    """However the flames are split into launches, every flame steps the same."""
    scene = Scene.load("variety")
    sims = [Simulator(scene, device=device, variant="fused") for _ in range(2)]
    sims[1]._stepper = FusedStepper(sims[1].model, sims[1].state, scene.sim_dt, workers=3)
    assert sims[1]._stepper.workers == (3 if device == "cpu" else 1)
    for sim in sims:
        sim.step(150)
    np.testing.assert_array_equal(sims[0].positions(local=True), sims[1].positions(local=True))


def test_tiled_block_size_does_not_change_results(device):
    """One lane per point or several points per lane: each point sums the same springs in the same order."""
    if device == "cpu":
        pytest.skip("the CPU runs one lane per block, whatever the block size")
    scene = shear_flexion_scene()  # 63 points
    sims = [Simulator(scene, device=device, variant="tiled") for _ in range(3)]
    assert sims[0]._stepper.block_dim == 64
    for sim, block_dim in zip(sims[1:], (32, 96), strict=True):
        sim._stepper = TiledStepper(sim.model, sim.state, scene.sim_dt, block_dim=block_dim)
    for sim in sims:
        sim.step(120)
    for sim in sims[1:]:
        np.testing.assert_array_equal(sim.positions(local=True), sims[0].positions(local=True))
        np.testing.assert_array_equal(sim.velocities(), sims[0].velocities())
    assert np.abs(sims[0].positions(local=True) - sims[0].model.topology.rest_points).max() > 0.5


@FAST
def test_reset_and_zero_frames(device, variant):
    sim = Simulator(Scene.load("variety"), device=device, variant=variant)
    rest = sim.positions()
    sim.step(0)
    np.testing.assert_array_equal(sim.positions(), rest)
    sim.step(150)
    first = sim.positions()
    sim.reset()
    assert sim.time == 0.0 and sim.frame == 0 and int(sim.state.clock.numpy()[0]) == 0
    np.testing.assert_array_equal(sim.positions(), rest)
    sim.step(150)
    np.testing.assert_array_equal(sim.positions(), first)


@FAST
def test_variant_is_validated_and_falls_back_for_heat_and_colliders(caplog, variant):
    with pytest.raises(ParamError, match="variant"):
        Simulator(Scene.grid(1), device="cpu", variant="fast")
    for name in ("hearth", "torch_sphere"):
        with caplog.at_level(logging.INFO, logger="silkflame_warp"):
            caplog.clear()
            sim = Simulator(Scene.load(name), device="cpu", variant=variant)
        assert sim.variant == "reference"
        assert sum("reference variant" in r.getMessage() for r in caplog.records) == 1


def test_auto_picks_the_fastest_variant_that_covers_the_scene(device, caplog):
    expected = "tiled" if device.startswith("cuda") else "fused"
    assert Simulator(Scene.load("torch"), device=device).variant == expected
    with caplog.at_level(logging.INFO, logger="silkflame_warp"):
        caplog.clear()
        assert Simulator(Scene.load("hearth"), device=device).variant == "reference"  # heat
        assert Simulator(Scene.load("torch_sphere"), device=device, variant="auto").variant == "reference"
    assert not any("variant" in r.getMessage() for r in caplog.records)  # a choice, not a fallback


def test_a_cloth_too_large_for_shared_memory_runs_the_fused_variant(caplog):
    cloth = Cloth(width=40, height=40)  # 1,600 points: 76,800 bytes of shared memory, over the CPU's 48 KiB
    scene = Scene.grid(2, cloth=cloth)
    with caplog.at_level(logging.INFO, logger="silkflame_warp"):
        sim = Simulator(scene, device="cpu", variant="tiled")
    assert sim.variant == "fused"
    assert any("does not fit" in r.getMessage() for r in caplog.records)
    assert TiledStepper.fits(1000, sim.device) and not TiledStepper.fits(1024, sim.device)
    reference = Simulator(scene, device="cpu", variant="reference")
    sim.step(20)
    reference.step(20)
    np.testing.assert_array_equal(sim.positions(local=True), reference.positions(local=True))
