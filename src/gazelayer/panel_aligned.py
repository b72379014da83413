"""Panel-aligned decomposition (paper Sec. 3.5, Eq. 5-8): the transition mode and NTF initialiser.

When the focal stack holds just the two images focused on the two layers (``r_front`` at the
front layer's distance ``D1``, ``r_back`` at the back layer's ``D2``), the forward model has an
exact special case (docs/design.md "The optics" 2): focused on layer ``i`` the eye sees that layer
sharp and the other blurred by the pupil disc of angular diameter ``pupil_m * |D1 - D2|``,

    r_i = p_i * (c * p_j).

Taking logs and **moving the blur inside the log** -- ``log(c * p) ~= c * log(p)``, the paper's
approximation (exact for constant patterns; by Jensen's inequality it underestimates the log of a
blurred pattern) -- gives a linear system in the log-patterns ``x_i = log p_i``:

    log r_front = U x_front + C x_back        (retina on the back grid, H x W)
    log r_back  = x_back + C U x_front

Grids and resampling (docs/design.md: both layers cover the same field ``fov_rad``, the retina is the
back grid): ``x_back`` lives on the back grid ``(H, W)``, ``x_front`` on the front grid
``(h, w)``. ``C`` is the true disc of diameter ``pupil_m |D1 - D2| / pitch_back`` pixels on the back
grid, its transfer function :func:`gazelayer.optics.disc_transfer` applied by FFT (:class:`DiscBlur`)
-- the same disc as the renderer's ground truth and the accurate forward model's, so the three
agree (issue 13). ``U`` carries the
front grid onto the back grid by **area overlap** (each back pixel takes the front pixels it
overlaps, weighted by the overlap: for an integer ratio ``H = s h`` that is pixel replication, the
footprint of an LCD pixel), and ``D = (h w / H W) U^T`` is the area average back onto the front
grid; for an integer ratio ``D U = I`` exactly. The front equation is brought to the front grid
with ``D``, so the two coupling operators of Eq. 5 are

    c_{front,back} = A = D C     (back grid -> front grid)
    c_{back,front} = B = C U     (front grid -> back grid)

and Eq. 5 (Jacobi, from zero) reads, with ``rho = D log r_front``,

    x_front <- x_front + (rho         - x_front - A x_back ) / 2
    x_back  <- x_back  + (log r_back  - x_back  - B x_front) / 2.

(The forward model of :mod:`gazelayer.layers` resamples the front layer bilinearly before the eye
blurs it, in the same order as ``C U`` here; the area resampling is the log-domain model's own
choice. It keeps ``D U = I``, which the closed form and the consistency of the system rely on.)

Closed form (Eq. 6-7). With ``K = [[0, A], [B, 0]]`` the iteration is ``z <- (I - K) z / 2 + b / 2``,
so after ``m`` steps from zero ``z = sum_l (-1)^l c_l K^l b`` with
``c_l = 2^-m (2^m - sum_{mu<=l} binom(m, mu))`` (the probability that a fair coin shows more than
``l`` heads in ``m`` throws). Even powers carry ``eta_k = c_{2k-2}``, odd powers ``zeta_k = c_{2k-1}``:
exactly Eq. 7, and Eq. 8 is ``P(odd number of heads) = 1/2``. Sorting the powers of ``K``
(``(BA)^q B = B (AB)^q``):

    x_front = P_eta(AB) rho - P_zeta(AB) A log r_back
    x_back  = eta_1 log r_back + B [Q(AB) A log r_back - P_zeta(AB) rho]

with ``P_eta(t) = sum_k eta_k t^(k-1)``, ``P_zeta(t) = sum_k zeta_k t^(k-1)``,
``Q(t) = sum_{k>=2} eta_k t^(k-2)``. Eq. 6 as printed agrees: its first sum convolves ``r_i``
``k - 1`` times with each of ``c_ji`` and ``c_ij``, its second convolves ``r_j`` ``k`` times with
``c_ij`` and ``k - 1`` times with ``c_ji`` (our reading of its notation; tested against ``m``
steps of Eq. 5 for every order 1-12). ``AB = D C^2 U`` is shift-invariant on the front grid (for
an integer resolution ratio and circular boundaries), so its transfer function ``t`` is real in
``[0, 1]`` and the polynomials are evaluated per frequency: any order costs the same eight FFTs
(four on each grid).

Boundaries: :attr:`Boundary.CIRCULAR` wraps around. :attr:`Boundary.SYMMETRIC` (the default)
mirrors the images about the field's edges (half-sample symmetric: the edge pixel is repeated,
then the image runs backwards), close to the forward model's clamped edges for the few pixels a
disc reaches beyond them. The iteration pads each convolution accordingly; the closed form
mirror-extends the log targets to twice the size on both grids (the field's edges are pixel edges
of both grids, so the resampling commutes with the mirror), solves that periodic problem and
crops the original quarter -- which is exactly the symmetric iteration. That periodic, even
problem is diagonalised by the DCT-II of the original grids, so for an integer resolution ratio it
is solved there, at a quarter of the FFT area and without building the extension
(:func:`_log_closed_form_symmetric`).
(Clamped edges, ``replicate``, are not offered: no FFT diagonalises them, so the closed form could
only approximate such an iteration.)

Back to intensities: targets are clamped to ``[floor, 1]`` before the log (``floor`` =
:data:`LOG_FLOOR` = 1e-3 by default, so a black target gives ``log = -6.9``, never ``-inf``), the
log-patterns exponentiated and clamped to ``[0, 1]``. The paper follows this with a few NTF
iterations ("initialisation scheme"); :mod:`gazelayer.decompose` ranks above this module, so do it
there: ``front, back = panel_aligned_closed_form(...)`` then
``gazelayer.decompose.ntf(stack, focus_dpt, weights, front_dpt, back_dpt, front_px, fov_rad,
init=(front, back), max_iterations=k)``.
"""

from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from gazelayer import optics
from gazelayer.checks import image_tensor, real_number
from gazelayer.linop import LinearOperator

__all__ = [
    "Boundary",
    "LOG_FLOOR",
    "panel_aligned_weights",
    "DiscBlur",
    "AreaUpsample",
    "AreaDownsample",
    "Composition",
    "PanelAlignedSystem",
    "panel_aligned_system",
    "log_iterate",
    "log_closed_form",
    "panel_aligned_iterate",
    "panel_aligned_closed_form",
]

#: Default floor (intensity) the targets are clamped to before the log: ``log(1e-3) = -6.9``.
LOG_FLOOR = 1e-3


class Boundary(enum.Enum):
    """How the blur of Eq. 5-6 treats the image edges."""

    CIRCULAR = "circular"
    SYMMETRIC = "symmetric"


# ----------------------------------------------------------------------------------------------
# Eq. 7 weights


def panel_aligned_weights(m: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The weights ``(eta, zeta)`` of Eq. 7 for decomposition order ``m``, each ``(ceil(m/2),)``
    float64.

    ``eta_k = 2^-m (2^m - sum_{mu=0}^{2(k-1)} binom(m, mu))`` and
    ``zeta_k = 2^-m (2^m - sum_{mu=0}^{2k-1} binom(m, mu))``, computed with exact integers and one
    correctly rounded division each (no overflow for large ``m``). ``sum(eta - zeta) = 1/2``
    (Eq. 8).
    """
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise ValueError(f"m (the decomposition order) must be a positive int, got {m!r}")
    n = (m + 1) // 2
    total = 1 << m
    eta, zeta = [], []
    cum, comb = 0, 1  # running sum_{mu <= l} binom(m, mu) and binom(m, l)
    for l in range(2 * n):
        cum += comb
        comb = comb * (m - l) // (l + 1)
        (eta if l % 2 == 0 else zeta).append((total - cum) / total)
    return torch.tensor(eta, dtype=torch.float64), torch.tensor(zeta, dtype=torch.float64)


# ----------------------------------------------------------------------------------------------
# linear operators of the log-domain system


def _mirror_adjoint(z: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """Adjoint of :func:`_mirror`: fold the four quadrants ``(..., 2H, 2W)`` back onto ``(..., H, W)``."""
    h, w = hw
    z = z[..., :h, :] + z[..., h:, :].flip(-2)
    return z[..., :w] + z[..., w:].flip(-1)


@dataclass(frozen=True)
class DiscBlur:
    """Convolution of ``(C, H, W)`` images with the true pupil disc of ``diameter_px`` pixels (the
    ``C`` of the log-domain system): its transfer function
    :func:`gazelayer.optics.disc_transfer` -- the same disc as the renderer and the accurate
    forward model -- applied by FFT, edges per ``boundary``: ``CIRCULAR`` on the grid itself,
    ``SYMMETRIC`` on the half-sample mirror extension (twice the size per axis, cropped).

    Implements :class:`gazelayer.linop.LinearOperator`; ``adjoint`` applies the (real, even)
    transfer function to the zero-embedded image and folds the mirror extension back.
    """

    shape: tuple[int, int, int]
    diameter_px: float
    boundary: Boundary = Boundary.CIRCULAR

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

    def _blur(self, x: torch.Tensor) -> torch.Tensor:
        hw = self._fft_hw
        tf = optics.disc_transfer(hw, self.diameter_px, device=x.device, dtype=x.dtype)
        return torch.fft.irfft2(torch.fft.rfft2(x) * tf, s=hw)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.diameter_px == 0:
            return x.clone()
        if self.boundary is Boundary.CIRCULAR:
            return self._blur(x)
        h, w = self.shape[1:]
        return self._blur(_mirror(x))[..., :h, :w]

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        if self.diameter_px == 0:
            return y.clone()
        if self.boundary is Boundary.CIRCULAR:
            return self._blur(y)  # a real, even transfer function: self-adjoint
        h, w = self.shape[1:]
        return _mirror_adjoint(self._blur(F.pad(y, (0, w, 0, h))), (h, w))


@functools.lru_cache(maxsize=32)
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


@functools.lru_cache(maxsize=64)
def _axis_tensors(n_lo: int, n_hi: int, device: torch.device, dtype: torch.dtype):
    i0, i1, w1 = _area_weights(n_lo, n_hi)
    return (
        torch.tensor(i0, device=device),
        torch.tensor(i1, device=device),
        torch.tensor(w1, device=device, dtype=dtype),
    )


def _axis(n_lo: int, n_hi: int, dim: int, like: torch.Tensor):
    i0, i1, w1 = _axis_tensors(n_lo, n_hi, like.device, like.dtype)
    shape = [1] * like.ndim
    shape[dim] = n_hi
    return i0, i1, w1.reshape(shape)


def _up_axis(x: torch.Tensor, dim: int, n_hi: int) -> torch.Tensor:
    n_lo = x.shape[dim]
    if n_lo == n_hi:
        return x
    if n_hi % n_lo == 0:  # integer ratio: pixel replication, exactly what the weights give
        return x.repeat_interleave(n_hi // n_lo, dim=dim)
    i0, i1, w1 = _axis(n_lo, n_hi, dim, x)
    return x.index_select(dim, i0) * (1 - w1) + x.index_select(dim, i1) * w1


def _up_axis_adjoint(y: torch.Tensor, dim: int, n_lo: int) -> torch.Tensor:
    n_hi = y.shape[dim]
    if n_lo == n_hi:
        return y
    if n_hi % n_lo == 0:  # integer ratio: the sum over each block of replicated pixels
        d = dim % y.ndim
        return y.unflatten(d, (n_lo, n_hi // n_lo)).sum(d + 1)
    i0, i1, w1 = _axis(n_lo, n_hi, dim, y)
    shape = list(y.shape)
    shape[dim] = n_lo
    out = torch.zeros(shape, device=y.device, dtype=y.dtype)
    return out.index_add_(dim, i0, y * (1 - w1)).index_add_(dim, i1, y * w1)


def _check_grids(lo: tuple[int, int, int], hi: tuple[int, int, int]) -> None:
    if lo[0] != hi[0] or lo[1] > hi[1] or lo[2] > hi[2] or min(lo) < 1:
        raise ValueError(
            f"the front grid {lo} must have the back grid's channels and at most its pixels {hi}"
        )


@dataclass(frozen=True)
class AreaUpsample:
    """``U``: front grid ``(C, h, w)`` -> back grid ``(C, H, W)`` by area overlap (both grids cover
    the same field; pixel replication for an integer ratio). Rows sum to one."""

    front_shape: tuple[int, int, int]
    back_shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        _check_grids(self.front_shape, self.back_shape)

    @property
    def in_shape(self) -> tuple[int, ...]:
        return tuple(self.front_shape)

    @property
    def out_shape(self) -> tuple[int, ...]:
        return tuple(self.back_shape)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return _up_axis(_up_axis(x, -2, self.back_shape[1]), -1, self.back_shape[2])

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return _up_axis_adjoint(_up_axis_adjoint(y, -2, self.front_shape[1]), -1, self.front_shape[2])


@dataclass(frozen=True)
class AreaDownsample:
    """``D = (h w / H W) U^T``: back grid -> front grid, the area-weighted mean of the back pixels
    each front pixel covers (the left inverse of :class:`AreaUpsample` for an integer ratio)."""

    front_shape: tuple[int, int, int]
    back_shape: tuple[int, int, int]

    def __post_init__(self) -> None:
        _check_grids(self.front_shape, self.back_shape)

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

    def forward(self, y: torch.Tensor) -> torch.Tensor:
        return AreaUpsample(self.front_shape, self.back_shape).adjoint(y) * self._scale

    def adjoint(self, x: torch.Tensor) -> torch.Tensor:
        return AreaUpsample(self.front_shape, self.back_shape).forward(x) * self._scale


@dataclass(frozen=True)
class Composition:
    """``outer o inner`` of two linear operators; its adjoint is ``inner^T o outer^T``."""

    outer: LinearOperator
    inner: LinearOperator

    def __post_init__(self) -> None:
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

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.outer.forward(self.inner.forward(x))

    def adjoint(self, y: torch.Tensor) -> torch.Tensor:
        return self.inner.adjoint(self.outer.adjoint(y))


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


def _hw(front_px, back_hw: tuple[int, int]) -> tuple[int, int]:
    if isinstance(front_px, bool):
        raise ValueError(f"front_px must be an int or (h, w), got {front_px!r}")
    if isinstance(front_px, int):
        hw = (max(1, round(front_px * back_hw[0] / back_hw[1])), front_px)
    elif (
        isinstance(front_px, (tuple, list))
        and len(front_px) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in front_px)
    ):
        hw = (front_px[0], front_px[1])
    else:
        raise ValueError(f"front_px must be an int or (h, w), got {front_px!r}")
    if min(hw) < 1 or hw[0] > back_hw[0] or hw[1] > back_hw[1]:
        raise ValueError(f"front_px {hw} must be positive and at most the back grid {back_hw}")
    return hw


def panel_aligned_system(
    back_shape: tuple[int, int, int],
    front_dpt: float,
    back_dpt: float,
    fov_rad: float,
    front_px,
    pupil_m: float = 4e-3,
    boundary: Boundary = Boundary.SYMMETRIC,
) -> PanelAlignedSystem:
    """The log-domain system of Eq. 5 for layers at ``front_dpt`` and ``back_dpt`` (dpt, front
    nearer: ``front_dpt >= back_dpt >= 0``), a field ``fov_rad`` (rad) across the width of the back
    grid ``back_shape = (C, H, W)``, a front grid of ``front_px`` pixels across (int, or ``(h, w)``)
    and a pupil of ``pupil_m`` metres."""
    front_dpt = real_number("front_dpt", front_dpt, nonnegative=True)
    back_dpt = real_number("back_dpt", back_dpt, nonnegative=True)
    if front_dpt < back_dpt:
        raise ValueError(
            f"front_dpt ({front_dpt}) must be >= back_dpt ({back_dpt}): the front layer is nearer"
        )
    fov_rad = real_number("fov_rad", fov_rad, positive=True)
    pupil_m = real_number("pupil_m", pupil_m, positive=True)
    if not isinstance(boundary, Boundary):
        raise ValueError(f"boundary must be a Boundary, got {boundary!r}")
    c, hh, ww = (int(s) for s in back_shape)
    h, w = _hw(front_px, (hh, ww))
    diameter = optics.coc_px(front_dpt, back_dpt, fov_rad / ww, pupil_m)
    return PanelAlignedSystem((c, h, w), (c, hh, ww), float(diameter), boundary)


# ----------------------------------------------------------------------------------------------
# solvers in the log domain


def log_iterate(
    system: PanelAlignedSystem,
    log_front: torch.Tensor,
    log_back: torch.Tensor,
    steps: int,
    *,
    clamp_below: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``steps`` Jacobi steps of Eq. 5 from zero with spatial convolutions.

    ``log_front``/``log_back`` are the log targets ``(C, H, W)`` on the back grid. With
    ``clamp_below`` (a log value, e.g. ``log(floor)``) each step clamps the log-patterns to
    ``[clamp_below, 0]`` (patterns in ``[floor, 1]``); by default nothing is clamped, which is the
    iteration Eq. 6 sums in closed form. Returns ``(x_front (C, h, w), x_back (C, H, W))``.
    """
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"steps must be an int >= 0, got {steps!r}")
    rho = system.down.forward(log_front)
    xf = torch.zeros_like(rho)
    xb = torch.zeros_like(log_back)
    for _ in range(steps):
        xf, xb = (
            xf + 0.5 * (rho - xf - system.a.forward(xb)),
            xb + 0.5 * (log_back - xb - system.b.forward(xf)),
        )
        if clamp_below is not None:
            xf, xb = xf.clamp(clamp_below, 0.0), xb.clamp(clamp_below, 0.0)
    return xf, xb


@functools.lru_cache(maxsize=4)
def _transfer64(back_hw: tuple[int, int], front_hw: tuple[int, int], diameter_px: float):
    """Circular transfer functions (rfft2 layout, real, float64 on the CPU): the disc ``C`` on the
    back grid and ``AB`` on the front grid (from its impulse response at the origin)."""
    hh, ww = back_hw
    c_hat = optics.disc_transfer((hh, ww), diameter_px, dtype=torch.float64)
    sys = PanelAlignedSystem((1, *front_hw), (1, hh, ww), diameter_px, Boundary.CIRCULAR)
    delta = torch.zeros(1, *front_hw, dtype=torch.float64)
    delta[0, 0, 0] = 1.0
    t_hat = torch.fft.rfft2(sys.a.forward(sys.b.forward(delta))[0]).real.clamp(0.0, 1.0)
    return c_hat, t_hat


def _horner(coefs: list[float], t: torch.Tensor) -> torch.Tensor:
    out = torch.zeros_like(t)
    for c in reversed(coefs):
        out = out * t + c
    return out


@functools.lru_cache(maxsize=8)
def _spectra(
    back_hw: tuple[int, int],
    front_hw: tuple[int, int],
    diameter_px: float,
    order: int,
    device: torch.device,
    dtype: torch.dtype,
) -> tuple[torch.Tensor, ...]:
    """``C`` on the back grid and ``P_eta(AB), P_zeta(AB), Q(AB)`` on the front grid, evaluated in
    float64 and cached per geometry and order: a call then costs only its FFTs."""
    c_hat, t_hat = _transfer64(back_hw, front_hw, diameter_px)
    eta, zeta = (v.tolist() for v in panel_aligned_weights(order))
    polys = (_horner(eta, t_hat), _horner(zeta, t_hat), _horner(eta[1:], t_hat))
    return tuple(v.to(device=device, dtype=dtype) for v in (c_hat, *polys))


@functools.lru_cache(maxsize=8)
def _spectra_dct(
    back_hw: tuple[int, int],
    front_hw: tuple[int, int],
    diameter_px: float,
    order: int,
    device: torch.device,
    dtype: torch.dtype,
) -> tuple[torch.Tensor, ...]:
    """:func:`_spectra` of the mirror-extended grids (twice the size per axis) at the frequencies
    of the DCT-II of the original grids (the first half of each axis): the symmetric problem's
    transfer functions, ``C`` ``(H, W)`` and the three polynomials ``(h, w)``."""
    (hh, ww), (h, w) = back_hw, front_hw
    c_hat, *polys = _spectra((2 * hh, 2 * ww), (2 * h, 2 * w), diameter_px, order, device, dtype)
    return (c_hat[:hh, :ww].contiguous(), *(v[:h, :w].contiguous() for v in polys))


@functools.lru_cache(maxsize=32)
def _dct_twiddle(
    n: int, scale: float, device: torch.device, dtype: torch.dtype
) -> tuple[torch.Tensor, torch.Tensor]:
    """``scale cos`` and ``scale sin`` of ``pi k / 2N`` for ``k = 0 .. N // 2``."""
    theta = math.pi * torch.arange(n // 2 + 1, dtype=torch.float64) / (2 * n)
    return (scale * theta.cos()).to(device=device, dtype=dtype), (scale * theta.sin()).to(
        device=device, dtype=dtype
    )


def _every(x: torch.Tensor, dim: int, start: int) -> torch.Tensor:
    """``x`` at indices ``start, start + 2, ...`` along ``dim`` (a view)."""
    index = [slice(None)] * x.ndim
    index[dim] = slice(start, None, 2)
    return x[tuple(index)]


def _dct(x: torch.Tensor, dim: int) -> torch.Tensor:
    """Unnormalised DCT-II along ``dim`` (Makhoul's reordering and one real FFT of the same length):
    ``X_k = 2 sum_n x_n cos(pi k (2n + 1) / 2N)``, the spectrum of the half-sample symmetric
    extension (length ``2N``) at its first ``N`` frequencies, up to the phase ``exp(i pi k / 2N)``.
    A real transfer function applied there and :func:`_idct` therefore equal the circular
    convolution of the mirror-extended signal, cropped. With ``z = rfft(v) exp(-i pi k / 2N)``,
    ``X_k = 2 Re z_k`` and ``X_{N-k} = -2 Im z_k``, in real arithmetic."""
    n = x.shape[dim]
    v = torch.cat([_every(x, dim, 0), _every(x, dim, 1).flip(dim)], dim=dim)
    z = torch.view_as_real(torch.fft.rfft(v, dim=dim))
    re, im = z[..., 0], z[..., 1]
    cos2, sin2 = (_along(t, dim, x.ndim) for t in _dct_twiddle(n, 2.0, x.device, x.dtype))
    head = torch.addcmul(re * cos2, im, sin2)
    tail = torch.addcmul(re * sin2, im, cos2, value=-1.0)  # X_{N-k} = -2 Im z_k
    return torch.cat([head, tail.narrow(dim, 1, (n + 1) // 2 - 1).flip(dim)], dim=dim)


def _idct(big_x: torch.Tensor, dim: int) -> torch.Tensor:
    """Inverse of :func:`_dct` along ``dim``: ``V_k = exp(i pi k / 2N) (X_k - i X_{N-k}) / 2`` for
    ``k <= N // 2`` (``X_N = 0``), ``v = irfft(V)``, undo the reordering."""
    n = big_x.shape[dim]
    m = n // 2 + 1
    head = big_x.narrow(dim, 0, m)
    tail = torch.cat(
        [torch.zeros_like(big_x.narrow(dim, 0, 1)), big_x.narrow(dim, n - m + 1, m - 1).flip(dim)], dim=dim
    )  # X_{N-k}
    cos, sin = (_along(t, dim, big_x.ndim) for t in _dct_twiddle(n, 0.5, big_x.device, big_x.dtype))
    spec = torch.complex(
        torch.addcmul(head * cos, tail, sin), torch.addcmul(head * sin, tail, cos, value=-1.0)
    )
    v = torch.fft.irfft(spec, n=n, dim=dim)
    half = (n + 1) // 2
    x = torch.empty_like(v)
    _every(x, dim, 0).copy_(v.narrow(dim, 0, half))
    _every(x, dim, 1).copy_(v.narrow(dim, half, n - half).flip(dim))
    return x


def _dct2(x: torch.Tensor) -> torch.Tensor:
    return _dct(_dct(x, -1), -2)


def _idct2(x: torch.Tensor) -> torch.Tensor:
    return _idct(_idct(x, -2), -1)


@functools.lru_cache(maxsize=32)
def _replication_dct(n: int, ratio: int, device: torch.device, dtype: torch.dtype):
    """Pixel replication by ``ratio`` (``n -> ratio n`` samples) in the domain of :func:`_dct`:
    ``X_k = g_k E_k`` with ``g_k = sum_r cos(pi k (2r + 1 - ratio) / (2 ratio n))`` (the block's
    mean of the finer cosine) and ``E`` the DCT-II ``Y`` of length ``n`` continued beyond ``n`` by
    its symmetries, ``Y_n = 0``, ``Y_{2n - k} = -Y_k``, ``Y_{k + 2n} = -Y_k`` (:func:`_continue`).
    Returns ``g`` and the weights of the adjoint map, the area mean ``D = U^T / ratio``:
    ``(1 / ratio^2) L_n g^T L_{ratio n}^{-1}`` with ``L = diag(2, 1, 1, ...)`` (the squared norms of
    the unnormalised DCT-II rows, over ``2N``), as ``(g / L_{ratio n}, L_n / ratio^2)``."""
    k = torch.arange(ratio * n, dtype=torch.float64)
    g = sum(torch.cos(math.pi * k * (2 * r + 1 - ratio) / (2 * ratio * n)) for r in range(ratio))
    lam_hi = torch.ones(ratio * n, dtype=torch.float64)
    lam_hi[0] = 2.0
    lam_lo = torch.ones(n, dtype=torch.float64)
    lam_lo[0] = 2.0
    return tuple(v.to(device=device, dtype=dtype) for v in (g, g / lam_hi, lam_lo / ratio**2))


def _along(v: torch.Tensor, dim: int, ndim: int) -> torch.Tensor:
    shape = [1] * ndim
    shape[dim] = v.shape[0]
    return v.reshape(shape)


def _continue(y: torch.Tensor, dim: int, n_hi: int) -> torch.Tensor:
    """The DCT-II ``y`` (length ``n`` along ``dim``) continued to ``n_hi`` frequencies by its
    symmetries (see :func:`_replication_dct`): blocks ``[Y_0..Y_{n-1}, 0, -Y_{n-1}..-Y_1]``, every
    other block of ``2n`` negated."""
    n = y.shape[dim]
    period = torch.cat(
        [y, torch.zeros_like(y.narrow(dim, 0, 1)), -y.narrow(dim, 1, n - 1).flip(dim)], dim=dim
    )
    reps = -(-n_hi // (2 * n))
    if reps > 1:
        period = torch.cat([period if b % 2 == 0 else -period for b in range(reps)], dim=dim)
    return period.narrow(dim, 0, n_hi)


def _fold(x: torch.Tensor, dim: int, n: int) -> torch.Tensor:
    """Adjoint of :func:`_continue`: ``n_hi`` continued frequencies summed back onto the ``n``
    they came from."""
    n_hi = x.shape[dim]
    shape = list(x.shape)
    shape[dim] = n
    out = x.new_zeros(shape)
    for b, start in enumerate(range(0, n_hi, 2 * n)):
        sign = 1.0 if b % 2 == 0 else -1.0
        length = min(2 * n, n_hi - start)
        head = min(n, length)
        out.narrow(dim, 0, head).add_(x.narrow(dim, start, head), alpha=sign)
        tail = length - n - 1  # frequencies 2n - k of this block, k = n - 1 down to n - tail
        if tail > 0:
            out.narrow(dim, n - tail, tail).add_(x.narrow(dim, start + n + 1, tail).flip(dim), alpha=-sign)
    return out


def _replicate_dct(y: torch.Tensor, dim: int, n_hi: int) -> torch.Tensor:
    """:func:`_up_axis` (integer ratio) of a signal given by its :func:`_dct` along ``dim``."""
    n = y.shape[dim]
    if n == n_hi:
        return y
    g, _, _ = _replication_dct(n, n_hi // n, y.device, y.dtype)
    return _continue(y, dim, n_hi) * _along(g, dim, y.ndim)


def _area_mean_dct(x: torch.Tensor, dim: int, n_lo: int) -> torch.Tensor:
    """The area mean (``D``, integer ratio) of a signal given by its :func:`_dct` along ``dim``."""
    n_hi = x.shape[dim]
    if n_lo == n_hi:
        return x
    _, weight, scale = _replication_dct(n_lo, n_hi // n_lo, x.device, x.dtype)
    return _fold(x * _along(weight, dim, x.ndim), dim, n_lo) * _along(scale, dim, x.ndim)


def _log_closed_form_symmetric(
    system: PanelAlignedSystem, log_front: torch.Tensor, log_back: torch.Tensor, order: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The symmetric-edge closed form for an integer resolution ratio, without building the mirror
    extension: every "FFT, multiply, inverse FFT" of the extended (periodic, even) problem is a
    DCT-II, the same multiplication on the first half of the frequencies and an inverse DCT on the
    original grid (a quarter of the FFT area); ``U`` and ``D`` (which commute with the mirror) are
    applied in that domain too, so the whole solve costs two DCTs and one inverse DCT on the back
    grid and one inverse DCT on the front grid."""
    (_, h, w), (_, hh, ww) = system.front_shape, system.back_shape
    c_hat, p_eta, p_zeta, q = _spectra_dct(
        (hh, ww), (h, w), system.diameter_px, order, log_back.device, log_back.dtype
    )
    eta_1 = 1.0 - 0.5**order

    def down(x: torch.Tensor) -> torch.Tensor:
        return _area_mean_dct(_area_mean_dct(x, -2, h), -1, w)

    def up(x: torch.Tensor) -> torch.Tensor:
        return _replicate_dct(_replicate_dct(x, -2, hh), -1, ww)

    rho_hat = _dct2(system.down.forward(log_front))  # D in space: one transform on the small grid
    a_hat = down(_dct2(log_back) * c_hat)
    x_front = _idct2(p_eta * rho_hat - p_zeta * a_hat)
    y_hat = q * a_hat - p_zeta * rho_hat
    return x_front, _idct2(c_hat * up(y_hat)).add_(log_back, alpha=eta_1)


def _mirror(x: torch.Tensor) -> torch.Tensor:
    """Half-sample symmetric extension to twice the size along both image axes."""
    x = torch.cat([x, x.flip(-1)], dim=-1)
    return torch.cat([x, x.flip(-2)], dim=-2)


def log_closed_form(
    system: PanelAlignedSystem, log_front: torch.Tensor, log_back: torch.Tensor, order: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 6 with the weights of Eq. 7, evaluated in the Fourier domain (see the module docstring).

    Equals :func:`log_iterate` with ``steps=order`` and the same boundary (to float rounding when
    the back resolution is an integer multiple of the front's; for other ratios ``AB`` is not
    shift-invariant on the front grid and is replaced by its response to the pixel at the
    origin, an approximation). Symmetric edges solve the mirror-extended problem (twice the size
    per axis, cropped): through DCTs of the original grids for an integer ratio, else on the
    extension itself. Returns ``(x_front (C, h, w), x_back (C, H, W))``.
    """
    (_, h, w), (_, hh, ww) = system.front_shape, system.back_shape
    if system.boundary is Boundary.SYMMETRIC:
        if hh % h == 0 and ww % w == 0:
            return _log_closed_form_symmetric(system, log_front, log_back, order)
        log_front, log_back = _mirror(log_front), _mirror(log_back)  # AB not shift-invariant: no DCT
    c, bh, bw = log_back.shape
    fh, fw = h * (bh // hh), w * (bw // ww)
    circ = PanelAlignedSystem((c, fh, fw), (c, bh, bw), system.diameter_px, Boundary.CIRCULAR)
    c_hat, p_eta, p_zeta, q = _spectra(
        (bh, bw), (fh, fw), system.diameter_px, order, log_back.device, log_back.dtype
    )
    eta_1 = 1.0 - 0.5**order

    def blur(x: torch.Tensor) -> torch.Tensor:
        return torch.fft.irfft2(torch.fft.rfft2(x) * c_hat, s=(bh, bw))

    rho_hat = torch.fft.rfft2(circ.down.forward(log_front))
    a_hat = torch.fft.rfft2(circ.down.forward(blur(log_back)))
    x_front = torch.fft.irfft2(p_eta * rho_hat - p_zeta * a_hat, s=(fh, fw))
    y = torch.fft.irfft2(q * a_hat - p_zeta * rho_hat, s=(fh, fw))
    x_back = eta_1 * log_back + blur(circ.up.forward(y))
    return x_front[:, :h, :w], x_back[:, :hh, :ww]


# ----------------------------------------------------------------------------------------------
# public entry points in intensities


def _check_targets(r_front, r_back) -> None:
    image_tensor("r_front", r_front, unit_range=True, range_tol=1e-4)
    image_tensor("r_back", r_back, unit_range=True, range_tol=1e-4)
    if r_front.shape != r_back.shape or r_front.device != r_back.device or r_front.dtype != r_back.dtype:
        raise ValueError(
            f"r_front and r_back must share shape, device and dtype, got {tuple(r_front.shape)} "
            f"{r_front.device} {r_front.dtype} and {tuple(r_back.shape)} {r_back.device} {r_back.dtype}"
        )


def _prepare(r_front, r_back, front_dpt, back_dpt, fov_rad, front_px, pupil_m, boundary, floor):
    _check_targets(r_front, r_back)
    if not (isinstance(floor, (int, float)) and 0 < floor < 1):
        raise ValueError(f"floor must lie in (0, 1), got {floor!r}")
    system = panel_aligned_system(
        tuple(r_back.shape), front_dpt, back_dpt, fov_rad, front_px, pupil_m, boundary
    )
    return system, r_front.clamp(floor, 1.0).log_(), r_back.clamp(floor, 1.0).log_()


def _intensities(x_front: torch.Tensor, x_back: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return x_front.exp().clamp_(0.0, 1.0), x_back.exp().clamp_(0.0, 1.0)


def panel_aligned_iterate(
    r_front: torch.Tensor,
    r_back: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    fov_rad: float,
    front_px,
    *,
    pupil_m: float = 4e-3,
    steps: int = 10,
    boundary: Boundary = Boundary.SYMMETRIC,
    floor: float = LOG_FLOOR,
    clamp_steps: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Panel-aligned decomposition by ``steps`` iterations of Eq. 5 from zero (Sec. 3.5).

    Args:
        r_front: target retinal image focused at the front layer, ``(C, H, W)`` in [0, 1], on the
            back grid.
        r_back: target retinal image focused at the back layer, ``(C, H, W)`` in [0, 1].
        front_dpt: front layer's virtual-image distance in dpt (the nearer, ``>= back_dpt``).
        back_dpt: back layer's virtual-image distance in dpt (``>= 0``).
        fov_rad: field of both layers across the width in rad.
        front_px: front-panel pixels across (int, height scaled by ``H / W``) or ``(h, w)``.
        pupil_m: pupil diameter in metres.
        steps: number of Jacobi steps ``m`` (the decomposition order).
        boundary: edge handling of the blur (:class:`Boundary`).
        floor: targets are clamped to ``[floor, 1]`` before the log.
        clamp_steps: clamp the patterns to ``[floor, 1]`` after every step (not what Eq. 6 sums).

    Returns:
        ``(front (C, h, w), back (C, H, W))``: transmittances in [0, 1].
    """
    system, lf, lb = _prepare(
        r_front, r_back, front_dpt, back_dpt, fov_rad, front_px, pupil_m, boundary, floor
    )
    clamp = math.log(floor) if clamp_steps else None
    return _intensities(*log_iterate(system, lf, lb, steps, clamp_below=clamp))


def panel_aligned_closed_form(
    r_front: torch.Tensor,
    r_back: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    fov_rad: float,
    front_px,
    *,
    pupil_m: float = 4e-3,
    order: int = 10,
    boundary: Boundary = Boundary.SYMMETRIC,
    floor: float = LOG_FLOOR,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Panel-aligned decomposition in closed form: Eq. 6 with Eq. 7's weights, in the Fourier
    domain, so that every ``order`` costs the same eight FFTs (Sec. 3.5).

    Arguments as :func:`panel_aligned_iterate` (``order`` = its ``steps``); it equals that
    iteration with the same boundary (see :func:`log_closed_form`).
    The paper's m = 10 is the default. To refine with NTF, pass the
    result as ``init=(front, back)`` to :func:`gazelayer.decompose.ntf`.

    Returns:
        ``(front (C, h, w), back (C, H, W))``: transmittances in [0, 1].
    """
    system, lf, lb = _prepare(
        r_front, r_back, front_dpt, back_dpt, fov_rad, front_px, pupil_m, boundary, floor
    )
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ValueError(f"order must be a positive int, got {order!r}")
    return _intensities(*log_closed_form(system, lf, lb, order))
