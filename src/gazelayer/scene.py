"""RGB-D scenes: the input of the focal-stack renderer (paper Sec. 3.3; DESIGN.md "Conventions").

A :class:`Scene` is a colour image ``(3, H, W)`` (float32, linear intensity in [0, 1]) with a depth
map ``(H, W)`` in diopters (0 = infinity, larger = nearer) over a field of ``fov_rad`` radians
across its width (square pixels, pitch ``fov_rad / W``).

Sources:

* :func:`builtin` -- three procedural scenes of high depth complexity like the paper's scenes
  (a), (b), (c): ``"hall"`` (a), ``"shelf"`` (b) and ``"candle"`` (c). They are rendered by a small
  analytic ray caster (planes, axis-aligned boxes with a yaw, spheres, vertical cylinders, textured
  with scikit-image's bundled sample images), deterministically, at any resolution. The world is
  fixed, the field is a window of it: at the default field (the prototype's angular pitch, DESIGN.md)
  a 256-pixel scene is the centre crop of the 1440-pixel one.
* :func:`middlebury` -- the real Middlebury 2014 *Motorcycle* scene bundled with scikit-image,
  converted to metric depth with its calibration.
* :func:`load_rgbd` -- the user's own colour and depth files.
"""

from __future__ import annotations

import enum
import functools
import math
import os
import pathlib
from dataclasses import dataclass

import numpy as np
import torch

from gazelayer.checks import real_number
from gazelayer.optics import prototype

__all__ = [
    "Scene",
    "DepthUnit",
    "builtin_names",
    "builtin",
    "middlebury",
    "load_rgbd",
    "srgb_to_linear",
    "linear_to_srgb",
    "MIDDLEBURY_FOCAL_PX",
    "MIDDLEBURY_BASELINE_MM",
    "MIDDLEBURY_DOFFS_PX",
]

# Calibration of skimage.data.stereo_motorcycle() (its docstring; valid for the 4x down-sampled pair).
MIDDLEBURY_FOCAL_PX = 994.978
MIDDLEBURY_BASELINE_MM = 193.001
MIDDLEBURY_DOFFS_PX = 31.086


# ----------------------------------------------------------------------------------------------
# colour encoding


def srgb_to_linear(x):
    """sRGB-encoded values in [0, 1] to linear intensity (IEC 61966-2-1). Tensors or arrays."""
    lib = torch if isinstance(x, torch.Tensor) else np
    return lib.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    """Linear intensity in [0, 1] to sRGB encoding (for viewing / PNG files). Tensors or arrays."""
    lib = torch if isinstance(x, torch.Tensor) else np
    x = lib.clip(x, 0.0, 1.0)
    return lib.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


# ----------------------------------------------------------------------------------------------
# the scene


@dataclass(frozen=True)
class Scene:
    """An RGB-D scene (paper Sec. 3.3), validated on construction.

    Attributes:
        color: ``(3, H, W)`` float32 tensor, linear intensity in [0, 1].
        depth_dpt: ``(H, W)`` float32 tensor, depth in diopters (finite, >= 0; 0 = infinity), on
            the same device as ``color``. Depth is axial (``1 / z``), so a fronto-parallel plane has
            constant depth.
        fov_rad: field of view across the width ``W`` in radians; pixels are square with pitch
            ``fov_rad / W``; pixel ``j`` is centred at ``((j + 0.5) / W - 0.5) * fov_rad``.
        name: a label for plots and file names.
    """

    color: torch.Tensor
    depth_dpt: torch.Tensor
    fov_rad: float
    name: str = "scene"

    def __post_init__(self) -> None:
        c, d = self.color, self.depth_dpt
        if not isinstance(c, torch.Tensor) or c.dtype != torch.float32 or c.ndim != 3 or c.shape[0] != 3:
            raise ValueError(
                f"color must be a float32 tensor of shape (3, H, W), got "
                f"{getattr(c, 'dtype', type(c))} {tuple(getattr(c, 'shape', ()))}"
            )
        if not isinstance(d, torch.Tensor) or d.dtype != torch.float32 or d.shape != c.shape[1:]:
            raise ValueError(
                f"depth_dpt must be a float32 tensor of shape {tuple(c.shape[1:])} "
                f"(the colour's H, W), got {getattr(d, 'dtype', type(d))} "
                f"{tuple(getattr(d, 'shape', ()))}"
            )
        if d.device != c.device:
            raise ValueError(f"depth_dpt is on {d.device} but color on {c.device}")
        if c.shape[1] < 1 or c.shape[2] < 1:
            raise ValueError(f"color must have at least one pixel, got shape {tuple(c.shape)}")
        if not bool(torch.isfinite(c).all()) or bool((c < 0).any()) or bool((c > 1).any()):
            raise ValueError("color must be finite and within [0, 1]")
        if not bool(torch.isfinite(d).all()):
            raise ValueError("depth_dpt must be finite (0 dpt is infinity; NaN/inf are not depths)")
        if bool((d < 0).any()):
            raise ValueError(f"depth_dpt must be >= 0 dpt, got minimum {float(d.min())}")
        f = self.fov_rad
        if not (isinstance(f, (int, float)) and math.isfinite(f) and 0 < f < math.pi):
            raise ValueError(f"fov_rad must be a finite angle in (0, pi) rad, got {f!r}")
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a str, got {self.name!r}")

    @property
    def height(self) -> int:
        return int(self.color.shape[1])

    @property
    def width(self) -> int:
        return int(self.color.shape[2])

    @property
    def pitch_rad(self) -> float:
        """Angular size of one pixel in radians, ``fov_rad / W``."""
        return self.fov_rad / self.width

    @property
    def depth_range_dpt(self) -> tuple[float, float]:
        """``(far, near)``: the smallest and largest depth in dpt."""
        return float(self.depth_dpt.min()), float(self.depth_dpt.max())

    def to(self, device) -> Scene:
        """The same scene with its tensors on ``device``."""
        return Scene(self.color.to(device), self.depth_dpt.to(device), self.fov_rad, self.name)

    @property
    def half_field_rad(self) -> tuple[float, float]:
        """Half the field across and down, ``(x, y)`` in rad."""
        return self.fov_rad / 2, self.fov_rad * self.height / self.width / 2

    def pixel_at(self, gaze_rad: tuple[float, float]) -> tuple[int, int]:
        """``(row, col)`` of the pixel a ray at visual angle ``gaze_rad = (x, y)`` (rad; x right,
        y down, 0 at the centre) hits; a ray on the field's edge hits the edge pixel.

        Raises:
            ValueError: the ray lies outside the field (the message gives both in degrees).
        """
        x, y = (float(v) for v in gaze_rad)
        hx, hy = self.half_field_rad
        if not (abs(x) <= hx * (1 + 1e-9) and abs(y) <= hy * (1 + 1e-9)):
            raise ValueError(
                f"gaze ({math.degrees(x):.3g}, {math.degrees(y):.3g}) deg lies outside the field of "
                f"scene {self.name!r} (|x| <= {math.degrees(hx):.3g}, |y| <= {math.degrees(hy):.3g} deg)"
            )
        p = self.pitch_rad
        col = min(self.width - 1, max(0, math.floor(x / p + self.width / 2)))
        row = min(self.height - 1, max(0, math.floor(y / p + self.height / 2)))
        return row, col

    def depth_at(self, gaze_rad: tuple[float, float]) -> float:
        """Depth in dpt of the pixel :meth:`pixel_at` finds."""
        row, col = self.pixel_at(gaze_rad)
        return float(self.depth_dpt[row, col])

    def pixel_rad(self, row: int, col: int) -> tuple[float, float]:
        """Visual angle ``(x, y)`` in rad of the centre of pixel ``(row, col)``."""
        p = self.pitch_rad
        return ((col + 0.5) - self.width / 2) * p, ((row + 0.5) - self.height / 2) * p


def _prototype_fov(n_px: int) -> float:
    return n_px * prototype().back.pitch_rad


# ----------------------------------------------------------------------------------------------
# textures (scikit-image's bundled sample images, offline)


@functools.cache
def _texture(name: str, device: str = "cpu") -> torch.Tensor:
    """Sample image ``name`` of ``skimage.data`` as a linear float32 ``(3, h, w)`` tensor on
    ``device`` (cached; callers never modify it)."""
    if device != "cpu":
        return _texture(name).to(device)
    from skimage import data

    img = np.asarray(getattr(data, name)())
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    img = srgb_to_linear(img[..., :3].astype(np.float32) / 255.0)
    return torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))


@dataclass(frozen=True)
class _Material:
    """Texture ``texture`` (a ``skimage.data`` name, or ``None`` for plain) tiled every ``tile_m``
    metres, multiplied by ``tint`` (linear RGB); ``emissive`` skips the shading."""

    texture: str | None
    tint: tuple[float, float, float]
    tile_m: float = 1.0
    emissive: bool = False


def _sample(tex: torch.Tensor, s: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Bilinear, wrapping samples of ``tex`` ``(3, h, w)`` at texture coordinates ``(s, t)``
    (1 = one tile) -> ``(3, n)``."""
    _, h, w = tex.shape
    x = torch.remainder(s, 1.0) * w - 0.5
    y = torch.remainder(t, 1.0) * h - 0.5
    x0, y0 = torch.floor(x), torch.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = torch.remainder(x0.long(), w), torch.remainder(y0.long(), h)
    x1, y1 = torch.where(x0 == w - 1, 0, x0 + 1), torch.where(y0 == h - 1, 0, y0 + 1)
    flat = tex.reshape(3, -1)
    out = 0
    for yy, wy in ((y0, 1 - fy), (y1, fy)):
        for xx, wx in ((x0, 1 - fx), (x1, fx)):
            out = out + flat.index_select(1, yy * w + xx) * (wy * wx)
    return out


# ----------------------------------------------------------------------------------------------
# a small analytic ray caster. Camera at the origin, x right, y down, z forward (metres); the ray
# of the pixel at angles (ax, ay) has direction (tan ax, tan ay, 1), so its depth is 1 / t.

_LIGHT = torch.tensor([-0.35, -0.8, -0.5], dtype=torch.float64)
_LIGHT = (_LIGHT / _LIGHT.norm()).tolist()


def _rot_y(yaw_rad: float):
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return ((c, 0.0, s), (0.0, 1.0, 0.0), (-s, 0.0, c))  # rows: local axes in camera coordinates


def _to_local(d, center, yaw_rad):
    """Ray origin (0) and directions ``d`` ``(3, n)`` in the frame of a primitive at ``center``
    rotated by ``yaw_rad`` about the vertical axis."""
    r = _rot_y(yaw_rad)
    o = [-sum(r[k][i] * center[i] for i in range(3)) for k in range(3)]
    dl = [r[k][0] * d[0] + r[k][1] * d[1] + r[k][2] * d[2] for k in range(3)]
    return o, dl, r


def _from_local(n_local, r):
    """Local normal components -> camera frame (inverse rotation)."""
    return torch.stack([sum(r[k][i] * n_local[k] for k in range(3)) for i in range(3)])


def _aabb(center, ext):
    return tuple(c - e for c, e in zip(center, ext)), tuple(c + e for c, e in zip(center, ext))


def _tan_rect(aabb):
    """Conservative rectangle ``(x0, x1, y0, y1)`` of ray directions ``(x/z, y/z)`` that can meet the
    axis-aligned box ``aabb`` (extremes of ``x/z`` over a box in ``z > 0`` lie at its corners);
    ``None`` when the box reaches behind the eye (test every ray)."""
    if aabb is None or aabb[0][2] <= 1e-9:
        return None
    (x0, y0, z0), (x1, y1, z1) = aabb
    xs = [x / z for x in (x0, x1) for z in (z0, z1)]
    ys = [y / z for y in (y0, y1) for z in (z0, z1)]
    return min(xs), max(xs), min(ys), max(ys)


@dataclass(frozen=True)
class _Plane:
    """A rectangle (or unbounded plane) through ``center`` spanned by the unit axes ``u``, ``v``."""

    center: tuple[float, float, float]
    u: tuple[float, float, float]
    v: tuple[float, float, float]
    half_u: float
    half_v: float
    material: _Material

    def aabb(self):
        if math.isinf(self.half_u) or math.isinf(self.half_v):
            return None
        ext = [abs(self.u[i]) * self.half_u + abs(self.v[i]) * self.half_v for i in range(3)]
        return _aabb(self.center, ext)

    def hit(self, d):
        u, v, c = self.u, self.v, self.center
        n = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
        den = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        num = n[0] * c[0] + n[1] * c[1] + n[2] * c[2]
        t = num / torch.where(den.abs() < 1e-12, torch.full_like(den, 1e-12), den)
        p = [t * d[i] - c[i] for i in range(3)]
        s = p[0] * u[0] + p[1] * u[1] + p[2] * u[2]
        q = p[0] * v[0] + p[1] * v[1] + p[2] * v[2]
        ok = (t > 0) & (s.abs() <= self.half_u) & (q.abs() <= self.half_v)
        normal = torch.tensor(n, dtype=d.dtype, device=d.device)[:, None].expand(3, d.shape[1])
        return torch.where(ok, t, math.inf), normal, s, q


@dataclass(frozen=True)
class _Box:
    """A box of half sizes ``half`` about ``center``, rotated by ``yaw_rad`` about the vertical."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]
    material: _Material
    yaw_rad: float = 0.0

    def aabb(self):
        r = _rot_y(self.yaw_rad)
        return _aabb(self.center, [sum(abs(r[k][i]) * self.half[k] for k in range(3)) for i in range(3)])

    def hit(self, d):
        o, dl, r = _to_local(d, self.center, self.yaw_rad)
        t_near, t_far, axis_near = None, None, None
        for k in range(3):
            dk = torch.where(dl[k].abs() < 1e-12, torch.full_like(dl[k], 1e-12), dl[k])
            t1, t2 = (-self.half[k] - o[k]) / dk, (self.half[k] - o[k]) / dk
            lo, hi = torch.minimum(t1, t2), torch.maximum(t1, t2)
            if t_near is None:
                t_near, t_far, axis_near = lo, hi, torch.zeros_like(lo, dtype=torch.long)
            else:
                axis_near = torch.where(lo > t_near, k, axis_near)
                t_near, t_far = torch.maximum(t_near, lo), torch.minimum(t_far, hi)
        ok = (t_far >= t_near) & (t_near > 0)
        p = [o[k] + t_near * dl[k] for k in range(3)]
        n_local = [torch.where(axis_near == k, torch.sign(p[k]), 0.0) for k in range(3)]
        # texture coordinates: the two coordinates of the face, plus an offset per face
        s = torch.where(axis_near == 0, p[2], p[0]) + axis_near * 0.37
        q = torch.where(axis_near == 1, p[2], p[1])
        return torch.where(ok, t_near, math.inf), _from_local(n_local, r), s, q


@dataclass(frozen=True)
class _Sphere:
    center: tuple[float, float, float]
    radius: float
    material: _Material

    def aabb(self):
        return _aabb(self.center, [self.radius] * 3)

    def hit(self, d):
        c = self.center
        a = d[0] ** 2 + d[1] ** 2 + d[2] ** 2
        b = d[0] * c[0] + d[1] * c[1] + d[2] * c[2]
        disc = b * b - a * (sum(ci * ci for ci in c) - self.radius**2)
        t = (b - torch.sqrt(disc.clamp_min(0))) / a
        ok = (disc >= 0) & (t > 0)
        n = torch.stack([(t * d[i] - c[i]) / self.radius for i in range(3)])
        s = torch.atan2(n[0], -n[2]) * (self.radius / 1.0)
        q = torch.acos(n[1].clamp(-1, 1)) * self.radius
        return torch.where(ok, t, math.inf), n, s, q


@dataclass(frozen=True)
class _Cylinder:
    """A vertical cylinder of ``radius`` about the axis ``(x, z) = axis_xz`` from ``y_top`` down to
    ``y_bottom`` (y points down), with a top cap."""

    axis_xz: tuple[float, float]
    radius: float
    y_top: float
    y_bottom: float
    material: _Material

    def aabb(self):
        (cx, cz), r = self.axis_xz, self.radius
        return (cx - r, self.y_top, cz - r), (cx + r, self.y_bottom, cz + r)

    def hit(self, d):
        cx, cz = self.axis_xz
        a = d[0] ** 2 + d[2] ** 2
        b = d[0] * cx + d[2] * cz
        disc = b * b - a * (cx * cx + cz * cz - self.radius**2)
        t_side = (b - torch.sqrt(disc.clamp_min(0))) / a
        y_side = t_side * d[1]
        side = (disc >= 0) & (t_side > 0) & (y_side >= self.y_top) & (y_side <= self.y_bottom)
        dy = torch.where(d[1].abs() < 1e-12, torch.full_like(d[1], 1e-12), d[1])
        t_cap = self.y_top / dy
        cap = (t_cap > 0) & ((t_cap * d[0] - cx) ** 2 + (t_cap * d[2] - cz) ** 2 <= self.radius**2)
        t_cap = torch.where(cap, t_cap, math.inf)
        t_side = torch.where(side, t_side, math.inf)
        use_cap = t_cap < t_side
        t = torch.minimum(t_cap, t_side)
        nx = torch.where(use_cap, 0.0, (t * d[0] - cx) / self.radius)
        nz = torch.where(use_cap, 0.0, (t * d[2] - cz) / self.radius)
        ny = torch.where(use_cap, -1.0, 0.0)
        s = torch.atan2(nx, -nz) * self.radius
        q = torch.where(use_cap, t * d[0], t * d[1])
        return t, torch.stack([nx, ny, nz]), s, q


def _shade(prims, d: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Colour ``(3, n)`` and ray parameter ``t`` ``(n,)`` of the nearest hit along each ray ``d``."""
    hits = [p.hit(d) for p in prims]
    t, idx = torch.stack([h[0] for h in hits]).min(dim=0)
    if not bool(torch.isfinite(t).all()):  # pragma: no cover - every scene has a backdrop
        raise RuntimeError("ray caster: a ray hit nothing")
    color = torch.zeros(3, d.shape[1], device=d.device)
    light = torch.tensor(_LIGHT, device=d.device)
    for k, (prim, (_, normal, s, q)) in enumerate(zip(prims, hits)):
        sel = (idx == k).nonzero().squeeze(1)
        if sel.numel() == 0:
            continue
        m = prim.material
        rgb = torch.tensor(m.tint, device=d.device)[:, None].expand(3, sel.numel())
        if m.texture is not None:
            tex = _texture(m.texture, str(d.device))
            rgb = rgb * _sample(tex, s[sel] / m.tile_m, q[sel] / m.tile_m)
        if not m.emissive:
            n = normal[:, sel]
            facing = torch.where((n * d[:, sel]).sum(0) > 0, -1.0, 1.0)  # normals face the eye
            lam = ((n * light[:, None]).sum(0) * facing).clamp_min(0)
            rgb = rgb * (0.4 + 0.6 * lam)
        color[:, sel] = rgb
    return color, t


def _raycast(prims, n_px: int, fov_rad: float, device) -> tuple[torch.Tensor, torch.Tensor]:
    """Colour ``(3, n, n)`` and depth ``(n, n)`` (dpt) of the primitives on an ``n_px`` square grid.

    Rays are cast in square tiles (small tensors stay in cache); a tile tests only the primitives
    whose conservative screen rectangle it overlaps."""
    pitch = fov_rad / n_px
    # pixel-centre angles computed as (i + 0.5 - n/2) * pitch, so that the grid of a smaller n at
    # the same pitch is exactly the centre crop of a larger one
    ang = (torch.arange(n_px, dtype=torch.float64) + 0.5 - n_px / 2) * pitch
    tan64 = torch.tan(ang)
    tan = tan64.to(device=device, dtype=torch.float32)
    rects = [_tan_rect(p.aabb()) for p in prims]
    color = torch.empty(3, n_px, n_px, device=device)
    depth = torch.empty(n_px, n_px, device=device)
    for r0 in range(0, n_px, _TILE_PX):
        ty = tan[r0 : r0 + _TILE_PX]
        y_lo, y_hi = float(tan64[r0]), float(tan64[min(n_px, r0 + _TILE_PX) - 1])
        for c0 in range(0, n_px, _TILE_PX):
            tx = tan[c0 : c0 + _TILE_PX]
            x_lo, x_hi = float(tan64[c0]), float(tan64[min(n_px, c0 + _TILE_PX) - 1])
            sub = [
                p
                for p, r in zip(prims, rects)
                if r is None or not (r[1] < x_lo or r[0] > x_hi or r[3] < y_lo or r[2] > y_hi)
            ]
            dy, dx = torch.meshgrid(ty, tx, indexing="ij")
            d = torch.stack([dx.reshape(-1), dy.reshape(-1), torch.ones_like(dx).reshape(-1)])
            c, t = _shade(sub, d)
            h, w = dy.shape
            color[:, r0 : r0 + h, c0 : c0 + w] = c.clamp(0, 1).reshape(3, h, w)
            depth[r0 : r0 + h, c0 : c0 + w] = (1.0 / t).reshape(h, w)
    return color, depth


_TILE_PX = 128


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
            (a centred window of the 46 deg field, DESIGN.md), so that 1440 px is the full field.
        device: torch device of the tensors.

    Deterministic: the same arguments give bit-identical tensors.
    """
    if name not in _BUILTINS:
        raise ValueError(f"name must be one of {builtin_names()}, got {name!r}")
    if not (isinstance(n_px, int) and n_px > 0):
        raise ValueError(f"n_px must be a positive int, got {n_px!r}")
    fov = _prototype_fov(n_px) if fov_rad is None else fov_rad
    if not (isinstance(fov, (int, float)) and math.isfinite(fov) and 0 < fov < math.radians(120)):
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
# the user's files


class DepthUnit(enum.Enum):
    """Unit of the values of a depth file."""

    DIOPTERS = "dpt"
    METRES = "m"
    MILLIMETRES = "mm"


def _imread(path: pathlib.Path, role: str) -> np.ndarray:
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # must precede OpenCV's first EXR read
    import cv2

    if not path.is_file():
        raise FileNotFoundError(f"{role} file {str(path)!r} does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if (
        img is None
        and path.suffix.lower() == ".exr"
        and "OpenEXR: NO" in " ".join(cv2.getBuildInformation().split())
    ):
        raise ValueError(
            f"{role} file {str(path)!r}: this OpenCV build has no OpenEXR support; "
            "convert the file to 16-bit PNG/TIFF or .npy"
        )
    if img is None:
        raise ValueError(f"{role} file {str(path)!r} could not be read as an image")
    return img


def _load_color(path: pathlib.Path) -> np.ndarray:
    img = _imread(path, "colour")
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] not in (1, 3, 4):
        raise ValueError(f"colour file {str(path)!r} has {img.shape[2]} channels; need 1, 3 or 4")
    if img.shape[2] >= 3:
        img = img[..., 2::-1]  # OpenCV's BGR(A) -> RGB
    img = np.repeat(img, 3, axis=2) if img.shape[2] == 1 else img
    if img.dtype == np.uint8:
        rgb = srgb_to_linear(img.astype(np.float32) / 255.0)
    elif img.dtype == np.uint16:
        rgb = srgb_to_linear(img.astype(np.float32) / 65535.0)
    elif img.dtype in (np.float32, np.float64):  # EXR/PFM: linear already
        rgb = img.astype(np.float32)
        if not np.isfinite(rgb).all() or rgb.min() < 0 or rgb.max() > 1:
            raise ValueError(
                f"colour file {str(path)!r}: floating-point colour must be finite and "
                f"in [0, 1] (linear), got [{np.nanmin(rgb)}, {np.nanmax(rgb)}]"
            )
    else:
        raise ValueError(f"colour file {str(path)!r} has unsupported sample type {img.dtype}")
    return np.ascontiguousarray(rgb.transpose(2, 0, 1))


def _load_depth(path: pathlib.Path, unit: DepthUnit | None) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise FileNotFoundError(f"depth file {str(path)!r} does not exist")
        try:
            raw = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"depth file {str(path)!r} could not be read: {exc}") from None
        default = DepthUnit.DIOPTERS
    else:
        raw = _imread(path, "depth")
        default = DepthUnit.MILLIMETRES if raw.dtype == np.uint16 else DepthUnit.DIOPTERS
        if raw.ndim == 3:
            if not np.array_equal(raw[..., :1].repeat(raw.shape[2], 2), raw):
                raise ValueError(f"depth file {str(path)!r} has {raw.shape[2]} different channels; need one")
            raw = raw[..., 0]
    unit = default if unit is None else unit
    if raw.ndim != 2 or raw.dtype.kind not in "fiu":
        raise ValueError(
            f"depth file {str(path)!r} must hold a 2-D numeric array, got {raw.dtype} {raw.shape}"
        )
    z = raw.astype(np.float64)
    if np.isnan(z).any():
        raise ValueError(f"depth file {str(path)!r} contains NaN")
    if unit is DepthUnit.DIOPTERS:
        if np.isinf(z).any() or (z < 0).any():
            raise ValueError(
                f"depth file {str(path)!r}: diopters must be finite and >= 0 "
                f"(0 = infinity), got minimum {z.min()}"
            )
        return z.astype(np.float32)
    if (z <= 0).any():
        raise ValueError(
            f"depth file {str(path)!r}: metric depth must be > 0, got minimum {z.min()} "
            f"{unit.value} (zero often marks missing depth; fill it first)"
        )
    metres = z / 1000.0 if unit is DepthUnit.MILLIMETRES else z
    return (1.0 / metres).astype(np.float32)  # +inf metres -> 0 dpt


def load_rgbd(
    color_path,
    depth_path,
    depth_unit: DepthUnit | None = None,
    fov_rad: float | None = None,
    name: str | None = None,
    *,
    device=None,
) -> Scene:
    """A :class:`Scene` from the user's colour and depth files (Sec. 3.3 input).

    Args:
        color_path: PNG/JPEG/TIFF (8 or 16 bit, sRGB-encoded, decoded to linear) or EXR/PFM
            (floating point, taken as linear, must lie in [0, 1]); grey images are replicated,
            alpha is dropped. Read with OpenCV (EXR support enabled).
        depth_path: ``.npy`` array ``(H, W)``, a 16-bit PNG, or a floating-point EXR/TIFF/PFM.
        depth_unit: unit of the depth values. ``None``: the file's own convention, millimetres
            for 16-bit PNG/TIFF, diopters for ``.npy`` and floating-point images. Diopters must be
            >= 0 (0 = infinity); metric depth must be > 0 (``inf`` m is infinity).
        fov_rad: field across the width in rad; default ``W`` times the prototype's back-panel
            pitch (DESIGN.md).
        name: the scene's name; default the colour file's stem.
        device: torch device of the tensors.

    Raises:
        ValueError naming the file: unreadable, mismatched sizes, NaN, negative or zero metric
        depth, out-of-range colour. FileNotFoundError for a missing file.
    """
    if depth_unit is not None and not isinstance(depth_unit, DepthUnit):
        raise ValueError(f"depth_unit must be a DepthUnit or None, got {depth_unit!r}")
    cpath, dpath = pathlib.Path(color_path), pathlib.Path(depth_path)
    color = _load_color(cpath)
    depth = _load_depth(dpath, depth_unit)
    if depth.shape != color.shape[1:]:
        raise ValueError(
            f"depth file {str(dpath)!r} is {depth.shape[1]}x{depth.shape[0]} px but colour "
            f"file {str(cpath)!r} is {color.shape[2]}x{color.shape[1]} px"
        )
    fov = _prototype_fov(color.shape[2]) if fov_rad is None else fov_rad
    dev = device or "cpu"
    return Scene(
        torch.from_numpy(color).to(dev),
        torch.from_numpy(depth).to(dev),
        fov,
        cpath.stem if name is None else name,
    )
