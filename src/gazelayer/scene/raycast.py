"""A small analytic ray caster for the built-in scenes: planes, boxes with a yaw, spheres and
vertical cylinders, textured with scikit-image's bundled sample images (offline), shaded by one
directional light. Deterministic: the same arguments give bit-identical tensors."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import torch

from gazelayer.scene.core import srgb_to_linear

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
