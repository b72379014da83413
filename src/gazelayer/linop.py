"""Linear operators as objects (in the spirit of deepinv's ``LinearPhysics``): every linear map of
gazelayer ships its adjoint, its shapes and a batch dimension, and composes.

A :class:`LinearOperator` maps tensors whose trailing dimensions are ``in_shape`` to tensors whose
trailing dimensions are ``out_shape``; any leading dimensions are a batch (``forward`` of
``(B, *in_shape)`` is the stack of ``forward`` of each item). Subclasses implement
:meth:`LinearOperator._forward` and :meth:`LinearOperator._adjoint` on one leading batch
dimension, ``(B, *in_shape) -> (B, *out_shape)`` and back; the base checks the shapes (a
``ValueError`` naming the expected and the given shape) and handles any batch layout.

``A @ B`` is the :class:`Composition` ``A o B`` (its adjoint ``B^T A^T``), ``A.T`` the
:class:`Adjoint`, ``A.normal(x) = A^T A x``. ``forward`` and ``adjoint`` are differentiable: an
input that requires grad goes through a ``torch.autograd.Function`` whose backward pass is the
other map (the exact adjoint, not autograd's trace of the kernels).

:class:`ViewsOperator` adds what iterative solvers reuse: an input's transform ("views") kept
once and used for the forward pass and, where the operator has one, for a related operator
(:meth:`gazelayer.layers.LayerOperator.other`). Operators that precompute something (kernels, transfer
functions, another layer's views) keep it on the instance, never in a process-wide cache.

The operators: the layer-to-retina maps of Eq. 2 (:class:`gazelayer.layers.LayerOperator`, what
NTF's updates use), the blur and resampling of the panel-aligned system
(:mod:`gazelayer.panel_aligned`), and the warp of a pattern onto a panel
(:class:`gazelayer.align.PatternWarp`). ``tests/test_operators.py`` runs each one through the same
adjointness, linearity, batch and composition checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

__all__ = ["LinearOperator", "ViewsOperator", "Composition", "Adjoint"]


class LinearOperator:
    """A linear map ``A`` from tensors of ``in_shape`` to tensors of ``out_shape``, with
    ``<A x, y> = <x, A^T y>``. Subclasses define ``in_shape`` and ``out_shape`` (tuples of ints) and
    implement :meth:`_forward` / :meth:`_adjoint` for one leading batch dimension."""

    in_shape: tuple[int, ...]
    out_shape: tuple[int, ...]

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        """``A x`` for ``x`` of shape ``(B, *in_shape)``: ``(B, *out_shape)``."""
        raise NotImplementedError

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """``A^T y`` for ``y`` of shape ``(B, *out_shape)``: ``(B, *in_shape)``."""
        raise NotImplementedError

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``A x``: ``(..., *in_shape)`` -> ``(..., *out_shape)`` (leading dimensions are a batch;
        differentiable in ``x``, its backward pass :meth:`adjoint`)."""
        if torch.is_grad_enabled() and isinstance(x, torch.Tensor) and x.requires_grad:
            return _Apply.apply(self, x, False)
        return _batched(self._forward, x, tuple(self.in_shape), tuple(self.out_shape), "x")

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        """``A^T y``: ``(..., *out_shape)`` -> ``(..., *in_shape)`` (differentiable in ``y``, its
        backward pass :meth:`forward`)."""
        if torch.is_grad_enabled() and isinstance(y, torch.Tensor) and y.requires_grad:
            return _Apply.apply(self, y, True)
        return _batched(self._adjoint, y, tuple(self.out_shape), tuple(self.in_shape), "y")

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return self.forward(x)

    def __matmul__(self, other: LinearOperator) -> Composition:
        return Composition(self, other)

    @property
    def T(self) -> Adjoint:
        """The adjoint as an operator."""
        return Adjoint(self)

    def normal(self, x: torch.Tensor) -> torch.Tensor:
        """``A^T A x``."""
        return self.adjoint(self.forward(x))


class ViewsOperator(LinearOperator):
    """A :class:`LinearOperator` whose input's transform can be kept and reused by iterative
    solvers. The defaults keep the input itself; operators with something to keep (another
    layer's filtered views, a spectrum) override all three."""

    def views(self, x: torch.Tensor):
        """What this operator keeps of one input ``x`` (``in_shape``)."""
        return x

    def forward_views(self, views) -> torch.Tensor:
        """``A x`` from :meth:`views` of ``x``."""
        return self.forward(views)

    def lerp_views(self, start, end, weight: float):
        """The :meth:`views` of ``x0 + weight (x1 - x0)`` from those of ``x0`` and ``x1``."""
        return torch.lerp(start, end, weight)


class _Apply(torch.autograd.Function):
    """``A x`` (or ``A^T y``) whose backward pass is the adjoint (or the forward) map: exact,
    whatever kernels (``out=``, in-place sums) the operator runs."""

    @staticmethod
    def forward(ctx, op: LinearOperator, t: torch.Tensor, transposed: bool) -> torch.Tensor:
        ctx.op, ctx.transposed = op, transposed
        with torch.no_grad():
            return op.adjoint(t.detach()) if transposed else op.forward(t.detach())

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        op = ctx.op
        return None, (op.forward(grad) if ctx.transposed else op.adjoint(grad)), None


def _batched(
    fn, t: torch.Tensor, shape: tuple[int, ...], out_shape: tuple[int, ...], name: str
) -> torch.Tensor:
    k = len(shape)
    if not isinstance(t, torch.Tensor) or t.ndim < k or tuple(t.shape[t.ndim - k :]) != shape:
        got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
        raise ValueError(f"{name} must have shape {shape} or (..., *{shape}), got {got}")
    lead = t.shape[: t.ndim - k]
    out = fn(t.reshape(-1, *shape))
    return out.reshape(*lead, *out_shape)


@dataclass(frozen=True, eq=False)
class Composition(LinearOperator):
    """``outer o inner`` of two linear operators; its adjoint is ``inner^T o outer^T``."""

    outer: LinearOperator
    inner: LinearOperator

    def __post_init__(self) -> None:
        for name, op in (("outer", self.outer), ("inner", self.inner)):
            if not isinstance(op, LinearOperator):
                raise ValueError(f"{name} must be a LinearOperator, got {type(op).__name__}")
        if tuple(self.outer.in_shape) != tuple(self.inner.out_shape):
            raise ValueError(
                f"cannot compose: inner gives {self.inner.out_shape}, outer takes {self.outer.in_shape}"
            )

    @property
    def in_shape(self) -> tuple[int, ...]:
        return tuple(self.inner.in_shape)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return tuple(self.outer.out_shape)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.outer._forward(self.inner._forward(x))

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return self.inner._adjoint(self.outer._adjoint(y))


@dataclass(frozen=True, eq=False)
class Adjoint(LinearOperator):
    """``A^T`` as an operator (its adjoint is ``A``)."""

    op: LinearOperator

    @property
    def in_shape(self) -> tuple[int, ...]:
        return tuple(self.op.out_shape)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return tuple(self.op.in_shape)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.op._adjoint(x)

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return self.op._forward(y)
