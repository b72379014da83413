"""The stack model (Eq. 2 for a whole focal stack), :func:`perceive` and the operators' factories.

:class:`StackModel` holds the layers' geometry, the grids and the focus distances and delegates
the mean over the pupil to its :attr:`StackModel.sampler`, one :class:`PupilSampler` per
:class:`PupilSampling` (:mod:`.eq1`, :mod:`.accurate`). :meth:`StackModel.perceive` accepts
tensors that require grad: its backward pass is the exact adjoint (:mod:`.autograd`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import torch

from gazelayer import cost
from gazelayer.checks import image_tensor, real_number, without_grad
from gazelayer.layers.accurate import AccurateSampler
from gazelayer.layers.autograd import perceive_function
from gazelayer.layers.eq1 import Eq1Sampler
from gazelayer.layers.geometry import (
    Layer,
    LayerGeometry,
    LayerViews,
    PupilSampler,
    PupilSampling,
    _check_n_side,
    _check_pair,
    _focus_list,
    _geometry,
)
from gazelayer.layers.operators import LayerOperator

__all__ = ["StackModel", "perceive", "perceive_stack", "front_operator", "back_operator"]

#: The eye behind each pupil sampling: its ``layout`` (pupil points and sides per slice) and its
#: constructor from a model.
_SAMPLERS: dict[PupilSampling, type] = {
    PupilSampling.EQ1: Eq1Sampler,
    PupilSampling.ACCURATE: AccurateSampler,
}
_BUILD: dict[PupilSampling, Callable[[StackModel], PupilSampler]] = {
    PupilSampling.EQ1: Eq1Sampler,
    PupilSampling.ACCURATE: AccurateSampler.for_model,
}


@dataclass(frozen=True, eq=False)
class StackModel:
    """Eq. 2 for a whole focal stack at fixed layer geometry and resolutions: the workhorse of
    :func:`perceive_stack`, :class:`LayerOperator` and :func:`gazelayer.decompose.ntf`; build it
    with :meth:`create`.

    With :attr:`PupilSampling.ACCURATE` (the default) each focus distance uses ``sides[n]`` pupil
    cells per side (:func:`cell_side`); the cells' transfer functions are computed once, on the
    model. With :attr:`PupilSampling.EQ1`, the pupil points of Eq. 1 as bilinear shifts, sampled
    in chunks of views of one slice (at most :func:`chunk_elements` sampled values per call).

    Attributes:
        geometry: the layers' distances, field and pupil.
        front_hw: front pattern ``(h, w)`` in pixels.
        back_hw: back pattern ``(H, W)`` in pixels (the retina's grid).
        focus_dpt: the ``N`` focus distances in dpt.
        offsets_m: per focus distance, its pupil points ``(M_n, 2)`` in m: Eq. 1's views, or the
            centroids of the accurate model's cells.
        sampling: the pupil integration.
        sides: per focus distance, pupil points or cells per side.
    """

    geometry: LayerGeometry
    front_hw: tuple[int, int]
    back_hw: tuple[int, int]
    focus_dpt: tuple[float, ...]
    offsets_m: tuple[torch.Tensor, ...]
    sampling: PupilSampling = PupilSampling.ACCURATE
    sides: tuple[int, ...] = ()

    @staticmethod
    def create(
        geometry: LayerGeometry,
        front_hw: tuple[int, int],
        back_hw: tuple[int, int],
        focus_dpt,
        n_side: int | None = None,
        *,
        max_views_side: int | None = None,
        sampling: PupilSampling = PupilSampling.ACCURATE,
        cell_px: float | None = None,
        device=None,
        dtype=torch.float32,
        max_bytes: int | None = None,
    ) -> StackModel:
        """The model for focus distances ``focus_dpt`` (``(N,)``, dpt).

        ``n_side`` fixes the pupil points (EQ1) or cells (ACCURATE) per side for every slice;
        by default Eq. 1 (:func:`view_side`) or :func:`cell_side` choose per slice.
        ``max_views_side`` caps that choice (an approximation for very large blurs: EQ1's views
        then shift the blurriest layer by more than half a pixel, ACCURATE's cells grow; a single
        layer stays exact with ACCURATE); it does not apply to ``n_side``. ``cell_px``: the
        cells' size for :func:`cell_side` (default :data:`CELL_PX`, the judging eye's).

        Before anything is allocated, the memory of one forward and one adjoint pass of three
        colour channels (:func:`gazelayer.cost.stack_model_cost`) is checked against ``max_bytes``
        (default :func:`gazelayer.cost.default_max_bytes`): :class:`gazelayer.errors.CostError`
        when it would not fit (layers far apart, huge blurs, very many slices).
        """
        geometry = _geometry(geometry)
        _check_n_side(n_side)
        _check_n_side(max_views_side, "max_views_side")
        if cell_px is not None:
            real_number("cell_px", cell_px, positive=True)
        if not isinstance(sampling, PupilSampling):
            raise ValueError(f"sampling must be a PupilSampling, got {sampling!r}")
        focus = tuple(_focus_list(focus_dpt))
        front_hw, back_hw = tuple(int(v) for v in front_hw), tuple(int(v) for v in back_hw)
        cost.check(
            cost.stack_model_cost(
                geometry,
                front_hw,
                back_hw,
                focus,
                accurate=sampling is PupilSampling.ACCURATE,
                cell_px=cell_px,
                n_side=n_side,
                max_views_side=max_views_side,
                device_type=torch.device(device if device is not None else "cpu").type,
            ),
            max_bytes,
        )
        offsets, sides = _SAMPLERS[sampling].layout(
            geometry, front_hw, back_hw, focus, n_side, max_views_side, cell_px, device, dtype
        )
        return StackModel(geometry, front_hw, back_hw, focus, offsets, sampling, sides)

    @functools.cached_property
    def sampler(self) -> PupilSampler:
        """The eye that takes the mean over the pupil (:class:`gazelayer.layers.eq1.Eq1Sampler`
        or :class:`gazelayer.layers.accurate.AccurateSampler`), built at its first use; whatever
        it precomputes (transfer functions, translation tables) is kept on it."""
        return _BUILD[self.sampling](self)

    @property
    def n_views(self) -> tuple[int, ...]:
        """Per focus distance, the views of the model: Eq. 1's pupil points, or the accurate
        model's cells plus its two residual views (1 with a layer in focus)."""
        return self.sampler.n_views

    def perceive(self, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        """Retinal images ``(N, C, H, W)`` of ``front`` ``(C, h, w)`` and ``back`` ``(C, H, W)``.

        Differentiable: where ``front`` or ``back`` requires grad (and autograd records), the
        result's backward pass is the exact adjoint of each layer's map (:meth:`adjoint`, with
        the other layer fixed; :func:`gazelayer.layers.autograd.perceive_function`)."""
        if torch.is_grad_enabled() and (front.requires_grad or back.requires_grad):
            return perceive_function(self, front, back)
        return self.sampler.perceive(front, back)

    def adjoint(
        self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, *, per_slice: bool = False
    ) -> torch.Tensor:
        """Adjoint of ``pattern of layer -> retinal images`` with the other layer ``fixed``.

        ``y`` is ``(G, N, C, H, W)``: ``G`` stacks mapped back at once, sharing the fixed layer's
        samples. Returns ``sum_n F_n^T y_n`` ``(G, C, h, w)``, or with ``per_slice`` each
        ``F_n^T y_n`` ``(G, N, C, h, w)`` (not itself differentiable: tensors that require grad
        are refused, :func:`gazelayer.checks.without_grad`).
        """
        without_grad("the adjoint", fixed=fixed, y=y)
        return self.sampler.adjoint(layer, fixed, y, per_slice)

    # -- kept views (the accurate eye's fast path for iterative solvers) -----------------------

    def layer_views(self, layer: Layer, pattern: torch.Tensor) -> LayerViews:
        """``pattern``'s views through every pupil cell of every slice, kept for
        :meth:`perceive_views` and :meth:`adjoint_views` (the accurate eye: one set of inverse
        FFTs per pattern instead of one per call; memory: about the views' count times the
        retina per layer). With Eq. 1's grid it only holds the pattern."""
        return self.sampler.views(layer, pattern)

    def lerp_views(self, start: LayerViews, end: LayerViews, weight: float) -> LayerViews | None:
        """The :meth:`layer_views` of ``start.pattern + weight (end.pattern - start.pattern)`` from
        the two sets of views, with no transform: every view is linear in the pattern (the
        same values to float rounding). ``None`` where they cannot be combined (Eq. 1's grid, a
        constant pattern's missing views, other layers); ``weight`` is any real number."""
        return self.sampler.lerp_views(start, end, weight)

    def perceive_views(self, front: LayerViews, back: LayerViews) -> torch.Tensor:
        """:meth:`perceive` of two :meth:`layer_views`."""
        return self.sampler.perceive_views(front, back)

    def adjoint_views(
        self, layer: Layer, fixed: LayerViews, y: torch.Tensor, *, per_slice: bool = False
    ) -> torch.Tensor:
        """:meth:`adjoint` with the fixed layer's :meth:`layer_views`."""
        return self.sampler.adjoint_views(layer, fixed, y, per_slice)

    def operator(self, layer: Layer, fixed) -> LayerOperator:
        """The :class:`LayerOperator` of ``layer``'s pattern with the other layer ``fixed``: a
        pattern ``(C, h, w)`` or its :meth:`layer_views` (kept, not recomputed)."""
        other = Layer.BACK if layer is Layer.FRONT else Layer.FRONT
        if not isinstance(fixed, LayerViews):
            fixed = self.layer_views(other, fixed)
        elif fixed.layer is not other:
            raise ValueError(
                f"fixed must be the views of the {other.value} layer, got the {fixed.layer.value}'s"
            )
        return LayerOperator(layer, fixed, self)


def perceive(
    front: torch.Tensor,
    back: torch.Tensor,
    geometry: LayerGeometry,
    focus_dpt: float,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    max_bytes: int | None = None,
) -> torch.Tensor:
    """Retinal image of an eye focused at ``focus_dpt`` looking through two layers (Eq. 1-2).

    Args:
        front: front pattern ``(C, h, w)``, transmittance in [0, 1], virtual image at
            ``geometry.front_dpt``.
        back: back pattern ``(C, H, W)`` in [0, 1] at ``geometry.back_dpt``; the retina uses its grid.
        geometry: the layers' distances (dpt), their field (rad) and the eye.
        focus_dpt: the eye's focus distance in dpt (>= 0).
        n_side: pupil cells (ACCURATE) or grid points (EQ1) per side; default
            :func:`cell_side` or :func:`view_side` (Eq. 1).
        sampling: :class:`PupilSampling`: the accurate eye (default) or Eq. 1's fast grid.
        max_bytes: the memory limit (:meth:`StackModel.create`; default
            :func:`gazelayer.cost.default_max_bytes`).

    Returns:
        The perceived image ``(C, H, W)``. With the accurate eye a transparent layer (all ones)
        gives the other layer blurred by the true disc of diameter ``pupil_m * |D - focus_dpt|``
        (:func:`gazelayer.render.disc_blur`; the front on the retina's grid after its
        resampling), and at ``focus_dpt == front_dpt`` the image is
        ``front (resampled) * disc_blur(back)``.
    """
    focus = real_number("focus_dpt", focus_dpt, nonnegative=True)
    return perceive_stack(
        front,
        back,
        geometry,
        torch.tensor([focus], dtype=torch.float64),
        n_side=n_side,
        sampling=sampling,
        max_bytes=max_bytes,
    )[0]


def perceive_stack(
    front: torch.Tensor,
    back: torch.Tensor,
    geometry: LayerGeometry,
    focus_dpt: torch.Tensor,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    max_bytes: int | None = None,
) -> torch.Tensor:
    """:func:`perceive` for every focus distance of ``focus_dpt`` ``(N,)`` (dpt): ``(N, C, H, W)``.

    Each focus distance uses its own number of cells or views unless ``n_side`` fixes it; the
    memory is checked against ``max_bytes`` first (:meth:`StackModel.create`).
    """
    _check_pair(front, back)
    model = StackModel.create(
        _geometry(geometry),
        front.shape[1:],
        back.shape[1:],
        focus_dpt,
        n_side,
        sampling=sampling,
        device=back.device,
        dtype=back.dtype,
        max_bytes=max_bytes,
    )
    return model.perceive(front, back)


def _operator(
    layer: Layer, fixed: torch.Tensor, pattern_shape, geometry, focus_dpt, n_side, sampling: PupilSampling
) -> LayerOperator:
    image_tensor("fixed", fixed)
    shape = tuple(int(s) for s in pattern_shape)
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"pattern shape must be (C, h, w), got {tuple(pattern_shape)}")
    if shape[0] != fixed.shape[0]:
        raise ValueError(
            f"pattern and fixed layer must have the same channels, got {shape[0]} and {fixed.shape[0]}"
        )
    focus = torch.as_tensor(focus_dpt, dtype=torch.float64).reshape(-1)
    front_hw, back_hw = (shape[1:], fixed.shape[1:]) if layer is Layer.FRONT else (fixed.shape[1:], shape[1:])
    model = StackModel.create(
        _geometry(geometry),
        front_hw,
        back_hw,
        focus,
        n_side,
        sampling=sampling,
        device=fixed.device,
        dtype=fixed.dtype,
    )
    return model.operator(layer, fixed)


def front_operator(
    back: torch.Tensor,
    front_shape: tuple[int, int, int],
    geometry: LayerGeometry,
    focus_dpt,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
) -> LayerOperator:
    """The map ``front (C, h, w) -> perceived stack (N, C, H, W)`` with ``back`` ``(C, H, W)`` fixed.

    ``focus_dpt`` is one distance or a tensor ``(N,)`` in dpt; other arguments as :func:`perceive`.
    """
    return _operator(Layer.FRONT, back, front_shape, geometry, focus_dpt, n_side, sampling)


def back_operator(
    front: torch.Tensor,
    back_shape: tuple[int, int, int],
    geometry: LayerGeometry,
    focus_dpt,
    *,
    n_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
) -> LayerOperator:
    """The map ``back (C, H, W) -> perceived stack (N, C, H, W)`` with ``front`` ``(C, h, w)`` fixed.

    ``focus_dpt`` is one distance or a tensor ``(N,)`` in dpt; other arguments as :func:`perceive`.
    """
    return _operator(Layer.BACK, front, back_shape, geometry, focus_dpt, n_side, sampling)
