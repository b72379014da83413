"""The Fourier transforms a computation makes, recorded and replayed on their own: the floor of an
eye computed in the Fourier domain.

The accurate eye (:mod:`gazelayer.layers.accurate`) filters both layers with exact transfer
functions, so every ``perceive`` makes a forward transform per layer and colour, then the cells'
and the disc's inverse transforms (column and row passes). :func:`record_transforms` runs a function once with
:mod:`torch.fft`'s two-dimensional and one-dimensional real and complex transforms wrapped, and
returns the calls it made (:class:`TransformLog`); :meth:`TransformLog.replay` makes the same
calls (the same shapes, dtypes, sizes and dimensions) on zero inputs into outputs allocated once.
Timed beside the function, the replay is what its transforms alone cost: however the function's
other work is arranged, it is not faster than that on the same machine. The recording patches :mod:`torch.fft`'s functions for the one call and restores
them after it, also when the call raises; nothing else may run transforms meanwhile (the bench is
one thread).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import torch

__all__ = ["TransformCall", "TransformLog", "record_transforms"]

#: The :mod:`torch.fft` functions recorded.
RECORDED = ("fft", "ifft", "rfft", "irfft", "fft2", "ifft2", "rfft2", "irfft2")


@dataclass(frozen=True)
class TransformCall:
    """One transform: the :mod:`torch.fft` function's name, its input's shape and dtype, and its
    keyword arguments other than ``out`` (``s``, ``n``, ``dim``, ``norm``)."""

    name: str
    shape: tuple[int, ...]
    dtype: torch.dtype
    device: torch.device
    kwargs: tuple[tuple[str, object], ...]

    @property
    def two_dimensional(self) -> bool:
        """A 2-D transform (``fft2``, ``rfft2``, ...), else a 1-D one."""
        return self.name.endswith("2")

    @property
    def count(self) -> int:
        """The number of independent transforms in the call: the input's elements outside the
        transformed dimensions (the last two for the 2-D functions, the last one otherwise,
        unless ``dim`` names others): planes of a 2-D call, lines of a 1-D one."""
        kw = dict(self.kwargs)
        dims = kw.get("dim")
        if dims is None:
            dims = (-2, -1) if self.two_dimensional else (-1,)
        elif isinstance(dims, int):
            dims = (dims,)
        ndim = len(self.shape)
        transformed = {d % ndim for d in dims}
        n = 1
        for axis, size in enumerate(self.shape):
            if axis not in transformed:
                n *= size
        return n


@dataclass(frozen=True)
class TransformLog:
    """The transforms one call made, in order (:func:`record_transforms`)."""

    calls: tuple[TransformCall, ...]

    @property
    def planes(self) -> int:
        """The 2-D calls' planes (:attr:`TransformCall.count`)."""
        return sum(c.count for c in self.calls if c.two_dimensional)

    @property
    def lines(self) -> int:
        """The 1-D calls' lines (:attr:`TransformCall.count`)."""
        return sum(c.count for c in self.calls if not c.two_dimensional)

    def replay(self) -> Callable[[], None]:
        """A function that makes the same calls on zero inputs into outputs allocated here, once,
        one input and one output per distinct call (as a reused workspace would): the transforms'
        own cost, without the allocations and the work around them."""
        buffers: dict[TransformCall, tuple] = {}
        for c in self.calls:
            if c not in buffers:
                x = torch.zeros(c.shape, dtype=c.dtype, device=c.device)
                buffers[c] = (x, _ORIGINAL[c.name](x, **dict(c.kwargs)))
        steps = [(_ORIGINAL[c.name], *buffers[c], dict(c.kwargs)) for c in self.calls]

        def run() -> None:
            for fn, x, out, kw in steps:
                fn(x, out=out, **kw)

        return run


_ORIGINAL = {name: getattr(torch.fft, name) for name in RECORDED}


def _recorder(name: str, log: list) -> Callable:
    original = _ORIGINAL[name]
    params = {
        "fft": ("n", "dim", "norm"),
        "ifft": ("n", "dim", "norm"),
        "rfft": ("n", "dim", "norm"),
        "irfft": ("n", "dim", "norm"),
    }.get(name, ("s", "dim", "norm"))

    def wrapped(x, *args, out=None, **kwargs):
        kw = dict(zip(params, args))
        kw.update(kwargs)
        log.append(
            TransformCall(
                name,
                tuple(x.shape),
                x.dtype,
                x.device,
                tuple(
                    (k, tuple(v) if isinstance(v, (list, torch.Size)) else v)
                    for k, v in kw.items()
                    if v is not None
                ),
            )
        )
        return original(x, *args, out=out, **kwargs) if out is not None else original(x, *args, **kwargs)

    return wrapped


@contextlib.contextmanager
def _recording(log: list) -> Iterator[None]:
    try:
        for name in RECORDED:
            setattr(torch.fft, name, _recorder(name, log))
        yield
    finally:
        for name in RECORDED:
            setattr(torch.fft, name, _ORIGINAL[name])


def record_transforms(fn: Callable[[], object]) -> TransformLog:
    """Run ``fn()`` once and return the :mod:`torch.fft` transforms it made (module docstring)."""
    if not callable(fn):
        raise ValueError(f"fn must be callable, got {type(fn).__name__}")
    log: list[TransformCall] = []
    with _recording(log):
        fn()
    return TransformLog(tuple(log))
