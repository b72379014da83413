"""The accurate eye's Fourier domain (:mod:`.accurate`, :mod:`.relative`): one layer's replicate-padded
grid, its spectra, the crop and the folded padding (the crop's and the padding's adjoints), and the
separable transfer functions of the pupil cells."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from gazelayer import optics
from gazelayer.cost import fourier_grid
from gazelayer.layers.workspace import Workspace

__all__ = ["FourierGrid", "complex_dtype", "pieces", "cell_rows"]

#: Cells whose y-centroid and y-width agree to this (units of the pupil diameter) share one column
#: pass (:func:`cell_rows`): mirror images of each other, equal but for the quadrature's rounding
#: (a few 1e-16).
ROW_TOLERANCE = 1e-12


def complex_dtype(dtype: torch.dtype) -> torch.dtype:
    """The complex dtype of a real one (complex64 for float32)."""
    return torch.complex128 if dtype == torch.float64 else torch.complex64


@dataclass(frozen=True, eq=False)
class FourierGrid:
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
    def create(hw, max_coc_px: float, device) -> FourierGrid:
        pad, (fh, fw) = fourier_grid(hw, max_coc_px)  # as the cost model sizes it
        ey, oy = optics.transfer_frequencies(fh, device=device)
        ex, ox = optics.transfer_frequencies(fw, half=True, device=device)
        freq = (
            torch.fft.fftfreq(fh, dtype=torch.float64, device=device),
            torch.fft.rfftfreq(fw, dtype=torch.float64, device=device),
        )
        return FourierGrid(tuple(hw), pad, (fh, fw), freq, (ey, ex), (oy, ox))

    @property
    def plane(self) -> int:
        """Complex values of one half spectrum."""
        return self.fft_hw[0] * (self.fft_hw[1] // 2 + 1)

    def padded(self, x: torch.Tensor) -> torch.Tensor:
        """``x`` ``(..., h, w)`` replicate-padded to the FFT size ``(..., Fh, Fw)``."""
        (h, w), p, (fh, fw) = self.hw, self.pad, self.fft_hw
        flat = F.pad(x.reshape(-1, h, w)[None], (p, fw - w - p, p, fh - h - p), mode="replicate")[0]
        return flat.reshape(*x.shape[:-2], fh, fw)

    def embed(self, y: torch.Tensor) -> torch.Tensor:
        """:meth:`crop`'s adjoint: ``y`` ``(..., h, w)`` in the interior of zeros ``(..., Fh, Fw)``."""
        (h, w), p, (fh, fw) = self.hw, self.pad, self.fft_hw
        return F.pad(y, (p, fw - w - p, p, fh - h - p))

    def spectrum(self, x: torch.Tensor) -> torch.Tensor:
        """``rfft2`` of ``x`` ``(..., h, w)`` replicate-padded to the FFT size."""
        return torch.fft.rfft2(self.padded(x))

    def spectrum_into(self, x: torch.Tensor, ws: Workspace, name: tuple) -> torch.Tensor:
        """:meth:`spectrum` of ``x`` ``(C, h, w)`` computed in ``ws``'s buffers ``name`` (the same
        values: the replicate padding written by copies, the transform with ``out=``); the result
        is a workspace buffer, valid until the next call with ``name``."""
        (h, w), p, (fh, fw) = self.hw, self.pad, self.fft_hw
        buf, _ = ws.get((*name, "padded"), (*x.shape[:-2], fh, fw), x)
        buf[..., p : p + h, p : p + w] = x
        buf[..., :p, p : p + w] = x[..., :1, :]
        buf[..., p + h :, p : p + w] = x[..., -1:, :]
        buf[..., :, :p] = buf[..., :, p : p + 1]
        buf[..., :, p + w :] = buf[..., :, p + w - 1 : p + w]
        out, _ = ws.get((*name, "spectrum"), (*x.shape[:-2], fh, fw // 2 + 1), x, complex_dtype(x.dtype))
        return torch.fft.rfft2(buf, out=out)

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


def cell_rows(cells: optics.PupilCells) -> tuple[tuple[int, ...], ...]:
    """The cells grouped by their extent along y (centroid and width equal to
    :data:`ROW_TOLERANCE`), so that through any circle of confusion they share the factor ``ty``
    of :meth:`FourierGrid.cell_factors` (to rounding; the group's first cell's is used); in order
    of their first cell. A separable filter ``ty (x) tx`` is a column pass and a row pass, so the
    cells of one group share their column pass."""
    keys = list(zip(cells.centre_y.tolist(), cells.width_y.tolist()))
    groups: list[list[int]] = []
    for v, (cy, wy) in enumerate(keys):
        for g in groups:
            gy, gw = keys[g[0]]
            if abs(cy - gy) <= ROW_TOLERANCE and abs(wy - gw) <= ROW_TOLERANCE:
                g.append(v)
                break
        else:
            groups.append([v])
    return tuple(tuple(g) for g in groups)


def pieces(k: int, step: int) -> list[tuple[int, int]]:
    """``(k0, k1)`` of ``k`` filters in pieces of at most ``step``."""
    return [(a, min(a + step, k)) for a in range(0, k, step)]
