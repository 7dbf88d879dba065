"""The command line, end to end, in a subprocess run outside the checkout."""

import subprocess
import sys

import numpy as np
import pytest
import warp as wp

from silkflame_warp import Scene, Simulator, builtin_scenes, load_scene


def test_help_lists_commands(silkflame, tmp_path):
    result = silkflame(tmp_path, "--help")
    assert result.returncode == 0
    assert "run" in result.stdout and "simulate a scene" in result.stdout


def test_parsing_imports_no_warp_and_offers_every_variant():
    """``--help`` and ``--version`` stay fast: the parser names the variants without importing Warp."""
    from silkflame_warp.sim.simulator import VARIANTS

    code = ("import sys; from silkflame_warp.app.cli import _parser; p = _parser(); "
            "p.parse_args(['run', 'torch', '--variant', 'tiled']); print('warp' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60).stdout.strip() == "False"
    from silkflame_warp.app.cli import VARIANT_NAMES

    assert VARIANT_NAMES == VARIANTS

def test_run_writes_frames_equal_to_the_api(silkflame, tmp_path):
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
def test_run_variant_is_the_api_variant(silkflame, tmp_path, variant):
    result = silkflame(tmp_path, "run", "variety", "--frames", "30", "--device", "cpu", "--variant", variant,
                       "--out", "v.npz")
    assert result.returncode == 0, result.stderr
    assert f"on cpu, {variant} variant" in result.stdout
    sim = Simulator(Scene.load("variety"), device="cpu", variant=variant)
    sim.step(30)
    np.testing.assert_array_equal(np.load(tmp_path / "v.npz")["positions"][-1], sim.positions())


def test_run_writes_usd_and_preview(silkflame, tmp_path):
    import imageio.v3 as iio

    result = silkflame(tmp_path, "run", "torch", "--frames", "50", "--device", "cpu", "--out", "t.usdz",
                       "--preview", "t.png", "--size", "96x64")
    assert result.returncode == 0, result.stderr
    image = iio.imread(tmp_path / "t.png")
    assert image.shape == (64, 96, 3) and image.max() > 200  # a bright flame over the dark background
    assert (tmp_path / "t.usdz").stat().st_size > 10_000


@pytest.mark.parametrize("suffix", [".usda", ".usdz"])
def test_default_scene_exports_valid_usd(silkflame, tmp_path, suffix, usd_problems):
    result = silkflame(tmp_path, "run", "torch", "--frames", "30", "--device", "cpu", "--out", f"torch{suffix}")
    assert result.returncode == 0, result.stderr
    errors, warnings = usd_problems(tmp_path / f"torch{suffix}")
    assert errors == [] and warnings == []


def test_run_scene_file_without_output(silkflame, tmp_path):
    (tmp_path / "two.toml").write_text("frames = 20\n[layout]\nflames = 2\n[params]\nbuoyancy = [3.0, 9.0]\n")
    result = silkflame(tmp_path, "run", "two.toml", "--device", "cpu")
    assert result.returncode == 0, result.stderr
    assert "two: 2 flames, 20 frames" in result.stdout


@pytest.mark.parametrize(
    "args,message",
    [
        (["run", "nowhere.toml"], "scene 'nowhere.toml' not found"),
        (["run", "torch", "--device", "cuda:9"], "device 'cuda:9' is not available"),
        (["run", "torch", "--device", "gpu"], "device 'gpu' is unknown: use cpu, cuda or cuda:N (devices here: "),
        (["run", "torch", "--out", "x.obj"], "--out x.obj: unknown format '.obj'"),
        (["run", "torch", "--frames", "0"], "--frames 0: must be an integer >= 1"),
        (["run", "torch", "--frames", "-5"], "--frames -5: must be an integer >= 1"),
        (["run", "bad.toml"], "bad.toml: params.mass = -1.0 for flame 0: must be > 0"),
        (["run", "torch", "--out", "x.usda", "--preview", "p.jpg"], "--preview p.jpg: must be a .png file"),
        (["run", "torch", "--out", "x.usda", "--preview", "p.gif"], "--preview p.gif: must be a .png file"),
        (["run", "torch", "--out", "x.usda", "--preview", "p.png", "--size", "big"], "--size 'big'"),
        (["run", "torch", "--out", "x.usda", "--size", "64x64"], "--size 64x64 applies to --preview"),
        (["run", "torch", "--out", "x.usda", "--clip-frames", "0"], "--clip-frames 0: must be an integer >= 1"),
        (["run", "torch", "--out", "x.npz", "--clip-frames", "10"], "--clip-frames applies to USD output"),
        (["run", "torch", "--clip-frames", "10", "NO_OUT"], "--clip-frames applies to USD output"),
        (["run", "torch", "--out", "x.usdc", "--jobs", "0"], "--jobs 0: must be an integer >= 1"),
        (["run", "torch", "--out", "x.npz", "--jobs", "2"],
         "--jobs applies to USD output (--out with .usda, .usdc, .usd, .usdz), not to --out x.npz"),
        (["run", "torch", "--velocities", "NO_OUT"], "--velocities applies to the frames written with --out"),
        (["run", "torch", "--out", "bad.toml/x.npz"], "--out bad.toml/x.npz: bad.toml is not a folder"),
        (["run", "torch", "--out", "x.npz", "--preview", "bad.toml/p.png"],
         "--preview bad.toml/p.png: bad.toml is not"),
        (["run", "torch", "--out", "."], "--out .: unknown format"),
        (["run", "torch", "--out", ""], "--out '': must be a file name ending in one of: .usda, .usdc"),
        (["render", "torch", "-o", ""], "-o '': must be a file name ending in one of: .png, .gif, .mp4"),
        (["render", "torch", "-o", "x.png", "--frames", "0"], "--frames 0: must be an integer >= 1"),
        (["scenes", "nowhere"], f"scene 'nowhere' is not packaged; packaged scenes: {', '.join(builtin_scenes())}"),
        (["run", "torch", "--frames", "ten"], "argument --frames: invalid int value: 'ten' (see silkflame run --help)"),
        (["run", "torch", "--variant", "fast"], "argument --variant: invalid choice: 'fast'"),
        (["render"], "the following arguments are required: scene, -o/--out (see silkflame render --help)"),
    ],
)
def test_errors_are_one_line_without_traceback(silkflame, tmp_path, args, message):
    (tmp_path / "bad.toml").write_text("[params]\nmass = -1.0\n")
    if args[0] == "run" and "--out" not in args and "NO_OUT" not in args:
        args = [*args, "--out", "keep.npz"]  # a run that would write, so that writing nothing is checked
    result = silkflame(tmp_path, *(a for a in args if a != "NO_OUT"))
    assert result.returncode == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("silkflame: error:")]
    assert len(errors) == 1 and message in errors[0], result.stderr
    assert "Traceback" not in result.stderr and "usage:" not in result.stderr
    assert result.stdout == ""  # validated before anything is announced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # nothing written, not even a temp file


def test_run_writes_velocities_to_npz(silkflame, tmp_path):
    result = silkflame(tmp_path, "run", "variety", "--frames", "20", "--device", "cpu", "--out", "v.npz",
                       "--velocities")
    assert result.returncode == 0, result.stderr
    data = np.load(tmp_path / "v.npz")
    sim = Simulator(Scene.load("variety"), device="cpu")
    assert data["velocities"].shape == data["positions"].shape == (21, 16, 120, 3)
    np.testing.assert_array_equal(data["velocities"][0], sim.velocities())
    sim.step(20)
    np.testing.assert_array_equal(data["velocities"][-1], sim.velocities())
    np.testing.assert_array_equal(data["positions"][-1], sim.positions())
    plain = silkflame(tmp_path, "run", "torch", "--frames", "3", "--device", "cpu", "--out", "p.npz")
    assert plain.returncode == 0 and "velocities" not in np.load(tmp_path / "p.npz").files


def test_warp_start_up_lines_only_with_verbose(silkflame, tmp_path):
    quiet = silkflame(tmp_path, "run", "torch", "--frames", "5")
    assert quiet.returncode == 0, quiet.stderr
    assert "Warp" not in quiet.stdout + quiet.stderr and "Module " not in quiet.stdout + quiet.stderr
    if not wp.is_cuda_available():  # the package's one line about the fallback stays
        assert quiet.stderr.splitlines() == ["silkflame: no CUDA device available; running on the CPU"]
    for args in (["run", "torch", "--frames", "5", "--verbose"], ["-v", "run", "torch", "--frames", "5"]):
        loud = silkflame(tmp_path, *args)
        assert loud.returncode == 0, loud.stderr
        assert f"Warp {wp.config.version} initialized" in loud.stdout + loud.stderr


def test_scenes_lists_every_packaged_scene_with_its_description(silkflame, tmp_path):
    result = silkflame(tmp_path, "scenes")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    for name in builtin_scenes():
        scene = load_scene(name)  # a packaged scene may place its flames from a stage ([emit])
        assert scene.description
        assert any(line.split()[0] == name and line.endswith(scene.description) for line in lines), name
    printed = silkflame(tmp_path, "scenes", "hearth")
    assert printed.returncode == 0, printed.stderr
    (tmp_path / "copy.toml").write_text(printed.stdout)
    copy, packaged = Scene.load(tmp_path / "copy.toml"), Scene.load("hearth")
    assert copy.name == "hearth" and copy.n_flames == packaged.n_flames == 9
    np.testing.assert_array_equal(copy.offsets, packaged.offsets)


def test_missing_extra_hint_gives_the_index_and_the_checkout_form():
    from silkflame_warp.core.extras import missing_extra

    hint = missing_extra("the viewer (viser)", "viewer")
    assert "pip install 'silkflame-warp[viewer]'" in hint and "pip install '.[viewer]'" in hint


def test_package_namespace_is_the_public_names():
    import types

    import silkflame_warp as sf

    extra = {n for n in dir(sf) if not n.startswith("_") and n not in sf.__all__}
    assert all(isinstance(getattr(sf, n), types.ModuleType) for n in extra), extra  # only its own submodules
    assert not {"version", "PackageNotFoundError"} & set(dir(sf))
    assert all(hasattr(sf, n) for n in sf.__all__)


def test_a_reader_that_stops_early_gets_no_traceback():
    """`silkflame scenes | head -1`: the closed pipe ends the command quietly, with SIGPIPE's status."""
    import os

    read, write = os.pipe()
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # a write per line: the pipe is found closed at once
    child = subprocess.Popen([sys.executable, "-m", "silkflame_warp", "scenes"], stdout=write,
                             stderr=subprocess.PIPE, env=env)
    os.close(write)
    os.close(read)  # the reader is gone before the first line
    _, err = child.communicate(timeout=60)
    assert child.returncode == 141, err.decode()
    assert b"Traceback" not in err and b"BrokenPipe" not in err


def test_run_and_render_take_frames_by_one_rule_and_count_images_in_words(silkflame, tmp_path):
    """``--frames``: at least 1 for both commands, as a scene file's frames, said alike in both helps;
    an animation of one image says "1 image"."""
    from silkflame_warp.app.cli import FRAMES_HELP

    for command in ("run", "render"):
        helped = silkflame(tmp_path, command, "--help")
        assert " ".join(FRAMES_HELP.split()) in " ".join(helped.stdout.split()), helped.stdout
    assert ">= 1" in FRAMES_HELP
    one = silkflame(tmp_path, "render", "torch", "-o", "one.gif", "--frames", "5", "--every", "10", "--size", "32x32",
                    "--device", "cpu")
    assert one.returncode == 0, one.stderr
    assert ", 1 image, every 10 frames, " in one.stdout, one.stdout


def test_a_run_says_how_long_it_takes_only_beyond_a_day(monkeypatch):
    """From the rate after its first call (which may compile kernels), once it has run a second:
    one line for a run of more than a day, none for a shorter one, whether or not stderr is a terminal."""
    import io
    import types

    from silkflame_warp.app import cli

    clock = [0.0]
    monkeypatch.setattr(cli, "time", types.SimpleNamespace(monotonic=lambda: clock[0]))
    for total, said in ((86400 * 1000 - 2000, None), (86400 * 1000 + 1000, "1 day"), (10**12, "31.7 years")):
        stream = io.StringIO()
        bar = cli.ProgressBar("torch", stream, estimate=True)
        for now, done in ((100.0, 1), (100.5, 501), (101.0, 1001), (102.0, 4001)):  # 1,000 frames/s, then faster
            clock[0] = now  # the first call late: compiling
            bar(done, total)
        lines = stream.getvalue().splitlines()
        assert lines == ([f"silkflame: torch: {total:,} frames at the measured 1,000 frames/s take about {said}; "
                          "Ctrl-C stops the run, --frames asks for fewer"] if said else []), lines
    plain = io.StringIO()
    bar = cli.ProgressBar("farm", plain)  # without estimate: nothing said
    for done in range(1, 100):
        clock[0] += 1.0
        bar(done, 10**12)
    assert plain.getvalue() == ""
