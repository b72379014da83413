"""Depth-of-field images and dense focal stacks: the ground truth (paper Sec. 3.3).

The eye is the thin lens of :class:`gazelayer.optics.EyeModel` (docs/design.md "The optics"): a point
at depth ``D`` seen by an eye focused at ``D_f`` blurs into a uniform disc of angular diameter
``pupil_m * |D - D_f|``, i.e. ``pupil_m * |D - D_f| / pitch_rad`` pixels. The disc is the true
one (issue 13): its transfer function ``2 J1(x) / x`` (:func:`gazelayer.optics.disc_transfer`)
applied in the Fourier domain of the replicate-padded image, exact for frequencies up to
:data:`gazelayer.optics.EXACT_BAND_CPP` cycles per pixel along each axis and every diameter down to
zero (see :mod:`gazelayer.optics` for why this and not pixel-area coverage). The accurate forward
model of :mod:`gazelayer.layers` applies the same transfer function, so a display showing the right
image reproduces this ground truth.

Occlusion (:func:`focal_stack`): the depth map is cut into thin layers (bins of ``layer_px`` pixels
of circle of confusion); each layer's premultiplied colour and its coverage are blurred with the
disc of the layer's mean depth and composited front to back (nearest first, "over"), and the
result is divided by the accumulated coverage (normalised layered blur, as in Ebner et al.'s
renderer the paper uses). The true disc's spectrum ends at the Nyquist limit, so its kernel rings
a little at sharp edges (down to -0.7 % of the peak for a 1.5 px disc): a layer's coverage is
clamped to [0, 1] with its colour scaled alike (a uniform colour stays uniform over any depth
map), colour is otherwise kept signed, and only the result is clamped to [0, 1] (a bright point on
black loses its negative ring there, about 2 % more energy for a 10 px disc). A fronto-parallel
plane is one layer, so it renders as ``disc_blur`` of its texture; in focus, as the texture itself. Edges are clamped (the image is
extended by replicating its border pixels, :func:`gazelayer.optics.blur_margin_px` of them per
side). Each layer's blurs are computed on its bounding window: one real FFT of the window and one
inverse per focus distance.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from gazelayer import cost, time_cost
from gazelayer.checks import image_tensor, real_number
from gazelayer.cost import FFT_BUDGET, depth_bin_dpt
from gazelayer.optics import (
    IN_FOCUS_PX,
    EyeModel,
    blur_margin_px,
    disc_transfer_at,
    fft_length,
    transfer_frequencies,
)
from gazelayer.scene import Scene

__all__ = ["disc_blur", "dof_image", "focal_stack", "stack_depths"]  # and disc_blur_adjoint (its backward)


def _blur_valid(
    x: torch.Tensor, diameters_px: Sequence[float], r: int, frequencies: dict | None = None
) -> torch.Tensor:
    """Each channel of ``x`` ``(C, h + 2r, w + 2r)`` (the window replicate-padded by ``r`` per
    side, ``r >= blur_margin_px`` of every diameter) blurred by the true disc of each of
    ``diameters_px``, keeping the window: ``(N, C, h, w)``. Diameters below
    :data:`gazelayer.optics.IN_FOCUS_PX` give an exact copy. ``frequencies``: a dict the caller
    keeps for one call of its own (e.g. a focal stack), holding the warped frequencies per FFT
    length so that windows of the same size share them."""
    c, hp, wp = x.shape
    h, w = hp - 2 * r, wp - 2 * r
    n = len(diameters_px)
    out = torch.empty(n, c, h, w, dtype=x.dtype, device=x.device)
    moving = [j for j, d in enumerate(diameters_px) if d >= IN_FOCUS_PX]
    for j in set(range(n)) - set(moving):  # in focus: the window itself, without FFT rounding
        out[j] = x[:, r : r + h, r : r + w]
    if not moving:
        return out
    fh, fw = fft_length(hp), fft_length(wp)
    padded = F.pad(x[None], (0, fw - wp, 0, fh - hp), mode="replicate")[0] if (fh, fw) != (hp, wp) else x
    spec = torch.fft.rfft2(padded)
    step = max(1, FFT_BUDGET // (c * fh * (fw // 2 + 1)))
    for a in range(0, len(moving), step):
        idx = moving[a : a + step]
        tf = disc_transfer_at(
            _even(frequencies, fh, False, x.device),
            _even(frequencies, fw, True, x.device),
            torch.tensor([diameters_px[j] for j in idx]),
        ).to(x.dtype)
        full = torch.fft.irfft2(spec[None] * tf[:, None], s=(fh, fw))
        out[idx] = full[..., r : r + h, r : r + w]
    return out


def _even(cache: dict | None, n: int, half: bool, device) -> torch.Tensor:
    """The even warped frequencies of an ``n``-point axis (:func:`gazelayer.optics.transfer_frequencies`),
    from ``cache`` where present."""
    if cache is None:
        return transfer_frequencies(n, half=half, device=device)[0]
    key = (n, half)
    if key not in cache:
        cache[key] = transfer_frequencies(n, half=half, device=device)[0]
    return cache[key]


def disc_blur(image: torch.Tensor, diameter_px: float, *, max_bytes: int | None = None) -> torch.Tensor:
    """Blur ``image`` by the true uniform disc of ``diameter_px`` pixels (Sec. 3.3; docs/design.md
    "The optics" 1): its transfer function :func:`gazelayer.optics.disc_transfer` applied in the
    Fourier domain, edges clamped (replicate padding of :func:`gazelayer.optics.blur_margin_px`
    pixels per side).

    Args:
        image: ``(C, H, W)`` or ``(N, C, H, W)`` floating-point tensor (any values, finite).
            Differentiable: where it requires grad, the backward pass is the exact adjoint
            :func:`disc_blur_adjoint`.
        diameter_px: the disc's diameter in pixels (>= 0; below
            :data:`gazelayer.optics.IN_FOCUS_PX` the identity, any larger value blurs).
        max_bytes: the memory limit, checked before anything is allocated
            (:func:`gazelayer.cost.disc_blur_cost`; default :func:`gazelayer.cost.default_max_bytes`).

    Returns:
        The blurred image, same shape, dtype and device. A grating's contrast falls by exactly
        ``2 J1(x) / x`` (:func:`gazelayer.optics.disc_mtf`) up to 0.3 cycles per pixel; a point's
        energy stays 1 and its second moment is the disc's.
    """
    image_tensor("image", image, ndim=(3, 4))
    d = real_number("diameter_px", diameter_px, nonnegative=True)
    if d < IN_FOCUS_PX:
        return image.clone()
    cost.check(cost.disc_blur_cost(image.shape, d), max_bytes)
    if torch.is_grad_enabled() and image.requires_grad:
        return _DiscBlur.apply(image, d)
    return _disc_blur(image, d)


def _disc_blur(image: torch.Tensor, d: float) -> torch.Tensor:
    r = blur_margin_px(d)
    shape = image.shape
    flat = image.reshape(-1, *shape[-2:])
    padded = F.pad(flat[None], (r, r, r, r), mode="replicate")[0]
    return _blur_valid(padded, [d], r)[0].reshape(shape)


def _replicate_fold(z: torch.Tensor, top: int, bottom: int, left: int, right: int) -> torch.Tensor:
    """Adjoint of replicate padding by ``(left, right, top, bottom)``: every padded row and column
    of ``z`` ``(..., h + top + bottom, w + left + right)`` added onto its edge pixel."""
    hp, wp = z.shape[-2:]
    rows = z[..., top : hp - bottom, :].clone()
    rows[..., 0, :] += z[..., :top, :].sum(-2)
    rows[..., -1, :] += z[..., hp - bottom :, :].sum(-2)
    out = rows[..., left : wp - right].clone()
    out[..., 0] += rows[..., :left].sum(-1)
    out[..., -1] += rows[..., wp - right :].sum(-1)
    return out


def disc_blur_adjoint(y: torch.Tensor, diameter_px: float) -> torch.Tensor:
    """The exact adjoint of :func:`disc_blur` (``<disc_blur(x), y> = <x, disc_blur_adjoint(y)>``):
    ``y`` ``(C, H, W)`` or ``(N, C, H, W)`` zero-embedded in the FFT grid, filtered by the same
    (real, even) transfer function, and the replicate padding folded back onto the edge pixels.

    Args:
        y: floating-point tensor of :func:`disc_blur`'s output shape.
        diameter_px: the disc's diameter in pixels (>= 0).
    """
    image_tensor("y", y, ndim=(3, 4))
    d = real_number("diameter_px", diameter_px, nonnegative=True)
    if d < IN_FOCUS_PX:
        return y.clone()
    r = blur_margin_px(d)
    shape = y.shape
    h, w = shape[-2:]
    fh, fw = fft_length(h + 2 * r), fft_length(w + 2 * r)
    flat = y.reshape(-1, h, w)
    embedded = F.pad(flat, (r, fw - w - r, r, fh - h - r))
    tf = disc_transfer_at(
        transfer_frequencies(fh, device=y.device)[0],
        transfer_frequencies(fw, half=True, device=y.device)[0],
        torch.tensor([d]),
    ).to(y.dtype)[0]
    full = torch.fft.irfft2(torch.fft.rfft2(embedded) * tf, s=(fh, fw))
    return _replicate_fold(full, r, fh - h - r, r, fw - w - r).reshape(shape)


class _DiscBlur(torch.autograd.Function):
    """:func:`disc_blur` whose backward pass is :func:`disc_blur_adjoint`."""

    @staticmethod
    def forward(ctx, image: torch.Tensor, d: float) -> torch.Tensor:
        ctx.d = d
        return _disc_blur(image.detach(), d)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        return disc_blur_adjoint(grad.contiguous(), ctx.d), None


def _focus_list(focus_dpt) -> list[float]:
    if isinstance(focus_dpt, torch.Tensor):
        if focus_dpt.ndim > 1:
            raise ValueError(f"focus_dpt must be a 1-D list of diopters, got shape {tuple(focus_dpt.shape)}")
        values = [float(v) for v in focus_dpt.reshape(-1).tolist()]
    elif isinstance(focus_dpt, numbers.Real) and not isinstance(focus_dpt, bool):
        values = [float(focus_dpt)]
    elif isinstance(focus_dpt, (str, bytes)):  # a string is iterable: "12" would be 1 and 2 dpt
        raise ValueError(f"focus_dpt must be diopters (numbers), got the string {focus_dpt!r}")
    else:
        try:
            values = [float(v) for v in focus_dpt]
        except (TypeError, ValueError):
            raise ValueError(f"focus_dpt must be a sequence of diopters, got {focus_dpt!r}") from None
    if not values:
        raise ValueError("focus_dpt must hold at least one focus distance")
    if any(not math.isfinite(v) or v < 0 for v in values):
        raise ValueError(f"focus_dpt must be finite and >= 0 dpt, got {values}")
    return values


def _layers(depth_dpt: torch.Tensor, bin_dpt: float):
    """Cut ``depth_dpt`` ``(H, W)`` into bins of ``bin_dpt`` diopters; nearest first.

    Returns ``(bins (H, W) long, layers)`` with ``layers`` a list of ``(mean_depth_dpt, bin,
    (y0, y1, x0, x1) bounding box)``: the layer is where ``bins == bin``. Counts, sums and boxes
    of all bins come from a few passes over the map (``bincount``, ``index_add_`` and one
    occupancy scatter per axis), never one pass per layer."""
    h, w = depth_dpt.shape
    dev = depth_dpt.device
    idx = torch.floor(depth_dpt.double() / bin_dpt).long()
    lo, hi = (int(v) for v in torch.aminmax(idx))
    nb = hi - lo + 1
    if nb > max(1 << 16, idx.numel()):  # absurdly spread depths: compact the bin ids first
        _, idx = torch.unique(idx, return_inverse=True)
        lo, nb = 0, int(idx.max()) + 1
    bins = idx - lo
    flat = bins.reshape(-1)
    counts = torch.bincount(flat, minlength=nb)
    sums = torch.zeros(nb, dtype=torch.float64, device=dev).index_add_(
        0, flat, depth_dpt.reshape(-1).double()
    )
    one = torch.ones((), dtype=torch.uint8, device=dev)
    rows = torch.zeros((h, nb), dtype=torch.uint8, device=dev).scatter_(1, bins, one.expand(h, w))
    cols = torch.zeros((w, nb), dtype=torch.uint8, device=dev).scatter_(1, bins.t(), one.expand(w, h))
    y0, x0 = rows.argmax(0), cols.argmax(0)  # first occupied row / column of each bin
    y1, x1 = h - rows.flip(0).argmax(0), w - cols.flip(0).argmax(0)
    present = (counts > 0).nonzero().reshape(-1)
    stats = torch.stack([present, y0[present], y1[present], x0[present], x1[present]]).tolist()
    means = (sums[present] / counts[present]).tolist()
    out = [(means[i], b, (a, bb, c, d)) for i, (b, a, bb, c, d) in enumerate(zip(*stats))]
    return bins, out[::-1]  # largest dpt (nearest) first


def _layer_window(
    color: torch.Tensor, bins: torch.Tensor, b: int, y0: int, y1: int, x0: int, x1: int, r: int
) -> torch.Tensor:
    """The premultiplied colour and coverage of layer ``b`` (``(4, ...)``) on rows ``y0 - r .. y1 + r``
    and columns ``x0 - r .. x1 + r``, indices clamped to the image (replicate padding), computed
    on the in-image part of that window only."""
    h, w = bins.shape
    ya, yb, xa, xb = max(0, y0 - r), min(h, y1 + r), max(0, x0 - r), min(w, x1 + r)
    mask = (bins[ya:yb, xa:xb] == b).to(color.dtype)
    src = torch.cat([color[:, ya:yb, xa:xb] * mask, mask[None]])
    pad = (xa - (x0 - r), (x1 + r) - xb, ya - (y0 - r), (y1 + r) - yb)
    if any(pad):
        src = F.pad(src[None], pad, mode="replicate")[0]
    return src


def focal_stack(
    scene: Scene,
    focus_dpt,
    eye: EyeModel = EyeModel(),
    progress: bool = False,
    *,
    layer_px: float = 0.5,
    max_bytes: int | None = None,
) -> torch.Tensor:
    """The dense focal stack of ``scene``: its depth-of-field image for each focus distance
    (Sec. 3.3), occlusion-aware (see the module docstring).

    Args:
        scene: the RGB-D scene; pixel pitch ``scene.fov_rad / W``.
        focus_dpt: focus distances in dpt (>= 0), a sequence or 1-D tensor of ``N`` values.
        eye: the thin-lens eye; its ``pupil_m`` (m) sets the circle of confusion.
        progress: show a tqdm progress bar (stderr) over the depth layers.
        layer_px: thickness of a depth layer in pixels of circle of confusion
            (``layer_px * pitch / pupil_m`` dpt); smaller is more accurate and slower.
        max_bytes: the memory limit, checked before anything is allocated
            (:func:`gazelayer.cost.focal_stack_cost`; default
            :func:`gazelayer.cost.default_max_bytes`): a :class:`gazelayer.errors.CostError`
            names what drives the cost (a depth map read in the wrong unit spans thousands of
            dpt: tens of thousands of depth layers and blurs wider than the image). Its time is
            checked too (:func:`gazelayer.time_cost.focal_stack_seconds` against
            :func:`gazelayer.time_cost.default_max_seconds`: 10 000 focus distances are refused
            unless ``$GAZELAYER_MAX_SECONDS`` allows them).

    Returns:
        ``(N, 3, H, W)`` float32 on the scene's device, linear intensity in [0, 1].
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    if not isinstance(eye, EyeModel):
        raise ValueError(f"eye must be an EyeModel, got {type(eye).__name__}")
    real_number("layer_px", layer_px, positive=True)
    focus = _focus_list(focus_dpt)
    cost.check(
        cost.focal_stack_cost(
            (scene.height, scene.width), scene.depth_range_dpt, focus, scene.pitch_rad, eye, layer_px
        ),
        max_bytes,
    )
    from tqdm.auto import tqdm

    pitch = scene.pitch_rad
    h, w = scene.height, scene.width
    dev = scene.color.device
    n = len(focus)
    acc = torch.zeros(n, 3, h, w, device=dev)
    trans = torch.ones(n, 1, h, w, device=dev)
    focus_t = torch.tensor(focus, dtype=torch.float64)
    bins, layers = _layers(scene.depth_dpt, depth_bin_dpt(pitch, eye.pupil_m, layer_px))
    boxes = [(d, y1 - y0, x1 - x0) for d, _, (y0, y1, x0, x1) in layers]  # the time of these layers
    time_cost.check_seconds(
        time_cost.focal_stack_seconds(
            (h, w), scene.depth_range_dpt, focus, pitch, eye, layer_px, layers=boxes
        )
    )
    frequencies: dict = {}  # warped frequencies per FFT length, for this stack only
    for depth, b, (y0, y1, x0, x1) in tqdm(
        layers, desc=f"focal stack {scene.name}", unit="layer", disable=not progress, leave=False
    ):
        diam = (eye.pupil_m * (depth - focus_t).abs() / pitch).tolist()
        r = blur_margin_px(max(diam))
        oy0, oy1, ox0, ox1 = max(0, y0 - r), min(h, y1 + r), max(0, x0 - r), min(w, x1 + r)
        src = _layer_window(scene.color, bins, b, oy0, oy1, ox0, ox1, r)
        blurred = _blur_valid(src, diam, r, frequencies)  # (N, 4, h', w')
        # the true disc rings a little at sharp edges (its spectrum is band-limited): clamp the
        # coverage to [0, 1] and scale the colour with it, so the layer keeps its colour
        raw = blurred[:, 3:]
        alpha = raw.clamp(0, 1)
        color = blurred[:, :3] * torch.where(raw > 0, alpha / raw.clamp_min(1e-30), 0.0)
        t = trans[:, :, oy0:oy1, ox0:ox1]
        acc[:, :, oy0:oy1, ox0:ox1] += t * color
        trans[:, :, oy0:oy1, ox0:ox1] = t * (1 - alpha)
    coverage = 1 - trans
    return (acc / coverage.clamp_min(1e-12)).clamp(0, 1)


def dof_image(
    scene: Scene, focus_dpt: float, eye: EyeModel = EyeModel(), *, max_bytes: int | None = None
) -> torch.Tensor:
    """The depth-of-field image ``(3, H, W)`` of ``scene`` seen by ``eye`` focused at
    ``focus_dpt`` dpt (Sec. 3.3; the varifocal mode's input). See :func:`focal_stack` (and its
    ``max_bytes``)."""
    if isinstance(focus_dpt, torch.Tensor) and focus_dpt.numel() == 1:
        focus_dpt = focus_dpt.reshape(())
    return focal_stack(scene, [real_number("focus_dpt", focus_dpt)], eye, max_bytes=max_bytes)[0]


def stack_depths(near_dpt: float, far_dpt: float, spacing_dpt: float = 0.1) -> torch.Tensor:
    """Focus distances of a dense focal stack from ``far_dpt`` to ``near_dpt`` (Sec. 3.3: the
    paper's 0.1 dpt slice spacing): evenly spaced, both ends included, spacing at most
    ``spacing_dpt``.

    Args:
        near_dpt: the nearest focus distance in dpt (>= far_dpt).
        far_dpt: the farthest focus distance in dpt (>= 0).
        spacing_dpt: the largest allowed spacing in dpt (> 0).

    Returns:
        ``(N,)`` float32 tensor, strictly ascending in dpt (far to near); one value when near and
        far are equal in float32.
    """
    near_dpt = real_number("near_dpt", near_dpt)
    far_dpt = real_number("far_dpt", far_dpt, nonnegative=True)
    spacing_dpt = real_number("spacing_dpt", spacing_dpt, positive=True)
    if near_dpt < far_dpt:
        raise ValueError(f"near_dpt ({near_dpt}) must be >= far_dpt ({far_dpt})")
    cost.check(cost.stack_depths_cost(near_dpt, far_dpt, spacing_dpt))
    steps = math.ceil((near_dpt - far_dpt) / spacing_dpt - 1e-9)
    depths = torch.linspace(far_dpt, near_dpt, steps + 1, dtype=torch.float64).to(torch.float32)
    return torch.unique_consecutive(depths)  # ends closer than float32 resolves are one slice
