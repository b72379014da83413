"""Optics of the eye, the panels and the magnifier (paper Sec. 3.3, 3.4 Eq. 1, 4; docs/design.md "The optics").

Conventions (binding, see docs/design.md):

* depth is in diopters (``*_dpt``), 0 dpt is optical infinity, larger is nearer;
* lateral position is paraxial visual angle from the pupil centre in radians (``*_rad``);
* a panel's virtual image is ``n_px`` pixels across ``fov_rad``; pixel ``i`` is centred at
  ``((i + 0.5) / n_px - 0.5) * fov_rad`` (:func:`pixel_centres_rad`).

A ray through pupil point ``u`` (m) that reaches retinal angle ``x`` (rad) of an eye focused at
``D_f`` crosses the plane at depth ``D`` at angle ``x + u (D - D_f)``; a point at ``D`` therefore
blurs into a uniform disc of angular diameter ``pupil_m * |D - D_f|`` (:func:`coc_rad`).

The true disc, the one defocus PSF every judged image uses. Its transfer function is ``2 J1(x) / x`` with ``x = pi rho c`` (``rho``
in cycles per pixel, ``c`` the diameter in pixels; :func:`disc_mtf`). The renderer and the
accurate forward model apply it in the Fourier domain of a replicate-padded image
(:func:`disc_transfer`, :func:`fft_length`, :func:`blur_margin_px`), exactly for every frequency
whose components along both axes are at most :data:`EXACT_BAND_CPP` = 0.3 cycles per pixel, for
every diameter down to zero: contrast falls continuously from exactly 1, with no dead zone and no
interpolation blur. Above that band the frequency is *warped* (:func:`transfer_frequencies`): the
transfer function is evaluated at a frequency that bends smoothly into a plateau at the Nyquist
limit, so that it is smooth on the whole periodic frequency grid. Measured alternatives, and why
not them: the plain transfer function cut at Nyquist has a kink there, so its spatial kernel rings
with tails decaying like ``1 / r^2`` (a point's second moment does not converge: the
area-equivalent diameter of a 1 px disc came out 0.0-1.4 px depending on the window); exact
pixel-area coverage of the disc adds a pixel-box blur (``sinc(0.3) = 0.86`` at 0.3 cycles per
pixel) and has its own dead zone below 1 px. With the warp the point spread function sums to
exactly 1, has exactly the disc's second moment ``c^2 / 8`` (area-equivalent diameter ``c``), and
its tails fall below 5e-5 of the total within :data:`FFT_MARGIN_PX` pixels beyond the disc.

The accurate forward model (:mod:`gazelayer.layers`) splits the pupil into the cells of
:func:`pupil_cells`. The pupil grid of Eq. 1 (:func:`pupil_side`, :func:`pupil_offsets_m`,
:func:`disc_kernel`) remains the fast model's (the paper's) sampling.
"""

from __future__ import annotations

import enum
import functools
import math
import numbers
from dataclasses import dataclass, field

import numpy as np
import torch

from gazelayer.checks import positive_int, real_number

__all__ = [
    "Layer",
    "EyeModel",
    "PanelSpec",
    "DisplaySpec",
    "prototype",
    "front_hw",
    "pixel_centres_rad",
    "coc_rad",
    "coc_px",
    "n_pupil_views",
    "pupil_side",
    "pupil_offsets_m",
    "disc_kernel",
    "EXACT_BAND_CPP",
    "FFT_MARGIN_PX",
    "IN_FOCUS_PX",
    "fft_length",
    "blur_margin_px",
    "transfer_frequencies",
    "disc_mtf",
    "disc_transfer",
    "disc_transfer_at",
    "PupilCells",
    "pupil_cells",
    "image_dpt_from_panel_m",
    "panel_m_from_image_dpt",
    "virtual_image_fov_rad",
    "INCH_M",
    "IPD_M",
]

INCH_M = 0.0254

IPD_M = 0.063
"""The average adult inter-pupillary distance in m, 63 mm (Sec. 3.1: "an average IPD of 63 mm"):
the one default of every ``ipd_m`` (the vergence's uncertainty, :func:`gazelayer.tracking.uncertainty_dpt`;
a reading's :attr:`gazelayer.tracking.window.Reading.ipd_m`; the synthetic tracker)."""


class Layer(enum.Enum):
    """The two display layers (the one enum of every module): ``FRONT`` is the nearer virtual
    image (larger dpt, the low-resolution panel), ``BACK`` the farther one."""

    FRONT = "front"
    BACK = "back"


@dataclass(frozen=True)
class EyeModel:
    """Thin-lens eye of Sec. 3.3.

    Attributes:
        pupil_m: pupil (aperture) diameter in metres; the paper uses the average 4 mm.
        lens_retina_m: lens-to-retina distance in metres (17 mm).
    """

    pupil_m: float = 4e-3
    lens_retina_m: float = 17e-3

    def __post_init__(self) -> None:
        real_number("pupil_m", self.pupil_m, positive=True)
        real_number("lens_retina_m", self.lens_retina_m, positive=True)


@dataclass(frozen=True)
class PanelSpec:
    """One LCD panel, described by its virtual image.

    Attributes:
        n_px: pixels across (square panel).
        fov_rad: angular size of the panel's virtual image in radians (after alignment both
            panels cover the same field).
        refresh_hz: refresh rate in Hz.
        ppi: physical pixel density in pixels per inch.
    """

    n_px: int
    fov_rad: float
    refresh_hz: float
    ppi: float

    def __post_init__(self) -> None:
        positive_int("n_px", self.n_px)
        real_number("fov_rad", self.fov_rad, positive=True)
        real_number("refresh_hz", self.refresh_hz, positive=True)
        real_number("ppi", self.ppi, positive=True)

    @property
    def pitch_rad(self) -> float:
        """Angular size of one pixel of the virtual image, in radians."""
        return self.fov_rad / self.n_px

    @property
    def pixel_pitch_m(self) -> float:
        """Physical pixel pitch in metres."""
        return INCH_M / self.ppi

    @property
    def width_m(self) -> float:
        """Physical width of the active area in metres."""
        return self.n_px * self.pixel_pitch_m

    def window(self, n_px: int) -> PanelSpec:
        """A centred window of ``n_px`` pixels that keeps this panel's angular pitch (docs/design.md)."""
        positive_int("n_px", n_px)
        return PanelSpec(n_px, self.pitch_rad * n_px, self.refresh_hz, self.ppi)


@dataclass(frozen=True)
class DisplaySpec:
    """A two-layer head-mounted display (paper Sec. 4).

    Attributes:
        front: the panel nearer the eye in the optical path (nearer virtual image, low resolution).
        back: the farther, high-resolution panel; the retina is sampled on its grid.
        magnifier_f_m: focal length of the magnifier lens in metres (Fresnel lens, 7 cm).
        near_limit_dpt: nearest reachable virtual-image distance in dpt.
        far_limit_dpt: farthest reachable virtual-image distance in dpt (0 = infinity).
        travel_time_s: time for an actuator to move a layer across its whole range, in seconds.
        eye: the viewer's eye model.
    """

    front: PanelSpec
    back: PanelSpec
    magnifier_f_m: float = 0.07
    near_limit_dpt: float = 5.0
    far_limit_dpt: float = 0.0
    travel_time_s: float = 1.0
    eye: EyeModel = field(default_factory=EyeModel)

    def __post_init__(self) -> None:
        real_number("magnifier_f_m", self.magnifier_f_m, positive=True)
        real_number("travel_time_s", self.travel_time_s, positive=True)
        real_number("near_limit_dpt", self.near_limit_dpt)
        real_number("far_limit_dpt", self.far_limit_dpt)
        if not (0.0 <= self.far_limit_dpt < self.near_limit_dpt):
            raise ValueError(
                f"need 0 <= far_limit_dpt < near_limit_dpt, got far={self.far_limit_dpt}, "
                f"near={self.near_limit_dpt}"
            )

    @property
    def fov_rad(self) -> float:
        """The common field of both (aligned) panels, in radians."""
        return self.back.fov_rad

    def front_hw(self, back_hw: tuple[int, int]) -> tuple[int, int]:
        """The front pattern's ``(h, w)`` for a back grid ``back_hw``: the display's front/back
        resolution ratio across the width (rounded, at least 1), the height by :func:`front_hw`."""
        ratio = self.front.n_px / self.back.n_px
        return front_hw(back_hw, max(1, round(int(back_hw[1]) * ratio)))

    def window(self, back_px: int) -> DisplaySpec:
        """A reduced-size display: a centred window of the field with the same angular pitches.

        ``back_px`` back pixels; the front keeps the front/back resolution ratio (rounded, at
        least 1 pixel). Both windows then cover (nearly) the same field.
        """
        ratio = self.front.n_px / self.back.n_px
        front_px = max(1, round(back_px * ratio))
        back = self.back.window(back_px)
        front = PanelSpec(front_px, back.fov_rad, self.front.refresh_hz, self.front.ppi)
        return DisplaySpec(
            front,
            back,
            self.magnifier_f_m,
            self.near_limit_dpt,
            self.far_limit_dpt,
            self.travel_time_s,
            self.eye,
        )


def prototype() -> DisplaySpec:
    """The paper's Sec. 4 headset, per eye.

    Back: Sharp LS029B3SX02, 1440 x 1440 px, 706 ppi, 120 Hz. Front: JDI LT031MDZ4000,
    720 x 720 px, 329 ppi, 60 Hz. Field about 46 deg; Fresnel magnifier f = 7 cm; actuators
    move a layer across its range in about one second. The paper gives the mechanism's range as
    "3 dpt to infinity" but places layers at 4-5 dpt elsewhere; we take 0-5 dpt as reachable.
    """
    fov = math.radians(46.0)
    back = PanelSpec(1440, fov, 120.0, 706.0)
    front = PanelSpec(720, fov, 60.0, 329.0)
    return DisplaySpec(front, back, 0.07, 5.0, 0.0, 1.0, EyeModel())


def pixel_centres_rad(n_px: int, fov_rad: float, *, device=None, dtype=torch.float32) -> torch.Tensor:
    """Angles (rad) of the ``n_px`` pixel centres of a grid covering ``fov_rad``, shape ``(n_px,)``."""
    if n_px <= 0:
        raise ValueError(f"n_px must be positive, got {n_px}")
    real_number("fov_rad", fov_rad, positive=True)
    i = torch.arange(n_px, device=device, dtype=dtype)
    return ((i + 0.5) / n_px - 0.5) * fov_rad


def front_hw(back_hw: tuple[int, int], front_px) -> tuple[int, int]:
    """The one rule for the front grid's size: ``(h, w)`` for a back grid ``back_hw = (H, W)`` and
    ``front_px``, either pixels across (an int: the height follows the back's aspect ratio,
    ``max(1, round(front_px * H / W))``) or an ``(h, w)`` pair of positive ints.

    Raises:
        ValueError: naming ``front_px``, for anything else.
    """
    hh, ww = (positive_int("back_hw", v) for v in back_hw)
    if isinstance(front_px, (tuple, list)) and len(front_px) == 2:
        hw = tuple(front_px)
        if all(isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= 1 for v in hw):
            return int(hw[0]), int(hw[1])
    elif isinstance(front_px, numbers.Integral) and not isinstance(front_px, bool) and front_px >= 1:
        return max(1, round(int(front_px) * hh / ww)), int(front_px)
    raise ValueError(f"front_px must be a positive int or an (h, w) pair of positive ints, got {front_px!r}")


def coc_rad(depth_dpt, focus_dpt, pupil_m: float = EyeModel.pupil_m):
    """Angular diameter (rad) of the circle of confusion of a point at ``depth_dpt`` seen by an eye
    focused at ``focus_dpt`` through a pupil of ``pupil_m`` metres: ``pupil_m * |D - D_f|``.

    Works on floats and tensors alike.
    """
    return pupil_m * abs(depth_dpt - focus_dpt)


def coc_px(depth_dpt, focus_dpt, pitch_rad: float, pupil_m: float = EyeModel.pupil_m):
    """Circle-of-confusion diameter in pixels of a grid whose pixels subtend ``pitch_rad`` rad."""
    real_number("pitch_rad", pitch_rad, positive=True)
    return coc_rad(depth_dpt, focus_dpt, pupil_m) / pitch_rad


def n_pupil_views(max_coc_px: float) -> int:
    """Number of pupil views of Eq. 1, ``M = 4 * (max_i CoC_i)^2`` with the CoC in pixels of the
    layer where it is largest, rounded up; at least 1.

    Eq. 1 writes the CoC as ``A |d_i - d_f| r_i / (d_f e_i)`` (distances in metres, resolution
    ``r_i`` over extent ``e_i``); in diopters and angles that is ``pupil * |D_i - D_f| / pitch_i``.
    The views lie on the square grid of :func:`pupil_side` points per side clipped to the pupil
    disc, so the actual count is about ``pi/4`` of this number.
    """
    real_number("max_coc_px", max_coc_px, nonnegative=True)
    return max(1, math.ceil(4.0 * max_coc_px**2))


def pupil_side(max_coc_px: float) -> int:
    """Grid points per side of the pupil sampling: ``ceil(2 * CoC_px)`` (Eq. 1's square root),
    made odd so that the pupil centre is a sample, and at least 1. Adjacent views then shift the
    most-blurred layer by at most half a pixel."""
    real_number("max_coc_px", max_coc_px, nonnegative=True)
    n = max(1, math.ceil(2.0 * max_coc_px - 1e-9))
    return n if n % 2 == 1 else n + 1


def pupil_offsets_m(
    n_side: int, pupil_m: float = EyeModel.pupil_m, *, device=None, dtype=torch.float32
) -> torch.Tensor:
    """Pupil sample positions ``u`` (m), shape ``(M, 2)`` as ``(u_x, u_y)``.

    A regular ``n_side x n_side`` grid of cell centres over the pupil's bounding square, keeping
    the points inside the disc of diameter ``pupil_m`` (the centre when ``n_side == 1``). The set is
    symmetric under ``u -> -u`` and under swapping x and y.
    """
    if not (isinstance(n_side, int) and n_side >= 1):
        raise ValueError(f"n_side must be a positive int, got {n_side!r}")
    real_number("pupil_m", pupil_m, positive=True)
    c = ((torch.arange(n_side, dtype=torch.float64) + 0.5) / n_side - 0.5) * pupil_m
    uy, ux = torch.meshgrid(c, c, indexing="ij")
    r = pupil_m / 2
    inside = ux**2 + uy**2 <= r * r * (1 + 1e-12)
    pts = torch.stack([ux[inside], uy[inside]], dim=-1)
    return pts.to(device=device, dtype=dtype)


def disc_kernel(
    diameter_px: float, n_side: int | None = None, *, device=None, dtype=torch.float32
) -> torch.Tensor:
    """The disc as the fast forward model (Eq. 1's pupil grid, :class:`gazelayer.layers.PupilSampling`
    ``EQ1``) sees it through a single layer: shape ``(K, K)``, ``K`` odd, summing to 1.

    The pupil grid of :func:`pupil_offsets_m` scaled to shifts in pixels, each shift splatted
    bilinearly onto the integer grid: convolving an image with this kernel equals averaging its
    bilinearly shifted copies over the pupil views (up to edge clamping). It is *not* the true
    disc: below half a pixel it is the identity (one pupil sample) and above it the bilinear
    splats add a tent blur (docs/manual/optics.md); the ground truth uses :func:`disc_transfer`. ``n_side``
    defaults to :func:`pupil_side` of the diameter; diameter 0 gives the 1x1 identity kernel.
    """
    real_number("diameter_px", diameter_px, nonnegative=True)
    if n_side is None:
        n_side = pupil_side(diameter_px)
    # shifts in pixels: u / pupil * diameter
    shifts = pupil_offsets_m(n_side, 1.0, dtype=torch.float64) * diameter_px
    half = math.ceil(diameter_px / 2 + 1e-9) + 1
    size = 2 * half + 1
    k = torch.zeros(size, size, dtype=torch.float64)
    sx, sy = shifts[:, 0] + half, shifts[:, 1] + half
    x0, y0 = torch.floor(sx), torch.floor(sy)
    fx, fy = sx - x0, sy - y0
    x0, y0 = x0.long(), y0.long()
    for dy, wy in ((0, 1 - fy), (1, fy)):
        for dx, wx in ((0, 1 - fx), (1, fx)):
            k.index_put_((y0 + dy, x0 + dx), wy * wx, accumulate=True)
    k /= k.sum()
    # trim all-zero border rows/columns symmetrically
    while (
        k.shape[0] > 1
        and k[0].abs().sum() == 0
        and k[-1].abs().sum() == 0
        and k[:, 0].abs().sum() == 0
        and k[:, -1].abs().sum() == 0
    ):
        k = k[1:-1, 1:-1]
    return k.to(device=device, dtype=dtype)


# ----------------------------------------------------------------------------------------------
# the true disc in the Fourier domain

#: Frequencies (cycles per pixel, along each axis) up to which the transfer functions of
#: :func:`disc_transfer` and of the accurate forward model are exact.
EXACT_BAND_CPP = 0.3
#: Blurs with a diameter below this (pixels) are the identity: their transfer function differs
#: from 1 by less than 1e-12, below float rounding (depths given in float32 differ by that much).
IN_FOCUS_PX = 1e-6
#: Replicate padding (pixels) added beyond a blur's radius before a Fourier-domain blur: the
#: point spread function's tails are below 5e-5 there (measured for diameters 0.1-20 px), and
#: images blurred with different FFT sizes (e.g. within a stack) agree to 1e-4.
FFT_MARGIN_PX = 12
_NYQUIST_CPP = 0.5


def fft_length(n: int) -> int:
    """Smallest integer ``>= n`` of the form ``2^a 3^b 5^c`` with ``b <= 2`` and ``c <= 1`` (a fast
    FFT length: torch's pocketfft is 2-3x slower per element on higher powers of 3 and 5, measured
    on this CPU for an rfft2/irfft2 pair of 6 planes: 125 px 0.73 ms, 128 px 0.26 ms; 729 px 41 ms,
    768 px 31 ms, 720 px 24 ms)."""
    n = positive_int("n", n)
    while True:
        odd = n
        while odd % 2 == 0:
            odd //= 2
        if odd in _FAST_ODD_FACTORS:
            return n
        n += 1


#: The odd parts ``3^b 5^c`` (``b <= 2``, ``c <= 1``) of :func:`fft_length`'s lengths.
_FAST_ODD_FACTORS = frozenset({1, 3, 5, 9, 15, 45})


def blur_margin_px(diameter_px: float) -> int:
    """Replicate padding (pixels per side) for a Fourier-domain blur of diameter ``diameter_px``
    pixels: the radius, rounded up, plus :data:`FFT_MARGIN_PX`."""
    d = real_number("diameter_px", diameter_px, nonnegative=True)
    return math.ceil(d / 2 - 1e-9) + FFT_MARGIN_PX


def _smooth_step(x: torch.Tensor) -> torch.Tensor:
    """The C-infinity step: 0 for ``x <= 0``, 1 for ``x >= 1``, ``1 / (1 + exp(1/x - 1/(1-x)))``
    between (all derivatives vanish at both ends)."""
    inner = (x > 0) & (x < 1)
    xc = x.clamp(1e-12, 1 - 1e-12)
    mid = torch.sigmoid(1.0 / (1.0 - xc) - 1.0 / xc)
    return torch.where(inner, mid, (x >= 1).to(x.dtype))


def transfer_frequencies(n: int, *, half: bool = False, device=None) -> tuple[torch.Tensor, torch.Tensor]:
    """The warped frequencies (cycles per pixel, float64) at which transfer functions are evaluated
    on an ``n``-point DFT axis: ``(even, odd)``, each ``(n,)`` in ``torch.fft.fftfreq`` order, or
    ``(n // 2 + 1,)`` in ``rfftfreq`` order with ``half``.

    Both equal the DFT frequency ``f`` for ``|f| <=`` :data:`EXACT_BAND_CPP`. Beyond it, ``even``
    (for zero-phase factors: the disc, box blurs) is ``|f|`` bent by a C-infinity step into a
    plateau (0.4 at Nyquist, zero slope there); ``odd`` (for phase ramps of sub-pixel shifts) is
    ``f`` faded to 0 at Nyquist by the same step. Either way a transfer function is C-infinity on
    the periodic frequency grid (and real at Nyquist), so its spatial kernel is compact to
    rounding.
    """
    n = positive_int("n", n)
    even, odd = _transfer_frequencies(n, bool(half))
    return even.to(device=device, copy=True), odd.to(device=device, copy=True)


@functools.lru_cache(maxsize=64)
def _transfer_frequencies(n: int, half: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`transfer_frequencies` on the CPU, computed once per size (every accurate eye of a
    scrub or a sweep builds the same grids; callers get copies)."""
    f = (torch.fft.rfftfreq if half else torch.fft.fftfreq)(n, dtype=torch.float64)
    a, b = EXACT_BAND_CPP, _NYQUIST_CPP
    af = f.abs()
    # even: a + integral_a^|f| (1 - step((t - a) / (b - a))) dt, by 48-point Gauss-Legendre
    nodes, weights = (torch.from_numpy(v) for v in _leggauss(48))
    hi = af.clamp(a, b)
    t = a + (hi - a)[:, None] * (nodes[None] + 1) / 2
    integral = ((1 - _smooth_step((t - a) / (b - a))) * weights[None]).sum(1) * (hi - a) / 2
    even = torch.where(af <= a, af, a + integral)
    odd = torch.where(af <= a, f, f * (1 - _smooth_step((af - a) / (b - a))))
    return even, odd


def _leggauss(n: int):
    """Gauss-Legendre nodes and weights on [-1, 1] (numpy, float64), for the two sizes used here."""
    return _GAUSS_LEGENDRE[n]


_GAUSS_LEGENDRE = {n: np.polynomial.legendre.leggauss(n) for n in (24, 48)}


def _jinc(x: torch.Tensor) -> torch.Tensor:
    """``2 J1(x) / x`` (1 at 0), by its series below ``x = 1e-3``."""
    small = x.abs() < 1e-3
    xs = torch.where(small, torch.ones_like(x), x)
    return torch.where(small, 1 - x * x / 8, 2 * torch.special.bessel_j1(xs) / xs)


def disc_mtf(rho_cpp, diameter_px):
    """The analytic transfer function of a uniform disc of diameter ``diameter_px`` pixels at
    ``rho_cpp`` cycles per pixel: ``2 J1(x) / x``, ``x = pi rho c`` (floats or tensors; a float in,
    a float out). The reference every blur of the eye is tested against."""
    as_float = not isinstance(rho_cpp, torch.Tensor) and not isinstance(diameter_px, torch.Tensor)
    x = (
        math.pi
        * torch.as_tensor(rho_cpp, dtype=torch.float64)
        * torch.as_tensor(diameter_px, dtype=torch.float64)
    )
    out = _jinc(x)
    return float(out) if as_float else out


def _diameters(diameter_px) -> tuple[float, float]:
    if isinstance(diameter_px, (tuple, list)):
        if len(diameter_px) != 2:
            raise ValueError(f"diameter_px must be a number or a (dy, dx) pair, got {diameter_px!r}")
        return tuple(real_number("diameter_px", v, nonnegative=True) for v in diameter_px)
    d = real_number("diameter_px", diameter_px, nonnegative=True)
    return d, d


def disc_transfer(
    fft_hw: tuple[int, int], diameter_px, *, half: bool = True, device=None, dtype=torch.float32
):
    """The true disc's transfer function on an ``fft_hw = (Fh, Fw)`` DFT grid: real, shape
    ``(Fh, Fw // 2 + 1)`` (the ``rfft2`` layout) or ``(Fh, Fw)`` without ``half``.

    ``2 J1(x) / x`` with ``x = pi sqrt((g_y d_y)^2 + (g_x d_x)^2)``, ``g`` the even warped
    frequencies of :func:`transfer_frequencies` and ``diameter_px`` the disc's diameter in pixels:
    one number, ``(d_y, d_x)`` where the pixels are not square (an ellipse in pixel units), or a
    1-D tensor of ``N`` diameters (then ``(N, Fh, ...)``, the frequencies computed once).
    Exactly :func:`disc_mtf` for frequencies up to :data:`EXACT_BAND_CPP` along both axes;
    1 everywhere for diameter 0.
    """
    fh, fw = (positive_int("fft_hw", v) for v in fft_hw)
    gy, _ = transfer_frequencies(fh, device=device)
    gx, _ = transfer_frequencies(fw, half=half, device=device)
    return disc_transfer_at(gy, gx, diameter_px).to(dtype)


def disc_transfer_at(even_y: torch.Tensor, even_x: torch.Tensor, diameter_px) -> torch.Tensor:
    """:func:`disc_transfer` (float64) at given even warped frequencies ``(Fy,)`` and ``(Fx,)`` of
    :func:`transfer_frequencies` (computed once by a caller that needs many discs on one grid)."""
    if isinstance(diameter_px, torch.Tensor):
        d = diameter_px.to(device=even_y.device, dtype=torch.float64).reshape(-1, 1, 1)
        if not (torch.isfinite(d).all() and (d >= 0).all()):
            raise ValueError(f"diameter_px must be finite and >= 0, got {diameter_px!r}")
        return _jinc(math.pi * d * torch.sqrt(even_y[:, None] ** 2 + even_x[None, :] ** 2))
    dy, dx = _diameters(diameter_px)
    return _jinc(math.pi * torch.sqrt((even_y[:, None] * dy) ** 2 + (even_x[None, :] * dx) ** 2))


#: Cells of :func:`pupil_cells` smaller than this fraction of a whole grid cell are merged into a
#: neighbour (the corner slivers: 4 of 16 cells for a 4 x 4 grid).
_MERGE_BELOW = 0.35


@dataclass(frozen=True, eq=False)
class PupilCells:
    """A partition of the pupil disc into the cells of an ``n x n`` grid over its bounding square,
    each clipped to the disc (cells of zero area dropped, slivers merged into a neighbour). Lengths in units of the pupil diameter
    (the disc has radius 1/2, centred at 0); every field is a float64 ``(V,)`` tensor.

    Attributes:
        area: each cell's share of the disc's area (they sum to 1).
        centre_x: the cell's centroid, x.
        centre_y: the cell's centroid, y.
        width_x: width of the rectangle with the cell's variance along x, ``sqrt(12 var_x)``.
        width_y: the same along y.
    """

    area: torch.Tensor
    centre_x: torch.Tensor
    centre_y: torch.Tensor
    width_x: torch.Tensor
    width_y: torch.Tensor

    def __len__(self) -> int:
        return int(self.area.shape[0])


def pupil_cells(n_side: int) -> PupilCells:
    """The cells of an ``n_side x n_side`` grid over the pupil, clipped to the disc
    (:class:`PupilCells`): area shares, centroids and the widths of the rectangles with the same
    second moments. Slivers under a third of a whole cell are merged into their neighbour
    towards the centre along x. The moments are integrated exactly along y and, along x, by Gauss-Legendre
    quadrature in ``theta`` (``x = r sin theta``) on the pieces between the points where the circle
    crosses a row edge, where every integrand is smooth: exact to rounding. The set is symmetric
    under ``u -> -u`` (and under swapping x and y where nothing is merged)."""
    n = positive_int("n_side", n_side)
    return PupilCells(*(torch.tensor(v) for v in _pupil_cell_arrays(n)))  # copies of the cached


@functools.lru_cache(maxsize=64)
def _pupil_cell_arrays(n: int) -> tuple[np.ndarray, ...]:
    """:func:`pupil_cells`' arrays ``(area, cx, cy, wx, wy)``, computed once per grid (read-only)."""
    r = 0.5
    edges = np.linspace(-r, r, n + 1)
    nodes, weights = _leggauss(24)
    crossings = np.sqrt(np.maximum(r * r - edges**2, 0.0))
    cols = []
    for j in range(n):
        x0, x1 = edges[j], edges[j + 1]
        cuts = np.unique(np.clip(np.concatenate([[x0, x1], crossings, -crossings]), x0, x1))
        ta, tb = np.arcsin(cuts[:-1] / r), np.arcsin(cuts[1:] / r)  # pieces in theta
        theta = (ta + tb)[:, None] / 2 + (tb - ta)[:, None] / 2 * nodes[None]
        wq = (weights[None] * (tb - ta)[:, None] / 2 * r * np.cos(theta)).ravel()  # dx = r cos(t) dt
        xs, half = (r * np.sin(theta)).ravel(), (r * np.cos(theta)).ravel()
        lo = np.maximum(edges[:-1, None], -half[None])  # (rows, nodes)
        hi = np.minimum(edges[1:, None], half[None])
        inside = hi > lo
        length = np.where(inside, hi - lo, 0.0)
        cols.append(
            np.stack(
                [
                    (wq * length).sum(-1),
                    (wq * length * xs).sum(-1),
                    (wq * length * xs * xs).sum(-1),
                    (wq * np.where(inside, (hi**2 - lo**2) / 2, 0.0)).sum(-1),
                    (wq * np.where(inside, (hi**3 - lo**3) / 3, 0.0)).sum(-1),
                ]
            )
        )
    moments = np.stack(cols)  # (columns, 5, rows)
    # slivers (less than MERGE_BELOW of a whole cell) join their neighbour towards the centre
    # along x (along y in the middle column): a view less, for little of the disc
    whole = 1.0 / n**2  # a whole cell's area
    order = sorted(((moments[j, 0, k], j, k) for j in range(n) for k in range(n)), key=lambda t: t[0])
    for area, j, k in order:
        if area <= 1e-12 * whole or area >= _MERGE_BELOW * whole:
            continue
        if 2 * j + 1 != n:
            tj, tk = j + (1 if 2 * j + 1 < n else -1), k
        else:
            tj, tk = j, k + (1 if 2 * k + 1 < n else -1)
        moments[tj, :, tk] += moments[j, :, k]
        moments[j, :, k] = 0.0
    m0, m1x, m2x, m1y, m2y = moments.transpose(1, 0, 2).reshape(5, -1)  # cells in column-major order
    keep = m0 > 1e-12 / n**2
    m0, m1x, m2x, m1y, m2y = (v[keep] for v in (m0, m1x, m2x, m1y, m2y))
    cx, cy = m1x / m0, m1y / m0
    wx = np.sqrt(np.maximum(12 * (m2x / m0 - cx**2), 0.0))
    wy = np.sqrt(np.maximum(12 * (m2y / m0 - cy**2), 0.0))
    area = m0 / m0.sum()
    out = tuple(np.ascontiguousarray(v) for v in (area, cx, cy, wx, wy))
    for v in out:
        v.setflags(write=False)
    return out


def image_dpt_from_panel_m(panel_m, magnifier_f_m: float = 0.07):
    """Virtual-image distance in dpt of a panel ``panel_m`` metres behind a magnifier of focal
    length ``magnifier_f_m`` (thin lens, eye at the lens): ``1/s - 1/f``. Needs ``0 < s <= f``."""
    real_number("magnifier_f_m", magnifier_f_m, positive=True)
    s = torch.as_tensor(panel_m, dtype=torch.float64)
    if not torch.isfinite(s).all() or (s <= 0).any() or (s > magnifier_f_m * (1 + 1e-12)).any():
        raise ValueError(f"panel_m must lie in (0, f={magnifier_f_m}] m, got {panel_m!r}")
    out = 1.0 / s - 1.0 / magnifier_f_m
    return float(out) if out.ndim == 0 else out


def panel_m_from_image_dpt(image_dpt, magnifier_f_m: float = 0.07):
    """Inverse of :func:`image_dpt_from_panel_m`: panel distance (m) behind the magnifier that puts
    its virtual image at ``image_dpt`` (>= 0): ``1 / (D + 1/f)``."""
    real_number("magnifier_f_m", magnifier_f_m, positive=True)
    d = torch.as_tensor(image_dpt, dtype=torch.float64)
    if not torch.isfinite(d).all() or (d < 0).any():
        raise ValueError(f"image_dpt must be finite and >= 0, got {image_dpt!r}")
    out = 1.0 / (d + 1.0 / magnifier_f_m)
    return float(out) if out.ndim == 0 else out


def virtual_image_fov_rad(
    panel_width_m: float, image_dpt: float, magnifier_f_m: float = 0.07, eye_relief_m: float = 0.0
) -> float:
    """Angular size (rad) of the virtual image of a panel ``panel_width_m`` wide whose virtual
    image sits at ``image_dpt``, seen from an eye ``eye_relief_m`` in front of the magnifier.

    The panel sits at ``s = 1/(D + 1/f)``; its image, at ``v = 1/D`` from the lens, is magnified
    ``f / (f - s)``. Seen from the lens (``eye_relief_m = 0``) the angle is ``2 atan(w / 2s)``: it
    shrinks as the panel moves away from the lens, i.e. as its image moves farther (towards
    infinity, where it is ``2 atan(w / 2f)`` from any eye relief) (Sec. 3.6).
    """
    real_number("panel_width_m", panel_width_m, positive=True)
    real_number("eye_relief_m", eye_relief_m, nonnegative=True)
    s = panel_m_from_image_dpt(image_dpt, magnifier_f_m)
    if image_dpt == 0:
        half = panel_width_m / 2 / magnifier_f_m  # image at infinity: angle independent of relief
        return 2 * math.atan(half)
    v = 1.0 / image_dpt
    mag = magnifier_f_m / (magnifier_f_m - s)
    return 2 * math.atan(panel_width_m * mag / 2 / (v + eye_relief_m))
