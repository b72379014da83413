"""Solvers of the panel-aligned system (paper Sec. 3.5, Eq. 5-8; see :mod:`gazelayer.panel_aligned`):
the weights of Eq. 7, ``m`` Jacobi steps of Eq. 5 (:func:`log_iterate`), the closed form of
Eq. 6 in the Fourier (or DCT) domain (:func:`log_closed_form`), and the entry points in intensities
(:func:`panel_aligned_iterate`, :func:`panel_aligned_closed_form`). The closed form's spectra are
kept on the :class:`~gazelayer.panel_aligned.operators.PanelAlignedSystem` they belong to."""

from __future__ import annotations

import math

import torch

from gazelayer.checks import image_tensor
from gazelayer.layers import LayerGeometry
from gazelayer.opcache import OperatorCache
from gazelayer.panel_aligned.dct import area_mean_dct, dct2, idct2, replicate_dct
from gazelayer.panel_aligned.operators import Boundary, PanelAlignedSystem, mirror, panel_aligned_system

__all__ = [
    "LOG_FLOOR",
    "panel_aligned_weights",
    "log_iterate",
    "log_closed_form",
    "panel_aligned_iterate",
    "panel_aligned_closed_form",
    "system_iterate",
    "system_closed_form",
]

#: Default floor (intensity) the targets are clamped to before the log: ``log(1e-3) = -6.9``.
LOG_FLOOR = 1e-3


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


def _horner(coefs: list[float], t: torch.Tensor) -> torch.Tensor:
    out = torch.zeros_like(t)
    for c in reversed(coefs):
        out = out * t + c
    return out


def _spectra(system: PanelAlignedSystem, order: int, device, dtype) -> tuple[torch.Tensor, ...]:
    """``C`` on the back grid and ``P_eta(AB), P_zeta(AB), Q(AB)`` on the front grid of the
    circular ``system``, evaluated in float64 and kept on the system per order, device and dtype:
    a further call costs only its FFTs."""

    def compute():
        c_hat, t_hat = system.transfer64()
        eta, zeta = (v.tolist() for v in panel_aligned_weights(order))
        polys = (_horner(eta, t_hat), _horner(zeta, t_hat), _horner(eta[1:], t_hat))
        return tuple(v.to(device=device, dtype=dtype) for v in (c_hat, *polys))

    return system.memo(("spectra", order, device, dtype), compute)


def _mirrored(system: PanelAlignedSystem) -> PanelAlignedSystem:
    """The circular system on the mirror extensions of ``system``'s grids (twice the size)."""
    (c, h, w), (_, hh, ww) = system.front_shape, system.back_shape
    return system.memo(
        "mirrored",
        lambda: PanelAlignedSystem(
            (c, 2 * h, 2 * w), (c, 2 * hh, 2 * ww), system.diameter_px, Boundary.CIRCULAR
        ),
    )


def _spectra_dct(system: PanelAlignedSystem, order: int, device, dtype) -> tuple[torch.Tensor, ...]:
    """:func:`_spectra` of the mirror-extended grids at the frequencies of the DCT-II of the
    original grids (the first half of each axis): the symmetric problem's transfer functions,
    ``C`` ``(H, W)`` and the three polynomials ``(h, w)``."""
    (_, h, w), (_, hh, ww) = system.front_shape, system.back_shape

    def compute():
        c_hat, *polys = _spectra(_mirrored(system), order, device, dtype)
        return (c_hat[:hh, :ww].contiguous(), *(v[:h, :w].contiguous() for v in polys))

    return system.memo(("spectra_dct", order, device, dtype), compute)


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
    c_hat, p_eta, p_zeta, q = _spectra_dct(system, order, log_back.device, log_back.dtype)
    eta_1 = 1.0 - 0.5**order

    rho_hat = dct2(system.down.forward(log_front))  # D in space: one transform on the small grid
    a_hat = area_mean_dct(dct2(log_back) * c_hat, (h, w))
    x_front = idct2(p_eta * rho_hat - p_zeta * a_hat)
    y_hat = q * a_hat - p_zeta * rho_hat
    return x_front, idct2(c_hat * replicate_dct(y_hat, (hh, ww))).add_(log_back, alpha=eta_1)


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
        log_front, log_back = mirror(log_front), mirror(log_back)  # AB not shift-invariant: no DCT
        circ = _mirrored(system)
    else:
        circ = system
    (_, fh, fw), (_, bh, bw) = circ.front_shape, circ.back_shape
    c_hat, p_eta, p_zeta, q = _spectra(circ, order, log_back.device, log_back.dtype)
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
# entry points in intensities


def _check_targets(r_front, r_back) -> None:
    image_tensor("r_front", r_front, unit_range=True, range_tol=1e-4)
    image_tensor("r_back", r_back, unit_range=True, range_tol=1e-4)
    if r_front.shape != r_back.shape or r_front.device != r_back.device or r_front.dtype != r_back.dtype:
        raise ValueError(
            f"r_front and r_back must share shape, device and dtype, got {tuple(r_front.shape)} "
            f"{r_front.device} {r_front.dtype} and {tuple(r_back.shape)} {r_back.device} {r_back.dtype}"
        )


def _logs(system: PanelAlignedSystem, r_front, r_back, floor):
    """The log targets, clamped to ``[floor, 1]`` first."""
    _check_targets(r_front, r_back)
    if not isinstance(system, PanelAlignedSystem):
        raise ValueError(f"system must be a PanelAlignedSystem, got {type(system).__name__}")
    if tuple(r_back.shape) != tuple(system.back_shape):
        raise ValueError(
            f"r_front and r_back must have the system's back shape {system.back_shape}, got {tuple(r_back.shape)}"
        )
    if not (isinstance(floor, (int, float)) and 0 < floor < 1):
        raise ValueError(f"floor must lie in (0, 1), got {floor!r}")
    return r_front.clamp(floor, 1.0).log_(), r_back.clamp(floor, 1.0).log_()


def _intensities(x_front: torch.Tensor, x_back: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return x_front.exp().clamp_(0.0, 1.0), x_back.exp().clamp_(0.0, 1.0)


def system_iterate(
    system: PanelAlignedSystem,
    r_front: torch.Tensor,
    r_back: torch.Tensor,
    *,
    steps: int = 10,
    floor: float = LOG_FLOOR,
    clamp_steps: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`panel_aligned_iterate` on a system built once (:func:`panel_aligned_system`)."""
    lf, lb = _logs(system, r_front, r_back, floor)
    clamp = math.log(floor) if clamp_steps else None
    return _intensities(*log_iterate(system, lf, lb, steps, clamp_below=clamp))


def system_closed_form(
    system: PanelAlignedSystem,
    r_front: torch.Tensor,
    r_back: torch.Tensor,
    *,
    order: int = 10,
    floor: float = LOG_FLOOR,
) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`panel_aligned_closed_form` on a system built once (:func:`panel_aligned_system`): its
    spectra, computed at the first call of each order, are reused by the next."""
    if isinstance(order, bool) or not isinstance(order, int) or order < 1:
        raise ValueError(f"order must be a positive int, got {order!r}")
    lf, lb = _logs(system, r_front, r_back, floor)
    return _intensities(*log_closed_form(system, lf, lb, order))


def _system(r_back, geometry, front_px, boundary, operators=None) -> PanelAlignedSystem:
    image_tensor("r_back", r_back, unit_range=True, range_tol=1e-4)
    return panel_aligned_system(tuple(r_back.shape), geometry, front_px, boundary, operators=operators)


def panel_aligned_iterate(
    r_front: torch.Tensor,
    r_back: torch.Tensor,
    geometry: LayerGeometry,
    front_px,
    *,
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
        geometry: the layers (front nearer, ``front_dpt >= back_dpt``), their field across the
            width of the back grid and the eye (its pupil sets the disc):
            ``LayerGeometry.of(display, front_dpt, back_dpt)``.
        front_px: front-panel pixels across (int, height scaled by ``H / W``) or ``(h, w)``
            (:func:`gazelayer.optics.front_hw`).
        steps: number of Jacobi steps ``m`` (the decomposition order).
        boundary: edge handling of the blur (:class:`Boundary`).
        floor: targets are clamped to ``[floor, 1]`` before the log.
        clamp_steps: clamp the patterns to ``[floor, 1]`` after every step (not what Eq. 6 sums).

    Returns:
        ``(front (C, h, w), back (C, H, W))``: transmittances in [0, 1].
    """
    system = _system(r_back, geometry, front_px, boundary)
    return system_iterate(system, r_front, r_back, steps=steps, floor=floor, clamp_steps=clamp_steps)


def panel_aligned_closed_form(
    r_front: torch.Tensor,
    r_back: torch.Tensor,
    geometry: LayerGeometry,
    front_px,
    *,
    order: int = 10,
    boundary: Boundary = Boundary.SYMMETRIC,
    floor: float = LOG_FLOOR,
    operators: OperatorCache | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Panel-aligned decomposition in closed form: Eq. 6 with Eq. 7's weights, in the Fourier
    domain, so that every ``order`` costs the same eight FFTs (Sec. 3.5).

    Arguments as :func:`panel_aligned_iterate` (``order`` = its ``steps``); it equals that
    iteration with the same boundary (see :func:`log_closed_form`). The paper's m = 10 is the
    default. To refine with NTF, pass the result as ``init=(front, back)`` to
    :func:`gazelayer.decompose.ntf`. For many calls on one geometry, build the system once and
    call :func:`system_closed_form` (the spectra are then computed once), or pass ``operators``
    (a :class:`gazelayer.opcache.OperatorCache`): the system of an equal geometry is then taken
    from it, its spectra computed at most once (the result is bit-identical either way).

    Returns:
        ``(front (C, h, w), back (C, H, W))``: transmittances in [0, 1].
    """
    system = _system(r_back, geometry, front_px, boundary, operators)
    return system_closed_form(system, r_front, r_back, order=order, floor=floor)
