"""Flipbooks of flames that move: each cell is the renderer's picture of the flame where its base has taken it."""

import numpy as np

import silkflame_warp as sf
from silkflame_warp import Cloth, FlameParams, Scene, Simulator, bake_flipbook
from silkflame_warp.pipeline.flipbook.record import bake_scene
from silkflame_warp.pipeline.sim_render import SimulatorRenderer
from silkflame_warp.render.camera import Camera

CELL = (64, 48)


def test_a_carried_flame_moves_across_its_cells(tmp_path):
    """A flame carried 2 m to the right and turned a little, drag on: each cell (on a simulated frame) is what
    the renderer draws of the flame in the world, from the sidecar's camera (relative to the flame's offset)."""
    motion = sf.Motion(path=[[0.0, 0.0, 0.0, 0.0], [0.4, 2.0, 0.0, 0.0]], rotate=[[0.0, 0.0, 0.0, 0.0],
                                                                                  [0.4, 0.0, 0.0, 20.0]])
    scene = Scene(offsets=[[3.0, 0.0, -1.0]], params=FlameParams(rest_length=0.5, drag=2.0, wind=(0.0, 0.0, 0.0)),
                  cloth=Cloth(width=3, height=3, spacing=0.5), textures=2, motion=motion, orient=(0.0, 30.0, 0.0))
    book = bake_flipbook(scene, tmp_path / "carried.png", grid=(4, 1), cell=CELL, duration=0.4, device="cpu")
    baked, _ = bake_scene(scene, [0], 1)
    assert baked.motion is scene.motion and np.array_equal(baked.orient, scene.orient) and baked.params.drag == 2.0
    c = book.info["camera"]
    camera = Camera(position=np.add(c["position"], scene.offsets[0]), target=np.add(c["target"], scene.offsets[0]),
                    up=c["up"], fov_y_degrees=c["fov_y_degrees"])
    sim = Simulator(baked, device="cpu")
    renderer = SimulatorRenderer(sim, *CELL, camera=camera, alpha=True, ground=False)
    columns = []
    for j in range(4):
        drawn, cell = renderer.render()[..., 3] > 0, book.cell(j)[..., 3] > 0
        assert cell.sum() > 100 and np.count_nonzero(drawn != cell) <= 6, f"frame {j}"  # edges, float rounding
        columns.append(np.nonzero(cell)[1].max())
        sim.step(10)
    assert columns[-1] - columns[0] > 10  # the flame went right across the cell


def test_keyed_parameters_and_per_flame_motion_are_baked():
    keyed = sf.Curve([0.0, 1.0], [0.0, 3.0])
    motions = [sf.Motion(path=[[0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 0.0, 0.0]]), None, sf.Motion(rotate=[[0.0, 0, 9, 0]])]
    scene = Scene.grid(3, FlameParams(drag=[keyed, keyed, keyed]), motion=motions, orient=[[0, 0, 0], [0, 5, 0],
                                                                                            [0, 10, 0]])
    baked, params = bake_scene(scene, [2, 0], 1)
    assert baked.motion == (motions[2], motions[0]) and baked.params.drag == (keyed, keyed)
    np.testing.assert_array_equal(baked.orient, [[0, 10, 0], [0, 0, 0]])
    np.testing.assert_array_equal(baked.offsets, scene.offsets[[2, 0]])
    np.testing.assert_array_equal(params["drag"], [0.0, 0.0])  # the parameters at time 0
