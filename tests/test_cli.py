"""The command line, end to end, in a subprocess run outside the checkout."""

import subprocess
import sys

import numpy as np
import pytest

from silkflame_warp import Scene, Simulator


def silkflame(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "silkflame_warp", *args], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)


def test_help_lists_commands(tmp_path):
    result = silkflame(tmp_path, "--help")
    assert result.returncode == 0
    assert "run" in result.stdout and "simulate a scene" in result.stdout


def test_run_writes_frames_equal_to_the_api(tmp_path):
    result = silkflame(tmp_path, "run", "variety", "--frames", "60", "--device", "cpu", "--out", "out/v.npz")
    assert result.returncode == 0, result.stderr
    assert "frames/s" in result.stdout and "wrote" in result.stdout
    data = np.load(tmp_path / "out" / "v.npz")
    scene = Scene.load("variety")
    assert data["positions"].shape == (61, 16, 120, 3)
    np.testing.assert_allclose(data["time"], np.arange(61) * 0.01)
    np.testing.assert_array_equal(data["offsets"], scene.offsets)
    sim = Simulator(scene, device="cpu")
    np.testing.assert_array_equal(data["positions"][0], sim.positions())
    sim.step(60)
    np.testing.assert_array_equal(data["positions"][-1], sim.positions())
    assert list(tmp_path.joinpath("out").iterdir()) == [tmp_path / "out" / "v.npz"]  # no temporary left


@pytest.mark.parametrize("variant", ["reference", "tiled"])
def test_run_variant_is_the_api_variant(tmp_path, variant):
    result = silkflame(tmp_path, "run", "variety", "--frames", "30", "--device", "cpu", "--variant", variant,
                       "--out", "v.npz")
    assert result.returncode == 0, result.stderr
    assert f"on cpu, {variant} variant" in result.stdout
    sim = Simulator(Scene.load("variety"), device="cpu", variant=variant)
    sim.step(30)
    np.testing.assert_array_equal(np.load(tmp_path / "v.npz")["positions"][-1], sim.positions())


def test_run_writes_usd_and_preview(tmp_path):
    import imageio.v3 as iio

    result = silkflame(tmp_path, "run", "torch", "--frames", "50", "--device", "cpu", "--out", "t.usdz",
                       "--preview", "t.png", "--size", "96x64")
    assert result.returncode == 0, result.stderr
    image = iio.imread(tmp_path / "t.png")
    assert image.shape == (64, 96, 3) and image.max() > 200  # a bright flame over the dark background
    assert (tmp_path / "t.usdz").stat().st_size > 10_000


@pytest.mark.parametrize("suffix", [".usda", ".usdz"])
def test_default_scene_exports_valid_usd(tmp_path, suffix, usd_problems):
    result = silkflame(tmp_path, "run", "torch", "--frames", "30", "--device", "cpu", "--out", f"torch{suffix}")
    assert result.returncode == 0, result.stderr
    errors, warnings = usd_problems(tmp_path / f"torch{suffix}")
    assert errors == [] and warnings == []


def test_run_scene_file_without_output(tmp_path):
    (tmp_path / "two.toml").write_text("frames = 20\n[layout]\nflames = 2\n[params]\nbuoyancy = [3.0, 9.0]\n")
    result = silkflame(tmp_path, "run", "two.toml", "--device", "cpu")
    assert result.returncode == 0, result.stderr
    assert "two: 2 flames, 20 frames" in result.stdout


@pytest.mark.parametrize(
    "args,message",
    [
        (["run", "nowhere.toml"], "scene 'nowhere.toml' not found"),
        (["run", "torch", "--device", "cuda:9"], "device 'cuda:9' is not available"),
        (["run", "torch", "--out", "x.obj"], "unknown format '.obj'"),
        (["run", "torch", "--frames", "0"], "frames = 0: must be an integer >= 1"),
        (["run", "bad.toml"], "bad.toml: params.mass = -1.0 for flame 0: must be > 0"),
        (["run", "torch", "--out", "x.usda", "--preview", "p.jpg"], "unknown format '.jpg'"),
        (["run", "torch", "--out", "x.usda", "--preview", "p.png", "--size", "big"], "--size 'big'"),
    ],
)
def test_errors_are_one_line_without_traceback(tmp_path, args, message):
    (tmp_path / "bad.toml").write_text("[params]\nmass = -1.0\n")
    result = silkflame(tmp_path, *args, "--out", "keep.npz") if "--out" not in args else silkflame(tmp_path, *args)
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("silkflame: error:")]
    assert len(errors) == 1 and message in errors[0], result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # nothing written, not even a temp file
