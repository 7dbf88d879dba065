"""Runs inside Blender for :mod:`bench.crowd_import`: how long Blender's USD importer takes over each file.

Usage: ``python blender_import.py -- RUNS OUT.json FILE...`` (a Python with bpy), or through
``blender -b --python``. For each file, ``RUNS`` times: an empty scene, then ``bpy.ops.wm.usd_import`` timed on
the wall clock; writes ``{"blender": version, "files": {file: {"seconds": [...], "objects": n, "meshes": n,
"lights": n}}}``.
"""

import json
import sys
import time

import bpy

args = sys.argv[sys.argv.index("--") + 1:]
runs, out, files = int(args[0]), args[1], args[2:]
results = {}
for path in files:
    seconds = []
    for _ in range(runs):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        start = time.perf_counter()
        bpy.ops.wm.usd_import(filepath=path)
        seconds.append(time.perf_counter() - start)
    objects = bpy.context.scene.objects
    results[path] = {"seconds": seconds, "objects": len(objects), "meshes": sum(o.type == "MESH" for o in objects),
                     "lights": sum(o.type == "LIGHT" for o in objects)}
with open(out, "w") as f:
    json.dump({"blender": bpy.app.version_string, "files": results}, f)
