"""What the documentation pages tell a user to do works, and says what it says."""

import re
from pathlib import Path

import numpy as np
import pytest

import silkflame_warp as sf

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _toml_blocks(page: str) -> list[str]:
    return re.findall(r"```toml\n(.*?)```", (DOCS / page).read_text(), flags=re.S)


@pytest.mark.parametrize("page", ["scene-files.md", "dcc.md", "model.md", "directing.md"])
def test_scene_file_examples_in_the_docs_load(tmp_path, page):
    blocks = _toml_blocks(page)
    assert blocks
    for i, block in enumerate(blocks):
        path = tmp_path / f"example_{i}.toml"
        path.write_text(block)
        scene = sf.Scene.load(path)
        assert scene.n_flames >= 1


def test_scaled_scene_moves_as_the_default_scaled(tmp_path):
    """dcc.md: spacing, buoyancy and wind times s give the default motion s times smaller."""
    (block,) = (b for b in _toml_blocks("dcc.md") if "spacing" in b)
    path = tmp_path / "small.toml"
    path.write_text(block)
    small = sf.Scene.load(path)
    s = small.cloth.spacing
    default = sf.Simulator(sf.Scene.grid(1), device="cpu", variant="reference")
    scaled = sf.Simulator(small, device="cpu", variant="reference")
    default.step(250)  # through a wind impulse and back
    scaled.step(250)
    height = default.positions()[..., 1].max()
    assert height > 9.0  # it moved
    np.testing.assert_allclose(scaled.positions(), s * default.positions(), atol=1e-5 * s * height)
    assert s * height == pytest.approx(scaled.positions()[..., 1].max(), rel=1e-5)


@pytest.mark.parametrize("page", ["README.md", "docs/cli.md", "docs/api.md"])
def test_python_examples_run(tmp_path, monkeypatch, page):
    """Every ```python block of the page runs as written (on the CPU), in a fresh folder."""
    blocks = re.findall(r"```python\n(.*?)```", (DOCS.parent / page).read_text(), flags=re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    for block in blocks:
        exec(compile(block, page, "exec"), {})


def test_a_24_fps_shot_plays_the_flames_in_real_time(tmp_path, monkeypatch):
    """dcc.md: referenced into a 24 fps stage, time 24 (one second) reads the flames' time code 100."""
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    from silkflame_warp.pipeline.export import simulate

    monkeypatch.chdir(tmp_path)
    sim = sf.Simulator(sf.Scene.load("torch"), device="cpu")
    simulate(sim, 120, out="flames.usdc")
    (block,) = re.findall(r"```python\n(.*?)```", (DOCS / "dcc.md").read_text(), flags=re.S)
    exec(compile(block, "dcc.md", "exec"), {})
    flames, shot = Usd.Stage.Open("flames.usdc"), Usd.Stage.Open("shot.usda")
    assert flames.GetTimeCodesPerSecond() == 100 and shot.GetTimeCodesPerSecond() == 24
    assert (shot.GetStartTimeCode(), shot.GetEndTimeCode()) == (0.0, pytest.approx(120 * 24 / 100))
    (mesh,) = [p for p in flames.Traverse() if p.IsA(UsdGeom.Mesh)]
    (shot_mesh,) = [p for p in shot.Traverse() if p.IsA(UsdGeom.Mesh)]
    points = UsdGeom.Mesh(mesh).GetPointsAttr()
    np.testing.assert_array_equal(np.asarray(UsdGeom.Mesh(shot_mesh).GetPointsAttr().Get(24)),
                                  np.asarray(points.Get(100)))
    assert not np.array_equal(np.asarray(points.Get(100)), np.asarray(points.Get(24)))


RUNNABLE = re.compile(r"<!-- runnable(?:: writes ([^>]*?))? -->\n```python\n(.*?)```", flags=re.S)
"""A ```python block of a page that the docs mark to be run: ``<!-- runnable -->`` on the line before it, or
``<!-- runnable: writes FILE ... -->`` naming the files it writes."""


@pytest.mark.parametrize("page", sorted(p.name for p in DOCS.glob("*.md") if RUNNABLE.search(p.read_text())))
def test_runnable_examples_run(tmp_path, monkeypatch, page):
    """Every block marked runnable runs as written (on the CPU), in a fresh folder, and writes what its mark says."""
    monkeypatch.chdir(tmp_path)
    for writes, block in RUNNABLE.findall((DOCS / page).read_text()):
        exec(compile(block, page, "exec"), {})
        for name in writes.split():
            assert (tmp_path / name).is_file(), f"{page}: the example wrote no {name}"


def test_directing_says_the_refusal_of_an_unstable_key_as_the_package_says_it(capsys):
    """directing.md: the curve it shows refused prints, as written there, the message the scene check raises."""
    page = (DOCS / "directing.md").read_text()
    ((code, said),) = re.findall(r"```python\n([^`]*?ParamError[^`]*?)```\s*```text\n(.*?)```", page, flags=re.S)
    exec(compile(code, "directing.md", "exec"), {})
    assert capsys.readouterr().out == said and " at t = " in said


def test_directing_shows_the_air_scene_its_picture_was_drawn_from():
    """directing.md prints docs/air_drag.toml whole, the file its picture's command renders."""
    shown = [b for b in _toml_blocks("directing.md") if b.startswith('name = "air_drag"')]
    assert shown == [(DOCS / "air_drag.toml").read_text()]
    assert "silkflame render docs/air_drag.toml" in (DOCS / "directing.md").read_text()
