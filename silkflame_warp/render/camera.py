"""The preview camera: a pinhole :class:`Camera`, its framings, and the box that holds a scene's flames
(wherever their motion takes them)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..core.params import Cloth, Curve, ParamError, check_real
from ..core.scene import Scene

__all__ = ["DEFAULT_FOV", "DEFAULT_VIEW", "Camera", "flame_bounds", "scene_bounds"]

DEFAULT_FOV = 40.0
"""Vertical field of view of the default framing, degrees."""
DEFAULT_VIEW = (0.0, 0.35, 1.0)
"""Direction from the flames to the default camera: in front (+Z) and a little above."""

def _vector(value, name: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = np.array([])
    if v.shape != (3,) or not np.isfinite(v).all():
        raise ParamError(f"camera {name} = {value!r}: must be three finite numbers")
    return v


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking from ``position`` at ``target``, world units (metres).

    Attributes:
        position: Eye position.
        target: The point at the centre of the image.
        up: World direction that appears upward; need not be orthogonal to the view direction.
        fov_y_degrees: Vertical field of view, degrees, in (0, 180).
        near: Triangles and edges with a corner closer than this (metres along the view
            direction) are not drawn.
    """

    position: tuple = (0.0, 5.0, 30.0)
    target: tuple = (0.0, 5.0, 0.0)
    up: tuple = (0.0, 1.0, 0.0)
    fov_y_degrees: float = DEFAULT_FOV
    near: float = 0.05

    def __post_init__(self) -> None:
        for name in ("position", "target", "up"):
            object.__setattr__(self, name, tuple(float(c) for c in _vector(getattr(self, name), name)))
        object.__setattr__(self, "fov_y_degrees", check_real("camera fov", self.fov_y_degrees, 0.0, 180.0,
                                                             lower_open=True, unit="degrees"))
        object.__setattr__(self, "near", check_real("camera near", self.near, 0.0, lower_open=True, unit="metres"))
        forward = np.subtract(self.target, self.position)
        if np.linalg.norm(forward) == 0.0:
            raise ParamError("camera position and target are the same point")
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-9 * np.linalg.norm(forward) * np.linalg.norm(self.up):
            raise ParamError(f"camera up = {self.up}: must not be parallel to the view direction")

    @property
    def focal(self) -> float:
        """``1 / tan(fov_y / 2)``: the projection's vertical scale."""
        return 1.0 / math.tan(math.radians(self.fov_y_degrees) / 2.0)

    @property
    def distance(self) -> float:
        """Distance from the position to the target."""
        return float(np.linalg.norm(np.subtract(self.target, self.position)))

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ``(right, up, forward)`` vectors of the camera, a right-handed view frame."""
        return _basis(np.subtract(self.target, self.position), np.asarray(self.up))

    def project(self, points, width: int, height: int) -> np.ndarray:
        """Where world ``points`` ``(..., 3)`` fall in an image of ``width`` x ``height`` pixels, as the
        renderer projects them: ``(..., 3)`` float64 ``(column, row, depth)``, pixels from the image's
        top-left corner (x right, y down; pixel ``(i, j)`` has its centre at ``(i + 0.5, j + 0.5)``) and
        metres along the view direction (a point at depth <= 0 is behind the eye: column and row 0)."""
        right, up, forward = self.basis()
        d = np.asarray(points, dtype=np.float64) - np.asarray(self.position)
        z = d @ forward
        ahead = z > 0.0
        safe = np.where(ahead, z, 1.0)
        ndc_x = self.focal * (d @ right) / (width / height * safe)
        ndc_y = self.focal * (d @ up) / safe
        column = np.where(ahead, (0.5 + 0.5 * ndc_x) * width, 0.0)
        row = np.where(ahead, (0.5 - 0.5 * ndc_y) * height, 0.0)
        return np.stack([column, row, z], axis=-1)

    @classmethod
    def parse(cls, text: str) -> Camera:
        """A camera from ``"px,py,pz:tx,ty,tz[:fov]"`` (position, target, optional fov degrees).

        Raises:
            ParamError: The text is not in that form.
        """
        parts = str(text).split(":")
        try:
            if len(parts) not in (2, 3):
                raise ValueError
            position, target = ([float(c) for c in p.split(",")] for p in parts[:2])
            fov = float(parts[2]) if len(parts) == 3 else DEFAULT_FOV
        except ValueError:
            raise ParamError(f"camera {text!r}: must be px,py,pz:tx,ty,tz or px,py,pz:tx,ty,tz:fov") from None
        return cls(position=position, target=target, fov_y_degrees=fov)

    @classmethod
    def framing(cls, lo, hi, aspect: float, fov_y_degrees: float = DEFAULT_FOV, view=DEFAULT_VIEW,
                up=(0.0, 1.0, 0.0), margin: float = 1.05) -> Camera:
        """The camera looking along ``-view`` at the centre of a box, just far enough to see it all.

        The distance is the smallest at which every corner of the box, its extent scaled by
        ``margin``, projects inside the image.

        Args:
            lo: One corner of the box, world coordinates.
            hi: The opposite corner.
            aspect: Image width over height.
            fov_y_degrees: Vertical field of view.
            view: Direction from the box's centre toward the camera.
            up: World up direction.
            margin: Extra room around the box, a factor >= 1.
        """
        lo, hi = _vector(lo, "lo"), _vector(hi, "hi")
        centre = (lo + hi) / 2.0
        right, cam_up, forward = _basis(-_vector(view, "view"), _vector(up, "up"))
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        rel = corners - centre
        tan_y = math.tan(math.radians(fov_y_degrees) / 2.0)
        tan_x = tan_y * aspect
        along = rel @ forward
        need = np.maximum(np.abs(rel @ right) * margin / tan_x, np.abs(rel @ cam_up) * margin / tan_y) - along
        distance = max(float(need.max()), 1e-3)
        return cls(position=centre - forward * distance, target=centre, up=up, fov_y_degrees=fov_y_degrees,
                   near=min(0.05, distance * 1e-3))

    @classmethod
    def fitting(cls, points, aspect: float, fov_y_degrees: float = DEFAULT_FOV, view=DEFAULT_VIEW,
                up=(0.0, 1.0, 0.0), margin: float = 1.05) -> Camera:
        """The nearest camera looking along ``-view`` whose image holds every one of ``points``.

        Unlike :meth:`framing`, which fits a box, this fits the points themselves, exactly: for
        each image axis, the constraints ``|x_i - c_x| <= a (z_i - c_z)`` (``a`` the half-angle's
        tangent over ``margin``) bound how near the camera may come, and centre it.

        Args:
            points: ``(n, 3)`` world positions, n >= 1.
            aspect: As for :meth:`framing`.
            fov_y_degrees: As for :meth:`framing`.
            view: As for :meth:`framing`.
            up: As for :meth:`framing`.
            margin: As for :meth:`framing`.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0 or not np.isfinite(pts).all():
            raise ParamError("camera fitting: needs at least one finite point")
        right, cam_up, forward = _basis(-_vector(view, "view"), _vector(up, "up"))
        x, y, z = pts @ right, pts @ cam_up, pts @ forward
        tan_y = math.tan(math.radians(fov_y_degrees) / 2.0) / margin
        centre, depth = [], math.inf
        for coord, tan in ((x, tan_y * aspect), (y, tan_y)):
            lo, hi = float((coord - tan * z).max()), float((coord + tan * z).min())
            depth = min(depth, (hi - lo) / (2.0 * tan))  # the camera's forward coordinate, at most
            centre.append((lo + hi) / 2.0)
        depth = min(depth, float(z.min()) - 1e-3)
        eye = right * centre[0] + cam_up * centre[1] + forward * depth
        distance = max(float(z.mean()) - depth, 1e-3)
        return cls(position=eye, target=eye + forward * distance, up=up, fov_y_degrees=fov_y_degrees,
                   near=min(0.05, (float(z.min()) - depth) * 0.5))

    @classmethod
    def for_flames(cls, cloth: Cloth, offsets, aspect: float, **kwargs) -> Camera:
        """The default framing of flames: every one, with room for it to rise and sway.

        Args:
            cloth: The flames' cloth.
            offsets: ``(n_flames, 3)`` world position of each flame's base, metres.
            aspect: Image width over height.
            **kwargs: Passed to :meth:`framing`.
        """
        return cls.framing(*flame_bounds(cloth, offsets), aspect, **kwargs)

    @classmethod
    def for_scene(cls, scene: Scene, aspect: float, **kwargs) -> Camera:
        """The default framing of a scene's flames, wherever its motion takes them (:func:`scene_bounds`);
        for flames that stand still and upright, :meth:`for_flames` at their offsets."""
        return cls.framing(*scene_bounds(scene), aspect, **kwargs)


def _basis(forward: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    forward = forward / np.linalg.norm(forward)
    right = np.cross(forward, up)
    right = right / np.linalg.norm(right)
    return right, np.cross(right, forward), forward


def flame_bounds(cloth: Cloth, offsets) -> tuple[np.ndarray, np.ndarray]:
    """A world box that holds every flame of ``cloth`` at ``offsets`` (``(n_flames, 3)``) through its motion.

    A flame of rest height ``H`` (its cloth's ``(height - 1) * spacing``) rises to about 1.5 H
    under buoyancy and sways back along -Z by up to about 0.7 H; the box allows for that, and for
    a little sideways sway.

    Returns:
        ``(lo, hi)``, opposite corners, float64 metres.
    """
    lo, hi = _flame_box(cloth)
    offsets = np.asarray(offsets, dtype=np.float64)
    return offsets.min(axis=0) + lo, offsets.max(axis=0) + hi


def _flame_box(cloth: Cloth) -> tuple[np.ndarray, np.ndarray]:
    """The box :func:`flame_bounds` allows one upright flame, relative to its base, metres."""
    spacing = float(cloth.spacing)
    half = (cloth.width - 1) * spacing / 2.0
    height = (cloth.height - 1) * spacing
    return (np.array([-half - 0.1 * height, 0.0, -0.7 * height]),
            np.array([half + 0.1 * height, 1.5 * height, 0.2 * height]))


def scene_bounds(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """A world box that holds every flame of ``scene`` wherever its motion takes it.

    Each base ranges over its offset plus its motion path's keys (``"smooth"`` runs monotonically
    between them, so it passes none). An upright flame that never turns gets :func:`flame_bounds`'s
    box about its base. One that turns about Y alone gets that box's height and its reach across
    (its farthest corner from the Y axis) in X and Z; one that turns otherwise, its reach (the
    farthest corner) every way, since buoyancy lifts its cloth whichever way its base faces. For
    flames that stand still and upright, this is :func:`flame_bounds` at their offsets.

    Returns:
        ``(lo, hi)``, opposite corners, float64 metres.
    """
    curves = scene.curves()
    n = scene.n_flames
    low, high = np.zeros((n, 3)), np.zeros((n, 3))
    for f, path in _each_flame(curves.get("path")):
        low[f], high[f] = path.extremes()
    tilted, turned = scene.orient[:, [0, 2]].any(axis=1), scene.orient[:, 1] != 0.0
    for f, rotate in _each_flame(curves.get("rotate")):
        tilted[f] |= bool(rotate.values[:, [0, 2]].any())
        turned[f] = True
    offsets = scene.offsets
    if not (tilted | turned).any():
        return flame_bounds(scene.cloth, np.concatenate([offsets + low, offsets + high]))
    box_lo, box_hi = _flame_box(scene.cloth)
    corner = np.maximum(-box_lo, box_hi)
    across, reach = float(np.hypot(corner[0], corner[2])), float(np.linalg.norm(corner))
    yawed = np.array([box_lo, box_hi]) * [0.0, 1.0, 0.0] + np.array([-across, across])[:, None] * [1.0, 0.0, 1.0]
    lo = np.where(tilted[:, None], -reach, np.where(turned[:, None], yawed[0], box_lo)) + offsets + low
    hi = np.where(tilted[:, None], reach, np.where(turned[:, None], yawed[1], box_hi)) + offsets + high
    return lo.min(axis=0), hi.max(axis=0)


def _each_flame(curve: Curve | tuple | None):
    """``(flames, curve)`` for each curve of a key (one for all, or one or None per flame): the index of
    the flame it drives, or a slice of them all for one for all."""
    if isinstance(curve, Curve):
        yield slice(None), curve
    elif curve is not None:
        yield from ((f, c) for f, c in enumerate(curve) if c is not None)
