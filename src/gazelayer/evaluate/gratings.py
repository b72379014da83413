"""The contrast study's stimulus and measure (paper Sec. 5.2): a sine grating on a plane at the
true focus, and its Michelson contrast."""

from __future__ import annotations

import math

import torch

from gazelayer.scene import Scene

__all__ = ["grating_scene", "michelson"]


def grating_scene(
    cpd: float,
    depth_dpt: float,
    width_px: int,
    pitch_rad: float,
    rows: int = 8,
    mean: float = 0.5,
    amplitude: float = 0.4,
) -> Scene:
    """A grey vertical sine grating ``mean + amplitude sin(2 pi cpd x_deg)`` on a plane at
    ``depth_dpt``, ``rows x width_px`` pixels of ``pitch_rad`` rad.

    Args:
        cpd: spatial frequency in cycles per degree (> 0, below the Nyquist limit
            ``1 / (2 pitch_deg)``).
        depth_dpt: the plane's depth in dpt (>= 0).
        width_px, rows: the image's size in pixels.
        pitch_rad: angular pixel pitch in rad.
        mean, amplitude: the grating's mean and amplitude (``0 <= mean - amplitude``,
            ``mean + amplitude <= 1``).
    """
    pitch_deg = math.degrees(pitch_rad)
    nyquist = 0.5 / pitch_deg
    if not (math.isfinite(cpd) and 0 < cpd < nyquist):
        raise ValueError(
            f"cpd must lie in (0, {nyquist:.3g}) (the Nyquist limit of {pitch_deg:.4g} deg pixels), got {cpd!r}"
        )
    if not (0 <= mean - amplitude and mean + amplitude <= 1 and amplitude > 0):
        raise ValueError(
            f"need 0 <= mean - amplitude < mean + amplitude <= 1, got mean={mean}, amplitude={amplitude}"
        )
    x_deg = ((torch.arange(width_px, dtype=torch.float64) + 0.5) - width_px / 2) * pitch_deg
    profile = (mean + amplitude * torch.sin(2 * math.pi * cpd * x_deg)).to(torch.float32)
    color = profile.expand(3, rows, width_px).contiguous()
    depth = torch.full((rows, width_px), float(depth_dpt), dtype=torch.float32)
    return Scene(color, depth, width_px * pitch_rad, f"grating-{cpd:g}cpd")


def michelson(image: torch.Tensor) -> float:
    """Michelson contrast ``(max - min) / (max + min)`` of the channel- and row-averaged profile of
    ``image`` ``(C, H, W)`` over its central half ``[W/4, 3W/4)``."""
    if not (isinstance(image, torch.Tensor) and image.ndim == 3 and image.shape[-1] >= 4):
        raise ValueError(
            f"image must be a (C, H, W) tensor with W >= 4, got {getattr(image, 'shape', image)}"
        )
    profile = image.double().mean(dim=(0, 1))
    w = profile.numel()
    centre = profile[w // 4 : w - w // 4]
    hi, lo = float(centre.max()), float(centre.min())
    return (hi - lo) / (hi + lo) if hi + lo > 0 else 0.0
