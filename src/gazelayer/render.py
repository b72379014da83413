"""Depth-of-field images and dense focal stacks: the ground truth (paper Sec. 3.3).

The eye is the thin lens of :class:`gazelayer.optics.EyeModel` (docs/design.md "The optics"): a point
at depth ``D`` seen by an eye focused at ``D_f`` blurs into a uniform disc of angular diameter
``pupil_m * |D - D_f|``, i.e. ``pupil_m * |D - D_f| / pitch_rad`` pixels. The disc is the discrete
PSF :func:`gazelayer.optics.disc_kernel`, built from the same pupil grid as the layered display's
forward model, so that a display showing the right patterns reproduces this ground truth exactly.

Occlusion (:func:`focal_stack`): the depth map is cut into thin layers (bins of ``layer_px`` pixels
of circle of confusion); each layer's premultiplied colour and its coverage are blurred with the
disc of the layer's mean depth and composited front to back (nearest first, "over"), and the
result is divided by the accumulated coverage (normalised layered blur, as in Ebner et al.'s
renderer the paper uses). A fronto-parallel plane is one layer, so it renders exactly as
``disc_blur`` of its texture; in focus, as the texture itself. Edges are clamped (the image is
extended by replicating its border pixels). Large kernels are applied by FFT on each layer's
bounding window, small ones by direct convolution.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import torch
import torch.nn.functional as F

from gazelayer.checks import image_tensor, real_number
from gazelayer.optics import EyeModel, disc_kernel
from gazelayer.scene import Scene

__all__ = ["disc_blur", "dof_image", "focal_stack", "stack_depths"]

# kernels up to this size (pixels across) are applied by direct convolution, larger ones by FFT
_DIRECT_MAX_PX = 9
# complex elements of one batched FFT product (bounds the memory of a step, ~256 MiB)
_FFT_BUDGET = 1 << 25


def _fast_len(n: int) -> int:
    """Smallest integer >= n whose prime factors are 2, 3 and 5 (fast FFT sizes)."""
    while True:
        m = n
        for p in (2, 3, 5):
            while m % p == 0:
                m //= p
        if m == 1:
            return n
        n += 1


def _conv_valid(x: torch.Tensor, kernels: torch.Tensor) -> torch.Tensor:
    """Each channel of ``x`` ``(C, h + 2r, w + 2r)`` convolved with each kernel ``(N, K, K)``
    (``K = 2r + 1``), keeping the fully supported part: ``(N, C, h, w)``."""
    n, k = kernels.shape[0], kernels.shape[-1]
    c, hp, wp = x.shape
    r = k // 2
    h, w = hp - 2 * r, wp - 2 * r
    if k == 1:
        return x[None] * kernels[:, :, :, None].reshape(n, 1, 1, 1)
    if k <= _DIRECT_MAX_PX:
        # conv2d is a correlation: flip the kernels; output channel c * n + j = channel c, kernel j
        weight = kernels.flip(-1, -2)[None].expand(c, n, k, k).reshape(c * n, 1, k, k)
        out = F.conv2d(x[None], weight, groups=c)[0]
        return out.reshape(c, n, h, w).transpose(0, 1)
    fh, fw = _fast_len(hp), _fast_len(wp)
    spec = torch.fft.rfft2(x, s=(fh, fw))
    kpad = torch.zeros(n, fh, fw, dtype=x.dtype, device=x.device)
    kpad[:, :k, :k] = kernels
    kspec = torch.fft.rfft2(torch.roll(kpad, shifts=(-r, -r), dims=(-2, -1)))
    out = torch.empty(n, c, h, w, dtype=x.dtype, device=x.device)
    step = max(1, _FFT_BUDGET // (c * fh * (fw // 2 + 1)))
    for j in range(0, n, step):
        full = torch.fft.irfft2(spec[None] * kspec[j : j + step, None], s=(fh, fw))
        out[j : j + step] = full[..., r : r + h, r : r + w]
    # in-focus slices (identity kernel) exactly, without the FFT's rounding
    identity = (kernels[:, r, r] == 1).nonzero().reshape(-1)
    if identity.numel():
        out[identity] = x[:, r : r + h, r : r + w]
    return out


def _stack_kernels(diameters_px: Sequence[float], n_side: int | None, device) -> torch.Tensor:
    """The disc kernels of ``diameters_px``, zero-padded to a common odd size: ``(N, K, K)``."""
    ks = [disc_kernel(float(d), n_side, device=device) for d in diameters_px]
    size = max(k.shape[0] for k in ks)
    out = torch.zeros(len(ks), size, size, device=device)
    for i, k in enumerate(ks):
        o = (size - k.shape[0]) // 2
        out[i, o : o + k.shape[0], o : o + k.shape[0]] = k
    return out


def disc_blur(image: torch.Tensor, diameter_px: float, *, n_side: int | None = None) -> torch.Tensor:
    """Convolve ``image`` with the uniform disc PSF of :func:`gazelayer.optics.disc_kernel`
    (Sec. 3.3; docs/design.md "The optics" 1), edges clamped (replicate padding).

    Args:
        image: ``(C, H, W)`` or ``(N, C, H, W)`` floating-point tensor (any values, finite).
        diameter_px: the disc's diameter in pixels (>= 0; 0 is the identity).
        n_side: pupil-grid points per side of the kernel; default
            :func:`gazelayer.optics.pupil_side` of the diameter.

    Returns:
        The blurred image, same shape, dtype and device. Energy is conserved away from the edges
        (the kernel sums to one).
    """
    image_tensor("image", image, ndim=(3, 4))
    d = real_number("diameter_px", diameter_px, nonnegative=True)
    kern = disc_kernel(d, n_side, device=image.device, dtype=image.dtype)
    r = kern.shape[0] // 2
    shape = image.shape
    flat = image.reshape(-1, *shape[-2:])
    padded = F.pad(flat, (r, r, r, r), mode="replicate") if r else flat
    out = _conv_valid(padded, kern[None])[0]
    return out.reshape(shape)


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
    scene: Scene, focus_dpt, eye: EyeModel = EyeModel(), progress: bool = False, *, layer_px: float = 0.5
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

    Returns:
        ``(N, 3, H, W)`` float32 on the scene's device, linear intensity in [0, 1].
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    if not isinstance(eye, EyeModel):
        raise ValueError(f"eye must be an EyeModel, got {type(eye).__name__}")
    real_number("layer_px", layer_px, positive=True)
    focus = _focus_list(focus_dpt)
    from tqdm.auto import tqdm

    pitch = scene.pitch_rad
    h, w = scene.height, scene.width
    dev = scene.color.device
    n = len(focus)
    acc = torch.zeros(n, 3, h, w, device=dev)
    trans = torch.ones(n, 1, h, w, device=dev)
    focus_t = torch.tensor(focus, dtype=torch.float64)
    bins, layers = _layers(scene.depth_dpt, layer_px * pitch / eye.pupil_m)
    for depth, b, (y0, y1, x0, x1) in tqdm(
        layers, desc=f"focal stack {scene.name}", unit="layer", disable=not progress, leave=False
    ):
        diam = (eye.pupil_m * (depth - focus_t).abs() / pitch).tolist()
        kernels = _stack_kernels(diam, None, dev)
        r = kernels.shape[-1] // 2
        oy0, oy1, ox0, ox1 = max(0, y0 - r), min(h, y1 + r), max(0, x0 - r), min(w, x1 + r)
        src = _layer_window(scene.color, bins, b, oy0, oy1, ox0, ox1, r)
        blurred = _conv_valid(src, kernels)  # (N, 4, h', w')
        color = blurred[:, :3].clamp_min(0)
        alpha = blurred[:, 3:].clamp(0, 1)
        t = trans[:, :, oy0:oy1, ox0:ox1]
        acc[:, :, oy0:oy1, ox0:ox1] += t * color
        trans[:, :, oy0:oy1, ox0:ox1] = t * (1 - alpha)
    coverage = 1 - trans
    return (acc / coverage.clamp_min(1e-12)).clamp(0, 1)


def dof_image(scene: Scene, focus_dpt: float, eye: EyeModel = EyeModel()) -> torch.Tensor:
    """The depth-of-field image ``(3, H, W)`` of ``scene`` seen by ``eye`` focused at
    ``focus_dpt`` dpt (Sec. 3.3; the varifocal mode's input). See :func:`focal_stack`."""
    if isinstance(focus_dpt, torch.Tensor) and focus_dpt.numel() == 1:
        focus_dpt = focus_dpt.reshape(())
    return focal_stack(scene, [real_number("focus_dpt", focus_dpt)], eye)[0]


def stack_depths(near_dpt: float, far_dpt: float, spacing_dpt: float = 0.1) -> torch.Tensor:
    """Focus distances of a dense focal stack from ``far_dpt`` to ``near_dpt`` (Sec. 3.3: the
    paper's 0.1 dpt slice spacing): evenly spaced, both ends included, spacing at most
    ``spacing_dpt``.

    Args:
        near_dpt: the nearest focus distance in dpt (>= far_dpt).
        far_dpt: the farthest focus distance in dpt (>= 0).
        spacing_dpt: the largest allowed spacing in dpt (> 0).

    Returns:
        ``(N,)`` float32 tensor, ascending in dpt (far to near); one value when near == far.
    """
    near_dpt = real_number("near_dpt", near_dpt)
    far_dpt = real_number("far_dpt", far_dpt, nonnegative=True)
    spacing_dpt = real_number("spacing_dpt", spacing_dpt, positive=True)
    if near_dpt < far_dpt:
        raise ValueError(f"near_dpt ({near_dpt}) must be >= far_dpt ({far_dpt})")
    steps = math.ceil((near_dpt - far_dpt) / spacing_dpt - 1e-9)
    return torch.linspace(far_dpt, near_dpt, steps + 1, dtype=torch.float64).to(torch.float32)
