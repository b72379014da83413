"""Images and plots for the browser: linear-intensity tensors to sRGB PNGs, depth histograms.

Images in the project are linear intensities (DESIGN.md); a browser shows sRGB, so the PNGs are
encoded with the sRGB transfer function (IEC 61966-2-1).
"""

from __future__ import annotations

import base64
import io

import numpy as np
import torch
from PIL import Image

__all__ = ["to_srgb8", "png_bytes", "png_data_url", "weight_histogram"]


def to_srgb8(image: torch.Tensor) -> np.ndarray:
    """``(C, H, W)`` (C = 1 or 3) linear intensities in [0, 1] -> ``(H, W, 3)`` uint8 sRGB."""
    if not isinstance(image, torch.Tensor) or image.ndim != 3 or image.shape[0] not in (1, 3):
        shape = tuple(image.shape) if isinstance(image, torch.Tensor) else type(image).__name__
        raise ValueError(f"image must be a (1 or 3, H, W) tensor, got {shape}")
    x = image.detach().to(torch.float32).nan_to_num(0.0).clamp(0.0, 1.0)
    if x.shape[0] == 1:
        x = x.expand(3, -1, -1)
    srgb = torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.clamp_min(0.0031308) ** (1 / 2.4) - 0.055)
    return (srgb * 255.0 + 0.5).clamp(0, 255).to(torch.uint8).permute(1, 2, 0).cpu().numpy()


def png_bytes(image: torch.Tensor) -> bytes:
    """PNG file contents of a linear-intensity ``(C, H, W)`` image (see :func:`to_srgb8`)."""
    buf = io.BytesIO()
    Image.fromarray(to_srgb8(image), mode="RGB").save(buf, format="PNG")
    return buf.getvalue()


def png_data_url(image: torch.Tensor) -> str:
    """``data:image/png;base64,...`` URL of a linear-intensity ``(C, H, W)`` image."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(image)).decode("ascii")


def weight_histogram(
    depths_dpt: torch.Tensor, weights: torch.Tensor | None, edges_dpt: torch.Tensor
) -> list[float]:
    """Sum of ``weights`` (all ones when ``None``) of the depths (dpt) falling in each bin of
    ``edges_dpt`` (``B + 1`` increasing edges; the last bin is closed); depths outside are
    dropped. Returns ``B`` floats: the histogram the depth strip draws."""
    d = torch.as_tensor(depths_dpt).detach().reshape(-1).to(torch.float64).cpu()
    w = (
        torch.ones_like(d)
        if weights is None
        else torch.as_tensor(weights).detach().reshape(-1).to(torch.float64).cpu()
    )
    if w.shape != d.shape:
        raise ValueError(f"weights must match depths_dpt, got {tuple(w.shape)} and {tuple(d.shape)}")
    e = torch.as_tensor(edges_dpt).detach().to(torch.float64).cpu()
    if e.ndim != 1 or e.numel() < 2 or not bool((e[1:] > e[:-1]).all()):
        raise ValueError("edges_dpt must be a 1-D increasing tensor of at least 2 edges")
    keep = (d >= e[0]) & (d <= e[-1]) & torch.isfinite(d) & torch.isfinite(w)
    d, w = d[keep], w[keep]
    idx = (torch.bucketize(d, e, right=True) - 1).clamp(0, e.numel() - 2)
    out = torch.zeros(e.numel() - 1, dtype=torch.float64).index_add_(0, idx, w)
    return [float(v) for v in out]
