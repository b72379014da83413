"""Gratings and their contrast, for the tests of the eye's blur against the disc's MTF (issue 13)."""

from __future__ import annotations

import math

import torch

#: The issue's circles of confusion (px) and frequencies (cycles per px) for the MTF must-hold.
MTF_COC_PX = (0.0, 0.1, 0.25, 0.4, 0.5, 0.55, 0.9, 1.2, 1.6, 2.0, 2.5, 3.0)
MTF_RHO_CPP = (0.05, 0.12, 0.19, 0.25, 0.3)


def fundamental(rows: torch.Tensor, rho: float, margin: int = 16) -> float:
    """Amplitude of the cosine of ``rho`` cycles per pixel along the last axis of ``rows``
    ``(..., H, W)`` (least squares on the mean row, ``margin`` pixels from every edge left out)."""
    row = rows.double().reshape(-1, *rows.shape[-2:])[:, margin:-margin, margin:-margin].mean((0, 1))
    x = torch.arange(margin, rows.shape[-1] - margin, dtype=torch.float64)
    basis = torch.stack(
        [torch.ones_like(x), torch.cos(2 * math.pi * rho * x), torch.sin(2 * math.pi * rho * x)], 1
    )
    c = torch.linalg.lstsq(basis, row[:, None]).solution[:, 0]
    return float(torch.hypot(c[1], c[2]))


def grating(h: int, w: int, rho: float, channels: int = 1) -> torch.Tensor:
    """A vertical cosine grating ``0.5 + 0.4 cos(2 pi rho x)`` (``rho`` in cycles per pixel)."""
    x = torch.arange(w, dtype=torch.float64)
    return (0.5 + 0.4 * torch.cos(2 * math.pi * rho * x)).float().expand(channels, h, w).contiguous()
