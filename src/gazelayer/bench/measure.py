"""What the benchmark measures besides time: the copy bandwidth, the memory floor of an algorithm
(the bytes it must touch at that bandwidth, issue 19) and the output differences."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from gazelayer import decompose, layers
from gazelayer.scene import Scene
from gazelayer.timing import time_ms

__all__ = [
    "copy_bandwidth",
    "floor_ms",
    "pass_bytes",
    "fit_model",
    "ntf_bytes",
    "render_bytes",
    "nbytes",
    "max_diff",
]

BYTES = 4  # float32
_BANDWIDTH_BYTES = 1 << 27  # copy buffers of 128 MiB each: larger than the caches


def copy_bandwidth(device, *, repeats: int = 5, n_bytes: int = _BANDWIDTH_BYTES) -> float:
    """The device's copy bandwidth in bytes per ms: ``2 n_bytes`` (one read and one write stream)
    over the median time of a ``copy_`` between two float32 buffers of ``n_bytes`` each."""
    if not (isinstance(n_bytes, int) and n_bytes >= BYTES):
        raise ValueError(f"n_bytes must be an int >= {BYTES}, got {n_bytes!r}")
    src = torch.rand(n_bytes // BYTES, device=device)
    dst = torch.empty_like(src)
    ms = time_ms(lambda: dst.copy_(src), device, repeats=max(repeats, 5), warmup=2)
    return 2 * src.numel() * BYTES / ms


def floor_ms(n_bytes: int, bandwidth: float) -> float:
    """The floor of an algorithm that must touch ``n_bytes`` bytes at ``bandwidth`` bytes per ms
    (:func:`copy_bandwidth`), in ms."""
    if not (isinstance(n_bytes, int) and n_bytes > 0):
        raise ValueError(f"n_bytes must be a positive int, got {n_bytes!r}")
    if not (isinstance(bandwidth, (int, float)) and math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"bandwidth must be a positive number of bytes per ms, got {bandwidth!r}")
    return n_bytes / bandwidth


def pass_bytes(
    model: layers.StackModel, channels: int, forward: int = 0, adjoint_stacks: Sequence[int] = ()
) -> int:
    """Bytes the two-layer model must touch for ``forward`` forward passes and one adjoint pass
    per entry of ``adjoint_stacks`` (its number ``G`` of stacks) over every pupil view and slice
    of ``model`` (``model.n_views``): per view and slice a forward pass reads two views and writes
    the retinal image, an adjoint pass reads the fixed layer's view and ``G`` retinal images and
    writes ``G`` sums; every image is ``channels`` float32 planes of the retina's grid."""
    image = channels * model.back_hw[0] * model.back_hw[1] * BYTES
    per_view = 3 * forward + sum(1 + 2 * g for g in adjoint_stacks)
    return sum(model.n_views) * per_view * image


def fit_model(geometry: layers.LayerGeometry, front_hw, back_hw, focus_dpt) -> layers.StackModel:
    """The forward model NTF fits (the accurate eye at :data:`gazelayer.decompose.FIT_CELL_PX`)."""
    return layers.StackModel.create(geometry, front_hw, back_hw, focus_dpt, cell_px=decompose.FIT_CELL_PX)


def ntf_bytes(model: layers.StackModel, channels: int, iterations: int, starts: int = 1) -> int:
    """:func:`pass_bytes` of an NTF (:func:`gazelayer.decompose.ntf_steps`): one forward pass per
    candidate start, then per iteration two forward passes and two adjoint passes of two stacks
    (numerator and denominator)."""
    return pass_bytes(model, channels, starts + 2 * iterations, (2, 2) * iterations)


def render_bytes(scene: Scene, slices: int) -> int:
    """Bytes a focal stack of ``slices`` must touch: the scene read (colour and depth) and each
    slice written, per slice."""
    return slices * (scene.color.shape[0] + 1 + 3) * scene.height * scene.width * BYTES


def nbytes(*tensors_or_counts) -> int:
    """Bytes of float32 tensors (or counts of bytes, added as they are)."""
    return sum(int(t.numel()) * BYTES if isinstance(t, torch.Tensor) else int(t) for t in tensors_or_counts)


def max_diff(a, b) -> float:
    """``max |a - b|`` in float64 on the CPU."""
    a = torch.as_tensor(a).detach().double().cpu()
    b = torch.as_tensor(b).detach().double().cpu()
    return float((a - b).abs().max())
