"""Inside Blender: import a silkflame USD file and add what Blender's USD importer does not read.

This module runs in Blender's own Python (the ``blender`` program, or a Python with the ``bpy``
module), which has neither this package's dependencies nor the USD Python bindings, so it uses
only ``bpy`` and the standard library. :func:`silkflame_warp.io.blender.import_into_blender` (the
``silkflame blender-import`` command) reads the animation that the importer leaves out from the
USD file with the USD bindings, hands it over as a JSON file of "keys", and runs this script::

    python blender_scene.py FILE.usd KEYS.json OUT.blend              # a Python with bpy
    blender -b --factory-startup --python blender_scene.py -- FILE.usd KEYS.json OUT.blend

What it does, on top of ``bpy.ops.wm.usd_import`` (which already brings in the animated meshes
through a MeshSequenceCache, their UVs, the texture materials with alpha, point lights that
follow the flames, and the moving flames' base transforms through Transform Cache constraints):

* sets the scene's frame rate to the stage's ``framesPerSecond`` (Blender keeps its 24 fps);
* keys every flame light's energy and colour on every frame from ``inputs:intensity`` and
  ``inputs:color`` (the importer reads them once, at time 0), with linear interpolation, using
  the importer's own intensity-to-watts conversion (the energy it gave each light divided by the
  intensity at time 0);
* wires the per-point heat primvars and the sequencing opacity into each flame material: base
  and emission colour = texture colour x ``displayColor``, alpha = texture alpha x
  ``displayOpacity`` x ``silkflame:opacity``, for whichever of those attributes the flames have.

The keys file is ``{"fps": float, "lights": {object name: {"frames": [...], "intensity": [...],
"color": [[r, g, b], ...]}}}``.
"""

from __future__ import annotations

import json
import math
import sys

import bpy

__all__ = ["import_usd", "main"]

TINT = "displayColor"
"""Per-point heat tint primvar, multiplied into the texture colour."""
FADES = ("displayOpacity", "silkflame:opacity")
"""Opacity primvars multiplied into the texture alpha: per-point heat opacity, per-flame sequencing opacity."""
FALLBACK_WATTS_PER_INTENSITY = math.pi
"""Blender 4.5's conversion of a sphere light's intensity to a point light's watts, for lights dark at time 0."""


def import_usd(path: str, keys: dict | None = None) -> dict:
    """Import the USD file at ``path`` into the current scene and apply ``keys`` (see the module docstring).

    Returns:
        What was done: ``{"fps": ..., "keyed_lights": [...], "wired_materials": [...]}``.
    """
    result = bpy.ops.wm.usd_import(filepath=path, set_frame_range=True, import_usd_preview=True,
                                   set_material_blend=True)
    if "FINISHED" not in result:
        raise RuntimeError(f"Blender could not import {path}")
    done = {"fps": None, "keyed_lights": [], "wired_materials": wire_materials()}
    if keys:
        done["fps"] = set_fps(keys["fps"])
        done["keyed_lights"] = key_lights(keys.get("lights", {}))
    return done


def set_fps(fps: float) -> float:
    """Set the scene's frame rate to ``fps`` (as ``fps / fps_base`` for a non-integer rate)."""
    render = bpy.context.scene.render
    render.fps = max(1, round(fps))
    render.fps_base = render.fps / fps
    return render.fps / render.fps_base


def key_lights(lights: dict) -> list[str]:
    """Key energy and colour of each named light object on every frame given; returns the names keyed."""
    keyed = []
    for name, key in lights.items():
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "LIGHT":
            raise RuntimeError(f"the USD has a light {name!r} that Blender did not import")
        light = obj.data
        intensity0 = key["intensity"][0] if key["frames"] and key["frames"][0] == bpy.context.scene.frame_start \
            else 0.0
        watts = light.energy / intensity0 if intensity0 > 0 else FALLBACK_WATTS_PER_INTENSITY
        for frame, intensity, colour in zip(key["frames"], key["intensity"], key["color"]):
            light.energy = watts * intensity
            light.color = colour
            light.keyframe_insert("energy", frame=frame)
            light.keyframe_insert("color", frame=frame)
        for fcurve in _fcurves(light):
            for point in fcurve.keyframe_points:
                point.interpolation = "LINEAR"
        keyed.append(name)
    return keyed


def wire_materials() -> list[str]:
    """Multiply the heat and opacity attributes of the flame meshes into their materials; returns their names."""
    wired = []
    for obj in bpy.data.objects:
        if obj.type != "MESH":
            continue
        names = {a.name for a in obj.data.attributes}
        tint = TINT if TINT in names else None
        fades = [f for f in FADES if f in names]
        if not tint and not fades:
            continue
        for slot in obj.material_slots:
            material = slot.material
            if material is None or material.name in wired or not material.use_nodes:
                continue
            if _wire(material.node_tree, tint, fades):
                wired.append(material.name)
    return wired


def _wire(tree, tint: str | None, fades: list[str]) -> bool:
    bsdf = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"), None)
    texture = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage"), None)
    if bsdf is None or texture is None:
        return False
    links = tree.links
    if tint:
        attribute = _attribute(tree, tint)
        multiply = tree.nodes.new("ShaderNodeMix")
        multiply.data_type, multiply.blend_type = "RGBA", "MULTIPLY"
        multiply.inputs["Factor"].default_value = 1.0
        links.new(texture.outputs["Color"], multiply.inputs[6])  # A (colour)
        links.new(attribute.outputs["Color"], multiply.inputs[7])  # B (colour)
        for socket in ("Base Color", "Emission Color"):
            if bsdf.inputs[socket].is_linked:
                links.new(multiply.outputs[2], bsdf.inputs[socket])
    alpha = texture.outputs["Alpha"]
    for name in fades:
        multiply = tree.nodes.new("ShaderNodeMath")
        multiply.operation = "MULTIPLY"
        links.new(alpha, multiply.inputs[0])
        links.new(_attribute(tree, name).outputs["Fac"], multiply.inputs[1])
        alpha = multiply.outputs["Value"]
    links.new(alpha, bsdf.inputs["Alpha"])
    return True


def _attribute(tree, name: str):
    node = tree.nodes.new("ShaderNodeAttribute")
    node.attribute_type, node.attribute_name = "GEOMETRY", name
    return node


def _fcurves(datablock):
    action = datablock.animation_data.action if datablock.animation_data else None
    if action is None:
        return []
    if hasattr(action, "layers") and action.layers:  # Blender 4.4+: layered actions
        slot = datablock.animation_data.action_slot
        return [c for layer in action.layers for strip in layer.strips
                for c in strip.channelbag(slot).fcurves] if slot else []
    return list(action.fcurves)


def main(argv: list[str]) -> None:
    """``FILE.usd KEYS.json OUT.blend``: import into an empty scene, apply the keys, save the .blend."""
    if len(argv) != 3:
        raise SystemExit("usage: blender_scene.py FILE.usd KEYS.json OUT.blend")
    usd, keys_path, out = argv
    with open(keys_path) as f:
        keys = json.load(f)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    done = import_usd(usd, keys)
    bpy.ops.wm.save_as_mainfile(filepath=out, check_existing=False)
    print(json.dumps({"blend": out, **done}))


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
