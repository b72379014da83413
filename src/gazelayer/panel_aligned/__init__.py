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
agree. ``U`` carries the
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
(:mod:`gazelayer.panel_aligned.dct`).
(Clamped edges, ``replicate``, are not offered: no FFT diagonalises them, so the closed form could
only approximate such an iteration.)

Back to intensities: targets are clamped to ``[floor, 1]`` before the log (``floor`` =
:data:`LOG_FLOOR` = 1e-3 by default, so a black target gives ``log = -6.9``, never ``-inf``), the
log-patterns exponentiated and clamped to ``[0, 1]``. The paper follows this with a few NTF
iterations ("initialisation scheme"); :mod:`gazelayer.decompose` ranks above this module, so do it
there: ``front, back = panel_aligned_closed_form(r_front, r_back, geometry, front_px)`` then
``gazelayer.decompose.ntf(stack, focus_dpt, weights, geometry, front_px, NTFSettings(k),
init=(front, back))``.

The package follows the seams: :mod:`~gazelayer.panel_aligned.operators` (the linear operators
``C``, ``U``, ``D`` and the system, :class:`gazelayer.linop.LinearOperator` objects keeping their
transfer functions), :mod:`~gazelayer.panel_aligned.dct` (the DCT-II machinery of the symmetric
closed form) and :mod:`~gazelayer.panel_aligned.solvers` (Eq. 5-8 and the entry points). Build one
system per geometry (:func:`panel_aligned_system`) to reuse its spectra across calls of
:func:`system_closed_form` (or :func:`log_closed_form`).
"""

from __future__ import annotations

from gazelayer.panel_aligned.operators import (
    AreaDownsample,
    AreaUpsample,
    Boundary,
    DiscBlur,
    PanelAlignedSystem,
    panel_aligned_system,
)
from gazelayer.panel_aligned.solvers import (
    LOG_FLOOR,
    log_closed_form,
    log_iterate,
    panel_aligned_closed_form,
    panel_aligned_iterate,
    panel_aligned_weights,
    system_closed_form,
    system_iterate,
)

__all__ = [
    "Boundary",
    "LOG_FLOOR",
    "panel_aligned_weights",
    "DiscBlur",
    "AreaUpsample",
    "AreaDownsample",
    "PanelAlignedSystem",
    "panel_aligned_system",
    "log_iterate",
    "log_closed_form",
    "panel_aligned_iterate",
    "panel_aligned_closed_form",
    "system_iterate",
    "system_closed_form",
]
