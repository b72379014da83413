"""The layers' geometry, the pupil samplings and what every eye shares (paper Sec. 3.4, Eq. 1-2).

:class:`LayerGeometry` places the two layers; :class:`PupilSampling` names the two eyes;
:class:`PupilSampler` is the one protocol both eyes implement (:mod:`.eq1`, :mod:`.accurate`),
which :class:`gazelayer.layers.StackModel` calls without asking which eye it holds;
:class:`LayerViews` is a layer's pattern with what an eye keeps of it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol

import torch

from gazelayer import cost, optics
from gazelayer.checks import image_tensor, real_number
from gazelayer.optics import DisplaySpec, EyeModel, Layer

__all__ = [
    "LayerGeometry",
    "PupilSampling",
    "PupilSampler",
    "LayerViews",
    "max_coc_px",
    "view_side",
    "chunk_elements",
    "fft_chunk_elements",
]


_F32, _F64, _C64 = 4, 8, 8  # bytes per float32, float64 and complex64 value (the samplers' footprints)


def chunk_elements(device) -> int:
    """Sampled values per ``grid_sample`` call on ``device`` (:data:`CPU_CHUNK_ELEMENTS` or
    :data:`DEVICE_CHUNK_ELEMENTS`)."""
    return cost.CPU_CHUNK_ELEMENTS if torch.device(device).type == "cpu" else cost.DEVICE_CHUNK_ELEMENTS


def fft_chunk_elements(device) -> int:
    """The accurate model's complex values per chunk of filtered views on ``device``
    (:data:`gazelayer.cost.CPU_FFT_CHUNK_ELEMENTS` or :data:`gazelayer.cost.DEVICE_CHUNK_ELEMENTS`)."""
    return cost.CPU_FFT_CHUNK_ELEMENTS if torch.device(device).type == "cpu" else cost.DEVICE_CHUNK_ELEMENTS


@dataclass(frozen=True)
class LayerGeometry:
    """Where the two layers' virtual images are and how the eye sees them (Sec. 3.4).

    Attributes:
        front_dpt: virtual-image distance of the front layer in dpt (>= 0).
        back_dpt: virtual-image distance of the back layer in dpt (>= 0).
        fov_rad: field of view of both layers across the width, in rad (> 0).
        eye: the viewer's eye (its ``pupil_m`` sets every circle of confusion).
    """

    front_dpt: float
    back_dpt: float
    fov_rad: float
    eye: EyeModel = field(default_factory=EyeModel)

    def __post_init__(self) -> None:
        object.__setattr__(self, "front_dpt", real_number("front_dpt", self.front_dpt, nonnegative=True))
        object.__setattr__(self, "back_dpt", real_number("back_dpt", self.back_dpt, nonnegative=True))
        object.__setattr__(self, "fov_rad", real_number("fov_rad", self.fov_rad, positive=True))
        if not isinstance(self.eye, EyeModel):
            raise ValueError(f"eye must be an EyeModel, got {type(self.eye).__name__}")

    @staticmethod
    def of(display: DisplaySpec, front_dpt: float, back_dpt: float) -> LayerGeometry:
        """The layers of ``display`` (its field and eye) at ``front_dpt`` and ``back_dpt`` (dpt)."""
        if not isinstance(display, DisplaySpec):
            raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
        return LayerGeometry(front_dpt, back_dpt, display.fov_rad, display.eye)

    @property
    def pupil_m(self) -> float:
        """The eye's pupil diameter in m."""
        return self.eye.pupil_m

    def depth_dpt(self, layer: Layer) -> float:
        """The virtual-image distance (dpt) of ``layer``."""
        return self.front_dpt if layer is Layer.FRONT else self.back_dpt


def _geometry(geometry) -> LayerGeometry:
    if not isinstance(geometry, LayerGeometry):
        raise ValueError(f"geometry must be a LayerGeometry, got {type(geometry).__name__}")
    return geometry


def _pitch_rad(shape_hw: tuple[int, int], retina_hw: tuple[int, int], fov_rad: float) -> float:
    """Smallest angular pixel pitch (rad) of a layer of ``shape_hw`` covering the retina's field."""
    fov_y = fov_rad * retina_hw[0] / retina_hw[1]
    return min(fov_rad / shape_hw[1], fov_y / shape_hw[0])


def max_coc_px(
    front_hw: tuple[int, int], back_hw: tuple[int, int], geometry: LayerGeometry, focus_dpt: float
) -> float:
    """The largest circle of confusion over both layers, in pixels of its own layer (Eq. 1), for
    layers of ``front_hw``/``back_hw`` pixels placed by ``geometry`` and an eye focused at
    ``focus_dpt`` (dpt)."""
    g = _geometry(geometry)
    focus = real_number("focus_dpt", focus_dpt, nonnegative=True)
    return max(
        optics.coc_px(g.front_dpt, focus, _pitch_rad(front_hw, back_hw, g.fov_rad), g.pupil_m),
        optics.coc_px(g.back_dpt, focus, _pitch_rad(back_hw, back_hw, g.fov_rad), g.pupil_m),
    )


def view_side(
    front_hw: tuple[int, int], back_hw: tuple[int, int], geometry: LayerGeometry, focus_dpt: float
) -> int:
    """Eq. 1's pupil-grid points per side for ``focus_dpt``: :func:`gazelayer.optics.pupil_side` of
    :func:`max_coc_px`. The views are ``optics.pupil_offsets_m(view_side(...), geometry.pupil_m)``."""
    return optics.pupil_side(max_coc_px(front_hw, back_hw, geometry, focus_dpt))


# ----------------------------------------------------------------------------------------------
# validation


def _check_pair(front: torch.Tensor, back: torch.Tensor) -> None:
    image_tensor("front", front, unit_range=True)
    image_tensor("back", back, unit_range=True)
    if front.shape[0] != back.shape[0]:
        raise ValueError(
            f"front and back must have the same channels, got {front.shape[0]} and {back.shape[0]}"
        )
    if front.device != back.device or front.dtype != back.dtype:
        raise ValueError(
            f"front and back must share device and dtype, got {front.device}/{front.dtype} "
            f"and {back.device}/{back.dtype}"
        )


def _check_n_side(n_side, name: str = "n_side") -> None:
    if n_side is not None and (isinstance(n_side, bool) or not (isinstance(n_side, int) and n_side >= 1)):
        raise ValueError(f"{name} must be a positive int or None, got {n_side!r}")


def _flat(x: torch.Tensor) -> bool:
    """Whether ``x`` ``(C, h, w)`` is constant in each channel (e.g. a transparent layer); the
    first row first, which settles it for almost every patterned layer."""
    first = x[:, :1, :1]
    return bool((x[:, 0] == first[:, 0]).all()) and bool((x == first).all())


def _focus_list(focus_dpt) -> list[float]:
    f = torch.as_tensor(focus_dpt, dtype=torch.float64)
    if f.ndim != 1 or f.numel() < 1:
        raise ValueError(f"focus_dpt must be a 1-D tensor (N,) with N >= 1, got shape {tuple(f.shape)}")
    vals = f.cpu().tolist()
    for v in vals:
        real_number("focus_dpt", v, nonnegative=True)
    return vals


class PupilSampling(enum.Enum):
    """How the forward model integrates over the pupil (issue 13)."""

    #: Pupil cells with exact transfer functions (see "the accurate model" in :mod:`gazelayer.layers.accurate`): the true disc
    #: through one layer at every defocus, the judging eye. The default.
    ACCURATE = "accurate"
    #: Eq. 1's grid of pupil points, each a bilinear shift (the paper's sampling): fast, but no blur
    #: at all below half a pixel of circle of confusion and a tent blur on top of the disc above.
    EQ1 = "eq1"


@dataclass(frozen=True, eq=False)
class LayerViews:
    """A layer's pattern and what an eye keeps of it (:meth:`PupilSampler.views`).

    Attributes:
        layer: which layer.
        pattern: the pattern ``(C, h, w)``.
        views: the accurate eye's kept views of the layer on the retina (its filtered views per
            slice, see :mod:`gazelayer.layers.accurate`: ``V + 1`` where both layers are blurred,
            one where only this one is, none where it is in focus or constant); ``None`` for
            Eq. 1's grid, which keeps nothing but the pattern.
    """

    layer: Layer
    pattern: torch.Tensor
    views: object | None


class PupilSampler(Protocol):
    """One eye's mean over the pupil for a whole focal stack (Eq. 2): what
    :class:`gazelayer.layers.StackModel` delegates to, the same calls for either eye.

    Patterns are ``front (C, h, w)`` and ``back (C, H, W)``; stacks ``(N, C, H, W)`` on the
    back grid; ``y`` of an adjoint ``(G, N, C, H, W)``, ``G`` stacks mapped back at once.
    """

    @property
    def n_views(self) -> tuple[int, ...]:
        """Per focus distance, the views the eye sums."""
        ...

    def perceive(self, front: torch.Tensor, back: torch.Tensor) -> torch.Tensor:
        """Retinal images ``(N, C, H, W)``."""
        ...

    def adjoint(self, layer: Layer, fixed: torch.Tensor, y: torch.Tensor, per_slice: bool) -> torch.Tensor:
        """``sum_n F_n^T y_n`` ``(G, C, h, w)``, or with ``per_slice`` ``(G, N, C, h, w)``, for
        ``layer``'s pattern with the other layer ``fixed``."""
        ...

    def views(self, layer: Layer, pattern: torch.Tensor) -> LayerViews:
        """``pattern``'s views, kept for :meth:`perceive_views` and :meth:`adjoint_views`."""
        ...

    def lerp_views(self, start: LayerViews, end: LayerViews, weight: float) -> LayerViews | None:
        """The views of ``lerp(start.pattern, end.pattern, weight)`` without a transform, or
        ``None`` where the eye cannot combine them."""
        ...

    def perceive_views(self, front: LayerViews, back: LayerViews) -> torch.Tensor:
        """:meth:`perceive` of two layers' :meth:`views`."""
        ...

    def adjoint_views(
        self, layer: Layer, fixed: LayerViews, y: torch.Tensor, per_slice: bool
    ) -> torch.Tensor:
        """:meth:`adjoint` with the fixed layer's :meth:`views`."""
        ...
