"""The flipbook's default camera: the nearest that frames the visible flame in every frame (:func:`fit_camera`)."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from ...core.topology import Topology
from ...render.camera import Camera

__all__ = ["CELL_PADDING", "FLIPBOOK_FOV", "FLIPBOOK_VIEW", "fit_camera", "visible_samples"]

FLIPBOOK_VIEW = (0.45, 0.12, 1.0)
"""Default direction from the flame to the camera: in front (+Z), a little to the side and above."""
FLIPBOOK_FOV = 30.0
"""Default vertical field of view, degrees: narrow, so a camera-facing card shows little perspective."""
CELL_PADDING = 0.03
"""The default camera keeps this fraction of a cell's smaller side (at least 2 pixels) clear on
every side, so that filtering and mipmaps do not bleed one cell into the next."""


def visible_samples(topology: Topology, textures: Iterable[int],
                    images: list[np.ndarray]) -> list[Callable[[np.ndarray], np.ndarray]]:
    """Per flame, a function from its point positions to points on its cloth where its texture
    is not transparent: what the camera must frame, rather than the whole cloth.

    Each triangle is sampled at 28 barycentric points (perspective-correct texture coordinates
    are linear in 3-D, so a sample's texture coordinate is the same mix of its corners').

    Args:
        topology: The flames' cloth.
        textures: Each flame's texture index into ``images``.
        images: The textures, RGBA.
    """
    tris = topology.triangles
    steps = 6
    bary = np.array([(i, j, steps - i - j) for i in range(steps + 1) for j in range(steps + 1 - i)],
                    np.float64) / steps
    uv = np.einsum("sc,tcd->tsd", bary, topology.uvs[tris].astype(np.float64)).reshape(-1, 2)
    out = []
    for texture in textures:
        alpha = images[int(texture)][..., 3]
        h, w = alpha.shape
        # the texels a bilinear sample here would read (v = 1 is the top row)
        cols = np.clip(uv[:, 0] * w - 0.5, 0, w - 1)
        rows = np.clip((1.0 - uv[:, 1]) * h - 0.5, 0, h - 1)
        seen = np.zeros(len(uv), bool)
        for c in (np.floor(cols), np.ceil(cols)):
            for r in (np.floor(rows), np.ceil(rows)):
                seen |= alpha[r.astype(int), c.astype(int)] > 0
        keep = seen.reshape(len(tris), len(bary))

        def points(x, keep=keep):
            samples = np.einsum("sc,tcd->tsd", bary, x[tris].astype(np.float64))
            return samples[keep] if keep.any() else x.astype(np.float64)

        out.append(points)
    return out


def fit_camera(visible: list[Callable[[np.ndarray], np.ndarray]], frames: Iterable[tuple[int, np.ndarray]],
               cell: tuple[int, int]) -> Camera:
    """The camera looking along :data:`FLIPBOOK_VIEW` that frames every visible point of ``frames``.

    Args:
        visible: Per variant, its :func:`visible_samples` function.
        frames: ``(variant, positions)`` of every frame to frame, positions relative to the variant's
            offset (:func:`~.record.record`).
        cell: ``(width, height)`` of a cell, pixels; :data:`CELL_PADDING` of it is kept clear.
    """
    cell_w, cell_h = cell
    span = [visible[k](x) for k, x in frames]
    pad = max(2, round(CELL_PADDING * min(cell_w, cell_h)))  # transparent pixels kept around the flame
    margin = max(cell_w / max(cell_w - 2 * pad, 1), cell_h / max(cell_h - 2 * pad, 1))
    return Camera.fitting(np.concatenate(span), cell_w / cell_h, fov_y_degrees=FLIPBOOK_FOV, view=FLIPBOOK_VIEW,
                          margin=margin)
