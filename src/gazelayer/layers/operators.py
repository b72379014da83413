"""The layer-to-retina linear operators (Eq. 2 with one layer fixed: the ``F`` of Eq. 4).

:class:`LayerOperator` is a :class:`gazelayer.linop.ViewsOperator`: besides ``forward`` and
``adjoint`` (batched, exact) it keeps an input's views (:meth:`LayerOperator.views`) for the
forward pass that follows and for the other layer's operator (:meth:`LayerOperator.other`). The
solvers (:mod:`gazelayer.decompose`) use only this interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import torch

from gazelayer.layers.geometry import Layer, LayerViews
from gazelayer.linop import ViewsOperator

if TYPE_CHECKING:
    from gazelayer.layers.model import StackModel

__all__ = ["LayerOperator"]


@dataclass(frozen=True, eq=False)
class LayerOperator(ViewsOperator):
    """The linear map from one layer's pattern to the retinal images of a focal stack, the other
    layer held fixed (Eq. 2 as ``r_n = F_{n,i} p_i``; the ``F`` of Eq. 4, what NTF's updates use).

    A :class:`gazelayer.linop.LinearOperator`: ``in_shape = (C, h, w)`` (the pattern),
    ``out_shape = (N, C, H, W)`` (the stack), leading dimensions a batch; the adjoint is exact
    (conjugate transfer functions and the folded padding for the accurate eye, the bilinear scatter
    for Eq. 1's). The fixed layer's views are computed once, when the operator is built
    (:meth:`StackModel.operator`, :func:`front_operator`, :func:`back_operator`).

    Attributes:
        layer: the layer whose pattern is the operator's input.
        fixed: the other layer's pattern and views (any real values: the map is linear whatever
            they are).
        model: the stack's geometry and pupil sampling.
    """

    layer: Layer
    fixed: LayerViews
    model: StackModel

    @property
    def in_shape(self) -> tuple[int, ...]:
        hw = self.model.front_hw if self.layer is Layer.FRONT else self.model.back_hw
        return (self.fixed.pattern.shape[0], *hw)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return (len(self.model.focus_dpt), self.fixed.pattern.shape[0], *self.model.back_hw)

    def views(self, x: torch.Tensor) -> LayerViews:
        """The input pattern's own views (for :meth:`forward_views`, and as the fixed layer of the
        other layer's operator)."""
        return self.model.layer_views(self.layer, x)

    def forward_views(self, x: LayerViews) -> torch.Tensor:
        """``A x`` from the input's :meth:`views`: ``(N, C, H, W)``."""
        pair = (x, self.fixed) if self.layer is Layer.FRONT else (self.fixed, x)
        return self.model.perceive_views(*pair)

    def lerp_views(self, start: LayerViews, end: LayerViews, weight: float) -> LayerViews:
        """The :meth:`views` of ``start.pattern + weight (end.pattern - start.pattern)``: combined
        from the two sets of views with no transform where the eye can (the accurate eye: every
        view is linear in the pattern), else computed afresh."""
        got = self.model.lerp_views(start, end, weight)
        return got if got is not None else self.views(torch.lerp(start.pattern, end.pattern, weight))

    def other(self, x: LayerViews) -> LayerOperator:
        """The other layer's operator with this operator's input ``x`` (its :meth:`views`) held
        fixed: the next half-step of an alternating solver, its views reused."""
        other = Layer.BACK if self.layer is Layer.FRONT else Layer.FRONT
        return self.model.operator(other, x)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.stack([self.forward_views(self.views(p)) for p in x])

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return self.model.adjoint_views(self.layer, self.fixed, y)

    def adjoint_per_slice(self, y: torch.Tensor) -> torch.Tensor:
        """Each slice's ``F_n^T y_n`` for ``y`` ``(G, N, C, H, W)``: ``(G, N, C, h, w)`` (the
        printed Eq. 4's per-slice ratios)."""
        return self.model.adjoint_views(self.layer, self.fixed, y, per_slice=True)
