"""Runs inside Blender for tests/test_blender.py: a layout made with bpy, exported by Blender's own USD exporter.

Usage: ``python blender_layout.py -- FOLDER`` (a Python with bpy), or through ``blender -b --python``. Builds a
scene of 24 frames at 24 a second from frame 1: an empty ``Torch`` that rises and turns about the vertical as it
crosses the scene (linear keys, so that the simulation's keys between the shot's frames lie on its path; stood on
its side, so that its +Y is up) and a ground mesh; writes
``FOLDER/shot.usda`` with ``bpy.ops.wm.usd_export`` (animation on, converted to Y up) and the empty's world matrix
at every frame to ``FOLDER/empty.json``.
"""

import json
import math
import sys

import bpy

folder = sys.argv[sys.argv.index("--") + 1]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.frame_start, scene.frame_end = 1, 24
scene.render.fps = 24
torch = bpy.data.objects.new("Torch", None)
scene.collection.objects.link(torch)
for frame, location, turn in ((1, (-1.0, 0.5, 0.2), 0.0), (24, (1.5, -0.5, 0.8), 120.0)):
    torch.location, torch.rotation_euler = location, (math.pi / 2, 0.0, math.radians(turn))
    torch.keyframe_insert("location", frame=frame)
    torch.keyframe_insert("rotation_euler", frame=frame)
for curve in torch.animation_data.action.fcurves:  # straight between the keys: the flame keeps to it exactly
    for key in curve.keyframe_points:
        key.interpolation = "LINEAR"
ground = bpy.data.meshes.new("Ground")
ground.from_pydata([(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], [], [(0, 1, 2, 3)])
scene.collection.objects.link(bpy.data.objects.new("Ground", ground))
worlds = {}
for frame in range(1, 25):
    scene.frame_set(frame)
    worlds[frame] = [list(row) for row in torch.matrix_world]
bpy.ops.wm.usd_export(filepath=f"{folder}/shot.usda", export_animation=True, convert_orientation=True,
                      export_global_forward_selection="NEGATIVE_Z", export_global_up_selection="Y")
with open(f"{folder}/empty.json", "w") as f:
    json.dump(worlds, f)
