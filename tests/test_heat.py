"""The heat model: off is the plain model bit for bit; temperatures stay bounded; heat lifts."""

import dataclasses

import numpy as np
import pytest

from silkflame_warp import FlameParams, NumpySimulator, ParamError, Scene, Simulator

WILD = dict(heat_base=40.0, heat_rise=90.0, cooling=9.0, cooling_height=3.0, heat_gain=7.0)


def run(scene, frames=300, device="cpu"):
    sim = Simulator(scene, device=device, variant="reference")  # the variant that has the heat model
    sim.step(frames)
    return sim


def test_heat_off_is_the_plain_model_bit_for_bit():
    plain = Scene.load("variety")
    assert plain.heat is False
    wild = dataclasses.replace(plain, params=dataclasses.replace(plain.params, **WILD))
    a, b = run(plain), run(wild)
    np.testing.assert_array_equal(a.positions(local=True), b.positions(local=True))
    np.testing.assert_array_equal(a.velocities(), b.velocities())
    np.testing.assert_array_equal(b.temperatures(), 0.0)
    # heat on with no gain moves exactly like heat off: the heat kernel adds nothing else
    no_gain = dataclasses.replace(plain, heat=True, params=dataclasses.replace(plain.params, heat_gain=0.0))
    c = run(no_gain)
    np.testing.assert_array_equal(a.positions(local=True), c.positions(local=True))
    assert c.temperatures().max() > 0.0


def test_temperatures_stay_bounded_and_fall_up_the_cloth(device):
    base = np.array([900.0, 1500.0, 2500.0])
    params = FlameParams(heat_base=base, heat_rise=[8.0, 40.0, 99.0], cooling=[0.6, 0.0, 1.0],
                         cooling_height=[0.05, 1.0, 0.0], phase=[0.0, 2.0, 4.0])
    scene = Scene.grid(3, params, heat=True)
    sim = Simulator(scene, device=device)
    width, height = scene.cloth.width, scene.cloth.height
    for _ in range(40):
        sim.step(25)
        t = sim.temperatures()
        assert np.isfinite(t).all() and (t >= 0.0).all() and (t <= base[:, None]).all()
        np.testing.assert_array_equal(t[:, :width], np.broadcast_to(base[:, None], (3, width)))
    rows = t.reshape(3, height, width).mean(axis=2)
    assert (np.diff(rows, axis=1) <= 1e-3).all()  # hottest at the base, cooling upward
    assert (rows[:, -1] > 0.0).all()
    # with no height term the cloth settles to the documented profile T_r = T_b (a / (a + b))^r
    calm = Scene.grid(1, FlameParams(wind=(0, 0, 0), cooling_height=0.0), heat=True)
    sim = run(calm, 600, device)
    a, b = 8.0 * calm.sim_dt, 0.6 * calm.sim_dt
    expected = 1500.0 * (a / (a + b)) ** np.arange(height)
    np.testing.assert_allclose(sim.temperatures()[0].reshape(height, width).mean(axis=1), expected, rtol=1e-3)


def test_hotter_rises_faster(device):
    plain = Scene.load("torch")
    hot = dataclasses.replace(plain, heat=True, params=dataclasses.replace(plain.params, heat_gain=1.0))
    mean_height = [run(s, 300, device).positions()[0, :, 1].mean() for s in (plain, hot)]
    assert mean_height[1] > mean_height[0] + 0.2


def test_heat_reference_and_reset(device):
    scene = dataclasses.replace(Scene.load("torch"), heat=True)
    sim, ref = Simulator(scene, device=device), NumpySimulator(scene)
    for _ in range(4):
        sim.step(50)
        ref.step(50)
        np.testing.assert_allclose(sim.positions(local=True), ref.positions(local=True), rtol=1e-4, atol=2e-3)
        np.testing.assert_allclose(sim.temperatures(), ref.temperature, rtol=1e-4, atol=0.15)
    sim.reset()
    t = sim.temperatures()
    assert (t[:, :10] == 1500.0).all() and (t[:, 10:] == 0.0).all()


def test_unstable_heat_rates_are_refused(tmp_path):
    with pytest.raises(ParamError, match=r"heat_rise \+ cooling = 120 1/s for flame 0: must be <= 1 / step = 100"):
        Scene.grid(1, FlameParams(heat_rise=100.0, cooling=20.0), heat=True)
    Scene.grid(1, FlameParams(heat_rise=100.0, cooling=20.0), heat=True, substeps=2)  # smaller steps do
    Scene.grid(1, FlameParams(heat_rise=100.0, cooling=20.0))  # and heat off ignores them
    with pytest.raises(ParamError, match=r"cooling = -1.0 for flame 0: must be >= 0"):
        FlameParams(cooling=[-1.0]).resolve(1, Scene.grid(1).cloth)
    path = tmp_path / "h.toml"
    path.write_text('heat = "yes"\n')
    with pytest.raises(ParamError, match="heat = 'yes'"):
        Scene.load(path)
    path.write_text('heat = true\n[params]\nheat_base = 0.0\n')
    with pytest.raises(ParamError, match=r"params\.heat_base = 0.0"):
        Scene.load(path)
