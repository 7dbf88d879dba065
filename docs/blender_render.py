"""Render a .blend made by ``silkflame blender-import`` with Cycles on the CPU: the pictures in docs/usd.md and
docs/layout.md.

Runs in Blender (a ``blender`` executable, or a Python that has ``bpy``)::

    silkflame run torch --frames 300 --out torch.usdc
    silkflame blender-import torch.usdc
    python docs/blender_render.py -- torch.blend docs/blender_torch.png 300
    # or: blender -b --python docs/blender_render.py -- torch.blend docs/blender_torch.png 300
    python docs/blender_render.py -- shot_with_fire.blend docs/shot_over.png 36 640x360

The camera looks at the flames from the front (-Y in Blender, +Z in the USD stage), framing every
flame mesh (``flame_*``, and a merged file's ``merged_*``), against a dark background; the flames light
the scene themselves. The picture is 360x480 unless a size ``WxH`` follows the frame.
"""

import math
import sys

import bpy
from mathutils import Vector

blend, out, frame, *size = sys.argv[sys.argv.index("--") + 1:]
width, height_px = map(int, (size[0] if size else "360x480").split("x"))
bpy.ops.wm.open_mainfile(filepath=blend)
scene = bpy.context.scene
scene.frame_set(int(frame))

depsgraph = bpy.context.evaluated_depsgraph_get()
corners = [ob.evaluated_get(depsgraph).matrix_world @ v.co for ob in scene.objects
           if ob.type == "MESH" and ob.name.startswith(("flame", "merged_"))
           for v in ob.evaluated_get(depsgraph).data.vertices]
lo = Vector([min(c[i] for c in corners) for i in range(3)])
hi = Vector([max(c[i] for c in corners) for i in range(3)])
centre, height = (lo + hi) / 2, max(hi.z - lo.z, (hi.x - lo.x) * height_px / width)

camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
scene.collection.objects.link(camera)
camera.data.lens = 50.0
across = math.tan(camera.data.angle / 2) * min(1.0, height_px / width)  # the vertical half-angle's tangent
distance = 1.25 * height / (2 * across)
camera.location = (centre.x, centre.y - distance, centre.z)
camera.rotation_euler = (math.pi / 2, 0.0, 0.0)
scene.camera = camera

world = bpy.data.worlds.new("dark")
world.use_nodes = True
world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.01, 0.01, 0.015, 1.0)
scene.world = world
scene.render.engine = "CYCLES"
scene.cycles.device = "CPU"
scene.cycles.samples = 64
scene.cycles.transparent_max_bounces = 128  # a crowd's rays pass through many flames before they leave
scene.render.resolution_x, scene.render.resolution_y = width, height_px
scene.render.resolution_percentage = 100
scene.render.image_settings.file_format = "PNG"
scene.render.filepath = out
bpy.ops.render.render(write_still=True)
