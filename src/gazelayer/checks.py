"""Input validation shared by every stage: scalars, counts and image tensors.

Each check raises a ``ValueError`` whose message begins with the argument's name (so a caller's
error names what the user passed), and returns the value in the form the numerics use. Modules
keep their own domain checks (ranges in dpt, shapes that must match) on top of these.

:class:`InputError` (from :mod:`gazelayer.errors`) is the one exception that means "the user's
input is wrong" at a boundary of the program; a plain ``ValueError`` from inside the numerics is a
bug, not bad input.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import torch

from gazelayer.errors import InputError

__all__ = [
    "InputError",
    "SUPPORTED_DTYPES",
    "real_number",
    "positive_int",
    "int_at_least",
    "tensor_kind",
    "image_tensor",
    "without_grad",
]

_LAYOUTS = {2: "(H, W)", 3: "(C, H, W)", 4: "(N, C, H, W)"}

SUPPORTED_DTYPES = (torch.float32, torch.float64)
"""The floating-point types the numerics run in. float16 and bfloat16 are refused by name: the
Fourier-domain blurs (``torch.fft`` has no half-precision kernels on the CPU), the transfer
functions and the multiplicative updates (ratios near ``eps = 1e-6``, below float16's resolution
of 1e-3 near 1) need float32's range and precision."""


def real_number(name: str, value: Any, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a finite Python ``float``.

    Accepts Python and NumPy real scalars (``int``, ``float``, ``np.float32``, ...) and 0-d real
    tensors (a focus distance taken out of a ``(N,)`` tensor); refuses ``bool``, strings, other
    types and NaN/inf.

    Args:
        name: the argument's name, for the message.
        value: the value to check (its unit is the caller's).
        positive: also require ``value > 0``.
        nonnegative: also require ``value >= 0``.

    Raises:
        ValueError: naming ``name``, when ``value`` is not a finite real number or breaks a bound.
    """
    if isinstance(value, torch.Tensor):
        ok = value.ndim == 0 and not (value.dtype == torch.bool or value.is_complex())
    else:
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
    try:
        v = float(value) if ok else math.nan
    except OverflowError:  # an int too large for a float
        v = math.inf
    bound = " > 0" if positive else " >= 0" if nonnegative else ""
    if not (math.isfinite(v) and (v > 0 or not positive) and (v >= 0 or not nonnegative)):
        raise ValueError(f"{name} must be a finite number{bound}, got {value!r}")
    return v


def positive_int(name: str, value: Any) -> int:
    """``value`` as an ``int >= 1`` (Python or NumPy integers; ``bool`` refused).

    Raises:
        ValueError: naming ``name``, when ``value`` is not a positive integer.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ValueError(f"{name} must be a positive int, got {value!r}")
    return int(value)


def int_at_least(name: str, value: Any, low: int) -> int:
    """``value`` as an ``int >= low`` (Python or NumPy integers; ``bool`` refused).

    Raises:
        ValueError: naming ``name``, when ``value`` is not an integer of at least ``low``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    return int(value)


def tensor_kind(name: str, x: torch.Tensor) -> torch.Tensor:
    """Check a tensor's dtype and device: one of :data:`SUPPORTED_DTYPES`, on a device that holds
    data (a ``meta`` tensor has a shape and no values: refused by name, before any kernel meets it).

    Args:
        name: the argument's name, for the message.
        x: the tensor.

    Returns:
        ``x`` itself.

    Raises:
        ValueError: naming ``name`` and the dtype or the device.
    """
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor, got {type(x).__name__}")
    if x.device.type == "meta":
        raise ValueError(
            f"{name} is a meta tensor (a shape without values); the numerics need real data on the CPU "
            "or an accelerator"
        )
    if x.dtype in (torch.float16, torch.bfloat16):
        raise ValueError(
            f"{name} is {str(x.dtype).removeprefix('torch.')}, which is not supported (the FFT blurs and the "
            f"multiplicative updates need float32's range and precision); pass {name}.float()"
        )
    if not x.is_floating_point():
        raise ValueError(f"{name} must be a floating-point tensor, got {x.dtype}")
    if x.dtype not in SUPPORTED_DTYPES:
        raise ValueError(f"{name} must be float32 or float64, got {x.dtype}")
    return x


def image_tensor(
    name: str, x: Any, *, ndim: int | Sequence[int] = 3, unit_range: bool = False, range_tol: float = 0.0
) -> torch.Tensor:
    """Check an image, pattern or focal stack: a non-empty, finite, floating-point tensor.

    Args:
        name: the argument's name, for the message.
        x: the tensor.
        ndim: allowed numbers of dimensions (2: ``(H, W)``, 3: ``(C, H, W)``, 4: ``(N, C, H, W)``).
        unit_range: also require values in ``[0, 1]`` (intensities or transmittances).
        range_tol: slack on both ends of ``[0, 1]`` (rounding of a computed image).

    Returns:
        ``x`` itself (not copied).

    Raises:
        ValueError: naming ``name``, for a non-tensor, a wrong number of dimensions, an empty or
            integer tensor, float16/bfloat16 or a meta tensor (:func:`tensor_kind`), NaN/inf, or
            values outside ``[0, 1]``.
    """
    dims = (ndim,) if isinstance(ndim, int) else tuple(ndim)
    layout = " or ".join(_LAYOUTS.get(d, f"{d}-D") for d in dims)
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name} must be a torch.Tensor of shape {layout}, got {type(x).__name__}")
    if x.ndim not in dims or x.numel() == 0:
        raise ValueError(f"{name} must have shape {layout} with no empty dimension, got {tuple(x.shape)}")
    tensor_kind(name, x)
    lo, hi = (float(v) for v in torch.aminmax(x.detach()))  # one pass; NaN and inf show in the extremes
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} contains NaN or inf")
    if unit_range and (lo < -range_tol or hi > 1 + range_tol):
        raise ValueError(f"{name} must hold values in [0, 1], got range [{lo:.4g}, {hi:.4g}]")
    return x


def without_grad(what: str, **tensors: Any) -> None:
    """Refuse tensors that require grad while autograd records (``torch.is_grad_enabled()``).

    For functions whose kernels write into preallocated buffers (``out=``, in-place sums): they
    are not differentiable, and torch would fail deep inside with "functions with out=...
    arguments don't support automatic differentiation".

    Args:
        what: the function, for the message.
        tensors: the arguments by name (non-tensors are ignored).

    Raises:
        ValueError: naming ``what`` and the first argument that requires grad.
    """
    if not torch.is_grad_enabled():
        return
    for name, x in tensors.items():
        if isinstance(x, torch.Tensor) and x.requires_grad:
            raise ValueError(
                f"{what}: {name} requires grad, but this model is not differentiable (its kernels write "
                f"into preallocated buffers); pass {name}.detach() or call it under torch.no_grad()"
            )
