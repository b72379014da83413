"""The two-layer multiplicative forward model (paper Sec. 3.4, Eq. 1-2; docs/design.md "The optics" 1-2).

An eye focused at ``D_f`` dpt looks through a front pattern ``p1`` whose virtual image lies at
``D1`` and a back pattern ``p2`` at ``D2``. The ray through pupil point ``u`` (m) that reaches
retinal angle ``x`` (rad) crosses layer ``i`` at ``x + u (D_i - D_f)``, so the retinal image is

    r(x) = mean_u  p1(x + u (D1 - D_f)) * p2(x + u (D2 - D_f))            (Eq. 2)

the mean over the pupil disc. Both layers cover the same field: ``fov_rad`` across the width and
``fov_rad * H / W`` down the height of the back grid; the retina is sampled on the back grid, and
the front reaches it by bilinear resampling with clamped edges (``align_corners=False``).

Two ways to take the mean over the pupil (:class:`PupilSampling`):

* ``ACCURATE`` (the default; issue 13): the eye that judges every result. The pupil disc is split
  into cells (:func:`gazelayer.optics.pupil_cells`, :func:`cell_side` per side); through each cell
  each layer is seen shifted and box-blurred by the cell, both as exact transfer functions in the
  Fourier domain of the replicate-padded layer, and the two residuals that make each layer's cells
  add up to the true disc (:func:`gazelayer.optics.disc_transfer`) enter as two more views (see
  "the accurate model" below). Through one constant (e.g. transparent) layer it is *exactly* the
  true disc blur of the other, :func:`gazelayer.render.disc_blur` (the front blurred on the
  retina's grid after its resampling: what the eye sees of the front panel), at every circle of
  confusion down to zero; with the eye focused on a layer it is exactly ``p_i * disc_blur(p_j)``.
  With both layers patterned and blurred it is second-order accurate in the cells' size.
* ``EQ1``: the paper's Eq. 1, the pupil sampled on the grid :func:`gazelayer.optics.pupil_offsets_m`
  of :func:`gazelayer.optics.pupil_side` points per side from the largest circle of confusion,
  each view a bilinear shift. Fast, but biased exactly where the paper's decisions live: below
  half a pixel of circle of confusion one view and no blur at all, above it the bilinear tent on
  top of the disc (0.72 instead of 0.91 contrast at 0.31 cycles/px for a 0.9 px disc).

Measured (``python`` on 64 px windows at the prototype's pitch, float64, PSNR of each model against
48 cells per side; uniform-noise patterns, the worst case, / smooth patterns): layers 1.3/1.0 dpt
focused at 1.15 (circles of confusion 1.1 back px, 0.54 front px): EQ1 28.7 / 55.0 dB, cells
n = 1, 2, 4, 8: 47.6 / 75.4, 57.9 / 86.5, 66.0 / 95.3, 73.9 / 108.8 dB; 1.5/0.9 at 1.2 (2.2, 1.1
px): EQ1 32.9 / 55.1, cells n = 4 (the default) 56.1 / 84.0; 5.0/0.8 at 2.0 (8.6, 10.8 px): EQ1
with 23^2 views 49.4 / 63.2, 8 cells per side (the default) 50.3 / 77.8. On patterns fitted by NTF
the default is 74-88 dB from 32 cells. The options weighed: a plain set of band-limited (Fourier)
shifts on a supersampled pupil sums to a staircase disc, so it cannot be exactly the true disc
through a single layer unless the renderer used that same staircase; cells whose own blur is
part of each view converge faster and, with the two residual views, are exact for one layer at
any cell count. The cost is one inverse FFT per cell and layer plus one for the disc (the two
residual views are folded into the cells', see "the accurate model" below; the accurate eye needs
fewer views than Eq. 1: see ``gazelayer bench``). Fitting (NTF) uses the
same model with cells of 1 px (:data:`gazelayer.decompose.FIT_CELL_PX`): patterns fitted with
Eq. 1 lose 0.2-2.2 dB (1.0 on average) under the accurate eye.

For one layer held fixed, the map from the other pattern to the retinal image is linear
(:class:`LayerOperator`, with its exact adjoint: conjugate transfer functions and the folded
padding, or the scatter of ``grid_sample``'s backward pass for EQ1), which is what the NTF updates
of Eq. 4 need (:mod:`gazelayer.decompose`). :meth:`StackModel.layer_views` keeps one layer's views
for the perceive and adjoint that follow (one set of FFTs per pattern and NTF half-step).

EQ1's views are pure translations of each layer. When the back grid is an integer multiple of the
front grid along both axes (the prototype's 2:1, or 1:1), views are computed as integer-plus-
fractional shifts: ``lerp`` of two slices of the layer padded by replication, the x pass shared by
the views of one pupil column (see "views as translations" below) -- the same values as
``grid_sample`` up to the float32 rounding of its coordinates, with no sampling grids and an exact
adjoint by the same slices. Other ratios batch the views of a focus distance into
``grid_sample`` calls (as rows of the sampling grid), a chunk of views per call
(:func:`chunk_elements`), bounding the memory of a call.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from gazelayer import cost, optics, time_cost
from gazelayer.checks import image_tensor, real_number, without_grad
from gazelayer.cost import (
    CELL_COC_CAP_PX,
    CELL_PX,
    CPU_CHUNK_ELEMENTS,
    DEVICE_CHUNK_ELEMENTS,
    cell_side,
    fourier_grid,
    signed_coc_px,
)
from gazelayer.linop import LinearOperator
from gazelayer.optics import DisplaySpec, EyeModel, Layer

__all__ = [
    "Layer",
    "LayerGeometry",
    "max_coc_px",
    "view_side",
    "perceive",
    "perceive_stack",
    "StackModel",
    "PupilSampling",
    "LayerViews",
    "cell_side",
    "CELL_PX",
    "CELL_COC_CAP_PX",
    "LayerOperator",
    "front_operator",
    "back_operator",
    "chunk_elements",
    "CPU_CHUNK_ELEMENTS",
    "DEVICE_CHUNK_ELEMENTS",
]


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
        eye: the viewer's eye (its ``pupil_m`` sets every circle of confusion).
    """

    front_dpt: float
    back_dpt: float
    fov_rad: float
    eye: EyeModel = field(default_factory=EyeModel)

    def __post_init__(self) -> None:
        object.__setattr__(self, "front_dpt", real_number("front_dpt", self.front_dpt, nonnegative=True))
        object.__setattr__(self, "back_dpt", real_number("back_dpt", self.back_dpt, nonnegative=True))
        object.__setattr__(self, "fov_rad", real_number("fov_rad", self.fov_rad, positive=True))
        if not isinstance(self.eye, EyeModel):
            raise ValueError(f"eye must be an EyeModel, got {type(self.eye).__name__}")

    @staticmethod
    def of(display: DisplaySpec, front_dpt: float, back_dpt: float) -> LayerGeometry:
        """The layers of ``display`` (its field and eye) at ``front_dpt`` and ``back_dpt`` (dpt)."""
        if not isinstance(display, DisplaySpec):
            raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
        return LayerGeometry(front_dpt, back_dpt, display.fov_rad, display.eye)

    @property
    def pupil_m(self) -> float:
        """The eye's pupil diameter in m."""
        return self.eye.pupil_m

    def depth_dpt(self, layer: Layer) -> float:
        """The virtual-image distance (dpt) of ``layer``."""
        return self.front_dpt if layer is Layer.FRONT else self.back_dpt


def _geometry(geometry) -> LayerGeometry:
    if not isinstance(geometry, LayerGeometry):
        raise ValueError(f"geometry must be a LayerGeometry, got {type(geometry).__name__}")
    return geometry


def _pitch_rad(shape_hw: tuple[int, int], retina_hw: tuple[int, int], fov_rad: float) -> float:
    """Smallest angular pixel pitch (rad) of a layer of ``shape_hw`` covering the retina's field."""
    fov_y = fov_rad * retina_hw[0] / retina_hw[1]
    return min(fov_rad / shape_hw[1], fov_y / shape_hw[0])


def max_coc_px(
    front_hw: tuple[int, int], back_hw: tuple[int, int], geometry: LayerGeometry, focus_dpt: float
) -> float:
    """The largest circle of confusion over both layers, in pixels of its own layer (Eq. 1), for
    layers of ``front_hw``/``back_hw`` pixels placed by ``geometry`` and an eye focused at
    ``focus_dpt`` (dpt)."""
    g = _geometry(geometry)
    focus = real_number("focus_dpt", focus_dpt, nonnegative=True)
    return max(
        optics.coc_px(g.front_dpt, focus, _pitch_rad(front_hw, back_hw, g.fov_rad), g.pupil_m),
        optics.coc_px(g.back_dpt, focus, _pitch_rad(back_hw, back_hw, g.fov_rad), g.pupil_m),
    )


def view_side(
    front_hw: tuple[int, int], back_hw: tuple[int, int], geometry: LayerGeometry, focus_dpt: float
) -> int:
    """Eq. 1's pupil-grid points per side for ``focus_dpt``: :func:`gazelayer.optics.pupil_side` of
    :func:`max_coc_px`. The views are ``optics.pupil_offsets_m(view_side(...), geometry.pupil_m)``."""
    return optics.pupil_side(max_coc_px(front_hw, back_hw, geometry, focus_dpt))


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


def _flat(x: torch.Tensor) -> bool:
    """Whether ``x`` ``(C, h, w)`` is constant in each channel (e.g. a transparent layer); the
    first row first, which settles it for almost every patterned layer."""
    first = x[:, :1, :1]
    return bool((x[:, 0] == first[:, 0]).all()) and bool((x == first).all())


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


# ----------------------------------------------------------------------------------------------
# the accurate model: pupil cells with exact transfer functions (issue 13)
#
# The pupil disc is split into the cells of an ``n x n`` grid (:func:`gazelayer.optics.pupil_cells`,
# ``n`` from :func:`cell_side`). Both layers are filtered on the retina's grid, the front after its
# resampling ``U`` (bilinear, the same as Eq. 1's unshifted sampling of the front). Through cell ``v``
# (area share ``a_v``) each layer is seen averaged over the cell's rays, ``B_v,i``: a shift by the
# cell's centroid times the layer's signed circle of confusion (in retinal pixels) and a box blur of
# the width of the rectangle with the cell's second moments, both as transfer functions in the
# Fourier domain of the replicate-padded retina (the shift as an exact integer part times a warped
# fractional phase, :func:`gazelayer.optics.transfer_frequencies`). The residual of each layer's
# cell views, ``E_i = K_i - sum_v a_v B_v,i`` (``K_i`` the true disc of
# :func:`gazelayer.optics.disc_transfer`; ``E_i`` kills constants), enters as two more views:
#
#     r = sum_v a_v (B_v,1 U p1)(B_v,2 p2) + (E_1 U p1)(K_2 p2) + (K_1 U p1)(E_2 p2)
#
# With either layer constant this is exactly the true disc blur of the other; with one layer in
# focus it is exactly ``p_i * K_j p_j`` (one view). With both layers blurred, replacing the mean
# over a cell of the product by the product of the cell means is second-order accurate in the
# cell's size (about 10 dB per halving; measurements in the module docstring).
#
# Computed (issue 19) in the equal form with ``V + 1`` filtered views per layer instead of
# ``V + 2``: with ``x_1 = U p1``, ``x_2 = p2``, ``d_v,i = (B_v,i - K_i) x_i``, ``k_i = K_i x_i``
# and ``S = sum_v a_v`` (1 up to rounding),
#
#     r = sum_v a_v d_v,1 d_v,2 + (2 - S) k_1 k_2
#
# (expand the products: the residual terms are ``k_1 k_2 - k_2 sum a_v B_v,1 x_1`` and its mirror).
# So each layer has the filters ``T_i = (B_1,i - K_i, ..., B_V,i - K_i, K_i)`` with the pair
# weights ``c = (a_1, ..., a_V, 2 - S)``, ``r = sum_k c_k (T_k,1 x_1)(T_k,2 x_2)``, and the adjoint
# for layer ``i`` with ``j`` fixed is ``sum_k T_k,i^H (c_k y (T_k,j x_j))``: the weights and the
# conjugate are folded into the adjoint filters ``c_k conj(T_k,i)``, kept with the forward ones
# (:data:`gazelayer.cost.TRANSFER_CACHE_BYTES`). A constant layer has ``d_v = 0`` and ``k = x``:
# its views need no transform, and the other layer's cell views drop out.


def _complex(dtype: torch.dtype) -> torch.dtype:
    """The complex dtype of a real one (complex64 for float32)."""
    return torch.complex128 if dtype == torch.float64 else torch.complex64


def _signed_coc(geometry: LayerGeometry, layer_hw, retina_hw, depth_dpt: float, focus_dpt: float):
    """Signed circle of confusion ``(y, x)`` in pixels of the layer: ``pupil (D - D_f) / pitch``
    (:func:`gazelayer.cost.signed_coc_px`, which the cost model sizes the work with)."""
    return signed_coc_px(geometry.pupil_m, geometry.fov_rad, layer_hw, retina_hw, depth_dpt, focus_dpt)


@dataclass(frozen=True, eq=False)
class _Grid:
    """One layer's Fourier domain: its ``(h, w)``, replicate padding ``pad`` (top/left; the rest of
    the FFT size at the bottom/right) and FFT size ``fft_hw``, with the DFT and warped frequencies
    (float64) along y (full) and x (``rfft`` half)."""

    hw: tuple[int, int]
    pad: int
    fft_hw: tuple[int, int]
    freq: tuple[torch.Tensor, torch.Tensor]  # DFT frequencies (y, x)
    even: tuple[torch.Tensor, torch.Tensor]
    odd: tuple[torch.Tensor, torch.Tensor]

    @staticmethod
    def create(hw, max_coc_px: float, device) -> _Grid:
        pad, (fh, fw) = fourier_grid(hw, max_coc_px)  # as the cost model sizes it
        ey, oy = optics.transfer_frequencies(fh, device=device)
        ex, ox = optics.transfer_frequencies(fw, half=True, device=device)
        freq = (
            torch.fft.fftfreq(fh, dtype=torch.float64, device=device),
            torch.fft.rfftfreq(fw, dtype=torch.float64, device=device),
        )
        return _Grid(tuple(hw), pad, (fh, fw), freq, (ey, ex), (oy, ox))

    @property
    def plane(self) -> int:
        """Complex values of one half spectrum."""
        return self.fft_hw[0] * (self.fft_hw[1] // 2 + 1)

    def spectrum(self, x: torch.Tensor) -> torch.Tensor:
        """``rfft2`` of ``x`` ``(..., h, w)`` replicate-padded to the FFT size."""
        (h, w), p, (fh, fw) = self.hw, self.pad, self.fft_hw
        lead = x.shape[:-2]
        padded = F.pad(x.reshape(-1, h, w)[None], (p, fw - w - p, p, fh - h - p), mode="replicate")[0]
        return torch.fft.rfft2(padded).reshape(*lead, fh, fw // 2 + 1)

    def padded(self, like: torch.Tensor, lead: tuple[int, ...]) -> torch.Tensor:
        """An uninitialised ``(*lead, Fh, Fw)`` buffer (``like``'s dtype and device) whose zero
        padding around the image is set: only its interior is written after (in place of padding
        every image written into it)."""
        (h, w), p, (fh, fw) = self.hw, self.pad, self.fft_hw
        buf = like.new_empty((*lead, fh, fw))
        buf[..., :p, :] = 0
        buf[..., p + h :, :] = 0
        buf[..., p : p + h, :p] = 0
        buf[..., p : p + h, p + w :] = 0
        return buf

    def crop(self, full: torch.Tensor) -> torch.Tensor:
        (h, w), p = self.hw, self.pad
        return full[..., p : p + h, p : p + w]

    def fold_into(self, dst: torch.Tensor, full: torch.Tensor) -> None:
        """Add the adjoint of the replicate padding of ``full`` ``(..., Fh, Fw)`` onto ``dst``
        ``(..., h, w)``: the interior, and every padded row and column onto its edge pixel."""
        (h, w), p = self.hw, self.pad
        dst += full[..., p : p + h, p : p + w]
        dst[..., 0, :] += full[..., :p, p : p + w].sum(-2)
        dst[..., -1, :] += full[..., p + h :, p : p + w].sum(-2)
        for col, side in ((0, full[..., :p].sum(-1)), (-1, full[..., p + w :].sum(-1))):  # (..., Fh)
            dst[..., col] += side[..., p : p + h]
            dst[..., 0, col] += side[..., :p].sum(-1)
            dst[..., -1, col] += side[..., p + h :].sum(-1)

    def cell_factors(self, cells: optics.PupilCells, coc_yx) -> tuple[torch.Tensor, torch.Tensor]:
        """The separable transfer functions of every cell on this layer, ``(V, Fh)`` along y and
        ``(V, Fw // 2 + 1)`` along x (complex128): for a circle of confusion ``coc_yx`` (signed
        pixels), shift by ``centre * coc`` (integer part exact, fraction by the odd warped phase)
        and box blur of ``width * |coc|`` (at the even warped frequency)."""
        out = []
        for axis, (centre, width) in enumerate(
            ((cells.centre_y, cells.width_y), (cells.centre_x, cells.width_x))
        ):
            c = coc_yx[axis]
            dev = self.freq[axis].device
            shift = (centre * c).to(dev)[:, None]
            whole = torch.round(shift)
            phase = 2 * math.pi * (self.freq[axis][None] * whole + self.odd[axis][None] * (shift - whole))
            box = torch.sinc(self.even[axis][None] * (width.to(dev)[:, None] * abs(c)))
            out.append(torch.polar(torch.ones_like(phase), phase) * box)
        return out[0], out[1]


@dataclass(frozen=True, eq=False)
class _CellSlice:
    """One focus distance of the accurate model. ``moving[i]``: layer ``i`` (0 front, 1 back) is
    out of focus. Both moving: the cells (``area``, separable ``factors`` per layer, complex) and
    each layer's true disc ``disc`` (real): the ``V + 1`` filters per layer and pair
    weights ``weights`` of the form above. One moving: its disc, one filter of weight 1. None: the
    plain product."""

    n: int
    moving: tuple[bool, bool]
    area: torch.Tensor | None = None
    factors: tuple | None = None  # ((ty, tx) front, (ty, tx) back)
    disc: tuple = (None, None)
    weights: tuple[float, ...] = ()

    @property
    def n_views(self) -> int:
        """The model's views: cells plus the two residual views (1 with a layer in focus)."""
        return len(self.area) + 2 if self.area is not None else 1

    @property
    def n_filters(self) -> int:
        """Filters per moving layer: ``V + 1``, 1 (one layer moving) or 0."""
        return len(self.weights)

    def transfers(self, i: int, k0: int, k1: int, adjoint: bool) -> torch.Tensor:
        """Filters ``k0 .. k1 - 1`` of layer ``i`` (or, with ``adjoint``, ``c_k conj(T_k)``),
        ``(k1 - k0, Fh, Fw // 2 + 1)`` (the factors' complex dtype)."""
        disc = self.disc[i]
        if self.area is None:
            t = disc[None].to(_complex(disc.dtype))
        else:
            v = len(self.area)
            ty, tx = self.factors[i]
            t = torch.empty((k1 - k0, *disc.shape), dtype=ty.dtype, device=ty.device)
            if k0 < v:
                cells = t[: min(k1, v) - k0]
                torch.mul(ty[k0 : min(k1, v), :, None], tx[k0 : min(k1, v), None, :], out=cells)
                cells -= disc
            if k1 > v:
                t[-1] = disc
        if not adjoint:
            return t
        c = torch.tensor(self.weights[k0:k1], dtype=disc.dtype, device=t.device)
        return t.conj() * c[:, None, None]


@dataclass(frozen=True, eq=False)
class _Kept:
    """One layer's kept views (:meth:`_CellPlan.views`): its pattern on the retina ``(C, H, W)``,
    whether it is constant, and per slice ``((k0, views (k, C, H, W)), ...)`` of its filters
    (empty where the layer is in focus or constant)."""

    retinal: torch.Tensor
    flat: bool
    pieces: tuple


@dataclass(frozen=True, eq=False)
class _CellPlan:
    """The accurate model of a :class:`StackModel`: the retina's Fourier grid (both layers are
    filtered there, the front after its resampling ``U``), one :class:`_CellSlice` per focus
    distance, and per layer the index of each slice's first filter in the layer's list of filters
    (``starts``, ``None`` where it is in focus) and their number (``counts``). ``keep``: the
    filters and adjoint filters of those lists fit :data:`TRANSFER_CACHE_BYTES`, so they are kept
    stacked (:attr:`filters`, :attr:`adjoint_filters`), else built per call."""

    grid: _Grid
    slices: tuple[_CellSlice, ...]
    front_hw: tuple[int, int]
    starts: tuple[tuple[int | None, ...], tuple[int | None, ...]]
    counts: tuple[int, int]
    keep: bool

    @staticmethod
    def create(model: StackModel, sides: tuple[int, ...], device, dtype) -> _CellPlan:
        g, retina = model.geometry, model.back_hw
        depths = (g.front_dpt, g.back_dpt)
        # circles of confusion in retinal (back) pixels: the front is filtered after U
        cocs = [[_signed_coc(g, retina, retina, d, f) for d in depths] for f in model.focus_dpt]
        grid = _Grid.create(retina, max([abs(v) for cc in cocs for c in cc for v in c] + [0.0]), device)
        cdtype = _complex(dtype)
        slices = []
        for n, (cc, side) in enumerate(zip(cocs, sides)):
            moving = tuple(max(abs(v) for v in cc[i]) >= _IN_FOCUS_PX for i in range(2))
            disc = tuple(
                optics.disc_transfer_at(*grid.even, (abs(cc[i][0]), abs(cc[i][1]))).to(dtype)
                if moving[i]
                else None
                for i in range(2)
            )
            if not all(moving):
                slices.append(_CellSlice(n, moving, disc=disc, weights=(1.0,) if any(moving) else ()))
                continue
            cells = optics.pupil_cells(side)
            area = cells.area.to(device)
            factors = tuple(tuple(t.to(cdtype) for t in grid.cell_factors(cells, cc[i])) for i in range(2))
            weights = tuple(cells.area.tolist()) + (2.0 - float(cells.area.sum()),)
            slices.append(_CellSlice(n, moving, area.to(dtype), factors, disc, weights))
        starts = []
        for i in range(2):
            k, row = 0, []
            for s in slices:
                row.append(k if s.moving[i] else None)
                k += s.n_filters if s.moving[i] else 0
            starts.append(tuple(row))
        counts = tuple(sum(s.n_filters for s in slices if s.moving[i]) for i in range(2))
        cached = 2 * sum(counts) * grid.plane * torch.empty((), dtype=cdtype).element_size()
        return _CellPlan(
            grid,
            tuple(slices),
            tuple(model.front_hw),
            tuple(starts),
            counts,
            cached <= cost.TRANSFER_CACHE_BYTES,
        )

    @functools.cached_property
    def filters(self) -> tuple:
        """Per layer, all its filters stacked, ``(K, Fh, Fw // 2 + 1)``, or ``None`` (none, or over
        the cache's budget); built at their first use, slice by slice."""
        out = []
        for i in range(2):
            stack = None
            for s in self.slices if self.keep else ():
                if s.moving[i]:
                    t = s.transfers(i, 0, s.n_filters, False)
                    if stack is None:
                        stack = t.new_empty((self.counts[i], *t.shape[1:]))
                    stack[self.starts[i][s.n] : self.starts[i][s.n] + s.n_filters] = t
            out.append(stack)
        return tuple(out)

    @functools.cached_property
    def adjoint_filters(self) -> tuple:
        """:attr:`filters`' adjoints ``c_k conj(T_k)``, built at their first use (a model that only
        perceives never builds them)."""
        out = []
        for i, stack in enumerate(self.filters):
            if stack is None:
                out.append(None)
                continue
            c = [w for s in self.slices if s.moving[i] for w in s.weights]
            real = stack.real.dtype
            out.append(stack.conj() * torch.tensor(c, dtype=real, device=stack.device)[:, None, None])
        return tuple(out)

    # -- helpers -------------------------------------------------------------------------------

    def _up(self, x: torch.Tensor) -> torch.Tensor:
        """``U``: front grid ``(C, h, w)`` -> retina (bilinear, clamped edges, ``align_corners=False``:
        the fast model's unshifted sampling of the front); for integer ratios the ``lerp`` of slices
        of :func:`_lerp_phases` (the phases :meth:`_up_adjoint` scatters with), else ``interpolate``."""
        (h, w), (hh, ww) = x.shape[-2:], self.grid.hw
        if (h, w) == (hh, ww):
            return x
        if hh % h or ww % w:
            return F.interpolate(x[None], size=self.grid.hw, mode="bilinear", align_corners=False)[0]
        rows = x.new_empty((x.shape[0], h + 2, ww))
        _lerp_phases(_replicate_pad(x, 1), _axis_phases(w, ww, 0.0), w, 1, -1, rows)
        out = x.new_empty((x.shape[0], hh, ww))
        _lerp_phases(rows, _axis_phases(h, hh, 0.0), h, 1, -2, out)
        return out

    def _up_adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """``U^T``: ``(..., H, W)`` -> ``(..., h, w)``; for integer ratios the bilinear weights'
        scatter through slices (:func:`_scatter_phases`), else ``upsample_bilinear2d``'s backward."""
        if self.front_hw == self.grid.hw:
            return y
        (h, w), (hh, ww) = self.front_hw, self.grid.hw
        lead = y.shape[:-2]
        flat = y.reshape(-1, hh, ww)
        if hh % h or ww % w:
            out = torch.ops.aten.upsample_bilinear2d_backward(
                flat[None], [hh, ww], [1, flat.shape[0], h, w], False
            )
            return out.reshape(*lead, h, w)
        rows = flat.new_zeros((flat.shape[0], h + 2, ww))
        _scatter_phases(rows, flat, None, _axis_phases(h, hh, 0.0), h, 1, -2)
        out = flat.new_zeros((flat.shape[0], h + 2, w + 2))
        _scatter_phases(out, rows, None, _axis_phases(w, ww, 0.0), w, 1, -1)
        return _replicate_pad_adjoint(out, 1).reshape(*lead, h, w)

    def _step(self, channels: int, device) -> int:
        """Filters per chunk: :func:`chunk_elements` complex values of one layer's spectra, at
        most one slice's (chunks may join the filters of several slices)."""
        most = max([s.n_filters for s in self.slices] + [1])
        return max(1, min(most, chunk_elements(device) // (channels * self.grid.plane)))

    @staticmethod
    def _pack(runs, step: int):
        """Chunks of at most ``step`` filters: lists of ``(n, k0, k1, offset)`` from the runs
        ``(n, k0, k1)`` (filters ``k0 .. k1 - 1`` of slice ``n``), a run longer than ``step`` split
        at ``k0 + multiples of step``."""
        chunk, size = [], 0
        for n, k0, k1 in runs:
            for a in range(k0, k1, step):
                b = min(a + step, k1)
                if size + b - a > step:
                    yield chunk
                    chunk, size = [], 0
                chunk.append((n, a, b, size))
                size += b - a
        if chunk:
            yield chunk

    def _transfers(self, i: int, chunk, adjoint: bool) -> torch.Tensor:
        """Layer ``i``'s filters (or adjoint filters) of a chunk, ``(k, Fh, Fw // 2 + 1)``."""
        stacked = (self.adjoint_filters if adjoint else self.filters)[i]
        if stacked is None:
            return torch.cat([self.slices[n].transfers(i, a, b, adjoint) for n, a, b, _ in chunk])
        idx = [self.starts[i][n] + k for n, a, b, _ in chunk for k in range(a, b)]
        if idx == list(range(idx[0], idx[0] + len(idx))):
            return stacked[idx[0] : idx[0] + len(idx)]
        return stacked[torch.tensor(idx, device=stacked.device)]

    def _see(self, i: int, spec: torch.Tensor, chunk) -> list[torch.Tensor]:
        """Layer ``i``'s views ``(k, C, H, W)`` for each entry of ``chunk`` from its spectrum ``spec``
        (one inverse transform for the chunk)."""
        t = self._transfers(i, chunk, False)
        full = torch.fft.irfft2(spec[None] * t[:, None], s=self.grid.fft_hw)
        return [self.grid.crop(full[off : off + b - a]) for _, a, b, off in chunk]

    def retinal(self, i: int, x: torch.Tensor) -> torch.Tensor:
        """Layer ``i``'s pattern on the retina (``U`` for the front)."""
        return self._up(x) if i == 0 else x

    # -- views ---------------------------------------------------------------------------------

    def views(self, i: int, x: torch.Tensor) -> _Kept:
        """Every filtered view of layer ``i`` (pattern ``x``) for every slice, kept (none for a
        constant pattern: its cell views vanish and its disc view is itself)."""
        r = self.retinal(i, x)
        flat = _flat(x)
        pieces: list[list] = [[] for _ in self.slices]
        runs = [(s.n, 0, s.n_filters) for s in self.slices if s.moving[i]]
        if runs and not flat:
            spec = self.grid.spectrum(r)
            for chunk in self._pack(runs, self._step(r.shape[-3], r.device)):
                for (n, a, _, _), v in zip(chunk, self._see(i, spec, chunk)):
                    pieces[n].append((a, v))
        return _Kept(r, flat, tuple(tuple(p) for p in pieces))

    @staticmethod
    def _kept_range(kept: _Kept, n: int, a: int, b: int) -> torch.Tensor:
        """Kept views ``a .. b - 1`` of slice ``n``, ``(b - a, C, H, W)``."""
        parts = []
        for k0, v in kept.pieces[n]:
            lo, hi = max(a, k0), min(b, k0 + len(v))
            if lo < hi:
                parts.append(v[lo - k0 : hi - k0])
        return parts[0] if len(parts) == 1 else torch.cat(parts)

    def _disc_view(self, kept: _Kept, n: int) -> torch.Tensor:
        """``K x`` of a kept layer in slice ``n`` (the pattern itself if constant)."""
        if kept.flat:
            return kept.retinal
        return kept.pieces[n][-1][1][-1]

    # -- forward -------------------------------------------------------------------------------

    def _slice_image(self, s: _CellSlice, x, flat, disc_view, cell_views, out: torch.Tensor) -> None:
        """Slice ``s``'s retinal image into ``out`` from the layers on the retina ``x``, their
        constancy ``flat``, their disc views ``disc_view(i)`` and ``cell_views(k0, k1)``:
        ``(views of layer 0, views of layer 1)`` of filters ``k0 .. k1 - 1`` (both moving)."""
        if not any(s.moving):
            torch.mul(x[0], x[1], out=out)
        elif not all(s.moving):
            i = 0 if s.moving[0] else 1
            torch.mul(disc_view(i), x[1 - i], out=out)
        elif flat[0] or flat[1]:  # the cell views of a constant layer vanish
            torch.mul(disc_view(0), disc_view(1), out=out)
            if s.weights[-1] != 1.0:
                out *= s.weights[-1]
        else:
            out.zero_()
            for k0, k1 in _pieces(s.n_filters, self._step(out.shape[0], out.device)):
                v0, v1 = cell_views(k0, k1)
                for k in range(k1 - k0):
                    out.addcmul_(v0[k], v1[k], value=s.weights[k0 + k])

    def perceive(self, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        """Retinal images ``(N, C, H, W)``, computing each slice's views chunk by chunk."""
        x = (self._up(front), back)
        flat = (_flat(front), _flat(back))
        specs = [None, None]

        def spec(i):
            if specs[i] is None:
                specs[i] = self.grid.spectrum(x[i])
            return specs[i]

        out = back.new_empty((len(self.slices), back.shape[0], *self.grid.hw))
        for s in self.slices:

            def disc_view(i, s=s):
                if flat[i]:
                    return x[i]
                return self._see(i, spec(i), [(s.n, s.n_filters - 1, s.n_filters, 0)])[0][0]

            def cell_views(k0, k1, s=s):
                c = [(s.n, k0, k1, 0)]
                return self._see(0, spec(0), c)[0], self._see(1, spec(1), c)[0]

            self._slice_image(s, x, flat, disc_view, cell_views, out[s.n])
        return out

    def perceive_views(self, front: _Kept, back: _Kept) -> torch.Tensor:
        """:meth:`perceive` from the kept views of :meth:`views` of both layers."""
        kept = (front, back)
        x = (front.retinal, back.retinal)
        flat = (front.flat, back.flat)
        out = back.retinal.new_empty((len(self.slices), back.retinal.shape[0], *self.grid.hw))
        for s in self.slices:
            self._slice_image(
                s,
                x,
                flat,
                lambda i, n=s.n: self._disc_view(kept[i], n),
                lambda k0, k1, n=s.n: tuple(self._kept_range(kept[i], n, k0, k1) for i in range(2)),
                out[s.n],
            )
        return out

    # -- adjoint -------------------------------------------------------------------------------

    def adjoint(self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, per_slice: bool) -> torch.Tensor:
        """``sum_n F_n^T y_n`` ``(G, C, h, w)`` (or per slice ``(N, G, C, h, w)``) for the pattern of
        ``layer``, the other layer ``fixed``; ``y`` is ``(G, N, C, H, W)``. The fixed layer's views
        are computed chunk by chunk."""
        j = 1 if layer is Layer.FRONT else 0
        r = self.retinal(j, fixed)
        flat = _flat(fixed)
        filtered = not flat and any(s.moving[j] for s in self.slices)
        spec = self.grid.spectrum(r) if filtered else None  # as views(): only if a filter reads it
        kept = _Kept(r, flat, ())

        def operands(chunk):
            need = [e for e in chunk if self.slices[e[0]].moving[j] and not flat]
            offsets = [sum(b - a for _, a, b, _ in need[:m]) for m in range(len(need))]
            need = [(n, a, b, o) for (n, a, b, _), o in zip(need, offsets)]
            seen = iter(self._see(j, spec, need) if need else ())
            return [next(seen) if self.slices[n].moving[j] and not flat else r for n, *_ in chunk]

        def disc(n):
            if flat:
                return r
            f = self.slices[n].n_filters
            return self._see(j, spec, [(n, f - 1, f, 0)])[0][0]

        return self._adjoint(layer, kept, operands, disc, y, per_slice)

    def adjoint_views(self, layer: Layer, fixed: _Kept, y: torch.Tensor, per_slice: bool) -> torch.Tensor:
        """:meth:`adjoint` with the other layer's kept views (:meth:`views`)."""
        j = 1 if layer is Layer.FRONT else 0

        def operands(chunk):
            return [
                self._kept_range(fixed, n, a, b)
                if self.slices[n].moving[j] and not fixed.flat
                else fixed.retinal
                for n, a, b, _ in chunk
            ]

        return self._adjoint(layer, fixed, operands, lambda n: self._disc_view(fixed, n), y, per_slice)

    def _adjoint(self, layer: Layer, fixed: _Kept, operands, disc, y: torch.Tensor, per_slice: bool):
        """The adjoint's passes: per filter ``k`` of layer ``i`` a transform of ``y_n`` times the
        fixed layer's view ``operands`` (through ``k`` of the fixed layer, or the fixed layer itself
        where it is in focus), times the adjoint filter, summed in the Fourier domain; where layer
        ``i`` is in focus, ``y_n`` times the fixed layer's disc view ``disc(n)``, in space."""
        i = 0 if layer is Layer.FRONT else 1
        j = 1 - i
        grid = self.grid
        (h, w), p = grid.hw, grid.pad
        g, n_slices, c = y.shape[:3]
        rows = n_slices if per_slice else 1
        acc = y.new_zeros((rows, g, c, h, w))
        runs = []
        for s in self.slices:
            if s.moving[i]:
                f = s.n_filters
                cells_vanish = s.moving[j] and fixed.flat
                runs.append((s.n, f - 1 if cells_vanish else 0, f))
            else:
                acc[s.n if per_slice else 0].addcmul_(
                    y[:, s.n], (disc(s.n) if s.moving[j] else fixed.retinal)[None]
                )
        acc_freq = None
        chunks = list(self._pack(runs, self._step(c, y.device)))
        sizes = [sum(b - a for _, a, b, _ in chunk) for chunk in chunks]
        buf = grid.padded(y, (max(sizes), g, c)) if chunks else None
        for chunk, k in zip(chunks, sizes):
            for (n, a, b, off), v in zip(chunk, operands(chunk)):
                dst = buf[off : off + b - a, :, :, p : p + h, p : p + w]
                torch.mul(y[None, :, n], v[:, None] if v.ndim == 4 else v, out=dst)
            spec = torch.fft.rfft2(buf[:k])
            adj = self._transfers(i, chunk, True)
            if acc_freq is None:
                acc_freq = spec.new_zeros((rows, g, c, *spec.shape[-2:]))
            for n, a, b, off in chunk:
                for m in range(off, off + b - a):
                    acc_freq[n if per_slice else 0].addcmul_(spec[m], adj[m])
        if acc_freq is not None:
            grid.fold_into(acc, torch.fft.irfft2(acc_freq, s=grid.fft_hw))
        return self._up_adjoint(acc) if i == 0 else acc


def _pieces(k: int, step: int):
    """``(k0, k1)`` of ``k`` filters in pieces of at most ``step``."""
    return [(a, min(a + step, k)) for a in range(0, k, step)]


class PupilSampling(enum.Enum):
    """How the forward model integrates over the pupil (issue 13)."""

    #: Pupil cells with exact transfer functions (see "the accurate model" above): the true disc
    #: through one layer at every defocus, the judging eye. The default.
    ACCURATE = "accurate"
    #: Eq. 1's grid of pupil points, each a bilinear shift (the paper's sampling): fast, but no blur
    #: at all below half a pixel of circle of confusion and a tent blur on top of the disc above.
    EQ1 = "eq1"


@dataclass(frozen=True, eq=False)
class StackModel:
    """Eq. 2 for a whole focal stack at fixed layer geometry and resolutions: the workhorse of
    :func:`perceive_stack`, :class:`LayerOperator` and :func:`gazelayer.decompose.ntf`; build it
    with :meth:`create`.

    With :attr:`PupilSampling.ACCURATE` (the default) each focus distance uses ``sides[n]`` pupil
    cells per side (:func:`cell_side`); the cells' transfer functions are computed once, on the
    model. With :attr:`PupilSampling.EQ1`, the pupil points of Eq. 1 as bilinear shifts, sampled
    in chunks of views of one slice (at most :func:`chunk_elements` sampled values per call).

    Attributes:
        geometry: the layers' distances, field and pupil.
        front_hw: front pattern ``(h, w)`` in pixels.
        back_hw: back pattern ``(H, W)`` in pixels (the retina's grid).
        focus_dpt: the ``N`` focus distances in dpt.
        offsets_m: per focus distance, its pupil points ``(M_n, 2)`` in m: Eq. 1's views, or the
            centroids of the accurate model's cells.
        sampling: the pupil integration.
        sides: per focus distance, pupil points or cells per side.
    """

    geometry: LayerGeometry
    front_hw: tuple[int, int]
    back_hw: tuple[int, int]
    focus_dpt: tuple[float, ...]
    offsets_m: tuple[torch.Tensor, ...]
    sampling: PupilSampling = PupilSampling.EQ1
    sides: tuple[int, ...] = ()

    @staticmethod
    def create(
        geometry: LayerGeometry,
        front_hw: tuple[int, int],
        back_hw: tuple[int, int],
        focus_dpt,
        n_side: int | None = None,
        *,
        max_views_side: int | None = None,
        sampling: PupilSampling = PupilSampling.ACCURATE,
        cell_px: float | None = None,
        device=None,
        dtype=torch.float32,
        max_bytes: int | None = None,
    ) -> StackModel:
        """The model for focus distances ``focus_dpt`` (``(N,)``, dpt).

        ``n_side`` fixes the pupil points (EQ1) or cells (ACCURATE) per side for every slice;
        by default Eq. 1 (:func:`view_side`) or :func:`cell_side` choose per slice.
        ``max_views_side`` caps that choice (an approximation for very large blurs: EQ1's views
        then shift the blurriest layer by more than half a pixel, ACCURATE's cells grow; a single
        layer stays exact with ACCURATE); it does not apply to ``n_side``. ``cell_px``: the
        cells' size for :func:`cell_side` (default :data:`CELL_PX`, the judging eye's).

        Before anything is allocated, the memory of one forward and one adjoint pass of three
        colour channels (:func:`gazelayer.cost.stack_model_cost`) is checked against ``max_bytes``
        (default :func:`gazelayer.cost.default_max_bytes`): :class:`gazelayer.errors.CostError`
        when it would not fit (layers far apart, huge blurs, very many slices).
        """
        geometry = _geometry(geometry)
        _check_n_side(n_side)
        _check_n_side(max_views_side, "max_views_side")
        if cell_px is not None:
            real_number("cell_px", cell_px, positive=True)
        if not isinstance(sampling, PupilSampling):
            raise ValueError(f"sampling must be a PupilSampling, got {sampling!r}")
        focus = tuple(_focus_list(focus_dpt))
        front_hw, back_hw = tuple(int(v) for v in front_hw), tuple(int(v) for v in back_hw)
        checked = cost.check(
            cost.stack_model_cost(
                geometry,
                front_hw,
                back_hw,
                focus,
                accurate=sampling is PupilSampling.ACCURATE,
                cell_px=cell_px,
                n_side=n_side,
                max_views_side=max_views_side,
                device_type=torch.device(device if device is not None else "cpu").type,
            ),
            max_bytes,
        )
        time_cost.check_seconds(time_cost.forward_seconds(checked))  # n_side=10000: refused by its time
        if sampling is PupilSampling.EQ1:
            offsets = tuple(
                _views(front_hw, back_hw, geometry, f, n_side, device, dtype, max_views_side) for f in focus
            )
            sides = tuple(round(math.sqrt(4 * u.shape[0] / math.pi)) for u in offsets)
            return StackModel(geometry, front_hw, back_hw, focus, offsets, sampling, sides)
        sides = []
        for f in focus:
            if n_side is not None:
                sides.append(n_side)
                continue
            c = [
                max(abs(v) for v in _signed_coc(geometry, hw, back_hw, d, f))
                for hw, d in ((front_hw, geometry.front_dpt), (back_hw, geometry.back_dpt))
            ]
            side = cell_side(*c, cell_px)
            sides.append(side if max_views_side is None else min(side, max_views_side))
        offsets = []
        for side in sides:
            cells = optics.pupil_cells(side)
            u = torch.stack([cells.centre_x, cells.centre_y], dim=-1) * geometry.pupil_m
            offsets.append(u.to(device=device, dtype=dtype))
        return StackModel(geometry, front_hw, back_hw, focus, tuple(offsets), sampling, tuple(sides))

    @property
    def n_views(self) -> tuple[int, ...]:
        """Per focus distance, the views of the model: Eq. 1's pupil points, or the accurate
        model's cells plus its two residual views (1 with a layer in focus; computed as one
        filtered view per cell and the disc, "the accurate model")."""
        if self.sampling is PupilSampling.EQ1:
            return tuple(int(u.shape[0]) for u in self.offsets_m)
        return tuple(s.n_views for s in self._cells.slices)

    @functools.cached_property
    def _cells(self) -> _CellPlan:
        """The accurate model's transfer functions, computed once per model."""
        u = self.offsets_m[0]
        return _CellPlan.create(self, self.sides, u.device, u.dtype)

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
        if self.sampling is PupilSampling.ACCURATE:
            return self._cells.perceive(front, back)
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
        if self.sampling is PupilSampling.ACCURATE:
            res = self._cells.adjoint(layer, fixed, y, per_slice)
            return res.transpose(0, 1) if per_slice else res[0]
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

    # -- kept views (the accurate eye's fast path for iterative solvers) -----------------------

    def layer_views(self, layer: Layer, pattern: torch.Tensor) -> LayerViews:
        """``pattern``'s views through every pupil cell of every slice, kept for
        :meth:`perceive_views` and :meth:`adjoint_views` (the accurate eye: one set of inverse
        FFTs per pattern instead of one per call; memory: about the views' count times the
        retina per layer). With Eq. 1's grid it only holds the pattern."""
        if self.sampling is PupilSampling.EQ1:
            return LayerViews(layer, pattern, None)
        return LayerViews(layer, pattern, self._cells.views(0 if layer is Layer.FRONT else 1, pattern))

    def lerp_views(self, start: LayerViews, end: LayerViews, weight: float) -> LayerViews | None:
        """The :meth:`layer_views` of ``start.pattern + weight (end.pattern - start.pattern)`` from
        the two sets of views, with no transform: every view is linear in the pattern (the
        same values to float rounding). ``None`` where they cannot be combined (Eq. 1's grid, a
        constant pattern's missing views, other layers); ``weight`` is any real number."""
        if start.layer is not end.layer or start.views is None or end.views is None:
            return None
        k0, k1 = start.views, end.views
        if k0.flat or k1.flat:
            return None
        pieces = tuple(
            tuple((a0, torch.lerp(v0, v1, weight)) for (a0, v0), (_, v1) in zip(p0, p1))
            for p0, p1 in zip(k0.pieces, k1.pieces)
        )
        pattern = torch.lerp(start.pattern, end.pattern, weight)
        return LayerViews(
            start.layer, pattern, _Kept(torch.lerp(k0.retinal, k1.retinal, weight), False, pieces)
        )

    def perceive_views(self, front: LayerViews, back: LayerViews) -> torch.Tensor:
        """:meth:`perceive` of two :meth:`layer_views`."""
        if front.views is None or back.views is None:
            return self.perceive(front.pattern, back.pattern)
        return self._cells.perceive_views(front.views, back.views)

    def adjoint_views(
        self, layer: Layer, fixed: LayerViews, y: torch.Tensor, *, per_slice: bool = False
    ) -> torch.Tensor:
        """:meth:`adjoint` with the fixed layer's :meth:`layer_views`."""
        if fixed.views is None:
            return self.adjoint(layer, fixed.pattern, y, per_slice=per_slice)
        res = self._cells.adjoint_views(layer, fixed.views, y, per_slice)
        return res.transpose(0, 1) if per_slice else res[0]

    def operator(self, layer: Layer, fixed) -> LayerOperator:
        """The :class:`LayerOperator` of ``layer``'s pattern with the other layer ``fixed``: a
        pattern ``(C, h, w)`` or its :meth:`layer_views` (kept, not recomputed)."""
        other = Layer.BACK if layer is Layer.FRONT else Layer.FRONT
        if not isinstance(fixed, LayerViews):
            fixed = self.layer_views(other, fixed)
        elif fixed.layer is not other:
            raise ValueError(
                f"fixed must be the views of the {other.value} layer, got the {fixed.layer.value}'s"
            )
        return LayerOperator(layer, fixed, self)


@dataclass(frozen=True, eq=False)
class LayerViews:
    """A layer's pattern and, for the accurate eye, its kept views (:meth:`StackModel.layer_views`).

    Attributes:
        layer: which layer.
        pattern: the pattern ``(C, h, w)``.
        views: the accurate eye's kept views of the layer on the retina (its filtered views per
            slice, see "the accurate model": ``V + 1`` where both layers are blurred, one where
            only this one is, none where it is in focus or constant); ``None`` for Eq. 1's grid.
    """

    layer: Layer
    pattern: torch.Tensor
    views: tuple | None


def perceive(
    front: torch.Tensor,
    back: torch.Tensor,
    geometry: LayerGeometry,
    focus_dpt: float,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    max_bytes: int | None = None,
) -> torch.Tensor:
    """Retinal image of an eye focused at ``focus_dpt`` looking through two layers (Eq. 1-2).

    Args:
        front: front pattern ``(C, h, w)``, transmittance in [0, 1], virtual image at
            ``geometry.front_dpt``.
        back: back pattern ``(C, H, W)`` in [0, 1] at ``geometry.back_dpt``; the retina uses its grid.
        geometry: the layers' distances (dpt), their field (rad) and the eye.
        focus_dpt: the eye's focus distance in dpt (>= 0).
        n_side: pupil cells (ACCURATE) or grid points (EQ1) per side; default
            :func:`cell_side` or :func:`view_side` (Eq. 1).
        sampling: :class:`PupilSampling`: the accurate eye (default) or Eq. 1's fast grid.
        max_bytes: the memory limit (:meth:`StackModel.create`; default
            :func:`gazelayer.cost.default_max_bytes`).

    Returns:
        The perceived image ``(C, H, W)``. With the accurate eye a transparent layer (all ones)
        gives the other layer blurred by the true disc of diameter ``pupil_m * |D - focus_dpt|``
        (:func:`gazelayer.render.disc_blur`; the front on the retina's grid after its
        resampling), and at ``focus_dpt == front_dpt`` the image is
        ``front (resampled) * disc_blur(back)``.
    """
    focus = real_number("focus_dpt", focus_dpt, nonnegative=True)
    return perceive_stack(
        front,
        back,
        geometry,
        torch.tensor([focus], dtype=torch.float64),
        n_side=n_side,
        sampling=sampling,
        max_bytes=max_bytes,
    )[0]


def perceive_stack(
    front: torch.Tensor,
    back: torch.Tensor,
    geometry: LayerGeometry,
    focus_dpt: torch.Tensor,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    max_bytes: int | None = None,
) -> torch.Tensor:
    """:func:`perceive` for every focus distance of ``focus_dpt`` ``(N,)`` (dpt): ``(N, C, H, W)``.

    Each focus distance uses its own number of cells or views unless ``n_side`` fixes it; the
    memory is checked against ``max_bytes`` first (:meth:`StackModel.create`).
    """
    _check_pair(front, back)
    model = StackModel.create(
        _geometry(geometry),
        front.shape[1:],
        back.shape[1:],
        focus_dpt,
        n_side,
        sampling=sampling,
        device=back.device,
        dtype=back.dtype,
        max_bytes=max_bytes,
    )
    return model.perceive(front, back)


# ----------------------------------------------------------------------------------------------
# linear operators


@dataclass(frozen=True, eq=False)
class LayerOperator(LinearOperator):
    """The linear map from one layer's pattern to the retinal images of a focal stack, the other
    layer held fixed (Eq. 2 as ``r_n = F_{n,i} p_i``; the ``F`` of Eq. 4, what NTF's updates use).

    A :class:`gazelayer.linop.LinearOperator`: ``in_shape = (C, h, w)`` (the pattern),
    ``out_shape = (N, C, H, W)`` (the stack), leading dimensions a batch; the adjoint is exact
    (conjugate transfer functions and the folded padding for the accurate eye, the bilinear scatter
    for Eq. 1's). The fixed layer's views are computed once, when the operator is built
    (:meth:`StackModel.operator`, :func:`front_operator`, :func:`back_operator`).

    Attributes:
        layer: the layer whose pattern is the operator's input.
        fixed: the other layer's pattern and views (any real values: the map is linear whatever
            they are).
        model: the stack's geometry and pupil sampling.
    """

    layer: Layer
    fixed: LayerViews
    model: StackModel

    @property
    def in_shape(self) -> tuple[int, ...]:
        hw = self.model.front_hw if self.layer is Layer.FRONT else self.model.back_hw
        return (self.fixed.pattern.shape[0], *hw)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return (len(self.model.focus_dpt), self.fixed.pattern.shape[0], *self.model.back_hw)

    def views(self, x: torch.Tensor) -> LayerViews:
        """The input pattern's own views (for :meth:`forward_views`, and as the fixed layer of the
        other layer's operator)."""
        return self.model.layer_views(self.layer, x)

    def forward_views(self, x: LayerViews) -> torch.Tensor:
        """``A x`` from the input's :meth:`views`: ``(N, C, H, W)``."""
        pair = (x, self.fixed) if self.layer is Layer.FRONT else (self.fixed, x)
        return self.model.perceive_views(*pair)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([self.forward_views(self.views(p)) for p in x])

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return self.model.adjoint_views(self.layer, self.fixed, y)

    def adjoint_per_slice(self, y: torch.Tensor) -> torch.Tensor:
        """Each slice's ``F_n^T y_n`` for ``y`` ``(G, N, C, H, W)``: ``(G, N, C, h, w)`` (the
        printed Eq. 4's per-slice ratios)."""
        return self.model.adjoint_views(self.layer, self.fixed, y, per_slice=True)


def _operator(
    layer: Layer, fixed: torch.Tensor, pattern_shape, geometry, focus_dpt, n_side, sampling: PupilSampling
) -> LayerOperator:
    image_tensor("fixed", fixed)
    shape = tuple(int(s) for s in pattern_shape)
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"pattern shape must be (C, h, w), got {tuple(pattern_shape)}")
    if shape[0] != fixed.shape[0]:
        raise ValueError(
            f"pattern and fixed layer must have the same channels, got {shape[0]} and {fixed.shape[0]}"
        )
    focus = torch.as_tensor(focus_dpt, dtype=torch.float64).reshape(-1)
    front_hw, back_hw = (shape[1:], fixed.shape[1:]) if layer is Layer.FRONT else (fixed.shape[1:], shape[1:])
    model = StackModel.create(
        _geometry(geometry),
        front_hw,
        back_hw,
        focus,
        n_side,
        sampling=sampling,
        device=fixed.device,
        dtype=fixed.dtype,
    )
    return model.operator(layer, fixed)


def front_operator(
    back: torch.Tensor,
    front_shape: tuple[int, int, int],
    geometry: LayerGeometry,
    focus_dpt,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
) -> LayerOperator:
    """The map ``front (C, h, w) -> perceived stack (N, C, H, W)`` with ``back`` ``(C, H, W)`` fixed.

    ``focus_dpt`` is one distance or a tensor ``(N,)`` in dpt; other arguments as :func:`perceive`.
    """
    return _operator(Layer.FRONT, back, front_shape, geometry, focus_dpt, n_side, sampling)


def back_operator(
    front: torch.Tensor,
    back_shape: tuple[int, int, int],
    geometry: LayerGeometry,
    focus_dpt,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
) -> LayerOperator:
    """The map ``back (C, H, W) -> perceived stack (N, C, H, W)`` with ``front`` ``(C, h, w)`` fixed.

    ``focus_dpt`` is one distance or a tensor ``(N,)`` in dpt; other arguments as :func:`perceive`.
    """
    return _operator(Layer.BACK, front, back_shape, geometry, focus_dpt, n_side, sampling)
