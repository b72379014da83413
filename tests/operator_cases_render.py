"""The renderer's disc blur (:func:`gazelayer.render.disc_blur`, replicate edges) and its adjoint
(:func:`gazelayer.render.disc_blur_adjoint`, the backward pass of its autograd function) as one
operator, through the shared checks."""

from dataclasses import dataclass

import torch

from gazelayer import render
from gazelayer.linop import LinearOperator


@dataclass(frozen=True)
class _RendererBlur(LinearOperator):
    shape: tuple[int, int, int]
    diameter_px: float

    @property
    def in_shape(self) -> tuple[int, ...]:
        return self.shape

    @property
    def out_shape(self) -> tuple[int, ...]:
        return self.shape

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return render.disc_blur(x, self.diameter_px)

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return render.disc_blur_adjoint(y, self.diameter_px)


CASES = {
    "disc_blur_small": lambda: _RendererBlur((3, 12, 10), 1.3),
    "disc_blur_wide": lambda: _RendererBlur((2, 9, 16), 6.5),
}
