"""The accurate eye: pupil cells with exact transfer functions (issue 13;
:attr:`gazelayer.layers.PupilSampling.ACCURATE`, the default and the eye that judges results).

The pupil disc is split into cells (:func:`gazelayer.optics.pupil_cells`,
:func:`gazelayer.cost.cell_side` per side); through each cell each layer is seen shifted and
box-blurred by the cell, both as exact transfer functions in the Fourier domain of the
replicate-padded layer, and the two residuals that make each layer's cells add up to the true disc
(:func:`gazelayer.optics.disc_transfer`) enter as two more views (below). Through one constant
layer it is exactly the true disc blur of the other (:func:`gazelayer.render.disc_blur`); with the
eye focused on a layer it is exactly ``p_i * disc_blur(p_j)``; with both layers patterned and
blurred it is second-order accurate in the cells' size.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar

import torch
import torch.nn.functional as F

from gazelayer import cost, optics
from gazelayer.cost import cell_side, fourier_grid, signed_coc_px
from gazelayer.layers import relative
from gazelayer.layers.fourier import FourierGrid as _Grid
from gazelayer.layers.fourier import cell_rows, pieces
from gazelayer.layers.fourier import complex_dtype as _complex
from gazelayer.layers.geometry import (
    _C64,
    _F32,
    _F64,
    Layer,
    LayerGeometry,
    LayerViews,
    _flat,
    fft_chunk_elements,
)
from gazelayer.layers.shifts import (
    _axis_phases,
    _lerp_phases,
    _replicate_pad,
    _replicate_pad_adjoint,
    _scatter_phases,
)
from gazelayer.layers.workspace import Workspace

if TYPE_CHECKING:
    from gazelayer.layers.model import StackModel

__all__ = ["AccurateSampler", "present_frame_side"]

#: A layer whose shifts stay below this (pixels) for every view of a slice counts as in focus there.
_IN_FOCUS_PX = optics.IN_FOCUS_PX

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
#
# The cells' filters are separable, ``B_v = ty_v (x) tx_v``, and the cells of a row of the grid
# (mirror images, :func:`gazelayer.layers.fourier.cell_rows`) share ``ty``; so ``B_v x`` is one
# column pass per row and one row pass per cell (:meth:`AccurateSampler._row_views`), and
# ``d_v = B_v x - K x`` with the disc's column pass taken once and subtracted before each row
# pass: the same values as the 2-D filters to rounding, with fewer of the strided column passes
# that dominate a 2-D inverse transform.


def _signed_coc(geometry: LayerGeometry, layer_hw, retina_hw, depth_dpt: float, focus_dpt: float):
    """Signed circle of confusion ``(y, x)`` in pixels of the layer: ``pupil (D - D_f) / pitch``
    (:func:`gazelayer.cost.signed_coc_px`, which the cost model sizes the work with)."""
    return signed_coc_px(geometry.pupil_m, geometry.fov_rad, layer_hw, retina_hw, depth_dpt, focus_dpt)


@dataclass(frozen=True, eq=False)
class _CellSlice:
    """One focus distance of the accurate model. ``moving[i]``: layer ``i`` (0 front, 1 back) is
    out of focus. In the relative frame (``relative``): the cells' ``area`` and that frame's
    filters (which hold the discs it needs), no filters or discs of either layer's own. Both moving: the cells (``area``, separable ``factors`` per layer, complex) and
    each layer's true disc ``disc`` (real): the ``V + 1`` filters per layer and pair
    weights ``weights`` of the form above. One moving: its disc, one filter of weight 1. None: the
    plain product."""

    n: int
    moving: tuple[bool, bool]
    area: torch.Tensor | None = None
    factors: tuple | None = None  # ((ty, tx) front, (ty, tx) back)
    disc: tuple = (None, None)
    weights: tuple[float, ...] = ()
    #: the slice in the frame that moves with one layer (:mod:`.relative`), or ``None``
    relative: relative.RelativeSlice | None = None
    #: both layers moving in the present frame: the cells in groups that share their factor along
    #: y (:func:`.fourier.cell_rows`), whose views take one column pass per group (:meth:`AccurateSampler._row_views`)
    rows: tuple[tuple[int, ...], ...] = ()

    def filtered(self, i: int) -> bool:
        """Whether layer ``i`` has filtered views of its own in this slice (out of focus, and the
        slice in the present frame)."""
        return self.moving[i] and self.relative is None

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
    """One layer's kept views (:meth:`AccurateSampler._kept`): its pattern on the retina ``(C, H, W)``,
    whether it is constant, and per slice ``((k0, views (k, C, H, W)), ...)`` of its filters
    (empty where the layer is in focus or constant)."""

    retinal: torch.Tensor
    flat: bool
    pieces: tuple


def _retinal_cocs(model: StackModel) -> list[list[tuple[float, float]]]:
    """Per slice, the signed circles of confusion ``(y, x)`` of (front, back) in retinal (back)
    pixels: the front is filtered after its resampling ``U``."""
    g, retina = model.geometry, model.back_hw
    return [
        [_signed_coc(g, retina, retina, d, f) for d in (g.front_dpt, g.back_dpt)] for f in model.focus_dpt
    ]


def _scales(front_hw, back_hw) -> tuple[tuple[float, float], tuple[float, float]]:
    """Each layer's own pixels per retinal (back) pixel, ``((y, x) front, (y, x) back)``."""
    return (front_hw[0] / back_hw[0], front_hw[1] / back_hw[1]), (1.0, 1.0)


def _frame(cc, scales) -> tuple[int | None, tuple[float, float]]:
    """A slice's frame and the pair of circles its cells are sized by
    (:func:`gazelayer.cost.cell_side`): the reference layer of the relative frame and its pair, or
    ``None`` and the present frame's (always where a layer is in focus: one exact view)."""
    present, rel = relative.relative_measures(cc, scales)
    return (None, present) if rel is None or not all(_moving(cc)) else rel


def _reference(cc, scales) -> int | None:
    """The reference layer of a slice in the relative frame, or ``None`` (:func:`_frame`)."""
    return _frame(cc, scales)[0]


def present_frame_side(geometry: LayerGeometry, front_hw, back_hw, focus_dpt: float, cell_px=None) -> int:
    """The cells per side the present frame's rule gives one focus distance (what the accurate
    eye used there before the relative frame, :mod:`.relative`; for comparisons with
    ``AccurateSampler.for_model(model, relative_frame=False)``)."""
    back_hw = tuple(back_hw)
    cc = [
        _signed_coc(geometry, back_hw, back_hw, d, focus_dpt) for d in (geometry.front_dpt, geometry.back_dpt)
    ]
    present, _ = relative.relative_measures(cc, _scales(tuple(front_hw), back_hw))
    return cell_side(*present, cell_px)


def _largest(cocs) -> float:
    """The largest circle of confusion (px) of :func:`_retinal_cocs` (0 for none)."""
    return max([abs(v) for cc in cocs for c in cc for v in c] + [0.0])


def _moving(cc) -> tuple[bool, bool]:
    """Which layers of one slice are out of focus (a shift of at least :data:`_IN_FOCUS_PX`)."""
    return tuple(max(abs(v) for v in cc[i]) >= _IN_FOCUS_PX for i in range(2))


@dataclass(frozen=True, eq=False)
class AccurateSampler:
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
    #: the scratch buffers of :meth:`perceive` and :meth:`adjoint`, reused across calls (issue 28)
    workspace: Workspace = field(default_factory=Workspace, repr=False)

    #: What costs less, for a :class:`gazelayer.errors.CostError`'s message.
    HINT: ClassVar[str] = (
        "Focus distances nearer the layers (or the layers nearer each other), fewer slices or a smaller "
        "image cost less."
    )

    @staticmethod
    def for_model(model: StackModel, relative_frame: bool = True) -> AccurateSampler:
        """The transfer functions of ``model``'s slices, computed once (on its device and dtype).
        ``relative_frame=False`` keeps every slice in the present frame (for comparisons: the
        model's cells per side are then used as they are)."""
        u = model.offsets_m[0]
        device, dtype, sides = u.device, u.dtype, model.sides
        retina = model.back_hw
        cocs = _retinal_cocs(model)
        grid = _Grid.create(retina, _largest(cocs), device)
        cdtype = _complex(dtype)
        scales = _scales(model.front_hw, retina)
        slices = []
        for n, (cc, side) in enumerate(zip(cocs, sides)):
            moving = _moving(cc)
            disc64 = tuple(
                optics.disc_transfer_at(*grid.even, (abs(cc[i][0]), abs(cc[i][1]))) if moving[i] else None
                for i in range(2)
            )
            disc = tuple(None if k is None else k.to(dtype) for k in disc64)
            if not all(moving):
                slices.append(_CellSlice(n, moving, disc=disc, weights=(1.0,) if any(moving) else ()))
                continue
            cells = optics.pupil_cells(side)
            area = cells.area.to(device)
            ref = _reference(cc, scales) if relative_frame else None
            if ref is not None:
                rel = relative.RelativeSlice.create(grid, cells, cc, ref, dtype, disc64)
                slices.append(_CellSlice(n, moving, area.to(dtype), relative=rel))  # its discs are in rel
                continue
            factors = tuple(tuple(t.to(cdtype) for t in grid.cell_factors(cells, cc[i])) for i in range(2))
            weights = tuple(cells.area.tolist()) + (2.0 - float(cells.area.sum()),)
            slices.append(
                _CellSlice(n, moving, area.to(dtype), factors, disc, weights, rows=cell_rows(cells))
            )
        starts = []
        for i in range(2):
            k, row = 0, []
            for s in slices:
                row.append(k if s.filtered(i) else None)
                k += s.n_filters if s.filtered(i) else 0
            starts.append(tuple(row))
        counts = tuple(sum(s.n_filters for s in slices if s.filtered(i)) for i in range(2))
        cached = 2 * sum(counts) * grid.plane * torch.empty((), dtype=cdtype).element_size()
        return AccurateSampler(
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
                if s.filtered(i):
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
            c = [w for s in self.slices if s.filtered(i) for w in s.weights]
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

    @property
    def _relative(self) -> list[_CellSlice]:
        """The slices in the relative frame."""
        return [s for s in self.slices if s.relative is not None]

    def _step(self, channels: int, device) -> int:
        """Filters per chunk: :func:`fft_chunk_elements` complex values of one layer's spectra (at
        least one filter), at most one slice's (chunks may join the filters of several slices)."""
        most = max([s.n_filters for s in self.slices] + [s.relative.n_filters for s in self._relative] + [1])
        return max(1, min(most, fft_chunk_elements(device) // (channels * self.grid.plane)))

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

    def _see(self, i: int, spec: torch.Tensor, chunk, scratch: bool = False) -> list[torch.Tensor]:
        """Layer ``i``'s views ``(k, C, H, W)`` for each entry of ``chunk`` from its spectrum ``spec``
        (one inverse transform for the chunk). ``scratch``: computed in :attr:`workspace` (the same
        values), so the views are valid only until the next ``_see`` of layer ``i`` with it."""
        t = self._transfers(i, chunk, False)
        if not scratch:
            full = torch.fft.irfft2(spec[None] * t[:, None], s=self.grid.fft_hw)
        else:
            k, ws = t.shape[0], self.workspace
            rows = max(k, self._step(spec.shape[-3], spec.device))
            prod, _ = ws.get(("see", i, "product"), (rows, *spec.shape), spec)
            torch.mul(spec[None], t[:, None], out=prod[:k])
            full, _ = ws.get(
                ("see", i, "views"), (rows, spec.shape[-3], *self.grid.fft_hw), spec, t.real.dtype
            )
            full = torch.fft.irfft2(prod[:k], s=self.grid.fft_hw, out=full[:k])
        return [self.grid.crop(full[off : off + b - a]) for _, a, b, off in chunk]

    def _disc_column(self, i: int, spec: torch.Tensor, s: _CellSlice) -> tuple[torch.Tensor, torch.Tensor]:
        """Layer ``i``'s disc view ``k = K x`` ``(C, H, W)`` in slice ``s`` from its spectrum
        ``spec`` ``(C, Fh, Fw2)``, and minus its column pass ``-ifft_y(K spec)`` on the rows the
        crop keeps ``(C, H, Fw2)`` (what :meth:`_row_views` subtracts before its row passes).
        Straight from the slice's real disc, not the stacked filters: a slice whose cells are taken
        row by row needs no other 2-D filter, so a model that only perceives never builds them.
        :attr:`workspace` buffers, valid until the next call for layer ``i``."""
        ws, grid = self.workspace, self.grid
        (h, w), p, fw = grid.hw, grid.pad, grid.fft_hw[1]
        c = spec.shape[0]
        column, _ = ws.get(("rows", i, "disc column"), spec.shape, spec)
        minus, _ = ws.get(("rows", i, "disc minus"), (c, h, spec.shape[-1]), spec)
        full, _ = ws.get(("rows", i, "disc view"), (c, h, fw), spec, s.disc[i].dtype)
        torch.fft.ifft(spec * s.disc[i], dim=-2, out=column)
        torch.neg(column[:, p : p + h], out=minus)
        torch.fft.irfft(column[:, p : p + h], n=fw, dim=-1, out=full)
        return full[..., p : p + w], minus

    def _row_views(
        self, i: int, spec: torch.Tensor, s: _CellSlice, row, minus_disc: torch.Tensor, targets=None
    ) -> list[torch.Tensor] | None:
        """Layer ``i``'s cell views ``d_v = (B_v - K) x`` ``(C, H, W)`` of the cells ``row`` of
        slice ``s`` (one of :attr:`_CellSlice.rows`) from its spectrum ``spec`` ``(C, Fh, Fw2)``
        and minus the disc's column pass ``minus_disc`` (:meth:`_disc_column`). ``B_v = ty_v (x)
        tx_v`` is separable and the row's cells share ``ty``: one column pass ``ifft_y(ty spec)``
        for the row, then per cell ``irfft_x(tx_v . - ifft_y(K spec))``, on the rows the crop keeps
        (a 2-D inverse transform is the two passes, and its strided column pass is the dearer
        one). Into ``targets`` (one ``(C, H, W)`` tensor per cell; returns ``None``) or as views
        of a :attr:`workspace` buffer, valid until the next call for layer ``i`` (returned, one
        ``(C, H, W)`` view per cell)."""
        ty, tx = s.factors[i]
        ws, grid = self.workspace, self.grid
        (h, w), p, fw = grid.hw, grid.pad, grid.fft_hw[1]
        c = spec.shape[0]
        column, _ = ws.get(("rows", i, "column"), spec.shape, spec)
        product, _ = ws.get(("rows", i, "product"), (c, h, spec.shape[-1]), spec)
        slots = 1 if targets is not None else max(len(r) for r in s.rows)  # one buffer per size
        full, _ = ws.get(("rows", i, "views", slots), (slots, c, h, fw), spec, minus_disc.real.dtype)
        torch.fft.ifft(spec * ty[row[0]][:, None], dim=-2, out=column)
        inner = column[:, p : p + h]  # the row pass only where the crop keeps rows
        views = []
        for j, v in enumerate(row):
            torch.addcmul(minus_disc, inner, tx[v], out=product)
            slot = full[0 if targets is not None else j]
            torch.fft.irfft(product, n=fw, dim=-1, out=slot)
            if targets is not None:
                targets[j].copy_(slot[..., p : p + w])
            else:
                views.append(slot[..., p : p + w])
        return None if targets is not None else views

    def retinal(self, i: int, x: torch.Tensor) -> torch.Tensor:
        """Layer ``i``'s pattern on the retina (``U`` for the front)."""
        return self._up(x) if i == 0 else x

    # -- views ---------------------------------------------------------------------------------

    def _kept(self, i: int, x: torch.Tensor) -> _Kept:
        """Every filtered view of layer ``i`` (pattern ``x``) for every slice, kept (none for a
        constant pattern: its cell views vanish and its disc view is itself)."""
        r = self.retinal(i, x)
        flat = _flat(x)
        pieces: list[list] = [[] for _ in self.slices]
        runs = [(s.n, 0, s.n_filters) for s in self.slices if s.filtered(i) and not s.rows]
        grouped = [s for s in self.slices if s.filtered(i) and s.rows]
        if (runs or grouped) and not flat:
            spec = self.grid.spectrum(r)
            for chunk in self._pack(runs, self._step(r.shape[-3], r.device)):
                for (n, a, _, _), v in zip(chunk, self._see(i, spec, chunk)):
                    pieces[n].append((a, v))
            for s in grouped:  # the cells row by row (:meth:`_row_views`), the disc view last
                v = len(s.area)
                views = r.new_empty((s.n_filters, *r.shape))
                k, minus = self._disc_column(i, spec, s)
                views[v] = k
                for row in s.rows:
                    self._row_views(i, spec, s, row, minus, [views[c] for c in row])
                pieces[s.n].append((0, views))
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

    def _slice_image(self, s: _CellSlice, x, flat, disc_view, cell_views, spectra, out: torch.Tensor) -> None:
        """Slice ``s``'s retinal image into ``out`` from the layers on the retina ``x``, their
        constancy ``flat``, their disc views ``disc_view(i)`` and ``cell_views(k0, k1)``:
        ``(views of layer 0, views of layer 1)`` of filters ``k0 .. k1 - 1`` (both moving). A slice
        in the relative frame is computed from ``x`` and their spectra ``spectra(i)`` alone
        (:func:`.relative.image`)."""
        if s.relative is not None:
            specs = (spectra(0), spectra(1))
            out.copy_(relative.image(s.relative, self.grid, x, specs, self._step(out.shape[0], out.device)))
        elif not any(s.moving):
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
            for k0, k1 in pieces(s.n_filters, self._step(out.shape[0], out.device)):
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
                specs[i] = self.grid.spectrum_into(x[i], self.workspace, ("perceive", i))
            return specs[i]

        out = back.new_empty((len(self.slices), back.shape[0], *self.grid.hw))
        for s in self.slices:
            if s.rows and not (flat[0] or flat[1]):
                self._rows_image(s, spec, out[s.n])
                continue

            def disc_view(i, s=s):
                if flat[i]:
                    return x[i]
                return self._see(i, spec(i), [(s.n, s.n_filters - 1, s.n_filters, 0)], True)[0][0]

            def cell_views(k0, k1, s=s):
                c = [(s.n, k0, k1, 0)]
                return self._see(0, spec(0), c, True)[0], self._see(1, spec(1), c, True)[0]

            self._slice_image(s, x, flat, disc_view, cell_views, spec, out[s.n])
        return out

    def _rows_image(self, s: _CellSlice, spec, out: torch.Tensor) -> None:
        """:meth:`_slice_image` of a slice with both layers blurred and patterned in the present
        frame, its cell views taken row by row (:meth:`_row_views`) from the layers' spectra
        ``spec(i)``: ``r = sum_v a_v d_v,1 d_v,2 + (2 - S) k_1 k_2``."""
        v = len(s.area)
        (k0, minus0), (k1, minus1) = (self._disc_column(i, spec(i), s) for i in range(2))
        torch.mul(k0, k1, out=out)
        if s.weights[v] != 1.0:
            out *= s.weights[v]
        for row in s.rows:
            d0 = self._row_views(0, spec(0), s, row, minus0)
            d1 = self._row_views(1, spec(1), s, row, minus1)
            for j, c in enumerate(row):
                out.addcmul_(d0[j], d1[j], value=s.weights[c])

    def _perceive_kept(self, front: _Kept, back: _Kept) -> torch.Tensor:
        """:meth:`perceive` from the kept views of :meth:`_kept` of both layers."""
        kept = (front, back)
        x = (front.retinal, back.retinal)
        flat = (front.flat, back.flat)
        out = back.retinal.new_empty((len(self.slices), back.retinal.shape[0], *self.grid.hw))
        specs: dict = {}  # the layers' spectra, for the slices in the relative frame: once per call

        def spectrum(i):
            if i not in specs:
                specs[i] = self.grid.spectrum(x[i])
            return specs[i]

        for s in self.slices:
            self._slice_image(
                s,
                x,
                flat,
                lambda i, n=s.n: self._disc_view(kept[i], n),
                lambda k0, k1, n=s.n: tuple(self._kept_range(kept[i], n, k0, k1) for i in range(2)),
                spectrum,
                out[s.n],
            )
        return out

    # -- adjoint -------------------------------------------------------------------------------

    def _adjoint_fresh(
        self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, per_slice: bool
    ) -> torch.Tensor:
        """``sum_n F_n^T y_n`` ``(1, G, C, h, w)`` (or per slice ``(N, G, C, h, w)``) for the pattern of
        ``layer``, the other layer ``fixed``; ``y`` is ``(G, N, C, H, W)``. The fixed layer's views
        are computed chunk by chunk."""
        j = 1 if layer is Layer.FRONT else 0
        r = self.retinal(j, fixed)
        flat = _flat(fixed)
        filtered = not flat and any(s.filtered(j) for s in self.slices)
        # as views(): only if a filter reads it
        spec = self.grid.spectrum_into(r, self.workspace, ("adjoint", j)) if filtered else None
        kept = _Kept(r, flat, ())

        def operands(chunk):
            need = [e for e in chunk if self.slices[e[0]].moving[j] and not flat]
            offsets = [sum(b - a for _, a, b, _ in need[:m]) for m in range(len(need))]
            need = [(n, a, b, o) for (n, a, b, _), o in zip(need, offsets)]
            seen = iter(self._see(j, spec, need, True) if need else ())
            return [next(seen) if self.slices[n].moving[j] and not flat else r for n, *_ in chunk]

        def disc(n):
            if flat:
                return r
            f = self.slices[n].n_filters
            return self._see(j, spec, [(n, f - 1, f, 0)], True)[0][0]

        return self._adjoint(layer, kept, operands, disc, y, per_slice)

    def _adjoint_kept(self, layer: Layer, fixed: _Kept, y: torch.Tensor, per_slice: bool) -> torch.Tensor:
        """:meth:`_adjoint_fresh` with the other layer's kept views (:meth:`_kept`)."""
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
        step = self._step(c, y.device)
        fixed_spec = grid.spectrum(fixed.retinal) if self._relative else None  # once per call
        for s in self.slices:
            if s.relative is not None:
                acc[s.n if per_slice else 0] += relative.adjoint(
                    s.relative, grid, i, fixed.retinal, fixed_spec, y[:, s.n], step
                )
            elif s.moving[i]:
                f = s.n_filters
                cells_vanish = s.moving[j] and fixed.flat
                runs.append((s.n, f - 1 if cells_vanish else 0, f))
            else:
                acc[s.n if per_slice else 0].addcmul_(
                    y[:, s.n], (disc(s.n) if s.moving[j] else fixed.retinal)[None]
                )
        acc_freq = None
        chunks = list(self._pack(runs, step))
        sizes = [sum(b - a for _, a, b, _ in chunk) for chunk in chunks]
        ws, half = self.workspace, (grid.fft_hw[0], grid.fft_hw[1] // 2 + 1)
        if chunks:
            buf, fresh = ws.get(("adjoint", i, "products"), (max(sizes), g, c, *grid.fft_hw), y)
            if fresh:  # its zero padding is set once: only the interior is ever written
                buf.zero_()
            spectra, _ = ws.get(("adjoint", i, "spectra"), (max(sizes), g, c, *half), y, _complex(y.dtype))
        for chunk, k in zip(chunks, sizes):
            for (n, a, b, off), v in zip(chunk, operands(chunk)):
                dst = buf[off : off + b - a, :, :, p : p + h, p : p + w]
                torch.mul(y[None, :, n], v[:, None] if v.ndim == 4 else v, out=dst)
            spec = torch.fft.rfft2(buf[:k], out=spectra[:k])
            adj = self._transfers(i, chunk, True)
            if acc_freq is None:
                acc_freq, _ = ws.get(("adjoint", i, "sum"), (rows, g, c, *half), spec)
                acc_freq.zero_()
            for n, a, b, off in chunk:
                for m in range(off, off + b - a):
                    acc_freq[n if per_slice else 0].addcmul_(spec[m], adj[m])
        if acc_freq is not None:
            inverse, _ = ws.get(("adjoint", i, "inverse"), (rows, g, c, *grid.fft_hw), y)
            grid.fold_into(acc, torch.fft.irfft2(acc_freq, s=grid.fft_hw, out=inverse))
        return self._up_adjoint(acc) if i == 0 else acc

    # -- the PupilSampler protocol --------------------------------------------------------------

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
        """The cells' centroids ``(M_n, 2)`` (m) of each slice and the cells per side:
        ``n_side``, or :func:`gazelayer.cost.cell_side` of both layers' circles of confusion in
        their own pixels (or, where the frame that moves with one layer needs fewer,
        :func:`_frame`'s pair; cells of ``cell_px``, default the judging
        eye's) capped by ``max_views_side``."""
        sides = []
        scales = _scales(front_hw, back_hw)
        for f in focus_dpt:
            if n_side is not None:
                sides.append(n_side)
                continue
            cc = [
                _signed_coc(geometry, back_hw, back_hw, d, f) for d in (geometry.front_dpt, geometry.back_dpt)
            ]
            side = cell_side(*_frame(cc, scales)[1], cell_px)
            sides.append(side if max_views_side is None else min(side, max_views_side))
        offsets = []
        for side in sides:
            cost.check_pupil_side(side)  # before the grid is laid out (n_side=10000 takes hours)
            cells = optics.pupil_cells(side)
            u = torch.stack([cells.centre_x, cells.centre_y], dim=-1) * geometry.pupil_m
            offsets.append(u.to(device=device, dtype=dtype))
        return tuple(offsets), tuple(sides)

    @staticmethod
    def footprint(
        model: StackModel, channels: int, stacks: int, kept_views: int, flat_front: bool, device_type: str
    ) -> tuple[int, dict]:
        """Peak bytes (before :data:`gazelayer.cost.SLACK`) and counts of one perceive and one
        adjoint of ``stacks`` stacks of ``channels`` channels on ``device_type``, ``kept_views``
        sets of one layer's views held, from ``model``'s own layout (its slices' cells and the
        Fourier grid :meth:`for_model` builds; ``flat_front``: a constant front, so no slice needs
        more than one view). Float32 buffers, as the work allocates them.

        What it holds: the transfer functions of every slice (each moving layer's disc and cell
        factors, a slice in the relative frame its filters and the complex128 planes of their
        build, and its kept filters and adjoint filters while they fit
        :data:`gazelayer.cost.TRANSFER_CACHE_BYTES`), the two layers' spectra, one chunk of views
        (:data:`gazelayer.cost.CPU_FFT_CHUNK_ELEMENTS` complex values, or one view's) per layer and
        their inverse transforms, and the ``(N, C, H, W)`` result."""
        bh, bw = model.back_hw
        n, c = len(model.focus_dpt), int(channels)
        cocs = _retinal_cocs(model)
        max_coc = _largest(cocs)
        image = _F32 * c * bh * bw
        out = _F32 * stacks * n * c * bh * bw
        e = fft_chunk_elements(device_type)
        _, (fh, fw) = fourier_grid(model.back_hw, max_coc)
        k = fw // 2 + 1
        plane = fh * k  # one real transfer function (half spectrum)
        views, plan, max_views, cached, kept_per_set, rel_filters = 0, 0, 1, 0, 0, 0
        scales = _scales(model.front_hw, model.back_hw)
        for cc, u in zip(cocs, model.offsets_m):
            moving = list(_moving(cc))
            if flat_front:
                moving[0] = False
            if _reference(cc, scales) is not None:  # the relative frame: its filters, kept (no views)
                v = int(u.shape[0]) + 2
                plan += (2 * (v - 1) + 2) * _C64 * plane
                views += v
                rel_filters = max(rel_filters, v - 1)
                continue
            if all(moving):
                v = int(u.shape[0]) + 2
                filters = v - 1  # the cells' and the disc's
                plan += 2 * _F64 * plane + 2 * 2 * _C64 * (v - 2) * (fh + k)  # discs, cell factors
                cached += 2 * 2 * _C64 * filters * plane  # both layers' filters and adjoint filters
                kept_per_set += filters * _F32 * c * bh * bw  # kept row by row, cropped
            else:
                v = filters = 1
                plan += _F64 * plane * sum(moving)
                cached += 2 * _C64 * plane * sum(moving)
                kept_per_set += _F32 * c * fh * fw if any(moving) else 0  # a crop of its transform
            views += v
            max_views = max(max_views, v)
        plan += cached if cached <= cost.TRANSFER_CACHE_BYTES else 0
        step = min(max(1, e // (c * plane)), max_views)
        # per view and layer: its transfer, the product with the layer's spectrum, the inverse
        # transform's copy of it and its result; the generators of both layers hold two chunks each
        chunk_view = step * (_C64 * plane + c * (2 * _C64 * plane + _F32 * fh * fw))
        forward_chunk = 2 * (2 * chunk_view) + 3 * _F32 * step * c * bh * bw
        adjoint_chunk = (
            stacks * step * c * (2 * _F32 * bh * bw + _F32 * fh * fw + 3 * _C64 * plane) + chunk_view
        )
        spectra = 2 * c * (_F32 * fh * fw + _C64 * plane)
        accumulators = stacks * c * (2 * _C64 * plane + _F32 * fh * fw)
        # building a relative slice: six complex128 planes (its discs, residuals and the cells' sums)
        creation = 6 * 2 * _C64 * plane
        # a relative slice's chunk: filtered spectra, their transforms and products (per stack)
        rel_step = min(max(1, e // (c * plane)), max(rel_filters, 1))
        rel_chunk = rel_step * stacks * c * (3 * _C64 * plane + 2 * _F32 * fh * fw) if rel_filters else 0
        adjoint_chunk = max(adjoint_chunk, rel_chunk)
        peak = (
            plan
            + max(creation, spectra + max(forward_chunk, adjoint_chunk) + accumulators)
            + kept_views * kept_per_set
            + 2 * out
            + 4 * image
        )
        counts = {
            "slices": n,
            "pupil_views": views,
            "blur_px": max_coc,
            "fft_px": max(fh, fw),
            "image_px": f"{bw}x{bh}",
        }
        return peak, counts

    @property
    def n_views(self) -> tuple[int, ...]:
        """Per focus distance, the cells plus the two residual views (1 with a layer in focus;
        computed as one filtered view per cell and the disc, see above)."""
        return tuple(s.n_views for s in self.slices)

    def adjoint(self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, per_slice: bool) -> torch.Tensor:
        """``sum_n F_n^T y_n`` ``(G, C, h, w)`` (or ``(G, N, C, h, w)``), the fixed layer's views
        computed chunk by chunk."""
        res = self._adjoint_fresh(layer, fixed, y, per_slice)
        return res.transpose(0, 1) if per_slice else res[0]

    def views(self, layer: Layer, pattern: torch.Tensor) -> LayerViews:
        """``pattern``'s views through every pupil cell of every slice (one set of inverse FFTs
        per pattern instead of one per call; memory: about the views' count times the retina)."""
        return LayerViews(layer, pattern, self._kept(0 if layer is Layer.FRONT else 1, pattern))

    def lerp_views(self, start: LayerViews, end: LayerViews, weight: float) -> LayerViews | None:
        """Every view is linear in the pattern: the views of the lerp are the lerp of the views
        (the same values to float rounding). ``None`` for other layers or a constant pattern's
        missing views."""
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
        return self._perceive_kept(front.views, back.views)

    def adjoint_views(
        self, layer: Layer, fixed: LayerViews, y: torch.Tensor, per_slice: bool
    ) -> torch.Tensor:
        res = self._adjoint_kept(layer, fixed.views, y, per_slice)
        return res.transpose(0, 1) if per_slice else res[0]
