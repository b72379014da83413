"""The forward model as a differentiable torch function (issue 29): Eq. 2 is bilinear in the two
patterns, so the gradient of a loss ``L(r)`` with respect to one layer is the adjoint of that
layer's map, the other layer fixed, applied to ``dL/dr``:

    dL/dp1 = F_1(p2)^T dL/dr,    dL/dp2 = F_2(p1)^T dL/dr

:func:`perceive_function` runs the eye's own kernels forward and these exact adjoints backward
(:meth:`gazelayer.layers.PupilSampler.adjoint`), not autograd's trace of the kernels (they
write into preallocated buffers, which autograd cannot trace). ``torch.autograd.gradcheck``
passes in float64 (``tests/test_gradients.py``). First derivatives only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from gazelayer.layers.geometry import Layer

if TYPE_CHECKING:
    from gazelayer.layers.model import StackModel

__all__ = ["perceive_function"]


class _Perceive(torch.autograd.Function):
    @staticmethod
    def forward(ctx, model: StackModel, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        front, back = front.detach(), back.detach()
        ctx.model = model
        ctx.save_for_backward(front, back)
        return model.sampler.perceive(front, back)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        front, back = ctx.saved_tensors
        sampler = ctx.model.sampler
        y = grad.contiguous()[None]  # one stack mapped back: (1, N, C, H, W)
        d_front = sampler.adjoint(Layer.FRONT, back, y, False)[0] if ctx.needs_input_grad[1] else None
        d_back = sampler.adjoint(Layer.BACK, front, y, False)[0] if ctx.needs_input_grad[2] else None
        return None, d_front, d_back


def perceive_function(model: StackModel, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
    """``model.perceive(front, back)`` ``(N, C, H, W)`` as a node of autograd's graph: its
    backward pass gives each pattern's gradient by the exact adjoint of its layer's map."""
    return _Perceive.apply(model, front, back)
