"""Decomposition of a focal stack into two attenuation patterns by NTF (paper Sec. 3.4, Eq. 3-4).

Eq. 3 is read as the weighted least-squares problem (docs/design.md, "Decomposition notes")

    min_{p1, p2}  sum_n w_n || r_hat_n - r_n(p1, p2) ||^2,   sum_n w_n = 1,   0 <= p_i <= 1,

with ``r_n`` the forward model of Eq. 2 (:mod:`gazelayer.layers`). It is solved by multiplicative
updates alternating front and back, starting from fully transparent layers (all ones) and clamping
to [0, 1] after each update. With the other layer fixed, ``r_n = F_n p`` is linear and non-negative
(:class:`gazelayer.layers.LayerOperator`, a :class:`gazelayer.linop.LinearOperator` whose adjoint,
batched over the numerator's and denominator's stacks, is what each update applies), and the default
update (:attr:`Update.RATIO_OF_SUMS`)

    p <- clamp(p * (sum_n w_n F_n^T r_hat_n + eps) / (sum_n w_n F_n^T r_n + eps), 0, 1)

is the Lee-Seung step of this weighted objective: it minimises a separable quadratic majoriser of
it (the ``eps`` only enlarges the majoriser's curvature, and clamping a separable convex quadratic
to the box is its constrained minimiser), so the objective never increases. The paper's printed
Eq. 4 puts the weighted sum outside the ratio (:attr:`Update.PRINTED`); it carries no such
guarantee.

Weights must already sum to one (within 1e-4): :func:`ntf` refuses others rather than silently
rescaling them (the caller normalises, e.g. ``w / w.sum()``, as Sec. 3.4 prescribes).

:func:`ntf_steps` runs the iteration as an iterator of :class:`NTFStep` (one per iteration, the
forward model built once), for callers that publish intermediate patterns (Sec. 4); :func:`ntf` is
its last step. Both take one :class:`NTFSettings` (its defaults are the planner's;
:meth:`NTFSettings.paper` is Eq. 4 as the studies run it).

The package: :mod:`.settings` (:class:`NTFSettings`, :class:`Update`), :mod:`.rules` (the objective
and each update rule: Eq. 4's two forms, over-relaxation, momentum, the line search),
:mod:`.starts` (the depth split, the half-resolution grid) and :mod:`.solver` (the iteration).

Coarse-to-fine (issue 19, :attr:`NTFSettings.coarse_iterations`): the same problem (Eq. 3) is first solved by the
same updates (Eq. 4) for the display at half the resolution -- the stack and the starting
patterns reduced by 2x2 area means (:func:`downsample`), the layers' field unchanged, so that
every pixel, every circle of confusion's pixel size and the pupil cells double in angle (a
quarter of the pixels, fewer views: measured, a quarter of the time at 256^2) -- and its patterns, upsampled bilinearly and clamped to
[0, 1] (:func:`upsample`), are a further candidate start of the full-resolution NTF, taken only
when their objective is the lowest. The full-resolution iterates are then monotone as before and
never worse than the plain NTF's start.

Momentum (issue 19, :attr:`NTFSettings.momentum`): Nesterov's extrapolation with adaptive restart (O'Donoghue and
Candes 2015), in the log domain of the multiplicative updates: each iteration first tries the
update from ``y = clamp(p_k (p_k / p_{k-1})^beta_k, 0, 1)`` instead of ``p_k``, kept only when its
objective is at most the last one (else the sequence restarts and the usual update is made).

Line search (issue 19, :attr:`NTFSettings.line_search`): with the other layer fixed the objective is a quadratic in
the pattern, ``f(p) = sum_n w_n ||F_n p - r_hat_n||^2 / (C H W)``, and each half-step's
multiplicative update ``p' = clamp(p * ratio, 0, 1)`` (Eq. 4) defines a direction ``d = p' - p``.
Since ``F_n`` is linear, ``F_n (p + a d) = F_n p + a (F_n p' - F_n p)`` (no forward pass more), and
the exact minimiser along ``d`` is ``a* = -<W (F p - r_hat), F d> / <F d, W F d>``. The half-step
tries ``clamp(p + a d, 0, 1)`` with ``a = min(a*, LINE_SEARCH_MAX_STEP)`` and keeps it when its
objective is at most that of ``p'`` (Eq. 4's, which never increases it). With ``momentum`` only.
"""

from gazelayer.decompose.rules import weighted_objective
from gazelayer.decompose.settings import FIT_CELL_PX, LINE_SEARCH_MAX_STEP, NTFSettings, Update
from gazelayer.decompose.solver import NTFResult, NTFStep, fit_cost, ntf, ntf_steps
from gazelayer.decompose.starts import DEPTH_SPLIT_CG_STEPS, depth_split, downsample, half_hw, upsample

__all__ = [
    "Update",
    "NTFSettings",
    "NTFResult",
    "NTFStep",
    "ntf",
    "ntf_steps",
    "weighted_objective",
    "downsample",
    "upsample",
    "half_hw",
    "depth_split",
    "DEPTH_SPLIT_CG_STEPS",
    "fit_cost",
    "FIT_CELL_PX",
    "LINE_SEARCH_MAX_STEP",
]
