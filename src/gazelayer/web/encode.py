"""Images for the browser: linear-intensity tensors to sRGB PNGs, maps through colour maps.

Images in the project are linear intensities (docs/design.md); a browser shows sRGB, so the PNGs are
encoded with the sRGB transfer function (IEC 61966-2-1).
"""

from __future__ import annotations

import base64
import io

import numpy as np
import torch
from PIL import Image

__all__ = [
    "to_srgb8",
    "png_bytes",
    "png_data_url",
    "colormap_png",
    "colormap_stops",
    "ssim_map_png_data_url",
    "DEPTH_COLORMAP",
    "SSIM_COLORMAP",
]

DEPTH_COLORMAP = "viridis"
"""Matplotlib colour map of the depth-map view (far dark, near bright)."""

SSIM_COLORMAP = "magma"
"""Matplotlib colour map of the SSIM maps (dark: low similarity, bright: 1)."""

_PNG_LEVEL = 1
"""zlib level of the PNGs: the viewer's images are small and change every step; level 1 encodes
a 256-px image several times faster than the default 6 for a few percent more bytes."""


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
    Image.fromarray(to_srgb8(image), mode="RGB").save(buf, format="PNG", compress_level=_PNG_LEVEL)
    return buf.getvalue()


def png_data_url(image: torch.Tensor) -> str:
    """``data:image/png;base64,...`` URL of a linear-intensity ``(C, H, W)`` image."""
    return "data:image/png;base64," + base64.b64encode(png_bytes(image)).decode("ascii")


def _cmap(name: str):
    from matplotlib import colormaps

    return colormaps[name]


def colormap_png(values: torch.Tensor, lo: float, hi: float, cmap: str) -> bytes:
    """PNG of a ``(H, W)`` map of ``values`` through the matplotlib colour map ``cmap``, ``lo``
    mapped to its first colour and ``hi`` to its last (a constant map to the middle)."""
    v = torch.as_tensor(values).detach().to(torch.float64).cpu().numpy()
    if v.ndim != 2:
        raise ValueError(f"values must be a (H, W) map, got shape {v.shape}")
    span = hi - lo
    t = np.full(v.shape, 0.5) if not span > 0 else np.clip((v - lo) / span, 0.0, 1.0)
    rgb = (_cmap(cmap)(np.nan_to_num(t, nan=0.0))[..., :3] * 255 + 0.5).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgb, mode="RGB").save(buf, format="PNG", compress_level=_PNG_LEVEL)
    return buf.getvalue()


def colormap_stops(cmap: str, n: int = 9) -> list[str]:
    """``n`` evenly spaced colours of ``cmap`` as ``#rrggbb`` (for the page's colour bars)."""
    colors = _cmap(cmap)(np.linspace(0.0, 1.0, n))[:, :3]
    return ["#" + "".join(f"{round(c * 255):02x}" for c in rgb) for rgb in colors]


def ssim_map_png_data_url(ssim: torch.Tensor, lo: float = 0.0) -> str:
    """Data URL of a per-pixel SSIM map ``(H, W)`` through :data:`SSIM_COLORMAP`, ``lo`` (and
    below) to the first colour, 1 to the last."""
    png = colormap_png(ssim, lo, 1.0, SSIM_COLORMAP)
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
