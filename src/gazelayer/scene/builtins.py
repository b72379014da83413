"""The scenes the project ships: the three procedural scenes of the paper's kind (a) hall,
(b) shelf, (c) candle, and the real Middlebury 2014 *Motorcycle* scene; :func:`named` gives any
of them by its name, the vocabulary of every command's ``--scene`` (paper Sec. 5.3)."""

from __future__ import annotations

import math
import numbers

import numpy as np
import torch

from gazelayer.checks import real_number
from gazelayer.scene.core import Scene, prototype_fov_rad, srgb_to_linear
from gazelayer.scene.raycast import (
    _Box,
    _Cylinder,
    _Material,
    _Plane,
    _raycast,
    _rot_y,
    _Sphere,
)

__all__ = [
    "builtin_names",
    "builtin",
    "middlebury",
    "names",
    "named",
    "MIDDLEBURY",
    "MIDDLEBURY_SCALE",
    "MIDDLEBURY_FOCAL_PX",
    "MIDDLEBURY_BASELINE_MM",
    "MIDDLEBURY_DOFFS_PX",
]

MIDDLEBURY = "middlebury"
"""The scene name of the Middlebury 2014 *Motorcycle* scene (:func:`middlebury`)."""

MIDDLEBURY_SCALE = 0.25
"""The scale of the Middlebury miniature a scene *name* gives (0.8-1.9 dpt, inside the display's
range; :func:`named`); :func:`middlebury` itself defaults to the real size."""

# Calibration of skimage.data.stereo_motorcycle() (its docstring; valid for the 4x down-sampled pair).
MIDDLEBURY_FOCAL_PX = 994.978
MIDDLEBURY_BASELINE_MM = 193.001
MIDDLEBURY_DOFFS_PX = 31.086

# ----------------------------------------------------------------------------------------------
# the three built-in scenes (world coordinates in metres; see _raycast for the axes)


def _yawed_axes(yaw_rad: float):
    """In-plane axes ``(u, v)`` of a vertical rectangle turned by ``yaw_rad`` (same sense as boxes)."""
    return _rot_y(yaw_rad)[0], (0.0, 1.0, 0.0)


def _hall():
    """Scene (a): a hall with a far brick wall (0.1 dpt), slanted floor and walls, a cabinet, a
    ball, a slanted picture, a book and a near marble (6.6 dpt) lined up around the line of sight."""
    brick = _Material("brick", (0.85, 0.55, 0.45), 1.6)
    floor = _Material("gravel", (0.7, 0.65, 0.55), 0.8)
    wall = _Material("grass", (0.55, 0.7, 0.6), 1.2)
    ceil = _Material("moon", (0.8, 0.8, 0.85), 2.0)
    return [
        _Plane((0, 0, 10.0), (1, 0, 0), (0, 1, 0), math.inf, math.inf, brick),
        _Plane((0, 1.5, 5.0), (1, 0, 0), (0, 0, 1), math.inf, math.inf, floor),
        _Plane((0, -2.0, 5.0), (1, 0, 0), (0, 0, 1), math.inf, math.inf, ceil),
        _Plane((-2.5, 0, 5.0), (0, 0, 1), (0, 1, 0), math.inf, math.inf, wall),
        _Plane((2.5, 0, 5.0), (0, 0, 1), (0, 1, 0), math.inf, math.inf, wall),
        _Box((-1.0, 0.9, 3.2), (0.5, 0.6, 0.35), _Material("coffee", (1.0, 0.9, 0.8), 0.9), 0.5),
        _Sphere((0.7, 0.25, 1.8), 0.35, _Material("chelsea", (1.0, 1.0, 1.0), 0.8)),
        _Plane(
            (0.03, -0.02, 1.0), *_yawed_axes(0.7), 0.12, 0.09, _Material("astronaut", (1.0, 1.0, 1.0), 0.24)
        ),
        _Box((-0.035, 0.03, 0.42), (0.03, 0.02, 0.03), _Material("text", (0.9, 0.85, 0.6), 0.06), 0.35),
        _Sphere((0.0071, 0.0063, 0.155), 0.004, _Material("immunohistochemistry", (1.0, 1.0, 1.0), 0.01)),
    ]


def _shelf():
    """Scene (b): a bookshelf receding obliquely from about 3 dpt to 0.4 dpt with books of several
    depths on three boards, the room's far wall (0.2 dpt) above it and a near ball (5 dpt)."""
    yaw = math.atan2(2.3, 1.0)  # the shelf runs along (1, 0, 2.3); its front faces the eye (-z local)
    along_axis, _ = _yawed_axes(yaw)
    front = _rot_y(yaw)[2]  # local +z (away from the front) in camera coordinates
    origin = (0.0, 0.3, 1.2)
    wood = _Material("gravel", (0.75, 0.5, 0.3), 0.5)

    def at(along_m, y_m, out_m):  # a point on the shelf frame
        return tuple(
            origin[i] + along_m * along_axis[i] - out_m * front[i] if i != 1 else y_m for i in range(3)
        )

    prims = [
        _Plane(
            (0, 0, 5.0), (1, 0, 0), (0, 1, 0), math.inf, math.inf, _Material("brick", (0.7, 0.75, 0.8), 1.4)
        ),
        _Plane(
            (0, 0.95, 5.0),
            (1, 0, 0),
            (0, 0, 1),
            math.inf,
            math.inf,
            _Material("gravel", (0.5, 0.45, 0.4), 1.0),
        ),
        _Plane(at(0, 0.3, 0), along_axis, (0, 1, 0), 1.7, 0.34, _Material("grass", (0.5, 0.4, 0.3), 0.6)),
    ]
    books = ["rocket", "page", "coins", "chelsea", "text", "camera", "coffee", "clock"]
    tints = [
        (1, 1, 1),
        (0.9, 0.8, 0.6),
        (0.6, 0.7, 0.9),
        (1, 1, 1),
        (0.9, 0.6, 0.5),
        (0.7, 0.9, 0.7),
        (1, 1, 1),
        (0.9, 0.9, 0.6),
    ]
    for row, y_board in enumerate((-0.03, 0.3, 0.63)):
        prims.append(_Box(at(0, y_board, 0.1), (1.7, 0.01, 0.1), wood, yaw))
        if row == 0:
            continue
        for i in range(13):
            along = -1.55 + 0.25 * i + 0.1 * row
            height = 0.16 + 0.14 * ((i * 7 + row * 3) % 5) / 4
            half_depth = 0.05 + 0.025 * ((i * 5 + row) % 3)
            k = (i + 3 * row) % len(books)
            prims.append(
                _Box(
                    at(along, y_board - 0.01 - height / 2, half_depth),
                    (0.04 + 0.02 * (i % 2), height / 2, half_depth),
                    _Material(books[k], tints[k], 0.3),
                    yaw,
                )
            )
    prims.append(_Sphere((0.01, 0.011, 0.2), 0.008, _Material("astronaut", (1, 1, 1), 0.03)))
    return prims


def _candle():
    """Scene (c): a candle (3 dpt) with its flame on a slanted table top in front of a far brick
    wall (0.4 dpt), a vase (1 dpt) and a near cup (5-6.6 dpt)."""
    table = _Material("gravel", (0.8, 0.55, 0.35), 0.4)
    return [
        _Plane(
            (0, 0, 2.5), (1, 0, 0), (0, 1, 0), math.inf, math.inf, _Material("brick", (0.85, 0.5, 0.4), 0.9)
        ),
        _Plane((0, 0.12, 1.25), (1, 0, 0), (0, 0, 1), 0.9, 1.25, table),
        _Plane(
            (0, 0.6, 2.5), (1, 0, 0), (0, 0, 1), math.inf, math.inf, _Material("grass", (0.3, 0.3, 0.35), 1.0)
        ),
        _Cylinder((0.0, 0.333), 0.009, -0.004, 0.12, _Material("moon", (1.9, 1.75, 1.45), 0.15)),
        _Sphere((0.0, -0.0125, 0.333), 0.0055, _Material(None, (1.0, 0.8, 0.35), emissive=True)),
        _Sphere((-0.07, 0.07, 1.0), 0.05, _Material("immunohistochemistry", (0.9, 0.9, 1.0), 0.1)),
        _Cylinder((0.06, 0.165), 0.02, 0.07, 0.12, _Material("colorwheel", (1, 1, 1), 0.08)),
    ]


_BUILTINS = {"hall": _hall, "shelf": _shelf, "candle": _candle}


def builtin_names() -> tuple[str, ...]:
    """Names of the built-in scenes, in the paper's order (a), (b), (c)."""
    return tuple(_BUILTINS)


def builtin(name: str, n_px: int = 256, fov_rad: float | None = None, *, device=None) -> Scene:
    """A built-in procedural scene (paper Sec. 5.3, scenes (a)-(c)) on an ``n_px`` square grid.

    Args:
        name: one of :func:`builtin_names`: ``"hall"`` (a), ``"shelf"`` (b), ``"candle"`` (c).
        n_px: pixels across (and down).
        fov_rad: field across in radians; default ``n_px`` times the prototype's back-panel pitch
            (a centred window of the 46 deg field, docs/design.md), so that 1440 px is the full field.
        device: torch device of the tensors.

    Deterministic: the same arguments give bit-identical tensors.
    """
    if name not in _BUILTINS:
        raise ValueError(f"name must be one of {builtin_names()}, got {name!r}")
    if not (isinstance(n_px, int) and n_px > 0):
        raise ValueError(f"n_px must be a positive int, got {n_px!r}")
    if fov_rad is None:
        fov = prototype_fov_rad(n_px)
        if not fov < math.radians(120):
            raise ValueError(
                f"n_px={n_px} at the prototype's pitch spans {math.degrees(fov):.4g} deg; the built-in "
                f"scenes cover less than 120 deg (at most {math.ceil(math.radians(120) / prototype_fov_rad(1)) - 1} "
                "px at that pitch): give a smaller n_px or a field fov_rad"
            )
    else:
        fov = fov_rad
    if not (
        isinstance(fov, numbers.Real)
        and not isinstance(fov, bool)
        and math.isfinite(fov)
        and 0 < fov < math.radians(120)
    ):
        raise ValueError(f"fov_rad must be a finite angle in (0, 120 deg), got {fov_rad!r}")
    color, depth = _raycast(_BUILTINS[name](), n_px, float(fov), device or "cpu")
    return Scene(color, depth, float(fov), name)


# ----------------------------------------------------------------------------------------------
# the real scene


def middlebury(
    scale: float = 1.0, n_px: int | None = None, fov_rad: float | None = None, *, device=None
) -> Scene:
    """The Middlebury 2014 *Motorcycle* scene bundled with scikit-image (offline), as RGB-D.

    ``skimage.data.stereo_motorcycle()`` returns the left and right images (500 x 741, 4x
    down-sampled) and the left view's ground-truth disparity (px, NaN/inf where unknown, about
    7 %). Depth follows from the calibration (:data:`MIDDLEBURY_FOCAL_PX`, baseline
    :data:`MIDDLEBURY_BASELINE_MM`, :data:`MIDDLEBURY_DOFFS_PX`): ``z_mm = f B / (d + doffs)``.
    **Unknown disparities are filled with the disparity of the nearest valid pixel** (Euclidean
    distance transform) before the conversion. As captured the scene spans about 2.1-5.0 m
    (0.20-0.47 dpt).

    Args:
        scale: geometric scale of a miniature of the scene (> 0): every diopter is multiplied by
            ``1 / scale`` (e.g. 0.8-1.9 dpt at 0.25), the image unchanged.
        n_px: if given, the centred 500 x 500 square, resized to ``n_px`` x ``n_px`` (colour by area
            averaging or bilinear, depth by nearest neighbour so no depths between surfaces arise).
        fov_rad: field across in rad; default the camera's own, ``width / f`` (paraxial), i.e.
            0.745 rad for the full image and 0.503 rad for the square.
        device: torch device of the tensors.
    """
    from scipy import ndimage
    from skimage import data

    real_number("scale", scale, positive=True)
    if n_px is not None and not (isinstance(n_px, int) and n_px > 0):
        raise ValueError(f"n_px must be a positive int or None, got {n_px!r}")
    left, _, disparity = data.stereo_motorcycle()
    valid = np.isfinite(disparity)
    _, (iy, ix) = ndimage.distance_transform_edt(~valid, return_indices=True)
    disparity = disparity[iy, ix].astype(np.float64)
    depth_m = MIDDLEBURY_FOCAL_PX * MIDDLEBURY_BASELINE_MM / (disparity + MIDDLEBURY_DOFFS_PX) / 1000.0
    depth = (1.0 / depth_m / scale).astype(np.float32)
    color = srgb_to_linear(left.astype(np.float32) / 255.0)
    width_px = color.shape[1]
    if n_px is not None:
        import cv2

        side = min(color.shape[:2])
        y0, x0 = (color.shape[0] - side) // 2, (color.shape[1] - side) // 2
        color, depth = color[y0 : y0 + side, x0 : x0 + side], depth[y0 : y0 + side, x0 : x0 + side]
        width_px = side
        if n_px != side:
            interp = cv2.INTER_AREA if n_px < side else cv2.INTER_LINEAR
            color = cv2.resize(color, (n_px, n_px), interpolation=interp)
            depth = cv2.resize(depth, (n_px, n_px), interpolation=cv2.INTER_NEAREST)
    fov = width_px / MIDDLEBURY_FOCAL_PX if fov_rad is None else fov_rad
    name = "middlebury" if scale == 1 else f"middlebury-x{scale:g}"
    color_t = torch.from_numpy(np.ascontiguousarray(np.clip(color, 0, 1).transpose(2, 0, 1)))
    return Scene(
        color_t.to(device or "cpu"),
        torch.from_numpy(np.ascontiguousarray(depth)).to(device or "cpu"),
        float(fov),
        name,
    )


# ----------------------------------------------------------------------------------------------
# every scene by name


def names() -> tuple[str, ...]:
    """Every scene name: the built-ins (a), (b), (c) and :data:`MIDDLEBURY`."""
    return (*builtin_names(), MIDDLEBURY)


def named(
    name: str,
    n_px: int = 256,
    fov_rad: float | None = None,
    *,
    middlebury_scale: float = MIDDLEBURY_SCALE,
    device=None,
) -> Scene:
    """The scene ``name`` (one of :func:`names`) on an ``n_px`` square grid over ``fov_rad``
    (rad; default ``n_px`` times the prototype's back-panel pitch).

    Built-ins are :func:`builtin`. :data:`MIDDLEBURY` is :func:`middlebury` at
    ``middlebury_scale`` (> 0; every dpt x 1/scale): its centred square resized to ``n_px``, shown
    over the same field as a built-in would be.
    """
    if name == MIDDLEBURY:
        fov = prototype_fov_rad(n_px) if fov_rad is None else fov_rad
        return middlebury(middlebury_scale, n_px=n_px, fov_rad=fov, device=device)
    if name not in builtin_names():
        raise ValueError(f"name must be one of {', '.join(names())}, got {name!r}")
    return builtin(name, n_px, fov_rad, device=device)
