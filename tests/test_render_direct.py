"""The renderer draws flames where their bases are: carried flames move in the picture, and their lights with
them; the default framing holds the path; still scenes draw as before."""

import dataclasses
import math

import numpy as np
import pytest
import warp as wp

import silkflame_warp as sf
from silkflame_warp import Cloth, FlameParams, Look, ParamError, Scene, Simulator, Topology
from silkflame_warp.pipeline.sim_render import SimulatorRenderer
from silkflame_warp.render.camera import Camera, flame_bounds, scene_bounds
from silkflame_warp.render.renderer import Renderer

CLOTH = Cloth(width=3, height=3, spacing=0.5)
OPAQUE = np.full((8, 8, 4), 255, np.uint8)  # a white, opaque texture: what is drawn is the cloth's outline
CAMERA = Camera(position=(1.0, 0.6, 6.0), target=(1.0, 0.6, 0.0), fov_y_degrees=40.0)


def small(drag=0.0, **fields):
    """One flame of a 3 x 3 cloth at the origin, without a light."""
    return Scene(offsets=np.zeros((1, 3)), params=FlameParams(rest_length=0.5, drag=drag), cloth=CLOTH, textures=0,
                 lights=False, **fields)


def covered(image):
    """Columns and rows of the drawn pixels' bounding box: (c0, c1, r0, r1)."""
    rows, cols = np.nonzero(image[..., 3])
    return cols.min(), cols.max(), rows.min(), rows.max()


def test_the_projection_is_the_renderers():
    front = Camera(position=(0.0, 0.5, 1.0), target=(0.0, 0.5, 0.0), fov_y_degrees=90.0)
    corners = [[-0.5, 1.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.5, 0.0]]
    np.testing.assert_allclose(front.project(corners, 64, 64), [[16, 16, 1], [48, 48, 1], [32, 32, 1]], atol=1e-12)
    np.testing.assert_array_equal(front.project([0.0, 0.5, 2.0], 64, 64), [0.0, 0.0, -1.0])  # behind the eye


def test_a_carried_flame_is_drawn_where_its_base_takes_it():
    """A flame carried at a steady 4 m/s across the view, every point starting at that speed, keeps the still
    flame's shape (Galilean invariance): its picture is the still flame's, moved as far as the base's projection
    moved (16 pixels a metre, seen square on from far away)."""
    u = 4.0
    scene = small(motion=sf.Motion(path=[[0.0, 0.0, 0.0, 0.0], [10.0, 10.0 * u, 0.0, 0.0]]))
    carried, still = Simulator(scene, device="cpu"), Simulator(small(), device="cpu")
    carried.state.v.fill_(wp.vec3(u, 0.0, 0.0))
    # 16 pixels a metre at the flame's depth, and nearly so for the little it sways back from it
    camera = Camera(position=(1.0, 0.6, 300.0), target=(1.0, 0.6, 0.0), fov_y_degrees=math.degrees(2 * math.atan(0.01)))
    images = {sim: SimulatorRenderer(sim, 160, 96, camera=camera, alpha=True, textures=[OPAQUE])
              for sim in (carried, still)}
    start = camera.project(carried.base_poses()[0][0], 160, 96)
    np.testing.assert_array_equal(images[carried].render(), images[still].render())
    for sim in (carried, still):
        sim.step(50)
    shift = camera.project(carried.base_poses()[0][0], 160, 96) - start
    np.testing.assert_allclose(shift, [32.0, 0.0, 0.0], atol=1e-9)  # 2 m to the right
    moved, there = images[carried].render()[..., 3] > 0, np.roll(images[still].render()[..., 3] > 0, 32, axis=1)
    assert moved.sum() > 200 and np.count_nonzero(moved != there) <= 4  # float rounding at an edge, at most


def test_lights_and_flames_follow_the_bases():
    """A base held 2 m to the side by its motion draws, ground light and all, as a still flame placed there."""
    shift = np.array([2.0, 0.0, -1.0])
    lit = dict(lights=True, ground=True)
    held = Simulator(dataclasses.replace(small(motion=sf.Motion(path=[[0.0, *shift]])), **lit), device="cpu")
    placed = Simulator(dataclasses.replace(small(), offsets=shift[None], **lit), device="cpu")
    assert held.control.directed and not placed.control.directed
    camera = Camera(position=(1.0, 3.0, 8.0), target=(1.0, 0.0, 0.0))
    image = SimulatorRenderer(held, 96, 64, camera=camera).render()
    np.testing.assert_array_equal(image, SimulatorRenderer(placed, 96, 64, camera=camera).render())
    still = SimulatorRenderer(Simulator(dataclasses.replace(small(), **lit), device="cpu"), 96, 64, camera=camera)
    assert np.abs(image.astype(int) - still.render()).max() > 50  # the flame and its pool of light moved


def test_bases_given_to_a_renderer_of_arrays():
    scene = small()
    renderer = Renderer(Topology.build(CLOTH), scene.offsets, Look.from_scene(scene), 64, 48, camera=CAMERA,
                        alpha=True, textures=[OPAQUE], device="cpu")
    rest = Topology.build(CLOTH).rest_points[None]
    at_offsets = renderer.render(rest)
    moved = renderer.render(rest, bases=[[1.0, 0.0, 0.0]])
    c0, _, _, _ = covered(at_offsets)
    assert covered(moved)[0] > c0 + 5
    np.testing.assert_array_equal(renderer.render(rest), at_offsets)  # a frame without bases: at the offsets
    renderer.camera = CAMERA
    np.testing.assert_array_equal(renderer.render(rest), at_offsets)
    with pytest.raises(ParamError, match=r"bases: shape \(3,\); must be \(1, 3\) finite numbers"):
        renderer.render(rest, bases=[1.0, 0.0, 0.0])


def test_the_default_framing_holds_the_path():
    path = [[0.0, 0.0, 0.0, 0.0], [1.0, 8.0, 2.0, 0.0], [2.0, -3.0, 0.0, 1.0]]
    scene = Scene.grid(2, motion=sf.Motion(path=path, interp="smooth"))
    lo, hi = scene_bounds(scene)
    keys = np.array(path)[:, 1:]
    assert (lo <= scene.offsets.min(axis=0) + keys.min(axis=0)).all()
    assert (hi >= scene.offsets.max(axis=0) + keys.max(axis=0)).all()
    sim = Simulator(scene, device="cpu")
    camera = SimulatorRenderer(sim, 64, 36).camera
    assert camera == Camera.for_scene(scene, 64 / 36)
    for t in np.linspace(0.0, 2.0, 9):  # every base along the path is in the picture
        ends = scene.offsets + sf.Motion(path=path, interp="smooth").path(t)
        column, row, depth = camera.project(ends, 64, 36).T
        assert ((column >= 0) & (column <= 64) & (row >= 0) & (row <= 36) & (depth > 0)).all()
    still = Scene.grid(4)  # still and upright: the framing of the offsets, as before
    np.testing.assert_array_equal(np.array(scene_bounds(still)), np.array(flame_bounds(still.cloth, still.offsets)))
    turned = dataclasses.replace(still, orient=(0.0, 90.0, 0.0))
    lo, hi = scene_bounds(turned)
    assert lo[1] == 0.0 and hi[1] == flame_bounds(still.cloth, still.offsets)[1][1]  # turned about Y: as tall
