"""Starting points of the NTF that need no iteration: the depth split of the RGB-D scene (issue 19,
beyond the paper), and the half-resolution grid of coarse-to-fine (:func:`downsample`,
:func:`upsample`)."""

from __future__ import annotations

import torch

from gazelayer.checks import image_tensor, real_number

__all__ = ["half_hw", "downsample", "upsample", "depth_split", "DEPTH_SPLIT_CG_STEPS"]

#: Conjugate-gradient steps of :func:`depth_split`'s front fit (chosen by measurement: README,
#: Performance).
DEPTH_SPLIT_CG_STEPS = 10


def half_hw(hw: tuple[int, int]) -> tuple[int, int]:
    """The grid of :func:`downsample`: ``(ceil(h / 2), ceil(w / 2))`` pixels."""
    return tuple(-(-int(v) // 2) for v in hw)


def downsample(x: torch.Tensor) -> torch.Tensor:
    """``x`` (``(..., H, W)``, a pattern ``(C, H, W)`` or a stack ``(N, C, H, W)``) at half the
    resolution: the area means of 2x2 pixels, ``(..., ceil(H / 2), ceil(W / 2))`` (an odd side's
    last pixel: torch's adaptive average pooling, overlapping windows). The focal stack of a
    display at half the resolution over the same field (exactly, for even sides: the mean of the
    four pixels of a coarse one is the light it receives)."""
    hw = half_hw(x.shape[-2:])
    flat = x.reshape(-1, 1, *x.shape[-2:])
    return torch.nn.functional.adaptive_avg_pool2d(flat, hw).reshape(*x.shape[:-2], *hw)


def upsample(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """A coarse pattern ``(C, h, w)`` on a grid of ``hw = (H, W)`` pixels over the same field:
    bilinear interpolation between the pixel centres (``align_corners=False``, the edges held),
    clamped to [0, 1]."""
    up = torch.nn.functional.interpolate(x[None], size=tuple(hw), mode="bilinear", align_corners=False)
    return up[0].clamp(0.0, 1.0)


def depth_split(
    color: torch.Tensor,
    depth_dpt: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    front_hw: tuple[int, int],
    *,
    floor: float,
    cg_steps: int = DEPTH_SPLIT_CG_STEPS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A start for the layered NTF taken from the RGB-D scene itself, no focal stack needed
    (issue 19; beyond the paper): the depth-weighted blending of multifocal displays (Akeley et
    al. 2004) done multiplicatively, i.e. in the log domain of the attenuations.

    A scene point of colour ``c`` at depth ``D`` puts the fraction
    ``w = clamp((D - D2) / (D1 - D2), 0, 1)`` of its attenuation on the front layer (at ``D1``)
    and the rest on the back (``D2``): the front should transmit ``t = c^w`` on the retina's
    grid. The front pattern is the least-squares fit of ``t`` through the forward model's front
    resampling ``U`` (:mod:`gazelayer.layers`: bilinear, ``align_corners=False``, edges held),
    ``min_f ||U f - t||^2``, by ``cg_steps`` conjugate-gradient steps on ``U^T U f = U^T t`` from
    ``t``'s area means (``U`` the identity when the grids are equal); the back is
    ``c / (U f)``; both are clamped to ``[floor, 1]`` (a multiplicative update cannot lift an
    exact zero). For the central view this is exact when every surface lies on a layer and the
    front's share is representable at the front's resolution; the pupil's parallax at occluding
    edges, and points outside the volume (put on the nearer layer, sharp, where the stack blurs
    them), are left to the NTF.

    Args:
        color: ``(C, H, W)`` scene colour in [0, 1] on the back layer's grid.
        depth_dpt: ``(H, W)`` scene depth in dpt (finite, >= 0).
        front_dpt: the front layer's distance ``D1`` in dpt.
        back_dpt: the back layer's distance ``D2`` in dpt (``!= front_dpt``).
        front_hw: the front grid ``(h, w)`` in pixels.
        floor: the patterns' lower bound, in (0, 1).
        cg_steps: conjugate-gradient steps of the front fit (>= 0).

    Returns:
        ``(front (C, h, w), back (C, H, W))`` in ``[floor, 1]``, ``color``'s dtype and device.
    """
    image_tensor("color", color, ndim=3, unit_range=True)
    c, hw = color.shape[0], tuple(color.shape[-2:])
    if not isinstance(depth_dpt, torch.Tensor) or tuple(depth_dpt.shape) != hw:
        raise ValueError(f"depth_dpt must be a tensor of shape {hw} (the colour's H, W)")
    if not torch.isfinite(depth_dpt).all() or (depth_dpt < 0).any():
        raise ValueError("depth_dpt must be finite and >= 0 (dpt)")
    d1 = real_number("front_dpt", front_dpt, nonnegative=True)
    d2 = real_number("back_dpt", back_dpt, nonnegative=True)
    if d1 == d2:
        raise ValueError(f"front_dpt and back_dpt must differ, both are {d1} dpt")
    if not 0 < real_number("floor", floor) < 1:
        raise ValueError(f"floor must lie in (0, 1), got {floor!r}")
    if isinstance(cg_steps, bool) or not isinstance(cg_steps, int) or cg_steps < 0:
        raise ValueError(f"cg_steps must be an int >= 0, got {cg_steps!r}")
    lo = tuple(int(v) for v in front_hw)
    col = color.clamp(floor, 1.0)
    share = ((depth_dpt.to(col) - d2) / (d1 - d2)).clamp(0.0, 1.0)
    t = col.pow(share)
    if lo == hw:
        front = t.clamp(floor, 1.0)
        return front, (col / front).clamp(floor, 1.0)

    def up(x):
        return torch.nn.functional.interpolate(x[None], size=hw, mode="bilinear", align_corners=False)[0]

    def up_adjoint(y):
        return torch.ops.aten.upsample_bilinear2d_backward(y[None], list(hw), [1, c, *lo], False)[0]

    front = torch.nn.functional.adaptive_avg_pool2d(t[None], lo)[0]
    res = up_adjoint(t - up(front))
    direction, rr = res.clone(), float((res * res).sum())
    for _ in range(cg_steps):
        if rr == 0.0:
            break
        normal = up_adjoint(up(direction))
        alpha = rr / float((direction * normal).sum())
        front = front + alpha * direction
        res = res - alpha * normal
        rr, previous = float((res * res).sum()), rr
        direction = res + (rr / previous) * direction
    front = front.clamp(floor, 1.0)
    return front, (col / up(front)).clamp(floor, 1.0)
