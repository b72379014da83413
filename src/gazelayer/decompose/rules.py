"""The update rules of the NTF (Eq. 4), each a small function, and the objective they lower (Eq. 3).

With one layer fixed the perceived stack is linear in the other pattern, ``r_n = F_n p``
(:class:`gazelayer.layers.LayerOperator`); every rule below reads the operator only through its
public interface (``adjoint``, batched; ``adjoint_per_slice``; ``views`` / ``forward_views`` /
``lerp_views``). :func:`ratio_of_sums` and :func:`printed_ratio` are the two forms of Eq. 4's
ratio, :func:`relaxed_update` applies a ratio (over-relaxed by ``ω``), :func:`nesterov_step` and
:func:`extrapolate` are the momentum, :func:`line_search` the exact line search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from gazelayer.decompose.settings import LINE_SEARCH_MAX_STEP, NTFSettings, Update
from gazelayer.layers import LayerOperator, LayerViews

__all__ = [
    "weighted_objective",
    "Fit",
    "ratio_of_sums",
    "printed_ratio",
    "relaxed_update",
    "update",
    "nesterov_step",
    "extrapolate",
    "line_search",
]


def weighted_objective(target: torch.Tensor, perceived: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Eq. 3 as a weighted mean squared error: ``sum_n w_n mean((r_hat_n - r_n)^2)`` (a float64
    scalar), i.e. the weighted sum of squared errors divided by the pixels per slice ``C H W``.
    ``target`` and ``perceived`` are ``(N, C, H, W)``, ``weights`` ``(N,)``. The differences are
    taken in the inputs' dtype (one correctly rounded subtraction, relative error 6e-8 in float32)
    and their squares summed in float64 (no float64 copies of the inputs, 4x faster at 256 px; the
    sum itself casts the squares to one float64 temporary)."""
    d = target - perceived
    err = d.mul_(d).flatten(1).sum(dim=1, dtype=torch.float64) / d[0].numel()
    return (weights.double() * err).sum()


@dataclass(frozen=True, eq=False)
class Fit:
    """What every update of one NTF shares: the target stack ``(N, C, H, W)`` (its slices of
    non-zero weight), their weights ``(N,)`` float64 and ``w4`` ``(N, 1, 1, 1)`` in the stack's
    dtype, the settings, and for :attr:`Update.RATIO_OF_SUMS` the adjoint's input ``(2, N, C, H,
    W)`` (``w * target``, written once, and ``w * perceived``, written per update)."""

    target: torch.Tensor
    weights: torch.Tensor
    w4: torch.Tensor
    settings: NTFSettings
    weighted: torch.Tensor | None

    @staticmethod
    def create(target: torch.Tensor, weights: torch.Tensor, settings: NTFSettings) -> Fit:
        w4 = weights.to(target.dtype)[:, None, None, None]
        weighted = None
        if settings.update is Update.RATIO_OF_SUMS:
            weighted = torch.empty((2, *target.shape), device=target.device, dtype=target.dtype)
            torch.mul(w4, target, out=weighted[0])
        return Fit(target, weights, w4, settings, weighted)

    def objective(self, perceived: torch.Tensor) -> float:
        """:func:`weighted_objective` of ``perceived`` against the target."""
        return float(weighted_objective(self.target, perceived, self.weights))


def ratio_of_sums(fit: Fit, op: LayerOperator, perceived: torch.Tensor) -> torch.Tensor:
    """Eq. 4's ratio as the ratio of the weighted sums over slices and views,
    ``(sum_n w_n F_n^T r_hat_n + eps) / (sum_n w_n F_n^T r_n + eps)``: the Lee-Seung step of the
    weighted objective (monotone). Numerator and denominator in one batched adjoint."""
    torch.mul(fit.w4, perceived, out=fit.weighted[1])
    num, den = op.adjoint(fit.weighted)
    eps = fit.settings.eps
    return num.add_(eps).div_(den.add_(eps))


def printed_ratio(fit: Fit, op: LayerOperator, perceived: torch.Tensor) -> torch.Tensor:
    """Eq. 4 as printed: ``sum_n w_n (F_n^T r_hat_n + eps) / (F_n^T r_n + eps)``, the weighted sum
    of per-slice ratios (no monotonicity guarantee)."""
    num, den = op.adjoint_per_slice(torch.stack([fit.target, perceived]))
    eps = fit.settings.eps
    return (fit.w4 * (num + eps) / (den + eps)).sum(0)


_RATIOS = {Update.RATIO_OF_SUMS: ratio_of_sums, Update.PRINTED: printed_ratio}


def relaxed_update(pattern: torch.Tensor, ratio: torch.Tensor, omega: float) -> torch.Tensor:
    """``clamp(pattern * ratio^omega, 0, 1)`` (over-relaxation for ``omega > 1``; ``ratio`` is
    consumed)."""
    return (pattern * (ratio if omega == 1.0 else ratio.pow_(omega))).clamp_(0.0, 1.0)


def update(
    fit: Fit, op: LayerOperator, pattern: torch.Tensor, perceived: torch.Tensor, omega: float
) -> torch.Tensor:
    """The multiplicative update of ``pattern`` through ``op`` (its layer -> the stack; ``perceived``
    the stack at ``pattern``) in the settings' form of Eq. 4, its ratio raised to ``omega``."""
    return relaxed_update(pattern, _RATIOS[fit.settings.update](fit, op, perceived), omega)


def nesterov_step(t: float) -> tuple[float, float]:
    """Nesterov's sequence: ``(beta_k, t_{k+1})`` with ``t_{k+1} = (1 + sqrt(1 + 4 t_k^2)) / 2``
    and ``beta_k = (t_k - 1) / t_{k+1}``."""
    t_next = (1.0 + math.sqrt(1.0 + 4.0 * t * t)) / 2.0
    return (t - 1.0) / t_next, t_next


def extrapolate(p: torch.Tensor, earlier: torch.Tensor, beta: float) -> torch.Tensor:
    """Nesterov's point in the log domain: ``clamp(p (p / earlier)^beta, 0, 1)``, the ratio
    clamped to ``[1/4, 4]`` (an exact zero stays zero)."""
    return (p * (p / earlier.clamp_min(1e-12)).clamp(0.25, 4.0).pow(beta)).clamp(0.0, 1.0)


def line_search(
    fit: Fit,
    op: LayerOperator,
    start: tuple[torch.Tensor, torch.Tensor, LayerViews | None],
    end: tuple[torch.Tensor, LayerViews, torch.Tensor],
) -> tuple[torch.Tensor, LayerViews, torch.Tensor, float, float]:
    """The exact line search along ``d = p1 - p0`` of the quadratic objective (the other layer
    fixed): ``a* = -<W (F p0 - r_hat), F d> / <F d, W F d>``, ``a = min(a*, LINE_SEARCH_MAX_STEP)``
    (``a* > 0``, else 1), ``clamp(p0 + a d, 0, 1)`` kept when its objective is at most ``p1``'s.

    ``start = (p0, its stack, its views or None)``, ``end = (p1, its views, its stack)`` (the
    update's). Returns the point kept, its views, its stack, its objective and ``a``. An
    unclamped point's views and stack are the linear combinations of the ends' (no transform, no
    forward pass); ``start``'s stack is not modified, ``end``'s consumed when a step is kept.
    """
    p0, per0, vp0 = start
    p1, vp1, per1 = end
    w = fit.weights
    fd = per1 - per0
    den = float((w * (fd * fd).flatten(1).sum(1, dtype=torch.float64)).sum())
    num = float((w * ((fit.target - per0) * fd).flatten(1).sum(1, dtype=torch.float64)).sum())
    a = min(num / den, LINE_SEARCH_MAX_STEP) if den > 0 and num > 0 else 1.0
    obj1 = fit.objective(per1)
    if a == 1.0:
        return p1, vp1, per1, obj1, 1.0
    free = torch.lerp(p0, p1, a)
    p = free.clamp(0.0, 1.0)
    if torch.equal(p, free):
        vp = op.views(p) if vp0 is None else op.lerp_views(vp0, vp1, a)
        per = fd.mul_(a).add_(per0)
    else:
        vp = op.views(p)
        per = op.forward_views(vp)
    obj = fit.objective(per)
    return (p, vp, per, obj, a) if obj <= obj1 else (p1, vp1, per1, obj1, 1.0)
