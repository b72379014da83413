"""The linear operators of the panel-aligned log-domain system (paper Sec. 3.5, Eq. 5; see
:mod:`gazelayer.panel_aligned`): the disc blur ``C`` (:class:`DiscBlur`), the area resampling ``U``
and ``D`` between the grids (:class:`AreaUpsample`, :class:`AreaDownsample`), and the system that
composes them (:class:`PanelAlignedSystem`, built by :func:`panel_aligned_system` from a
:class:`gazelayer.layers.LayerGeometry`). Every operator is a
:class:`gazelayer.linop.LinearOperator`; transfer functions and index tables are kept on the
instance that computes them."""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from gazelayer import optics
from gazelayer.checks import real_number
from gazelayer.layers import LayerGeometry
from gazelayer.linop import Composition, LinearOperator
from gazelayer.opcache import OperatorCache

__all__ = [
    "Boundary",
    "DiscBlur",
    "AreaUpsample",
    "AreaDownsample",
    "PanelAlignedSystem",
    "panel_aligned_system",
    "mirror",
]


class Boundary(enum.Enum):
    """How the blur of Eq. 5-6 treats the image edges."""

    CIRCULAR = "circular"
    SYMMETRIC = "symmetric"


def mirror(x: torch.Tensor) -> torch.Tensor:
    """Half-sample symmetric extension to twice the size along both image axes."""
    x = torch.cat([x, x.flip(-1)], dim=-1)
    return torch.cat([x, x.flip(-2)], dim=-2)


def _mirror_adjoint(z: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """Adjoint of :func:`mirror`: fold the four quadrants ``(..., 2H, 2W)`` back onto ``(..., H, W)``."""
    h, w = hw
    z = z[..., :h, :] + z[..., h:, :].flip(-2)
    return z[..., :w] + z[..., w:].flip(-1)


@dataclass(frozen=True, eq=False)
class DiscBlur(LinearOperator):
    """Convolution of ``(C, H, W)`` images with the true pupil disc of ``diameter_px`` pixels (the
    ``C`` of the log-domain system): its transfer function
    :func:`gazelayer.optics.disc_transfer` -- the same disc as the renderer and the accurate
    forward model -- applied by FFT, edges per ``boundary``: ``CIRCULAR`` on the grid itself,
    ``SYMMETRIC`` on the half-sample mirror extension (twice the size per axis, cropped). The
    transfer function is computed once per device and dtype and kept on the instance.

    The adjoint applies the (real, even) transfer function to the zero-embedded image and folds the
    mirror extension back.
    """

    shape: tuple[int, int, int]
    diameter_px: float
    boundary: Boundary = Boundary.CIRCULAR
    _transfers: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        real_number("diameter_px", self.diameter_px, nonnegative=True)
        if not isinstance(self.boundary, Boundary):
            raise ValueError(f"boundary must be a Boundary, got {self.boundary!r}")

    @property
    def in_shape(self) -> tuple[int, ...]:
        return tuple(self.shape)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return tuple(self.shape)

    @property
    def _fft_hw(self) -> tuple[int, int]:
        h, w = self.shape[1:]
        return (h, w) if self.boundary is Boundary.CIRCULAR else (2 * h, 2 * w)

    def _transfer(self, like: torch.Tensor) -> torch.Tensor:
        key = (like.device, like.dtype)
        if key not in self._transfers:
            self._transfers[key] = optics.disc_transfer(
                self._fft_hw, self.diameter_px, device=like.device, dtype=like.dtype
            )
        return self._transfers[key]

    def _blur(self, x: torch.Tensor) -> torch.Tensor:
        return torch.fft.irfft2(torch.fft.rfft2(x) * self._transfer(x), s=self._fft_hw)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.diameter_px == 0:
            return x.clone()
        if self.boundary is Boundary.CIRCULAR:
            return self._blur(x)
        h, w = self.shape[1:]
        return self._blur(mirror(x))[..., :h, :w]

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        if self.diameter_px == 0:
            return y.clone()
        if self.boundary is Boundary.CIRCULAR:
            return self._blur(y)  # a real, even transfer function: self-adjoint
        h, w = self.shape[1:]
        return _mirror_adjoint(self._blur(F.pad(y, (0, w, 0, h))), (h, w))


def _area_weights(n_lo: int, n_hi: int) -> tuple[tuple[int, ...], tuple[int, ...], tuple[float, ...]]:
    """1-D area overlap of ``n_hi`` fine pixels with ``n_lo`` coarse ones over the same field:
    fine pixel ``I`` takes ``(1 - w1)`` of coarse pixel ``i0`` and ``w1`` of ``i1 = i0 + 1``.
    Exact integer arithmetic in units of ``1 / (n_lo n_hi)`` of the field."""
    i0s, i1s, w1s = [], [], []
    for i in range(n_hi):
        i0 = (i * n_lo) // n_hi
        over = (i + 1) * n_lo - (i0 + 1) * n_hi  # part of fine pixel i beyond coarse pixel i0
        w1 = max(0, over) / n_lo
        i0s.append(i0)
        i1s.append(min(i0 + 1, n_lo - 1))
        w1s.append(w1)
    return tuple(i0s), tuple(i1s), tuple(w1s)


def _check_grids(lo: tuple[int, int, int], hi: tuple[int, int, int]) -> None:
    if lo[0] != hi[0] or lo[1] > hi[1] or lo[2] > hi[2] or min(lo) < 1:
        raise ValueError(
            f"the front grid {lo} must have the back grid's channels and at most its pixels {hi}"
        )


@dataclass(frozen=True, eq=False)
class AreaUpsample(LinearOperator):
    """``U``: front grid ``(C, h, w)`` -> back grid ``(C, H, W)`` by area overlap (both grids cover
    the same field; pixel replication for an integer ratio). Rows sum to one. A non-integer
    ratio's index tables are kept on the instance."""

    front_shape: tuple[int, int, int]
    back_shape: tuple[int, int, int]
    _axes: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_grids(self.front_shape, self.back_shape)

    @property
    def in_shape(self) -> tuple[int, ...]:
        return tuple(self.front_shape)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return tuple(self.back_shape)

    def _axis(self, n_lo: int, n_hi: int, dim: int, like: torch.Tensor):
        key = (n_lo, n_hi, like.device, like.dtype)
        if key not in self._axes:
            i0, i1, w1 = _area_weights(n_lo, n_hi)
            self._axes[key] = (
                torch.tensor(i0, device=like.device),
                torch.tensor(i1, device=like.device),
                torch.tensor(w1, device=like.device, dtype=like.dtype),
            )
        i0, i1, w1 = self._axes[key]
        shape = [1] * like.ndim
        shape[dim] = n_hi
        return i0, i1, w1.reshape(shape)

    def _up_axis(self, x: torch.Tensor, dim: int, n_hi: int) -> torch.Tensor:
        n_lo = x.shape[dim]
        if n_lo == n_hi:
            return x
        if n_hi % n_lo == 0:  # integer ratio: pixel replication, exactly what the weights give
            return x.repeat_interleave(n_hi // n_lo, dim=dim)
        i0, i1, w1 = self._axis(n_lo, n_hi, dim, x)
        return x.index_select(dim, i0) * (1 - w1) + x.index_select(dim, i1) * w1

    def _up_axis_adjoint(self, y: torch.Tensor, dim: int, n_lo: int) -> torch.Tensor:
        n_hi = y.shape[dim]
        if n_lo == n_hi:
            return y
        if n_hi % n_lo == 0:  # integer ratio: the sum over each block of replicated pixels
            d = dim % y.ndim
            return y.unflatten(d, (n_lo, n_hi // n_lo)).sum(d + 1)
        i0, i1, w1 = self._axis(n_lo, n_hi, dim, y)
        shape = list(y.shape)
        shape[dim] = n_lo
        out = torch.zeros(shape, device=y.device, dtype=y.dtype)
        return out.index_add_(dim, i0, y * (1 - w1)).index_add_(dim, i1, y * w1)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._up_axis(self._up_axis(x, -2, self.back_shape[1]), -1, self.back_shape[2])

    def _adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return self._up_axis_adjoint(
            self._up_axis_adjoint(y, -2, self.front_shape[1]), -1, self.front_shape[2]
        )


@dataclass(frozen=True, eq=False)
class AreaDownsample(LinearOperator):
    """``D = (h w / H W) U^T``: back grid -> front grid, the area-weighted mean of the back pixels
    each front pixel covers (the left inverse of :class:`AreaUpsample` for an integer ratio)."""

    front_shape: tuple[int, int, int]
    back_shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        _check_grids(self.front_shape, self.back_shape)

    @functools.cached_property
    def _up(self) -> AreaUpsample:
        return AreaUpsample(self.front_shape, self.back_shape)

    @property
    def _scale(self) -> float:
        (_, h, w), (_, hh, ww) = self.front_shape, self.back_shape
        return (h * w) / (hh * ww)

    @property
    def in_shape(self) -> tuple[int, ...]:
        return tuple(self.back_shape)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return tuple(self.front_shape)

    def _forward(self, y: torch.Tensor) -> torch.Tensor:
        return self._up._adjoint(y) * self._scale

    def _adjoint(self, x: torch.Tensor) -> torch.Tensor:
        return self._up._forward(x) * self._scale


def _replication_gain(n_lo: int, n_hi: int) -> torch.Tensor:
    """``|G(K)|^2 / s^2`` on the ``n_hi``-point DFT axis, ``G`` the transfer of replicating each
    of ``n_lo`` pixels ``s = n_hi / n_lo`` times (``G(K) = sum_r exp(-2 pi i K r / n_hi)``): the
    Fejer kernel ``(sin(pi K / n_lo) / (s sin(pi K / n_hi)))^2``, 1 at ``K = 0``, float64."""
    s = n_hi // n_lo
    k = torch.arange(n_hi, dtype=torch.float64)
    den = s * torch.sin(math.pi * k / n_hi)
    gain = (torch.sin(math.pi * k / n_lo) / torch.where(k == 0, 1.0, den)) ** 2
    gain[0] = 1.0
    return gain


def _ab_transfer(c_full: torch.Tensor, front_hw: tuple[int, int]) -> torch.Tensor:
    """The transfer function of ``AB = D C^2 U`` on the circular front grid (``rfft2`` layout,
    real, in ``[0, 1]``) from the disc's ``c_full`` ``(H, W)`` (``fft2`` layout) for an integer
    resolution ratio ``(s_y, s_x) = (H / h, W / w)``: ``U`` replicates, so front frequency ``k``
    reaches the back frequencies ``k + j (h, w)`` with the gain ``G`` of
    :func:`_replication_gain`, and ``D = U^T / (s_y s_x)`` folds them back:
    ``t(k) = sum_j |G(k + j h)|^2 c(k + j h)^2 / (s_y s_x)^2`` (separable ``G``)."""
    (hh, ww), (h, w) = c_full.shape, front_hw
    sy, sx = hh // h, ww // w
    weighted = c_full**2 * _replication_gain(h, hh)[:, None] * _replication_gain(w, ww)[None, :]
    t = weighted.reshape(sy, h, sx, w).sum(dim=(0, 2))
    return t[:, : w // 2 + 1].clamp(0.0, 1.0).contiguous()


@dataclass(frozen=True)
class PanelAlignedSystem:
    """The log-domain system of Eq. 5 on given grids (see the module docstring).

    Attributes:
        front_shape: ``(C, h, w)`` of the front pattern.
        back_shape: ``(C, H, W)`` of the back pattern and the retina.
        diameter_px: the disc's diameter in back pixels, ``pupil_m |D1 - D2| / pitch_back``.
        boundary: edge handling of the blur.
    """

    front_shape: tuple[int, int, int]
    back_shape: tuple[int, int, int]
    diameter_px: float
    boundary: Boundary = Boundary.SYMMETRIC
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def memo(self, key, compute):
        """``compute()``, kept on this system under ``key`` (its transfer functions and the
        closed form's spectra per order, device and dtype): one system, built once per geometry,
        pays for them once."""
        if key not in self._memo:
            self._memo[key] = compute()
        return self._memo[key]

    def transfer64(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Circular transfer functions (``rfft2`` layout, real, float64 on the CPU) on this
        system's grids: the disc ``C`` on the back grid and ``AB`` on the front grid (from its
        impulse response at the origin; exact for an integer resolution ratio)."""
        return self.memo("transfer64", self._transfer64)

    def _transfer64(self) -> tuple[torch.Tensor, torch.Tensor]:
        (_, h, w), (_, hh, ww) = self.front_shape, self.back_shape
        if hh % h or ww % w:
            return self._transfer64_impulse()
        c_hat = optics.disc_transfer((hh, ww), self.diameter_px, dtype=torch.float64)
        # the disc is even along x: the other half of the fft2 layout mirrors the rfft2 one
        c_full = torch.cat([c_hat, c_hat[:, 1 : ww - ww // 2].flip(1)], dim=1)
        return c_hat, _ab_transfer(c_full, (h, w))

    def _transfer64_impulse(self) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`transfer64` from ``AB``'s response to the pixel at the origin, applied in
        space (any resolution ratio; for an integer one it equals :func:`_ab_transfer`)."""
        (_, h, w), (_, hh, ww) = self.front_shape, self.back_shape
        c_hat = optics.disc_transfer((hh, ww), self.diameter_px, dtype=torch.float64)
        circ = PanelAlignedSystem((1, h, w), (1, hh, ww), self.diameter_px, Boundary.CIRCULAR)
        delta = torch.zeros(1, h, w, dtype=torch.float64)
        delta[0, 0, 0] = 1.0
        t_hat = torch.fft.rfft2(circ.a.forward(circ.b.forward(delta))[0]).real.clamp(0.0, 1.0)
        return c_hat, t_hat

    @functools.cached_property
    def blur(self) -> DiscBlur:
        """``C``: the disc on the back grid."""
        return DiscBlur(self.back_shape, self.diameter_px, self.boundary)

    @functools.cached_property
    def up(self) -> AreaUpsample:
        """``U``: front grid -> back grid."""
        return AreaUpsample(self.front_shape, self.back_shape)

    @functools.cached_property
    def down(self) -> AreaDownsample:
        """``D``: back grid -> front grid."""
        return AreaDownsample(self.front_shape, self.back_shape)

    @functools.cached_property
    def a(self) -> Composition:
        """``c_{front,back} = D C``: the back pattern's blur seen on the front grid."""
        return Composition(self.down, self.blur)

    @functools.cached_property
    def b(self) -> Composition:
        """``c_{back,front} = C U``: the front pattern's blur seen on the back grid."""
        return Composition(self.blur, self.up)

    def render_log(self, x_front: torch.Tensor, x_back: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The log retinal images the system predicts for log-patterns ``x_front`` ``(C, h, w)`` and
        ``x_back`` ``(C, H, W)``: ``(U x_f + C x_b, x_b + C U x_f)``, both on the back grid."""
        return self.up.forward(x_front) + self.blur.forward(x_back), x_back + self.b.forward(x_front)


def panel_aligned_system(
    back_shape: tuple[int, int, int],
    geometry: LayerGeometry,
    front_px,
    boundary: Boundary = Boundary.SYMMETRIC,
    *,
    operators: OperatorCache | None = None,
) -> PanelAlignedSystem:
    """The log-domain system of Eq. 5 for the layers of ``geometry`` (front nearer:
    ``front_dpt >= back_dpt``; its field across the width of the back grid, its eye's pupil), the
    back grid ``back_shape = (C, H, W)`` and a front grid of ``front_px`` pixels across (int, or
    ``(h, w)``; :func:`gazelayer.optics.front_hw`, at most the back grid).

    With ``operators`` (a :class:`gazelayer.opcache.OperatorCache`) an equal system built before
    (the same grids, disc diameter and boundary) is returned from it, with the transfer functions
    and spectra already computed on it; a new one is kept there."""
    if not isinstance(geometry, LayerGeometry):
        raise ValueError(f"geometry must be a LayerGeometry, got {type(geometry).__name__}")
    if geometry.front_dpt < geometry.back_dpt:
        raise ValueError(
            f"front_dpt ({geometry.front_dpt}) must be >= back_dpt ({geometry.back_dpt}): the front layer is nearer"
        )
    if not isinstance(boundary, Boundary):
        raise ValueError(f"boundary must be a Boundary, got {boundary!r}")
    c, hh, ww = (int(s) for s in back_shape)
    h, w = optics.front_hw((hh, ww), front_px)
    if h > hh or w > ww:
        raise ValueError(f"front_px {(h, w)} must be at most the back grid {(hh, ww)}")
    if operators is not None and not isinstance(operators, OperatorCache):
        raise ValueError(f"operators must be an OperatorCache or None, got {type(operators).__name__}")
    diameter = optics.coc_px(geometry.front_dpt, geometry.back_dpt, geometry.fov_rad / ww, geometry.pupil_m)
    system = PanelAlignedSystem((c, h, w), (c, hh, ww), float(diameter), boundary)
    if operators is None:
        return system
    # the system is its own key: its equality and hash are its grids, diameter and boundary
    return operators.get(("panel_aligned_system", system), lambda: system)
