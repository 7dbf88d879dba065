"""Every key a scene file may hold, with its default and meaning, read from the code.

The descriptions are the ``Attributes:`` sections of the dataclasses the keys fill in
(:class:`~silkflame_warp.Scene`, :class:`~silkflame_warp.Cloth`, :class:`~silkflame_warp.FlameParams`,
:class:`~silkflame_warp.Motion`, :class:`~silkflame_warp.core.emit.Emit`, :class:`~silkflame_warp.Collider`),
and the defaults are those classes' defaults, so this reference cannot drift from what
:meth:`Scene.load <silkflame_warp.Scene.load>` and :func:`silkflame_warp.load_scene` accept.
``silkflame scenes --keys`` prints it; the documentation's scene-file page is generated from
:func:`scene_file_markdown`.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
from dataclasses import dataclass

from .emit import Emit
from .params import Cloth, Collider, FlameParams, Motion
from .scene import _LAYOUT_KEYS, _LOOK_KEYS, _TOP_KEYS, Scene

__all__ = ["SECTIONS", "SceneKey", "scene_file_keys", "scene_file_markdown", "scene_file_text"]

SECTIONS = {
    "": "The scene as a whole.",
    "cloth": "The cloth grid every flame shares (`silkflame_warp.Cloth`).",
    "layout": "Where the flames stand: `flames` on a square grid `separation` apart, or explicit `offsets`, and "
              "which way they face.",
    "motion": "How every flame's base moves over time, on top of its offset and orientation "
              "(`silkflame_warp.Motion`): keys of a translation and of a rotation about the base's centre.",
    "emit": "The flames placed from a USD layout stage instead of `[layout]` and `[motion]` (not with them): one "
            "at each prim `prims` matches, and `count` scattered over the mesh `surface`, moving with the stage's "
            "animation when `follow` is on. Attributes `silkflame:params:<field>` on a prim override its flames' "
            "`[params]`. Read by `silkflame_warp.load_scene` and `silkflame run` (see the page From a layout).",
    "params": "The dynamics (`silkflame_warp.FlameParams`). Each value is a scalar (a 3-list for `wind` and `air`) "
              "for every flame, a list with one value per flame, `{ min = ..., max = ... }`: uniform random per "
              "flame, drawn reproducibly from `seed`, or keyed over time: `{ keys = [[t0, v0], [t1, v1], ...], "
              "interp = \"linear\" }` (`\"step\"` or `\"smooth\"`; a vector's key is `[t, x, y, z]`), the "
              "same for every flame, held before the first key and after the last.",
    "look": "How the flames are drawn and exported.",
    "colliders": "Any number of spheres and capsules in world space (`silkflame_warp.Collider`).",
}
"""Scene-file sections (``""`` is the top level) and what each holds, in file order."""

_LAYOUT = {  # [layout] keys (scene._LAYOUT_KEYS): default and meaning
    "flames": ("1", "Number of flames, >= 1, laid out on a square grid in the XZ (ground) plane centred on the "
                    "origin, like the original program's 1, 4, 9 ... 144 selector. With `offsets`, it must equal "
                    "their number."),
    "separation": ("(cloth width + 2) x spacing", "Distance between neighbouring flames on the grid, metres, > 0 "
                                                  "(not the cloth's point spacing)."),
    "offsets": ("none", "Explicit `[[x, y, z], ...]` base positions of the flames, metres, instead of the grid "
                        "(not with `separation`)."),
    "orient": ("[0.0, 0.0, 0.0]", "Rest orientation of each flame's base, Euler XYZ degrees (about X, then Y, then "
                                  "Z, as USD's `rotateXYZ`): one `[rx, ry, rz]` for all, one per flame, or "
                                  "`{ min = [...], max = [...] }`, uniform random per flame from `seed`. Buoyancy "
                                  "stays along world +Y."),
}


@dataclass(frozen=True)
class SceneKey:
    """One scene-file key.

    Attributes:
        section: Its table: ``""`` (top level), ``"cloth"``, ``"layout"``, ``"motion"``, ``"emit"``,
            ``"params"``, ``"look"`` or ``"colliders"``.
        name: The key.
        default: Its default, as TOML text or in words.
        doc: What it means, with units and allowed values.
    """

    section: str
    name: str
    default: str
    doc: str


def scene_file_keys() -> list[SceneKey]:
    """Every key a scene file may hold, section by section in :data:`SECTIONS` order."""
    scene_docs = _attribute_docs(Scene)
    scene_defaults = {f.name: f.default for f in dataclasses.fields(Scene)}
    keys = [SceneKey("", n, "the file's name" if n == "name" else _toml(scene_defaults[n]), scene_docs[n])
            for n in _TOP_KEYS if n not in SECTIONS]
    keys += [SceneKey("", n, "", SECTIONS[n]) for n in SECTIONS if n]  # the tables are top-level keys too
    keys += _fields("cloth", Cloth)
    keys += [SceneKey("layout", n, *_LAYOUT[n]) for n in _LAYOUT_KEYS]
    keys += _fields("motion", Motion)
    keys += [dataclasses.replace(k, default="the scene's seed") if k.name == "seed" else k
             for k in _fields("emit", Emit)]
    keys += _fields("params", FlameParams)
    keys += [SceneKey("look", n, "random from seed" if n == "textures" else _toml(scene_defaults[n]), scene_docs[n])
             for n in _LOOK_KEYS]
    keys += _fields("colliders", Collider)
    return keys


def _keys_by_section() -> dict[str, list[SceneKey]]:
    """The keys of each section; the top level's without the section tables themselves."""
    keys = scene_file_keys()
    return {s: [k for k in keys if k.section == s and not (not s and k.name in SECTIONS)] for s in SECTIONS}


def scene_file_markdown() -> str:
    """The reference as Markdown: one table per section."""
    by_section = _keys_by_section()
    out = []
    for section, about in SECTIONS.items():
        title = "Top level" if not section else f"`[{section}]`" if section != "colliders" else "`[[colliders]]`"
        out += [f"### {title}",
                "", about, "", "| key | default | meaning |", "| --- | --- | --- |"]
        for k in by_section[section]:
            default = k.default if k.default in _IN_WORDS else f"`{k.default}`"
            out.append(f"| `{k.name}` | {default} | {_markdown(k.doc)} |")
        out.append("")
    return "\n".join(out)


def scene_file_text() -> str:
    """The reference as plain text for a terminal: ``[section]``, then ``key = default`` and its meaning."""
    by_section = _keys_by_section()
    out = []
    for section, about in SECTIONS.items():
        header = "top level" if not section else f"[[{section}]]" if section == "colliders" else f"[{section}]"
        out += [f"{header}: {_plain(about)}"]
        for k in by_section[section]:
            out.append(f"  {k.name} = {k.default}\n      {_plain(k.doc)}")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def _fields(section: str, cls) -> list[SceneKey]:
    docs = _attribute_docs(cls)
    return [SceneKey(section, f.name, _toml(f.default), docs[f.name]) for f in dataclasses.fields(cls)]


def _attribute_docs(cls) -> dict[str, str]:
    """Name to text of each entry of a Google-style ``Attributes:`` section (``a, b:`` names two)."""
    lines = inspect.getdoc(cls).splitlines()
    start = lines.index("Attributes:") + 1
    docs: dict[str, str] = {}
    names: list[str] = []
    for line in lines[start:]:
        if line and not line.startswith(" "):
            break
        entry = re.match(r"^    ([\w, ]+):\s*(.*)$", line)
        if entry:
            names = [n.strip() for n in entry.group(1).split(",")]
            for n in names:
                docs[n] = entry.group(2)
        elif line.strip():
            for n in names:
                docs[n] += " " + line.strip()
    return docs


def _toml(value) -> str:
    if value is None or value is dataclasses.MISSING:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


_IN_WORDS = {"the file's name", "random from seed", "(cloth width + 2) x spacing", "none", "the scene's seed"}


def _markdown(text: str) -> str:
    """Docstring markup (``code``, :role:`~target`) as Markdown code, for a table cell."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", text)
    return re.sub(r"``([^`]+)``", r"`\1`", text).replace("|", "\\|")


def _plain(text: str) -> str:
    return re.sub(r"`+([^`]+)`+", r"\1", re.sub(r":\w+:`~?([^`]+)`", r"\1", text))
