"""The ground plane of a USD export: one upward-facing quad at Y = 0 under the flames, with a plain
material. :mod:`silkflame_warp.io.usd` describes what is written."""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, Vt

from ..core.look import GROUND_ALBEDO
from ..core.topology import Topology
from .usd_looks import Looks

__all__ = ["define_ground"]


def define_ground(stage: Usd.Stage, path: Sdf.Path, material: Sdf.Path, topology: Topology,
                  offsets: np.ndarray) -> UsdGeom.Mesh:
    """The ground at ``path``, bound to the plain material defined at ``material``: a square under every flame,
    two cloth rest heights beyond the outermost.

    Args:
        stage: The stage being written.
        path: The ground mesh's prim path.
        material: The ground material's prim path.
        topology: The flames' cloth (its rest height sets the margin).
        offsets: ``(n_flames, 3)`` world positions of the flames' bases, metres.
    """
    margin = 2.0 * float(np.ptp(topology.rest_points[:, 1]))  # two rest heights, metres
    lo = offsets[:, [0, 2]].min(axis=0) - margin
    hi = offsets[:, [0, 2]].max(axis=0) + margin
    corners = [(lo[0], lo[1]), (lo[0], hi[1]), (hi[0], hi[1]), (hi[0], lo[1])]  # counter-clockwise from +Y
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray([Gf.Vec3f(float(x), 0.0, float(z)) for x, z in corners]))
    mesh.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(float(lo[0]), 0.0, float(lo[1])),
                                         Gf.Vec3f(float(hi[0]), 0.0, float(hi[1]))]))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([4]))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray([0, 1, 2, 3]))
    mesh.CreateNormalsAttr(Vt.Vec3fArray([Gf.Vec3f(0.0, 1.0, 0.0)] * 4))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDisplayColorAttr(Vt.Vec3fArray([Gf.Vec3f(*GROUND_ALBEDO)]))
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(Looks.define_ground(stage, material))
    return mesh
