"""Declaring many prims of a USD stage at once.

A stage recomposes after every prim the Usd API defines, at a cost that grows with the prims the
stage already holds, so defining each flame's mesh, light and material one by one takes time in the
square of the flames. Their specs declared first, in one change block, the stage recomposes once, and
the schemas' ``Define`` then finds each prim as it is and authors only its attributes: the same layer,
in time linear in the flames (on a 2-core machine, a 4,096-flame stage took 31.6 s before, 6.7 s
now, bench/NOTES.md). The Usd API itself cannot be used inside a change block: it needs the stage
recomposed after each prim it defines.
"""

from __future__ import annotations

from collections.abc import Iterable

from pxr import Sdf

__all__ = ["declare_prims"]


def declare_prims(layer: Sdf.Layer, prims: Iterable[tuple[Sdf.Path, str]]) -> None:
    """Author a ``def`` spec of each ``(path, type name)`` of ``prims`` in ``layer``, in this order, in one
    change block (the parents exist already)."""
    with Sdf.ChangeBlock():
        for path, type_name in prims:
            spec = Sdf.CreatePrimInLayer(layer, path)
            spec.specifier = Sdf.SpecifierDef
            spec.typeName = type_name
