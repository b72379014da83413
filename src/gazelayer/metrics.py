"""Image-quality metrics of the evaluation (paper Sec. 5.3, Table 1, Figs. 9-11).

All metrics compare a test image with a reference, both ``torch.float32`` tensors of shape
``(C, H, W)`` (``C = 3`` for :func:`flip`) holding **linear** intensity in [0, 1] (docs/design.md), on
any device. Shapes must match exactly; NaN/inf or values outside [0, 1] (beyond a float32
rounding tolerance of ``1e-4``, which is clamped) raise ``ValueError`` naming the argument.

* :func:`mse255` -- mean squared error on the 0-255 scale, the unit of the paper's Table 1;
* :func:`psnr` -- peak signal-to-noise ratio in dB for peak 1 (``inf`` for identical images);
* :func:`ssim` / :func:`ssim_map` -- structural similarity (Wang et al. 2004) via scikit-image with
  the original paper's settings (11x11 Gaussian window, sigma 1.5, population covariance), on the
  channels separately and averaged; the map is the per-pixel SSIM of Fig. 9;
* :func:`flip` / :func:`flip_map` -- NVIDIA FLIP (LDR) via the ``flip-evaluator`` package, which
  runs offline. Our images are linear intensities, so they are passed with ``inputsRGB=False``
  (FLIP then skips its sRGB decoding). The observer's angular resolution ``ppd`` (pixels per
  degree) defaults to FLIP's 67; the studies pass the display's own value (the prototype's back
  panel: 1440 px / 46 deg = 31.3 ppd);
* :func:`lpips`, :func:`cvvdp` -- the optional extra ``perceptual``
  (``pip install 'gazelayer[perceptual]'``: lpips, torchvision, cvvdp). LPIPS also needs
  backbone weights that torchvision would download from the network, and ColorVideoVDP a display
  model name. They raise an explicit error saying what to supply, never a silent zero.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from gazelayer.checks import real_number

__all__ = [
    "mse255",
    "psnr",
    "ssim",
    "ssim_map",
    "flip",
    "flip_map",
    "lpips",
    "cvvdp",
    "METRICS",
    "HIGHER_IS_BETTER",
]

_TOL = 1e-4


def _check_image(name: str, x: torch.Tensor) -> None:
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape (C, H, W), got {type(x).__name__}")
    if x.ndim != 3:
        raise ValueError(f"{name} must have shape (C, H, W), got {tuple(x.shape)}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf")
    if x.numel() and (x.min() < -_TOL or x.max() > 1 + _TOL):
        raise ValueError(
            f"{name} must hold linear intensities in [0, 1], got range "
            f"[{float(x.min()):.4g}, {float(x.max()):.4g}]"
        )


def _pair(test: torch.Tensor, reference: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    _check_image("test", test)
    _check_image("reference", reference)
    if test.shape != reference.shape:
        raise ValueError(
            f"test and reference must have the same shape, got {tuple(test.shape)} and "
            f"{tuple(reference.shape)}"
        )
    return (test.detach().to(torch.float32).clamp(0, 1), reference.detach().to(torch.float32).clamp(0, 1))


def mse255(test: torch.Tensor, reference: torch.Tensor) -> float:
    """Mean squared error on the 0-255 scale (Table 1's MSE): ``mean((255 (a - b))^2)``.

    Args:
        test, reference: ``(C, H, W)`` linear intensities in [0, 1].
    """
    a, b = _pair(test, reference)
    return float(((a - b) * 255.0).square().mean())


def psnr(test: torch.Tensor, reference: torch.Tensor) -> float:
    """Peak signal-to-noise ratio in dB for peak value 1: ``10 log10(1 / MSE)``; ``inf`` when the
    images are identical.

    Args:
        test, reference: ``(C, H, W)`` linear intensities in [0, 1].
    """
    a, b = _pair(test, reference)
    mse = float((a - b).double().square().mean())
    return math.inf if mse == 0.0 else 10.0 * math.log10(1.0 / mse)


def _ssim_np(a: torch.Tensor, b: torch.Tensor, full: bool):
    from skimage.metrics import structural_similarity

    if min(a.shape[-2:]) < 11:
        raise ValueError(f"SSIM needs images of at least 11 x 11 pixels, got {tuple(a.shape[-2:])}")
    return structural_similarity(
        a.cpu().numpy(),
        b.cpu().numpy(),
        data_range=1.0,
        channel_axis=0,
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        full=full,
    )


def ssim(test: torch.Tensor, reference: torch.Tensor) -> float:
    """Mean structural similarity (Wang et al. 2004; scikit-image, Gaussian 11x11 window,
    sigma 1.5), per channel and averaged; 1 for identical images.

    Args:
        test, reference: ``(C, H, W)`` linear intensities in [0, 1], at least 11 x 11 pixels.
    """
    a, b = _pair(test, reference)
    return float(_ssim_np(a, b, full=False))


def ssim_map(test: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """Per-pixel SSIM (Fig. 9's colour-coded rows), averaged over channels: ``(H, W)`` float32 on
    the device of ``test``. Its mean equals :func:`ssim` up to the window's border crop."""
    a, b = _pair(test, reference)
    _, full = _ssim_np(a, b, full=True)
    return torch.from_numpy(np.ascontiguousarray(full.mean(axis=0), dtype=np.float32)).to(test.device)


def _flip(test: torch.Tensor, reference: torch.Tensor, ppd: float):
    import flip_evaluator

    a, b = _pair(test, reference)
    if a.shape[0] != 3:
        raise ValueError(f"FLIP needs RGB images of shape (3, H, W), got {tuple(a.shape)}")
    real_number("ppd", ppd, positive=True)
    ref = np.ascontiguousarray(b.permute(1, 2, 0).cpu().numpy())
    tst = np.ascontiguousarray(a.permute(1, 2, 0).cpu().numpy())
    err_map, mean, _ = flip_evaluator.evaluate(
        ref,
        tst,
        "LDR",
        inputsRGB=False,
        applyMagma=False,
        computeMeanError=True,
        parameters={"ppd": float(ppd)},
    )
    return err_map, float(mean)


def flip(test: torch.Tensor, reference: torch.Tensor, *, ppd: float = 67.0) -> float:
    """Mean NVIDIA FLIP error (LDR, ``flip-evaluator``), in [0, 1], 0 for identical images.

    Args:
        test, reference: ``(3, H, W)`` *linear* intensities in [0, 1] (passed to FLIP with
            ``inputsRGB=False``).
        ppd: observer's pixels per degree of visual angle (FLIP's default 67; the prototype's
            back panel has 31.3).
    """
    return _flip(test, reference, ppd)[1]


def flip_map(test: torch.Tensor, reference: torch.Tensor, *, ppd: float = 67.0) -> torch.Tensor:
    """Per-pixel FLIP error ``(H, W)`` in [0, 1] on the device of ``test`` (see :func:`flip`)."""
    err_map, _ = _flip(test, reference, ppd)
    return torch.from_numpy(np.ascontiguousarray(err_map[..., 0], dtype=np.float32)).to(test.device)


def lpips(
    test: torch.Tensor,
    reference: torch.Tensor,
    *,
    backbone_weights_path: str | None = None,
    net: str = "alex",
) -> float:
    """LPIPS distance (Zhang et al. 2018; Fig. 10 of the paper) -- an optional extra.

    LPIPS needs the ``lpips`` package *and* the ImageNet weights of its torchvision backbone
    (``net``: ``"alex"``, ``"vgg"`` or ``"squeeze"``), which torchvision would download from the
    network; this project runs offline, so the user supplies them as a local torchvision
    ``state_dict`` file. (The lpips linear heads ship inside the ``lpips`` package.) This path is
    not exercised by the project's tests, which have neither the package nor the weights.

    Args:
        test, reference: ``(3, H, W)`` linear intensities in [0, 1].
        backbone_weights_path: path of the torchvision backbone weights (``.pth``).
        net: the backbone's name.

    Raises:
        ValueError: when no weights are given (explicitly, never a silent zero).
        ModuleNotFoundError: naming the optional extra ``perceptual`` (``lpips``, ``torchvision``),
            when it is not installed.
    """
    a, b = _pair(test, reference)
    if backbone_weights_path is None:
        raise ValueError(
            "LPIPS needs backbone weights that are not shipped (torchvision downloads them from the "
            f"network): pass backbone_weights_path= a local torchvision state_dict of the {net!r} "
            "backbone, and install the optional extra: pip install 'gazelayer[perceptual]'"
        )
    try:
        import lpips as _lpips
        import torchvision
    except ModuleNotFoundError as exc:
        raise ModuleNotFoundError(
            f"LPIPS needs the optional extra 'perceptual' (lpips, torchvision; {exc.name} is missing): "
            "pip install 'gazelayer[perceptual]'"
        ) from exc
    builders = {"alex": "alexnet", "vgg": "vgg16", "squeeze": "squeezenet1_1"}
    if net not in builders:
        raise ValueError(f"net must be one of {sorted(builders)}, got {net!r}")
    backbone = getattr(torchvision.models, builders[net])(weights=None)
    backbone.load_state_dict(torch.load(backbone_weights_path, map_location="cpu"), strict=True)
    model = _lpips.LPIPS(net=net, pretrained=True, pnet_rand=True, verbose=False)
    dst, src = list(model.net.parameters()), list(backbone.features.parameters())
    if len(dst) != len(src) or any(d.shape != s.shape for d, s in zip(dst, src)):
        raise ValueError(f"backbone weights in {backbone_weights_path} do not fit LPIPS's {net!r} net")
    with torch.no_grad():
        for d, s in zip(dst, src):
            d.copy_(s)
        model = model.to(a.device).eval()
        dist = model(a[None] * 2 - 1, b[None] * 2 - 1)
    return float(dist.mean())


def cvvdp(test: torch.Tensor, reference: torch.Tensor, *, display_name: str | None = None) -> float:
    """ColorVideoVDP quality in JOD (Mantiuk et al. 2024) -- an optional extra.

    Needs the ``cvvdp`` package (the optional extra ``perceptual``:
    ``pip install 'gazelayer[perceptual]'``) and a display model name of its
    catalogue (``display_name``, e.g. ``"standard_4k"``). Not exercised by the project's tests,
    which do not have the package.

    Raises:
        ValueError: when no display model is named (explicitly, never a silent zero).
        ModuleNotFoundError: naming the optional extra ``perceptual``, when ``cvvdp`` is not
            installed.
    """
    a, b = _pair(test, reference)
    if display_name is None:
        raise ValueError(
            "ColorVideoVDP is an optional extra (pip install 'gazelayer[perceptual]'): pass display_name= one of "
            "its display models (e.g. 'standard_4k')"
        )
    try:
        import pycvvdp
    except ModuleNotFoundError as exc:
        raise ModuleNotFoundError(
            "ColorVideoVDP needs the optional extra 'perceptual' (cvvdp): pip install 'gazelayer[perceptual]'"
        ) from exc
    metric = pycvvdp.cvvdp(display_name=display_name)
    jod, _ = metric.predict(a, b, dim_order="CHW")
    return float(jod)


#: The metrics of the studies, by the names used in tables and JSON.
METRICS = {"mse": mse255, "ssim": ssim, "psnr": psnr, "flip": flip}
#: Whether a larger value of each metric of :data:`METRICS` is better.
HIGHER_IS_BETTER = {"mse": False, "ssim": True, "psnr": True, "flip": False}
