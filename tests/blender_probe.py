"""Runs inside Blender for tests/test_blender.py: open files, and write down what Blender sees.

Usage: ``python blender_probe.py -- JOBS.json RESULT.json`` (a Python with bpy), or through
``blender -b --python``. Each job opens one file into an empty scene, either a USD file with
Blender's importer (``"usd"``) or with the package's import script (``"usd"`` plus ``"keys"``),
or a saved .blend (``"blend"``), and records every object's name, type, parent, modifiers and
constraints and, at each of its ``"frames"``: every mesh's world-space vertices, per-vertex UVs,
attributes and what feeds its material's colour and alpha; every light's world position, energy
and colour. A ``"render"`` job also renders the scene with Cycles on the CPU into a PNG.
"""

import functools
import importlib.util
import json
import math
import sys

import bpy


@functools.cache
def script():
    spec = importlib.util.spec_from_file_location("blender_scene", JOBS["script"])
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def upstream(socket, seen=None):
    """(node type, image file, output name) of every node feeding ``socket``, depth first."""
    found = []
    for link in socket.links:
        node = link.from_node
        image = node.image.filepath_from_user() if getattr(node, "image", None) else None
        found.append((node.bl_idname, image, link.from_socket.name,
                      getattr(node, "attribute_name", None) or None))
        for s in node.inputs:
            found += upstream(s)
    return found


def material_info(material):
    tree = material.node_tree
    bsdf = next(n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
    images = [n.image for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image]
    return {
        "name": material.name,
        "base_color": upstream(bsdf.inputs["Base Color"]),
        "emission": upstream(bsdf.inputs["Emission Color"]),
        "emission_strength": bsdf.inputs["Emission Strength"].default_value,
        "alpha": upstream(bsdf.inputs["Alpha"]),
        "images": [{"file": i.filepath_from_user(), "size": list(i.size), "channels": i.channels,
                    "loaded": i.has_data or len(i.pixels) > 0} for i in images],
    }


def frame_info(scene):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    meshes, lights = {}, {}
    for obj in scene.objects:
        if obj.type == "MESH":
            ev = obj.evaluated_get(depsgraph)
            mesh = ev.data
            m = ev.matrix_world
            uv = None
            if mesh.uv_layers:
                layer = mesh.uv_layers.active.data
                uv = [None] * len(mesh.vertices)
                for loop in mesh.loops:
                    uv[loop.vertex_index] = list(layer[loop.index].uv)
            meshes[obj.name] = {"vertices": [list(m @ v.co) for v in mesh.vertices], "uv": uv}
        elif obj.type == "LIGHT":
            ev = obj.evaluated_get(depsgraph)
            lights[obj.name] = {"position": list(ev.matrix_world.translation), "energy": obj.data.energy,
                                "color": list(obj.data.color), "type": obj.data.type}
    return {"meshes": meshes, "lights": lights}


def render(scene, job):
    settings = job["render"]
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = settings["samples"]
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = settings["size"]
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.filepath = settings["out"]
    camera = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(camera)
    camera.location = settings["camera"]
    camera.rotation_euler = (math.pi / 2, 0.0, 0.0)  # looking along +Y, Z up
    camera.data.lens = settings["lens"]
    scene.camera = camera
    scene.frame_set(settings["frame"])
    bpy.ops.render.render(write_still=True)
    # where the flames' vertices land in the picture, pixels from the top left
    from bpy_extras.object_utils import world_to_camera_view

    depsgraph = bpy.context.evaluated_depsgraph_get()
    box = []
    for obj in scene.objects:
        if obj.type == "MESH" and obj.name.startswith("flame"):
            ev = obj.evaluated_get(depsgraph)
            for v in ev.data.vertices:
                p = world_to_camera_view(scene, camera, ev.matrix_world @ v.co)
                box.append((p.x * settings["size"][0], (1.0 - p.y) * settings["size"][1]))
    return {"projected": box}


def run(job):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    out = {"job": job["name"]}
    if "blend" in job:
        bpy.ops.wm.open_mainfile(filepath=job["blend"])
    elif "keys" in job:
        with open(job["keys"]) as f:
            out["done"] = script().import_usd(job["usd"], json.load(f))
    else:
        bpy.ops.wm.usd_import(filepath=job["usd"], **job.get("options", {}))
    scene = bpy.context.scene
    out["fps"] = scene.render.fps / scene.render.fps_base
    out["frame_range"] = [scene.frame_start, scene.frame_end]
    out["objects"] = {o.name: {"type": o.type, "parent": o.parent.name if o.parent else None,
                               "modifiers": [m.type for m in o.modifiers],
                               "constraints": [c.type for c in o.constraints],
                               "materials": [material_info(s.material) for s in o.material_slots if s.material],
                               "attributes": [a.name for a in o.data.attributes] if o.type == "MESH" else [],
                               "keys": {f"{c.data_path}[{c.array_index}]": [len(c.keyframe_points),
                                                                            sorted({k.interpolation for k in
                                                                                    c.keyframe_points})]
                                        for c in script()._fcurves(o.data)} if o.type == "LIGHT" else {}}
                      for o in scene.objects}
    out["frames"] = {}
    for frame in job.get("frames", []):
        scene.frame_set(frame)
        out["frames"][str(frame)] = frame_info(scene)
    if "render" in job:
        out["render"] = render(scene, job)
    return out


if __name__ == "__main__":
    jobs_path, result_path = sys.argv[sys.argv.index("--") + 1:]
    with open(jobs_path) as f:
        JOBS = json.load(f)
    results = {job["name"]: run(job) for job in JOBS["jobs"]}
    with open(result_path, "w") as f:
        json.dump(results, f)
