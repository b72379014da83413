"""The accurate eye in the frame that moves with one layer (issue 31 / 28: Eq. 2 far from both layers).

The accurate eye (:mod:`.accurate`) splits the pupil into cells so that, across one cell, the two
layers' shifts change by about :data:`gazelayer.cost.CELL_PX` (the geometric mean of the two
circles of confusion times the cell's width). Far from both layers the two circles of confusion are
large but almost equal (their difference is fixed by the layers' separation: 0.17 dpt of a 4 mm
pupil is 1.2 px at the prototype's pitch), and only that difference makes the mean of the product
differ from the product of the means. Write the ray through pupil point ``u`` of Eq. 2 with the
shifts ``u c_R`` of a reference layer ``R`` and ``u c_O = u c_R + u d`` of the other layer ``O``
(``d = c_O - c_R``, signed retinal pixels):

    r = mean_u  S_{u c_R} [ (S_{u d} x_O) x_R ]

Per cell ``v`` (area share ``a_v``) the inner product varies across the cell only with ``u d``, so
it is taken at the cell's mean view ``P_v = B_v(d)`` (the cell's shift and box for ``d``, the
transfer functions of :meth:`gazelayer.layers.fourier.FourierGrid.cell_factors`) and then seen through
the cell's mean view of the reference layer ``A_v = B_v(c_R)``. Two residuals keep it exact for a
constant layer, as in the present frame: with ``K_c`` the true disc of circle ``c``,
``E_R = K_R - sum_v a_v A_v`` and ``E' = K_O - sum_v a_v A_v P_v - E_R K_d``,

    r = sum_v a_v A_v[(P_v x_O) x_R] + E_R[(K_d x_O) x_R] + (E' x_O)(K_R x_R)

(with ``x_O`` constant: ``c K_R x_R``; with ``x_R`` constant: ``c K_O x_O``, since both residuals
kill constants; with one cell it is ``(K_O x_O) x_R`` when ``c_R = 0``). The outer filters
``O_k = (a_1 A_1, ..., a_V A_V, E_R)`` and inner filters ``P_k = (P_1, ..., P_V, K_d)`` are kept
per slice; the adjoints are the conjugate filters (every transfer function here is a real
convolution, real at Nyquist) and the folded replicate padding. The cells' filters are separable
(``P_v`` and ``A_v`` a shift and a box per axis), so :func:`image` applies them as column and row
passes, the column passes shared by the cells of a row (:func:`~gazelayer.layers.fourier.cell_rows`;
the same values as the 2-D filters to rounding).

:func:`relative_measures` chooses the frame per slice: the relative frame where the geometric mean of
``|d|`` (in the other layer's pixels) and ``|c_R|`` (in the reference layer's), each capped at
:data:`gazelayer.cost.CELL_COC_CAP_PX`, is below that of the two circles of confusion (the present
frame's rule, :func:`gazelayer.cost.cell_side`), and the reference is the layer that makes it
smallest (on a tie, the sharper one); the cells per side are :func:`~gazelayer.cost.cell_side` of those two. Between the
layers ``|d| = |c_1| + |c_2|`` and the present frame is kept.

Measured (``benchmarks/eye_accuracy.py relative``; 128 px, front at half resolution, float64;
layers 1.57 / 1.40 dpt, the web viewer's, focus 0-4.8 dpt outside the volume; PSNR of each frame's
default against its own limit of 24 (relative) / 40 (present) cells per side): the relative frame
with 3-4 cells per side 82.6-86.2 dB on band-limited noise, 82.3-87.2 on smooth patterns and
60.7-69.2 on white noise, against the present frame's 6-8 per side 70.9-82.9 / 68.3-84.6 /
53.9-55.8 dB; the two limits agree to 87-102 dB within 0.3 cycles/px (on white noise, whose energy
lies beyond the band where the transfer functions are exact and the two frames regularise
differently, to 53-63 dB). At 256 px one perceive there is 5.1-10.4x faster.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from gazelayer import cost, optics
from gazelayer.layers.fourier import cell_rows, pieces

__all__ = ["RelativeSlice", "relative_measures"]


def relative_measures(cc, scale) -> tuple[tuple[float, float], tuple[int, tuple[float, float]] | None]:
    """For one slice's signed circles of confusion ``cc = ((y, x) front, (y, x) back)`` in retinal
    pixels and each layer's own pixels per retinal pixel ``scale = ((y, x) front, (y, x) back)``:
    the present frame's pair (both circles in their own pixels) and, if it needs fewer cells, the
    relative frame's ``(reference layer, (|d| in the other's pixels, |c_R| in its own))``, else
    ``None`` (:func:`gazelayer.cost.cell_side` of the chosen pair sizes the cells)."""
    own = [max(abs(cc[i][a]) * scale[i][a] for a in range(2)) for i in range(2)]
    present = (own[0], own[1])
    best, best_measure = None, cost.cell_measure(*present)
    for ref in sorted((0, 1), key=lambda i: own[i]):  # a tie goes to the sharper layer
        other = 1 - ref
        d = max(abs(cc[other][a] - cc[ref][a]) * scale[other][a] for a in range(2))
        m = cost.cell_measure(d, own[ref])
        if m < best_measure:
            best, best_measure = (ref, (d, own[ref])), m
    return present, best


def _separable(factors, weights, out: torch.Tensor) -> torch.Tensor:
    """``out[v] = weights[v] ty_v (x) tx_v``: the 2-D transfer functions of separable factors
    ``((V, Fh), (V, Fw2))`` (``weights`` ``(V,)`` or ``None``) into ``out`` ``(V, Fh, Fw2)``, the
    products taken in ``out``'s dtype."""
    ty, tx = (t.to(out.dtype) for t in factors)
    if weights is not None:
        ty = ty * weights.to(out.dtype)[:, None]
    return torch.mul(ty[:, :, None], tx[:, None, :], out=out)


def _weighted_sum(weights, factors_a, factors_b=None) -> torch.Tensor:
    """``sum_v weights[v] (ay_v by_v) (x) (ax_v bx_v)`` of separable factors (complex128), as one
    matrix product ``(Fh, V) @ (V, Fw2)`` instead of a sum over ``V`` 2-D functions."""
    ty, tx = factors_a
    if factors_b is not None:
        ty, tx = ty * factors_b[0], tx * factors_b[1]
    return (ty * weights.to(ty.dtype)[:, None]).T @ tx


@dataclass(frozen=True, eq=False)
class RelativeSlice:
    """One slice of the accurate eye in the frame of layer ``ref`` (module docstring): the outer
    filters ``outer`` ``(V + 1, Fh, Fw2)`` (weights folded in), the inner filters on the other
    layer ``inner`` ``(V + 1, Fh, Fw2)``, the residual ``resid`` ``E'`` on the other layer and the
    reference layer's disc ``disc_ref`` ``K_R``, all complex on the grid's half spectrum."""

    ref: int
    outer: torch.Tensor
    inner: torch.Tensor
    resid: torch.Tensor
    disc_ref: torch.Tensor
    #: the cells' separable factors ``(ty, tx)`` of the outer (weights folded into ``ty``) and the
    #: inner filters, in the filters' complex type, and the cells grouped by their factor along y
    #: (:func:`~gazelayer.layers.fourier.cell_rows`): :func:`image` takes the cells row by row
    outer_factors: tuple = ()
    inner_factors: tuple = ()
    rows: tuple[tuple[int, ...], ...] = ()

    @staticmethod
    def create(grid, cells: optics.PupilCells, cc, ref: int, dtype: torch.dtype, discs) -> RelativeSlice:
        """The filters of a slice with retinal circles of confusion ``cc`` on ``grid`` (an
        :class:`~gazelayer.layers.fourier.FourierGrid`) with the pupil ``cells``, in ``dtype``'s
        complex type; ``discs``: both layers' true discs on ``grid`` (float64, front and back,
        :func:`gazelayer.optics.disc_transfer_at`).

        The cells' filters are separable (a shift and a box per axis), so their weighted sums in
        the residuals are matrix products of the factors, and each 2-D filter is the outer product
        of its factors, taken in the slice's own complex type."""
        other = 1 - ref
        c_ref = cc[ref]
        d = (cc[other][0] - c_ref[0], cc[other][1] - c_ref[1])
        k_ref, k_other = discs[ref], discs[other]
        k_d = optics.disc_transfer_at(*grid.even, (abs(d[0]), abs(d[1])))
        area = cells.area.to(device=k_ref.device, dtype=torch.float64)
        f_ref, f_d = grid.cell_factors(cells, c_ref), grid.cell_factors(cells, d)  # complex128
        e_ref = k_ref - _weighted_sum(area, f_ref)
        resid = k_other - _weighted_sum(area, f_ref, f_d) - e_ref * k_d
        cdtype = torch.complex128 if dtype == torch.float64 else torch.complex64
        v, plane = len(area), k_ref.shape
        outer = torch.empty((v + 1, *plane), dtype=cdtype, device=k_ref.device)
        inner = torch.empty_like(outer)
        _separable(f_ref, area, outer[:v])
        outer[v] = e_ref
        _separable(f_d, None, inner[:v])
        inner[v] = k_d
        outer_factors = ((f_ref[0] * area[:, None]).to(cdtype), f_ref[1].to(cdtype))
        inner_factors = (f_d[0].to(cdtype), f_d[1].to(cdtype))
        return RelativeSlice(
            ref,
            outer,
            inner,
            resid.to(cdtype),
            k_ref.to(cdtype),
            outer_factors,
            inner_factors,
            cell_rows(cells),
        )

    @property
    def n_filters(self) -> int:
        """Outer/inner filter pairs: the cells and the reference residual, ``V + 1``."""
        return int(self.outer.shape[0])


def image(s: RelativeSlice, grid, x: tuple, spectra: tuple, step: int) -> torch.Tensor:
    """The slice's retinal image ``(C, H, W)`` from the layers on the retina ``x = (x_front,
    x_back)`` and their spectra on ``grid`` (:meth:`FourierGrid.spectrum`, computed once per call
    for every slice), ``step`` filter pairs per batched transform (module docstring)."""
    fft_hw = grid.fft_hw
    spec_o, spec_r = spectra[1 - s.ref], spectra[s.ref]
    pad_r = grid.padded(x[s.ref])
    acc = torch.zeros_like(spec_o)
    if s.rows:
        _cells_by_rows(s, fft_hw[1], spec_o, pad_r, acc)
        first = s.n_filters - 1  # the disc's pair is left
    else:
        first = 0
    for k0, k1 in pieces(s.n_filters - first, step):
        k0, k1 = k0 + first, k1 + first
        inner = torch.fft.irfft2(spec_o[None] * s.inner[k0:k1, None], s=fft_hw)
        inner *= pad_r[None]
        acc += (torch.fft.rfft2(inner) * s.outer[k0:k1, None]).sum(0)
    out = grid.crop(torch.fft.irfft2(acc, s=fft_hw))
    e_o = grid.crop(torch.fft.irfft2(spec_o * s.resid, s=fft_hw))
    k_r = grid.crop(torch.fft.irfft2(spec_r * s.disc_ref, s=fft_hw))
    return out.addcmul_(e_o, k_r)


def _cells_by_rows(s: RelativeSlice, fw: int, spec_o, pad_r, acc) -> None:
    """Add the cells' part of :func:`image`, ``sum_v O_v F[(P_v x_O) x_R]``, to ``acc`` with
    separable passes: per row of cells (shared ``ty``) one column pass of ``spec_o`` and one of
    the row's accumulated spectra, per cell one row pass each way. ``P_v = ty_v (x) tx_v`` and
    ``O_v = a_v ty'_v (x) tx'_v``, so ``sum_v O_v F z_v = sum_rows ty'_row F_y(sum_v tx'_v F_x z_v)``
    (``F_x`` the real row transform, ``F_y`` the column one); the same values as the 2-D filters
    to rounding."""
    (ty_o, tx_o), (ty_i, tx_i) = s.outer_factors, s.inner_factors
    column = torch.empty_like(spec_o)
    product = torch.empty_like(spec_o)
    row_sum = torch.empty_like(spec_o)
    view = torch.empty(pad_r.shape, dtype=pad_r.dtype, device=pad_r.device)
    for row in s.rows:
        torch.fft.ifft(spec_o * ty_i[row[0]][:, None], dim=-2, out=column)
        row_sum.zero_()
        for v in row:
            torch.mul(column, tx_i[v], out=product)
            torch.fft.irfft(product, n=fw, dim=-1, out=view)
            view *= pad_r
            torch.fft.rfft(view, dim=-1, out=product)
            row_sum.addcmul_(product, tx_o[v])
        torch.fft.fft(row_sum, dim=-2, out=column)
        acc.addcmul_(column, ty_o[row[0]][:, None])


def adjoint(
    s: RelativeSlice,
    grid,
    layer: int,
    fixed: torch.Tensor,
    fixed_spec: torch.Tensor,
    y: torch.Tensor,
    step: int,
):
    """The adjoint of the slice's image in layer ``layer``'s pattern on the retina (0 front, 1
    back) with the other layer ``fixed`` ``(C, H, W)`` on the retina (and its spectrum on
    ``grid``), applied to ``y`` ``(G, C, H, W)``: ``(G, C, H, W)`` on the retina (the caller folds
    ``U`` for the front)."""
    fft_hw = grid.fft_hw
    y_spec = torch.fft.rfft2(grid.embed(y))  # (G, C, Fh, Fw2)
    out = torch.zeros_like(y)
    if layer != s.ref:  # the other layer's adjoint, the reference fixed
        pad_r = grid.padded(fixed)
        k_r = grid.crop(torch.fft.irfft2(fixed_spec * s.disc_ref, s=fft_hw))
        acc = torch.fft.rfft2(grid.embed(y * k_r[None])) * s.resid.conj()
        for k0, k1 in pieces(s.n_filters, step):
            u = torch.fft.irfft2(y_spec[None] * s.outer[k0:k1, None, None].conj(), s=fft_hw)
            u *= pad_r[None, None]
            acc += (torch.fft.rfft2(u) * s.inner[k0:k1, None, None].conj()).sum(0)
        grid.fold_into(out, torch.fft.irfft2(acc, s=fft_hw))
        return out
    # the reference layer's adjoint, the other layer fixed
    e_o = grid.crop(torch.fft.irfft2(fixed_spec * s.resid, s=fft_hw))
    full = torch.fft.irfft2(torch.fft.rfft2(grid.embed(y * e_o[None])) * s.disc_ref.conj(), s=fft_hw)
    for k0, k1 in pieces(s.n_filters, step):
        views = torch.fft.irfft2(fixed_spec[None] * s.inner[k0:k1, None], s=fft_hw)  # (k, C, Fh, Fw)
        u = torch.fft.irfft2(y_spec[None] * s.outer[k0:k1, None, None].conj(), s=fft_hw)
        full += (u * views[:, None]).sum(0)
    grid.fold_into(out, full)
    return out
