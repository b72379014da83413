"""The two-layer multiplicative forward model (paper Sec. 3.4, Eq. 1-2; docs/design.md "The optics" 1-2).

An eye focused at ``D_f`` dpt looks through a front pattern ``p1`` whose virtual image lies at
``D1`` and a back pattern ``p2`` at ``D2``. The ray through pupil point ``u`` (m) that reaches
retinal angle ``x`` (rad) crosses layer ``i`` at ``x + u (D_i - D_f)``, so the retinal image is

    r(x) = mean_u  p1(x + u (D1 - D_f)) * p2(x + u (D2 - D_f))            (Eq. 2)

with the pupil sampled on the regular grid :func:`gazelayer.optics.pupil_offsets_m` of
:func:`gazelayer.optics.pupil_side` points per side, from the largest circle of confusion (in
pixels of its layer) over both layers (Eq. 1). Both layers cover the same field: ``fov_rad`` across
the width and ``fov_rad * H / W`` down the height of the back grid; the retina is sampled on the
back grid. Layers are sampled bilinearly with clamped edges (``grid_sample`` with
``align_corners=False``, where the normalised coordinate of angle ``theta`` is ``2 theta / fov``
for either layer, whatever its resolution).

For one layer held fixed, the map from the other pattern to the retinal image is linear
(:class:`LayerOperator`, with its exact adjoint: the scatter of ``grid_sample``'s backward pass),
which is what the NTF updates of Eq. 4 need (:mod:`gazelayer.decompose`).

Every view is a pure translation of each layer. When the back grid is an integer multiple of the
front grid along both axes (the prototype's 2:1, or 1:1), views are computed as integer-plus-
fractional shifts: ``lerp`` of two slices of the layer padded by replication, the x pass shared by
the views of one pupil column (see "views as translations" below) -- the same values as
``grid_sample`` up to the float32 rounding of its coordinates, with no sampling grids and an exact
adjoint by the same slices. Other ratios batch the views of a focus distance into
``grid_sample`` calls (as rows of the sampling grid), a chunk of views per call
(:func:`chunk_elements`), bounding the memory of a call.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from gazelayer import optics
from gazelayer.checks import image_tensor, real_number, without_grad
from gazelayer.optics import Layer

__all__ = [
    "Layer",
    "LayerGeometry",
    "max_coc_px",
    "view_side",
    "perceive",
    "perceive_stack",
    "StackModel",
    "LayerOperator",
    "front_operator",
    "back_operator",
    "chunk_elements",
    "CPU_CHUNK_ELEMENTS",
    "DEVICE_CHUNK_ELEMENTS",
]

#: Sampled values (views x channels x pixels) per ``grid_sample`` call on the CPU (16 MiB per
#: tensor: a few views at 256 px; larger calls gain nothing single-threaded, and far fewer
#: thread synchronisations than tiny ones on a busy machine).
CPU_CHUNK_ELEMENTS = 1 << 22
#: The same on accelerators, where few large calls are fastest (bounded to ~128 MiB per tensor).
DEVICE_CHUNK_ELEMENTS = 1 << 25


def chunk_elements(device) -> int:
    """Sampled values per ``grid_sample`` call on ``device`` (:data:`CPU_CHUNK_ELEMENTS` or
    :data:`DEVICE_CHUNK_ELEMENTS`)."""
    return CPU_CHUNK_ELEMENTS if torch.device(device).type == "cpu" else DEVICE_CHUNK_ELEMENTS


@dataclass(frozen=True)
class LayerGeometry:
    """Where the two layers' virtual images are and how the eye sees them (Sec. 3.4).

    Attributes:
        front_dpt: virtual-image distance of the front layer in dpt (>= 0).
        back_dpt: virtual-image distance of the back layer in dpt (>= 0).
        fov_rad: field of view of both layers across the width, in rad (> 0).
        pupil_m: pupil diameter in metres (> 0).
    """

    front_dpt: float
    back_dpt: float
    fov_rad: float
    pupil_m: float = 4e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "front_dpt", real_number("front_dpt", self.front_dpt, nonnegative=True))
        object.__setattr__(self, "back_dpt", real_number("back_dpt", self.back_dpt, nonnegative=True))
        object.__setattr__(self, "fov_rad", real_number("fov_rad", self.fov_rad, positive=True))
        object.__setattr__(self, "pupil_m", real_number("pupil_m", self.pupil_m, positive=True))

    def depth_dpt(self, layer: Layer) -> float:
        """The virtual-image distance (dpt) of ``layer``."""
        return self.front_dpt if layer is Layer.FRONT else self.back_dpt


def _pitch_rad(shape_hw: tuple[int, int], retina_hw: tuple[int, int], fov_rad: float) -> float:
    """Smallest angular pixel pitch (rad) of a layer of ``shape_hw`` covering the retina's field."""
    fov_y = fov_rad * retina_hw[0] / retina_hw[1]
    return min(fov_rad / shape_hw[1], fov_y / shape_hw[0])


def max_coc_px(
    front_hw: tuple[int, int],
    back_hw: tuple[int, int],
    front_dpt: float,
    back_dpt: float,
    focus_dpt: float,
    fov_rad: float,
    pupil_m: float = 4e-3,
) -> float:
    """The largest circle of confusion over both layers, in pixels of its own layer (Eq. 1).

    ``front_hw``/``back_hw`` are the layers' ``(H, W)`` in pixels, distances in dpt, ``fov_rad``
    the field across the width in rad, ``pupil_m`` the pupil diameter in m.
    """
    g = LayerGeometry(front_dpt, back_dpt, fov_rad, pupil_m)
    focus = real_number("focus_dpt", focus_dpt, nonnegative=True)
    return max(
        optics.coc_px(g.front_dpt, focus, _pitch_rad(front_hw, back_hw, g.fov_rad), g.pupil_m),
        optics.coc_px(g.back_dpt, focus, _pitch_rad(back_hw, back_hw, g.fov_rad), g.pupil_m),
    )


def view_side(
    front_hw: tuple[int, int],
    back_hw: tuple[int, int],
    front_dpt: float,
    back_dpt: float,
    focus_dpt: float,
    fov_rad: float,
    pupil_m: float = 4e-3,
) -> int:
    """Pupil-grid points per side used for ``focus_dpt``: :func:`gazelayer.optics.pupil_side` of
    :func:`max_coc_px` (Eq. 1). The views are ``optics.pupil_offsets_m(view_side(...), pupil_m)``."""
    return optics.pupil_side(max_coc_px(front_hw, back_hw, front_dpt, back_dpt, focus_dpt, fov_rad, pupil_m))


# ----------------------------------------------------------------------------------------------
# sampling core


def _base_grid(retina_hw: tuple[int, int], device, dtype) -> torch.Tensor:
    """Normalised ``grid_sample`` coordinates of the retina's pixel centres, ``(H, W, 2)``."""
    h, w = retina_hw
    gx = (2.0 * torch.arange(w, device=device, dtype=dtype) + 1.0) / w - 1.0
    gy = (2.0 * torch.arange(h, device=device, dtype=dtype) + 1.0) / h - 1.0
    return torch.stack(torch.meshgrid(gx, gy, indexing="xy"), dim=-1)


def _view_grid(base: torch.Tensor, offsets_m: torch.Tensor, delta_dpt: float, fov_rad: float) -> torch.Tensor:
    """Sampling grid ``(1, m * H, W, 2)`` of one layer for ``m`` pupil views.

    The view ``u`` reads the layer at angle ``x + u * delta_dpt`` (``delta_dpt = D_i - D_f``), i.e.
    at normalised coordinate ``2 (x + u delta) / fov`` per axis (``fov * H / W`` vertically).
    """
    h, w = base.shape[:2]
    fov_xy = torch.tensor([fov_rad, fov_rad * h / w], device=base.device, dtype=base.dtype)
    shift = (2.0 * delta_dpt) * offsets_m.to(base) / fov_xy  # (m, 2)
    grid = base.unsqueeze(0) + shift[:, None, None, :]
    return grid.reshape(1, -1, w, 2)


def _sample(pattern: torch.Tensor, grid: torch.Tensor, m: int) -> torch.Tensor:
    """Bilinear, edge-clamped samples of ``pattern`` ``(C, h, w)`` on ``grid``: ``(C, m, H, W)``."""
    out = F.grid_sample(
        pattern.unsqueeze(0), grid, mode="bilinear", padding_mode="border", align_corners=False
    )
    c, _, w = out.shape[1:]
    return out.reshape(c, m, -1, w)


def _sample_adjoint(values: torch.Tensor, grid: torch.Tensor, pattern_hw: tuple[int, int]) -> torch.Tensor:
    """Exact adjoint of :func:`_sample`: scatter ``values`` ``(C, m, H, W)`` back onto a pattern
    grid ``(C, h, w)`` with the bilinear weights (``grid_sample``'s backward pass for its input)."""
    c, m, h, w = values.shape
    shape_in = torch.empty((1, c, *pattern_hw), device=values.device, dtype=values.dtype)
    grad_out = values.reshape(1, c, m * h, w)
    grad_in, _ = torch.ops.aten.grid_sampler_2d_backward(
        grad_out,
        shape_in,
        grid,
        0,
        1,
        False,
        [True, False],  # bilinear, border, align_corners=False
    )
    return grad_in[0]


def _views(
    front_hw,
    back_hw,
    geometry: LayerGeometry,
    focus_dpt: float,
    n_side: int | None,
    device,
    dtype,
    max_side: int | None = None,
):
    if n_side is None:
        n_side = view_side(
            front_hw,
            back_hw,
            geometry.front_dpt,
            geometry.back_dpt,
            focus_dpt,
            geometry.fov_rad,
            geometry.pupil_m,
        )
        if max_side is not None:
            n_side = min(n_side, max_side)
    return optics.pupil_offsets_m(n_side, geometry.pupil_m, device=device, dtype=dtype)


# ----------------------------------------------------------------------------------------------
# validation


def _check_pair(front: torch.Tensor, back: torch.Tensor) -> None:
    image_tensor("front", front, unit_range=True)
    image_tensor("back", back, unit_range=True)
    if front.shape[0] != back.shape[0]:
        raise ValueError(
            f"front and back must have the same channels, got {front.shape[0]} and {back.shape[0]}"
        )
    if front.device != back.device or front.dtype != back.dtype:
        raise ValueError(
            f"front and back must share device and dtype, got {front.device}/{front.dtype} "
            f"and {back.device}/{back.dtype}"
        )


def _check_n_side(n_side, name: str = "n_side") -> None:
    if n_side is not None and (isinstance(n_side, bool) or not (isinstance(n_side, int) and n_side >= 1)):
        raise ValueError(f"{name} must be a positive int or None, got {n_side!r}")


def _focus_list(focus_dpt) -> list[float]:
    f = torch.as_tensor(focus_dpt, dtype=torch.float64)
    if f.ndim != 1 or f.numel() < 1:
        raise ValueError(f"focus_dpt must be a 1-D tensor (N,) with N >= 1, got shape {tuple(f.shape)}")
    vals = f.cpu().tolist()
    for v in vals:
        real_number("focus_dpt", v, nonnegative=True)
    return vals


# ----------------------------------------------------------------------------------------------
# public forward model


# ----------------------------------------------------------------------------------------------
# views as translations (integer resolution ratios)
#
# Every view reads a layer at the retina's pixel centres shifted by one constant angle: a pure
# translation. Along an axis with ``n_out = R n_in`` retinal samples (R = 1 for the back layer),
# retinal sample ``R k + r`` reads the layer at pixel coordinate ``k + t_r``,
# ``t_r = (r + 0.5) / R - 0.5 + shift_px``, so each phase ``r`` is the layer shifted by the integer
# ``q_r = floor(t_r)`` plus the fraction ``f_r = t_r - q_r``: a ``lerp`` of two slices of the layer
# padded by replication (which is exactly the clamping of the coordinate to the outer pixel
# centres). The x pass is shared by all views of one pupil column (same ``u_x``), the y pass is
# one ``lerp`` per view and phase; the adjoint scatters back with the same slices. This equals
# ``grid_sample`` (bilinear, border, align_corners=False) up to the float32 rounding of its
# coordinates, without gathers or sampling grids.


def _axis_phases(n_in: int, n_out: int, shift_px: float) -> tuple[tuple[int, float], ...]:
    """``(q_r, f_r)`` of each phase ``r`` of an axis with ``n_out = R n_in`` samples shifted by
    ``shift_px`` pixels of the layer (see above)."""
    ratio = n_out // n_in
    out = []
    for r in range(ratio):
        t = (r + 0.5) / ratio - 0.5 + shift_px
        q = math.floor(t)
        out.append((q, t - q))
    return tuple(out)


@dataclass(frozen=True)
class _ColumnViews:
    """The views of slice ``n`` that share one pupil column: x phases of (front, back) and, per view,
    the y phases of (front, back)."""

    n: int
    x_phases: tuple[tuple[tuple[int, float], ...], tuple[tuple[int, float], ...]]
    y_phases: tuple[tuple[tuple[tuple[int, float], ...], tuple[tuple[int, float], ...]], ...]


def _lerp_phases(src: torch.Tensor, phases, n_in: int, pad: int, dim: int, out: torch.Tensor) -> None:
    """Write the phases of a shifted axis ``dim`` (-1 or -2) of the padded ``src`` into ``out``."""
    ratio = len(phases)
    for r, (q, f) in enumerate(phases):
        a = src.narrow(dim, q + pad, n_in)
        b = src.narrow(dim, q + pad + 1, n_in)
        dst = out if ratio == 1 else (out[..., r::ratio] if dim == -1 else out[..., r::ratio, :])
        torch.lerp(a, b, f, out=dst)


def _scatter_phases(
    dst: torch.Tensor,
    values: torch.Tensor,
    weight: torch.Tensor | None,
    phases,
    n_in: int,
    pad: int,
    dim: int,
) -> None:
    """Adjoint of :func:`_lerp_phases`: add ``values`` (times ``weight``, if given) back onto the
    padded ``dst`` with the phases' slices and bilinear weights."""
    ratio = len(phases)
    for r, (q, f) in enumerate(phases):
        if ratio == 1:
            v, w = values, weight
        elif dim == -1:
            v, w = values[..., r::ratio], None if weight is None else weight[..., r::ratio]
        else:
            v, w = values[..., r::ratio, :], None if weight is None else weight[..., r::ratio, :]
        for offset, k in ((0, 1.0 - f), (1, f)):
            if k == 0.0:
                continue
            d = dst.narrow(dim, q + pad + offset, n_in)
            if w is None:
                d.add_(v, alpha=k)
            else:
                d.addcmul_(v, w, value=k)


def _replicate_pad(x: torch.Tensor, pad: int) -> torch.Tensor:
    return F.pad(x.unsqueeze(0), (pad, pad, pad, pad), mode="replicate")[0]


def _replicate_pad_adjoint(z: torch.Tensor, pad: int) -> torch.Tensor:
    """Adjoint of :func:`_replicate_pad`: fold the padding back onto the edge pixels."""
    out = z[..., pad:-pad, :].clone()
    out[..., 0, :] += z[..., :pad, :].sum(dim=-2)
    out[..., -1, :] += z[..., -pad:, :].sum(dim=-2)
    res = out[..., pad:-pad].clone()
    res[..., 0] += out[..., :pad].sum(dim=-1)
    res[..., -1] += out[..., -pad:].sum(dim=-1)
    return res


#: A layer whose shifts stay below this (pixels) for every view of a slice counts as in focus there.
_IN_FOCUS_PX = 1e-6


@dataclass(frozen=True)
class _TranslationPlan:
    """The views of a :class:`StackModel` as integer-plus-fractional translations, grouped by
    slice and pupil column; ``pads`` is the replicate padding (px) of (front, back).

    ``focused[n]`` names the layer (0 front, 1 back) on which slice ``n`` is focused (its shifts
    are below :data:`_IN_FOCUS_PX` for every view), or is ``None``. That layer is then sampled
    once for the slice, without shift (``zero[i]``: its x and y phases): Eq. 2 becomes
    ``r = s_i * mean_v s_j,v`` and its adjoints need one pass over the views of the other layer
    only (the exact case of docs/design.md "The optics" 2)."""

    columns: tuple[_ColumnViews, ...]
    pads: tuple[int, int]
    focused: tuple[int | None, ...]
    zero: tuple[tuple, tuple]

    @staticmethod
    def create(model: StackModel) -> _TranslationPlan | None:
        (h, w), (hh, ww) = model.front_hw, model.back_hw
        if hh % h or ww % w:
            return None  # no translation structure: grid_sample
        g = model.geometry
        fov_x, fov_y = g.fov_rad, g.fov_rad * hh / ww
        layers_hw = ((h, w), (hh, ww))
        depths = (g.front_dpt, g.back_dpt)
        zero = tuple((_axis_phases(lw, ww, 0.0), _axis_phases(lh, hh, 0.0)) for lh, lw in layers_hw)
        columns, focused, qmax = [], [], [1, 1]
        for n, (focus, u) in enumerate(zip(model.focus_dpt, model.offsets_m)):
            views = u.detach().to("cpu", torch.float64).tolist()
            largest = max(max(abs(ux), abs(uy)) for ux, uy in views)
            still = [
                largest * abs(d - focus) / min(fov_x / lw, fov_y / lh) < _IN_FOCUS_PX
                for (lh, lw), d in zip(layers_hw, depths)
            ]
            focused.append(0 if still[0] else 1 if still[1] else None)
            by_column: dict[float, list[float]] = {}
            for ux, uy in views:
                by_column.setdefault(ux, []).append(uy)
            for ux, uys in by_column.items():
                xs = tuple(
                    zero[i][0] if still[i] else _axis_phases(lw, ww, ux * (d - focus) / fov_x * lw)
                    for i, ((_, lw), d) in enumerate(zip(layers_hw, depths))
                )
                ys = tuple(
                    tuple(
                        zero[i][1] if still[i] else _axis_phases(lh, hh, uy * (d - focus) / fov_y * lh)
                        for i, ((lh, _), d) in enumerate(zip(layers_hw, depths))
                    )
                    for uy in uys
                )
                for i in range(2):
                    qs = [q for q, _ in xs[i]] + [q for view in ys for q, _ in view[i]]
                    qmax[i] = max(qmax[i], max(abs(q) for q in qs))
                columns.append(_ColumnViews(n, xs, ys))
        return _TranslationPlan(tuple(columns), (qmax[0] + 1, qmax[1] + 1), tuple(focused), zero)

    def _slices(self):
        """``(n, focused layer or None, columns of slice n)``, in slice order."""
        start = 0
        while start < len(self.columns):
            n = self.columns[start].n
            stop = start
            while stop < len(self.columns) and self.columns[stop].n == n:
                stop += 1
            yield n, self.focused[n], self.columns[start:stop]
            start = stop

    def _still(
        self, i: int, padded: torch.Tensor, rows: torch.Tensor, out: torch.Tensor, n_in_hw
    ) -> torch.Tensor:
        """Layer ``i`` sampled without shift (the same for every view of an in-focus slice)."""
        _lerp_phases(padded, self.zero[i][0], n_in_hw[1], self.pads[i], -1, rows)
        _lerp_phases(rows, self.zero[i][1], n_in_hw[0], self.pads[i], -2, out)
        return out

    def perceive(self, model: StackModel, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        """Eq. 2 for every slice: ``(N, C, H, W)`` (not yet divided by the view counts)."""
        sizes = (model.front_hw, model.back_hw)
        hh, ww = model.back_hw
        c = back.shape[0]
        padded = (_replicate_pad(front, self.pads[0]), _replicate_pad(back, self.pads[1]))
        rows = tuple(back.new_empty((c, sizes[i][0] + 2 * self.pads[i], ww)) for i in range(2))
        s = (back.new_empty((c, hh, ww)), back.new_empty((c, hh, ww)))
        acc = back.new_empty((c, hh, ww))  # one column's sum (two-level summation: less rounding)
        out = back.new_zeros((len(model.focus_dpt), c, hh, ww))
        for n, still, columns in self._slices():
            moving = (0, 1) if still is None else (1 - still,)
            for col in columns:
                for i in moving:
                    _lerp_phases(padded[i], col.x_phases[i], sizes[i][1], self.pads[i], -1, rows[i])
                acc.zero_()
                for view in col.y_phases:
                    for i in moving:
                        _lerp_phases(rows[i], view[i], sizes[i][0], self.pads[i], -2, s[i])
                    if still is None:
                        acc.addcmul_(s[0], s[1])
                    else:
                        acc.add_(s[moving[0]])
                out[n] += acc
            if still is not None:
                out[n] *= self._still(still, padded[still], rows[still], s[still], sizes[still])
        return out

    def adjoint(
        self, model: StackModel, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, per_slice: bool
    ) -> torch.Tensor:
        """``F_n^T y_n`` summed over ``n`` ``(G, C, h, w)`` or per slice ``(N, G, C, h, w)``;
        ``y`` ``(G, N, C, H, W)`` already divided by the view counts."""
        g, n_slices, c, hh, ww = y.shape
        i, j = (0, 1) if layer is Layer.FRONT else (1, 0)  # the pattern's layer, the fixed one
        sizes = (model.front_hw, model.back_hw)
        (h_in, w_in), (h_fx, w_fx) = sizes[i], sizes[j]
        p_in, p_fx = self.pads[i], self.pads[j]
        padded = _replicate_pad(fixed, p_fx)
        rows_fx = fixed.new_empty((c, h_fx + 2 * p_fx, ww))
        s = fixed.new_empty((c, hh, ww))
        mean = fixed.new_empty((c, hh, ww))
        rows_in = y.new_empty((g, c, h_in + 2 * p_in, ww))
        acc = y.new_zeros((n_slices if per_slice else 1, g, c, h_in + 2 * p_in, w_in + 2 * p_in))
        for n, still, columns in self._slices():
            yn = y[:, n]
            target = acc[n if per_slice else 0]
            if still == i:  # the pattern's layer in focus: S_i^T (y * sum_v s_j,v), one scatter
                mean.zero_()
                for col in columns:
                    _lerp_phases(padded, col.x_phases[j], w_fx, p_fx, -1, rows_fx)
                    for view in col.y_phases:
                        _lerp_phases(rows_fx, view[j], h_fx, p_fx, -2, s)
                        mean.add_(s)
                rows_in.zero_()
                _scatter_phases(rows_in, yn, mean, self.zero[i][1], h_in, p_in, -2)
                _scatter_phases(target, rows_in, None, self.zero[i][0], w_in, p_in, -1)
                continue
            # the fixed layer in focus: its samples are the same for every view
            z = None if still is None else yn * self._still(j, padded, rows_fx, s, sizes[j])
            for col in columns:
                if z is None:
                    _lerp_phases(padded, col.x_phases[j], w_fx, p_fx, -1, rows_fx)
                rows_in.zero_()
                for view in col.y_phases:
                    if z is None:
                        _lerp_phases(rows_fx, view[j], h_fx, p_fx, -2, s)
                        _scatter_phases(rows_in, yn, s, view[i], h_in, p_in, -2)
                    else:
                        _scatter_phases(rows_in, z, None, view[i], h_in, p_in, -2)
                _scatter_phases(target, rows_in, None, col.x_phases[i], w_in, p_in, -1)
        return _replicate_pad_adjoint(acc, p_in)


@dataclass(frozen=True, eq=False)
class StackModel:
    """Eq. 2 for a whole focal stack at fixed layer geometry and resolutions: the pupil views of
    every focus distance (Eq. 1), sampled in chunks of views of one slice (at most
    :func:`chunk_elements` sampled values per ``grid_sample`` call). The workhorse of
    :func:`perceive_stack`, :class:`LayerOperator` and :func:`gazelayer.decompose.ntf`; build it
    with :meth:`create`.

    Attributes:
        geometry: the layers' distances, field and pupil.
        front_hw: front pattern ``(h, w)`` in pixels.
        back_hw: back pattern ``(H, W)`` in pixels (the retina's grid).
        focus_dpt: the ``N`` focus distances in dpt.
        offsets_m: per focus distance, its pupil views ``(M_n, 2)`` in m.
    """

    geometry: LayerGeometry
    front_hw: tuple[int, int]
    back_hw: tuple[int, int]
    focus_dpt: tuple[float, ...]
    offsets_m: tuple[torch.Tensor, ...]

    @staticmethod
    def create(
        geometry: LayerGeometry,
        front_hw: tuple[int, int],
        back_hw: tuple[int, int],
        focus_dpt,
        n_side: int | None = None,
        *,
        max_views_side: int | None = None,
        device=None,
        dtype=torch.float32,
    ) -> StackModel:
        """Views per focus distance ``focus_dpt`` (``(N,)``, dpt) from Eq. 1, or ``n_side`` per side.

        ``max_views_side`` caps Eq. 1's grid side (an approximation for very large blurs: views
        then shift the blurriest layer by more than half a pixel); it does not apply to ``n_side``.
        """
        _check_n_side(n_side)
        _check_n_side(max_views_side, "max_views_side")
        focus = tuple(_focus_list(focus_dpt))
        front_hw, back_hw = tuple(int(v) for v in front_hw), tuple(int(v) for v in back_hw)
        offsets = tuple(
            _views(front_hw, back_hw, geometry, f, n_side, device, dtype, max_views_side) for f in focus
        )
        return StackModel(geometry, front_hw, back_hw, focus, offsets)

    @property
    def n_views(self) -> tuple[int, ...]:
        """Pupil views ``M_n`` per focus distance."""
        return tuple(int(u.shape[0]) for u in self.offsets_m)

    @functools.cached_property
    def _plan(self) -> _TranslationPlan | None:
        """The views as translations (integer resolution ratios), else ``None``: ``grid_sample``."""
        return _TranslationPlan.create(self)

    def _chunks(self, channels: int):
        """``(slice, views, front grid, back grid)`` per chunk of one slice's views."""
        base = _base_grid(self.back_hw, self.offsets_m[0].device, self.offsets_m[0].dtype)
        pixels = self.back_hw[0] * self.back_hw[1]
        step = max(1, chunk_elements(base.device) // (channels * pixels))
        g = self.geometry
        for n, (f, u) in enumerate(zip(self.focus_dpt, self.offsets_m)):
            for a in range(0, u.shape[0], step):
                uu = u[a : a + step]
                yield (
                    n,
                    int(uu.shape[0]),
                    _view_grid(base, uu, g.front_dpt - f, g.fov_rad),
                    _view_grid(base, uu, g.back_dpt - f, g.fov_rad),
                )

    def perceive(self, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        """Retinal images ``(N, C, H, W)`` of ``front`` ``(C, h, w)`` and ``back`` ``(C, H, W)``
        (not differentiable: tensors that require grad are refused, :func:`gazelayer.checks.without_grad`)."""
        without_grad("perceive", front=front, back=back)
        counts = torch.tensor(self.n_views, device=back.device, dtype=back.dtype)
        if self._plan is not None:
            return self._plan.perceive(self, front, back) / counts[:, None, None, None]
        out = back.new_zeros((len(self.focus_dpt), back.shape[0], *self.back_hw))
        for n, m, gf, gb in self._chunks(2 * back.shape[0]):
            s1, s2 = _sample(front, gf, m), _sample(back, gb, m)
            if m == 1:
                out[n].addcmul_(s1[:, 0], s2[:, 0])
            else:
                out[n] += (s1 * s2).sum(dim=1)
        return out / counts[:, None, None, None]

    def adjoint(
        self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, *, per_slice: bool = False
    ) -> torch.Tensor:
        """Adjoint of ``pattern of layer -> retinal images`` with the other layer ``fixed``.

        ``y`` is ``(G, N, C, H, W)``: ``G`` stacks mapped back at once, sharing the fixed layer's
        samples. Returns ``sum_n F_n^T y_n`` ``(G, C, h, w)``, or with ``per_slice`` each
        ``F_n^T y_n`` ``(G, N, C, h, w)``.
        """
        without_grad("the adjoint", fixed=fixed, y=y)
        g, n_slices, c, h, w = y.shape
        hw = self.front_hw if layer is Layer.FRONT else self.back_hw
        counts = torch.tensor(self.n_views, device=y.device, dtype=y.dtype)
        ys = y / counts[None, :, None, None, None]
        if self._plan is not None:
            res = self._plan.adjoint(self, layer, fixed, ys, per_slice)
            return res.transpose(0, 1) if per_slice else res[0]
        out = y.new_zeros((n_slices if per_slice else 1, g * c, *hw))
        for n, m, gf, gb in self._chunks(2 * g * c):
            g_in, g_fixed = (gf, gb) if layer is Layer.FRONT else (gb, gf)
            vals = (ys[:, n].unsqueeze(2) * _sample(fixed, g_fixed, m).unsqueeze(0)).reshape(g * c, m, h, w)
            out[n if per_slice else 0] += _sample_adjoint(vals, g_in, hw)
        out = out.reshape(-1, g, c, *hw)
        return out.transpose(0, 1) if per_slice else out[0]


def perceive(
    front: torch.Tensor,
    back: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    focus_dpt: float,
    fov_rad: float,
    pupil_m: float = 4e-3,
    *,
    n_side: int | None = None,
) -> torch.Tensor:
    """Retinal image of an eye focused at ``focus_dpt`` looking through two layers (Eq. 1-2).

    Args:
        front: front pattern ``(C, h, w)``, transmittance in [0, 1], virtual image at ``front_dpt``.
        back: back pattern ``(C, H, W)`` in [0, 1] at ``back_dpt``; the retina uses its grid.
        front_dpt: front layer's virtual-image distance in dpt (>= 0).
        back_dpt: back layer's virtual-image distance in dpt (>= 0).
        focus_dpt: the eye's focus distance in dpt (>= 0).
        fov_rad: field of view of both layers across the width in rad (> 0).
        pupil_m: pupil diameter in metres.
        n_side: pupil-grid points per side; default :func:`view_side` (Eq. 1).

    Returns:
        The perceived image ``(C, H, W)``. A transparent layer is all ones: then the image is
        the other layer blurred by the disc of diameter ``pupil_m * |D - focus_dpt|``
        (``render.disc_blur`` with the same ``n_side``); at ``focus_dpt == front_dpt`` it is
        ``front (resampled) * disc_blur(back)`` exactly.
    """
    focus = real_number("focus_dpt", focus_dpt, nonnegative=True)
    return perceive_stack(
        front,
        back,
        front_dpt,
        back_dpt,
        torch.tensor([focus], dtype=torch.float64),
        fov_rad,
        pupil_m,
        n_side=n_side,
    )[0]


def perceive_stack(
    front: torch.Tensor,
    back: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    focus_dpt: torch.Tensor,
    fov_rad: float,
    pupil_m: float = 4e-3,
    *,
    n_side: int | None = None,
) -> torch.Tensor:
    """:func:`perceive` for every focus distance of ``focus_dpt`` ``(N,)`` (dpt): ``(N, C, H, W)``.

    Each focus distance uses its own number of views (Eq. 1) unless ``n_side`` fixes it.
    """
    _check_pair(front, back)
    g = LayerGeometry(front_dpt, back_dpt, fov_rad, pupil_m)
    model = StackModel.create(
        g, front.shape[1:], back.shape[1:], focus_dpt, n_side, device=back.device, dtype=back.dtype
    )
    return model.perceive(front, back)


# ----------------------------------------------------------------------------------------------
# linear operators


@dataclass(frozen=True, eq=False)
class LayerOperator:
    """The linear map from one layer's pattern to the retinal images of a focal stack, the other
    layer held fixed (Eq. 2 as ``r_n = F_{n,i} p_i``; the ``F`` of Eq. 4).

    Implements :class:`gazelayer.linop.LinearOperator`: ``forward`` maps a pattern
    ``in_shape = (C, h, w)`` to ``out_shape = (N, C, H, W)``; ``adjoint`` is its exact transpose
    (the bilinear scatter of ``grid_sample``'s backward pass). Build it with
    :func:`front_operator` or :func:`back_operator`.

    Attributes:
        layer: the layer whose pattern is the operator's input.
        fixed: the other layer's pattern (any real values: the map is linear whatever they are).
        model: the stack's geometry and pupil views.
    """

    layer: Layer
    fixed: torch.Tensor
    model: StackModel

    @property
    def in_shape(self) -> tuple[int, ...]:
        hw = self.model.front_hw if self.layer is Layer.FRONT else self.model.back_hw
        return (self.fixed.shape[0], *hw)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return (len(self.model.focus_dpt), self.fixed.shape[0], *self.model.back_hw)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``A x``: pattern ``(C, h, w)`` -> retinal images ``(N, C, H, W)``."""
        if tuple(x.shape) != self.in_shape:
            raise ValueError(f"x must have shape {self.in_shape}, got {tuple(x.shape)}")
        if self.layer is Layer.FRONT:
            return self.model.perceive(x, self.fixed)
        return self.model.perceive(self.fixed, x)

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """``A^T y``: retinal images ``(N, C, H, W)`` -> pattern ``(C, h, w)``."""
        if tuple(y.shape) != self.out_shape:
            raise ValueError(f"y must have shape {self.out_shape}, got {tuple(y.shape)}")
        return self.model.adjoint(self.layer, self.fixed, y.unsqueeze(0))[0]


def _operator(
    layer: Layer, fixed: torch.Tensor, pattern_shape, front_dpt, back_dpt, focus_dpt, fov_rad, pupil_m, n_side
) -> LayerOperator:
    image_tensor("fixed", fixed)
    shape = tuple(int(s) for s in pattern_shape)
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"pattern shape must be (C, h, w), got {tuple(pattern_shape)}")
    if shape[0] != fixed.shape[0]:
        raise ValueError(
            f"pattern and fixed layer must have the same channels, got {shape[0]} and {fixed.shape[0]}"
        )
    g = LayerGeometry(front_dpt, back_dpt, fov_rad, pupil_m)
    focus = torch.as_tensor(focus_dpt, dtype=torch.float64).reshape(-1)
    front_hw, back_hw = (shape[1:], fixed.shape[1:]) if layer is Layer.FRONT else (fixed.shape[1:], shape[1:])
    model = StackModel.create(g, front_hw, back_hw, focus, n_side, device=fixed.device, dtype=fixed.dtype)
    return LayerOperator(layer, fixed, model)


def front_operator(
    back: torch.Tensor,
    front_shape: tuple[int, int, int],
    front_dpt: float,
    back_dpt: float,
    focus_dpt,
    fov_rad: float,
    pupil_m: float = 4e-3,
    *,
    n_side: int | None = None,
) -> LayerOperator:
    """The map ``front (C, h, w) -> perceived stack (N, C, H, W)`` with ``back`` ``(C, H, W)`` fixed.

    ``focus_dpt`` is one distance or a tensor ``(N,)`` in dpt; other arguments as :func:`perceive`.
    """
    return _operator(Layer.FRONT, back, front_shape, front_dpt, back_dpt, focus_dpt, fov_rad, pupil_m, n_side)


def back_operator(
    front: torch.Tensor,
    back_shape: tuple[int, int, int],
    front_dpt: float,
    back_dpt: float,
    focus_dpt,
    fov_rad: float,
    pupil_m: float = 4e-3,
    *,
    n_side: int | None = None,
) -> LayerOperator:
    """The map ``back (C, H, W) -> perceived stack (N, C, H, W)`` with ``front`` ``(C, h, w)`` fixed.

    ``focus_dpt`` is one distance or a tensor ``(N,)`` in dpt; other arguments as :func:`perceive`.
    """
    return _operator(Layer.BACK, front, back_shape, front_dpt, back_dpt, focus_dpt, fov_rad, pupil_m, n_side)
