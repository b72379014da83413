"""Optics of the eye, the panels and the magnifier (paper Sec. 3.3, 3.4 Eq. 1, 4; docs/design.md "The optics").

Conventions (binding, see docs/design.md):

* depth is in diopters (``*_dpt``), 0 dpt is optical infinity, larger is nearer;
* lateral position is paraxial visual angle from the pupil centre in radians (``*_rad``);
* a panel's virtual image is ``n_px`` pixels across ``fov_rad``; pixel ``i`` is centred at
  ``((i + 0.5) / n_px - 0.5) * fov_rad`` (:func:`pixel_centres_rad`).

A ray through pupil point ``u`` (m) that reaches retinal angle ``x`` (rad) of an eye focused at
``D_f`` crosses the plane at depth ``D`` at angle ``x + u (D - D_f)``; a point at ``D`` therefore
blurs into a uniform disc of angular diameter ``pupil_m * |D - D_f|`` (:func:`coc_rad`).

The pupil is sampled on one regular grid (:func:`pupil_offsets_m`), shared by the layered forward
model and the depth-of-field renderer (:func:`disc_kernel`), so that a display showing the right
image reproduces the renderer's ground truth exactly.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import torch

from gazelayer.checks import positive_int, real_number

__all__ = [
    "Layer",
    "EyeModel",
    "PanelSpec",
    "DisplaySpec",
    "prototype",
    "pixel_centres_rad",
    "coc_rad",
    "coc_px",
    "n_pupil_views",
    "pupil_side",
    "pupil_offsets_m",
    "disc_kernel",
    "image_dpt_from_panel_m",
    "panel_m_from_image_dpt",
    "virtual_image_fov_rad",
    "INCH_M",
]

INCH_M = 0.0254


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


def coc_rad(depth_dpt, focus_dpt, pupil_m: float = 4e-3):
    """Angular diameter (rad) of the circle of confusion of a point at ``depth_dpt`` seen by an eye
    focused at ``focus_dpt`` through a pupil of ``pupil_m`` metres: ``pupil_m * |D - D_f|``.

    Works on floats and tensors alike.
    """
    return pupil_m * abs(depth_dpt - focus_dpt)


def coc_px(depth_dpt, focus_dpt, pitch_rad: float, pupil_m: float = 4e-3):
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


def pupil_offsets_m(n_side: int, pupil_m: float = 4e-3, *, device=None, dtype=torch.float32) -> torch.Tensor:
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
    """The discrete uniform-disc PSF of angular diameter ``diameter_px`` pixels, shape ``(K, K)``,
    ``K`` odd, summing to 1.

    Built exactly as the forward model sees a single layer: the pupil grid of
    :func:`pupil_offsets_m` scaled to shifts in pixels, each shift splatted bilinearly onto the
    integer grid. Convolving an image with this kernel therefore equals averaging its bilinearly
    shifted copies over the pupil views (up to edge clamping). ``n_side`` defaults to
    :func:`pupil_side` of the diameter; diameter 0 gives the 1x1 identity kernel.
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
