"""Eq. 1's eye: the pupil sampled on a grid of points, each view a bilinear shift of each layer
(the paper's sampling; :attr:`gazelayer.layers.PupilSampling.EQ1`).

Fast, but biased exactly where the paper's decisions live: below half a pixel of circle of
confusion one view and no blur at all, above it the bilinear tent on top of the disc (0.72 instead
of 0.91 contrast at 0.31 cycles/px for a 0.9 px disc; :mod:`gazelayer.layers`).

EQ1's views are pure translations of each layer. When the back grid is an integer multiple of the
front grid along both axes (the prototype's 2:1, or 1:1), views are computed as integer-plus-
fractional shifts: ``lerp`` of two slices of the layer padded by replication, the x pass shared by
the views of one pupil column (see "views as translations" below) -- the same values as
``grid_sample`` up to the float32 rounding of its coordinates, with no sampling grids and an exact
adjoint by the same slices. Other ratios batch the views of a focus distance into
``grid_sample`` calls (as rows of the sampling grid), a chunk of views per call
(:func:`gazelayer.layers.chunk_elements`), bounding the memory of a call.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F

from gazelayer import optics
from gazelayer.layers.geometry import Layer, LayerGeometry, LayerViews, chunk_elements, view_side
from gazelayer.layers.shifts import (
    _axis_phases,
    _lerp_phases,
    _replicate_pad,
    _replicate_pad_adjoint,
    _scatter_phases,
)

if TYPE_CHECKING:
    from gazelayer.layers.model import StackModel

__all__ = ["Eq1Sampler"]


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
        n_side = view_side(front_hw, back_hw, geometry, focus_dpt)
        if max_side is not None:
            n_side = min(n_side, max_side)
    return optics.pupil_offsets_m(n_side, geometry.pupil_m, device=device, dtype=dtype)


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


@dataclass(frozen=True)
class _ColumnViews:
    """The views of slice ``n`` that share one pupil column: x phases of (front, back) and, per view,
    the y phases of (front, back)."""

    n: int
    x_phases: tuple[tuple[tuple[int, float], ...], tuple[tuple[int, float], ...]]
    y_phases: tuple[tuple[tuple[tuple[int, float], ...], tuple[tuple[int, float], ...]], ...]


#: A layer whose shifts stay below this (pixels) for every view of a slice counts as in focus there.
_IN_FOCUS_PX = optics.IN_FOCUS_PX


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
class Eq1Sampler:
    """Eq. 1's eye for a :class:`gazelayer.layers.StackModel` (a
    :class:`gazelayer.layers.PupilSampler`): the model's ``offsets_m`` are the pupil points of
    each slice, every view a bilinear shift of each layer (translations for integer resolution
    ratios, else ``grid_sample`` in chunks of at most :func:`gazelayer.layers.chunk_elements`
    sampled values)."""

    model: StackModel

    @staticmethod
    def layout(
        geometry: LayerGeometry,
        front_hw: tuple[int, int],
        back_hw: tuple[int, int],
        focus_dpt: tuple[float, ...],
        n_side: int | None,
        max_views_side: int | None,
        cell_px: float | None,
        device,
        dtype,
    ) -> tuple[tuple[torch.Tensor, ...], tuple[int, ...]]:
        """The pupil points ``(M_n, 2)`` (m) of each slice and their grid's side: ``n_side``, or
        Eq. 1's :func:`gazelayer.layers.view_side` capped by ``max_views_side`` (``cell_px``
        is the accurate eye's and unused here)."""
        offsets = tuple(
            _views(front_hw, back_hw, geometry, f, n_side, device, dtype, max_views_side) for f in focus_dpt
        )
        return offsets, tuple(round(math.sqrt(4 * u.shape[0] / math.pi)) for u in offsets)

    @property
    def n_views(self) -> tuple[int, ...]:
        """Per focus distance, Eq. 1's pupil points."""
        return tuple(int(u.shape[0]) for u in self.model.offsets_m)

    @functools.cached_property
    def _plan(self) -> _TranslationPlan | None:
        """The views as translations (integer resolution ratios), else ``None``: ``grid_sample``."""
        return _TranslationPlan.create(self.model)

    def _chunks(self, channels: int):
        """``(slice, views, front grid, back grid)`` per chunk of one slice's views."""
        m = self.model
        base = _base_grid(m.back_hw, m.offsets_m[0].device, m.offsets_m[0].dtype)
        pixels = m.back_hw[0] * m.back_hw[1]
        step = max(1, chunk_elements(base.device) // (channels * pixels))
        g = m.geometry
        for n, (f, u) in enumerate(zip(m.focus_dpt, m.offsets_m)):
            for a in range(0, u.shape[0], step):
                uu = u[a : a + step]
                yield (
                    n,
                    int(uu.shape[0]),
                    _view_grid(base, uu, g.front_dpt - f, g.fov_rad),
                    _view_grid(base, uu, g.back_dpt - f, g.fov_rad),
                )

    def perceive(self, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        """Retinal images ``(N, C, H, W)``: the mean of the views' products."""
        counts = torch.tensor(self.n_views, device=back.device, dtype=back.dtype)
        if self._plan is not None:
            return self._plan.perceive(self.model, front, back) / counts[:, None, None, None]
        out = back.new_zeros((len(self.model.focus_dpt), back.shape[0], *self.model.back_hw))
        for n, m, gf, gb in self._chunks(2 * back.shape[0]):
            s1, s2 = _sample(front, gf, m), _sample(back, gb, m)
            if m == 1:
                out[n].addcmul_(s1[:, 0], s2[:, 0])
            else:
                out[n] += (s1 * s2).sum(dim=1)
        return out / counts[:, None, None, None]

    def adjoint(self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, per_slice: bool) -> torch.Tensor:
        """``sum_n F_n^T y_n`` ``(G, C, h, w)`` (or ``(G, N, C, h, w)``): the bilinear scatter."""
        g, n_slices, c, h, w = y.shape
        hw = self.model.front_hw if layer is Layer.FRONT else self.model.back_hw
        counts = torch.tensor(self.n_views, device=y.device, dtype=y.dtype)
        ys = y / counts[None, :, None, None, None]
        if self._plan is not None:
            res = self._plan.adjoint(self.model, layer, fixed, ys, per_slice)
            return res.transpose(0, 1) if per_slice else res[0]
        out = y.new_zeros((n_slices if per_slice else 1, g * c, *hw))
        for n, m, gf, gb in self._chunks(2 * g * c):
            g_in, g_fixed = (gf, gb) if layer is Layer.FRONT else (gb, gf)
            vals = (ys[:, n].unsqueeze(2) * _sample(fixed, g_fixed, m).unsqueeze(0)).reshape(g * c, m, h, w)
            out[n if per_slice else 0] += _sample_adjoint(vals, g_in, hw)
        out = out.reshape(-1, g, c, *hw)
        return out.transpose(0, 1) if per_slice else out[0]

    def views(self, layer: Layer, pattern: torch.Tensor) -> LayerViews:
        """The pattern alone: Eq. 1's views are cheap shifts, recomputed per call."""
        return LayerViews(layer, pattern, None)

    def lerp_views(self, start: LayerViews, end: LayerViews, weight: float) -> LayerViews | None:
        """``None``: nothing kept to combine."""
        return None

    def perceive_views(self, front: LayerViews, back: LayerViews) -> torch.Tensor:
        return self.perceive(front.pattern, back.pattern)

    def adjoint_views(
        self, layer: Layer, fixed: LayerViews, y: torch.Tensor, per_slice: bool
    ) -> torch.Tensor:
        return self.adjoint(layer, fixed.pattern, y, per_slice)
