"""Translations of a layer by integer-plus-fractional pixel shifts, and their adjoints: the
``lerp`` of two slices of the layer padded by replication (bilinear sampling with clamped edges,
``align_corners=False``), one phase per output sample of an integer resolution ratio.

Shared by Eq. 1's eye (:mod:`gazelayer.layers.eq1`, every view a translation) and the accurate
eye's resampling of the front onto the retina (:mod:`gazelayer.layers.accurate`).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

__all__: list[str] = []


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
