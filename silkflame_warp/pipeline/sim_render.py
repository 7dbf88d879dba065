"""Pictures of a running simulation: :class:`SimulatorRenderer`, a renderer that draws a simulator's frames.

:class:`~silkflame_warp.render.renderer.Renderer` knows arrays, not simulators; this is the one
place that knows both. It reads the simulator's device arrays in place, as they are after the last
step, so a frame costs no copy to the host but the finished image (and, for flames that move, their
bases' translations, :meth:`~silkflame_warp.Simulator.base_poses`, to the device).
"""

from __future__ import annotations

from ..core.look import Look
from ..core.topology import Topology
from ..render.camera import Camera
from ..render.renderer import Renderer
from ..sim.simulator import Simulator

__all__ = ["SimulatorRenderer"]


class SimulatorRenderer(Renderer):
    """A :class:`~silkflame_warp.render.renderer.Renderer` of a simulator's flames, on its device.

    Its look is the simulator's scene's (:meth:`~silkflame_warp.core.look.Look.from_scene`, with
    the heat model's base temperatures in effect when it is made), and :meth:`render` draws the
    simulator as it is now: its positions, velocities and temperatures, its colliders where it
    has them, and, while its control is directed (a base moves, a parameter is keyed or drag is on),
    each flame where its base is now (:meth:`~silkflame_warp.Simulator.base_poses`).

    Args:
        sim: The simulator to draw.
        width: Image width, pixels.
        height: Image height, pixels.
        **options: The other options of :class:`~silkflame_warp.render.renderer.Renderer`
            (``camera``, ``mode``, ``glow``, ``background``, ``alpha``, ``textures``, ``ground``,
            ``bits``, ``motion_vectors``). The default camera is :meth:`~silkflame_warp.render.camera.
            Camera.for_scene`'s, which frames where the scene's motion takes its flames.

    Example:
        >>> sim = Simulator(Scene.load("torch"), device="cpu")
        >>> sim.step(100)
        >>> SimulatorRenderer(sim, 160, 90).render().shape
        (90, 160, 3)
    """

    def __init__(self, sim: Simulator, width: int = 640, height: int = 360, **options):
        scene = sim.scene
        look = Look.from_scene(scene, heat_base=sim.params.heat_base if scene.heat else None)
        camera = options.pop("camera", None)
        super().__init__(Topology.build(scene.cloth), scene.offsets, look, width, height, camera=camera,
                         device=sim.device, **options)
        if camera is None:
            self.camera = Camera.for_scene(scene, self.width / self.height)
        self.sim = sim

    def _frame(self, state_x, state_v, temperature, colliders, bases) -> tuple:
        """The simulator's arrays for what is not given: its velocities only with its own positions, its
        bases where they move."""
        state = self.sim.state
        if state_x is None:
            state_x = state.x
        if state_v is None and state_x is state.x:
            state_v = state.v
        if temperature is None and self.sim.scene.heat:
            temperature = state.temperature
        if colliders is None and self.look.colliders:
            colliders = self.sim.collider_geometry()
        if bases is None and self.sim.control.directed:
            bases = self.sim.base_poses()[0]
        return super()._frame(state_x, state_v, temperature, colliders, bases)
