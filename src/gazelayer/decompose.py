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

:func:`ntf_steps` runs the same iteration as an iterator of :class:`NTFStep` (one per iteration,
the forward model built once), for callers that publish intermediate patterns (Sec. 4); :func:`ntf`
is implemented on top of it.

Coarse-to-fine (issue 19, ``coarse_iterations``): the same problem (Eq. 3) is first solved by the
same updates (Eq. 4) for the display at half the resolution -- the stack and the starting
patterns reduced by 2x2 area means (:func:`downsample`), the layers' field unchanged, so that
every pixel, every circle of confusion's pixel size and the pupil cells double in angle (a
quarter of the pixels, fewer views: measured, a quarter of the time at 256^2) -- and its patterns, upsampled bilinearly and clamped to
[0, 1] (:func:`upsample`), are a further candidate start of the full-resolution NTF, taken only
when their objective is the lowest. The full-resolution iterates are then monotone as before and
never worse than the plain NTF's start.

Momentum (issue 19, ``momentum``): Nesterov's extrapolation with adaptive restart (O'Donoghue and
Candes 2015), in the log domain of the multiplicative updates: each iteration first tries the
update from ``y = clamp(p_k (p_k / p_{k-1})^beta_k, 0, 1)`` instead of ``p_k``, kept only when its
objective is at most the last one (else the sequence restarts and the usual update is made).

Line search (issue 19, ``line_search``): with the other layer fixed the objective is a quadratic in
the pattern, ``f(p) = sum_n w_n ||F_n p - r_hat_n||^2 / (C H W)``, and each half-step's
multiplicative update ``p' = clamp(p * ratio, 0, 1)`` (Eq. 4) defines a direction ``d = p' - p``.
Since ``F_n`` is linear, ``F_n (p + a d) = F_n p + a (F_n p' - F_n p)`` (no forward pass more), and
the exact minimiser along ``d`` is ``a* = -<W (F p - r_hat), F d> / <F d, W F d>``. The half-step
tries ``clamp(p + a d, 0, 1)`` with ``a = min(a*, LINE_SEARCH_MAX_STEP)`` and keeps it when its
objective is at most that of ``p'`` (Eq. 4's, which never increases it). With ``momentum`` only.
"""

from __future__ import annotations

import contextlib
import enum
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import torch

from gazelayer import cost, optics
from gazelayer.checks import image_tensor, real_number, without_grad
from gazelayer.layers import Layer, LayerGeometry, LayerOperator, PupilSampling, StackModel

#: The accurate eye's pupil-cell size (pixels) for fitting: coarser than the judging eye's
#: :data:`gazelayer.layers.CELL_PX` (see :func:`ntf`). A single layer is exact at any size.
FIT_CELL_PX = 1.0

#: The largest step along a multiplicative update's direction that the line search takes
#: (``line_search``; 1 is the update itself).
LINE_SEARCH_MAX_STEP = 8.0

#: Conjugate-gradient steps of :func:`depth_split`'s front fit (chosen by measurement: README,
#: Performance).
DEPTH_SPLIT_CG_STEPS = 10

__all__ = [
    "Update",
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


class Update(enum.Enum):
    """Form of the multiplicative update of Eq. 4."""

    #: ratio of the weighted sums over slices (and views): monotone, the default (docs/design.md).
    RATIO_OF_SUMS = "ratio_of_sums"
    #: the paper's printed Eq. 4: weighted sum over slices of per-slice ratios.
    PRINTED = "printed"


@dataclass(frozen=True, eq=False)
class NTFResult:
    """Result of :func:`ntf`.

    Attributes:
        front: front pattern ``(C, h, w)`` in [0, 1].
        back: back pattern ``(C, H, W)`` in [0, 1].
        objective: ``(iterations + 1,)`` float64: the weighted objective
            :func:`weighted_objective` at the start (index 0) and after each iteration.
        iterations: number of full (front + back) iterations made.
        converged: whether the relative change of the objective fell below ``tol``.
    """

    front: torch.Tensor
    back: torch.Tensor
    objective: torch.Tensor
    iterations: int
    converged: bool

    def certificate(self, problem, *, reference=None):
        """The convergence certificate of these patterns on ``problem`` (a
        :class:`gazelayer.certify.FitProblem`: the stack, weights and model fitted), with the gap
        to a reference optimum when ``reference`` is given: :func:`gazelayer.certify.certify`."""
        return problem.certify(self.front, self.back, reference=reference)


@dataclass(frozen=True, eq=False)
class NTFStep:
    """One iterate of :func:`ntf_steps`.

    Attributes:
        iteration: full (front + back) iterations made; 0 is the starting point.
        front: front pattern ``(C, h, w)`` in [0, 1] (never modified afterwards).
        back: back pattern ``(C, H, W)`` in [0, 1] (never modified afterwards).
        objective: the weighted objective :func:`weighted_objective` of these patterns.
        converged: the objective's relative change over this iteration was at most ``tol``
            (the last step then).
        start: which starting point the NTF took (:func:`ntf_steps`'s ``candidates``): 0 for
            ``init`` (or transparent layers), ``k`` for ``candidates[k - 1]``, and
            ``len(candidates) + 1`` for the upsampled half-resolution fit (``coarse_iterations``).
        compared: the objectives of :func:`ntf_steps`'s ``compare`` pairs (same model, same
            stack), on every step.
        relaxed: this iteration's over-relaxed update (``relaxation > 1``) was kept.
        coarse_iterations: the half-resolution iterations made before the start (0 without
            ``coarse_iterations``; the same on every step).
        extrapolated: this iteration's update from the extrapolated point (``momentum``) was
            kept.
        line_steps: the steps ``a`` along the update's direction that the line search
            (``line_search``) kept in this iteration's front and back half-steps (1: the update
            itself; ``()`` without ``line_search`` and at the start).
    """

    iteration: int
    front: torch.Tensor
    back: torch.Tensor
    objective: float
    converged: bool
    start: int = 0
    compared: tuple[float, ...] = ()
    relaxed: bool = False
    coarse_iterations: int = 0
    extrapolated: bool = False
    line_steps: tuple[float, ...] = ()


def half_hw(hw: tuple[int, int]) -> tuple[int, int]:
    """The grid of :func:`downsample`: ``(ceil(h / 2), ceil(w / 2))`` pixels."""
    return tuple(-(-int(v) // 2) for v in hw)


def downsample(x: torch.Tensor) -> torch.Tensor:
    """``x`` (``(..., H, W)``, a pattern ``(C, H, W)`` or a stack ``(N, C, H, W)``) at half the
    resolution: the area means of 2x2 pixels, ``(..., ceil(H / 2), ceil(W / 2))`` (an odd side's
    last pixel: torch's adaptive average pooling, overlapping windows). The focal stack of a
    display at half the resolution over the same field (exactly, for even sides: the mean of the
    four pixels of a coarse one is the light it receives)."""
    hw = half_hw(x.shape[-2:])
    flat = x.reshape(-1, 1, *x.shape[-2:])
    return torch.nn.functional.adaptive_avg_pool2d(flat, hw).reshape(*x.shape[:-2], *hw)


def upsample(x: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """A coarse pattern ``(C, h, w)`` on a grid of ``hw = (H, W)`` pixels over the same field:
    bilinear interpolation between the pixel centres (``align_corners=False``, the edges held),
    clamped to [0, 1]."""
    up = torch.nn.functional.interpolate(x[None], size=tuple(hw), mode="bilinear", align_corners=False)
    return up[0].clamp(0.0, 1.0)


def depth_split(
    color: torch.Tensor,
    depth_dpt: torch.Tensor,
    front_dpt: float,
    back_dpt: float,
    front_hw: tuple[int, int],
    *,
    floor: float,
    cg_steps: int = DEPTH_SPLIT_CG_STEPS,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A start for the layered NTF taken from the RGB-D scene itself, no focal stack needed
    (issue 19; beyond the paper): the depth-weighted blending of multifocal displays (Akeley et
    al. 2004) done multiplicatively, i.e. in the log domain of the attenuations.

    A scene point of colour ``c`` at depth ``D`` puts the fraction
    ``w = clamp((D - D2) / (D1 - D2), 0, 1)`` of its attenuation on the front layer (at ``D1``)
    and the rest on the back (``D2``): the front should transmit ``t = c^w`` on the retina's
    grid. The front pattern is the least-squares fit of ``t`` through the forward model's front
    resampling ``U`` (:mod:`gazelayer.layers`: bilinear, ``align_corners=False``, edges held),
    ``min_f ||U f - t||^2``, by ``cg_steps`` conjugate-gradient steps on ``U^T U f = U^T t`` from
    ``t``'s area means (``U`` the identity when the grids are equal); the back is
    ``c / (U f)``; both are clamped to ``[floor, 1]`` (a multiplicative update cannot lift an
    exact zero). For the central view this is exact when every surface lies on a layer and the
    front's share is representable at the front's resolution; the pupil's parallax at occluding
    edges, and points outside the volume (put on the nearer layer, sharp, where the stack blurs
    them), are left to the NTF.

    Args:
        color: ``(C, H, W)`` scene colour in [0, 1] on the back layer's grid.
        depth_dpt: ``(H, W)`` scene depth in dpt (finite, >= 0).
        front_dpt: the front layer's distance ``D1`` in dpt.
        back_dpt: the back layer's distance ``D2`` in dpt (``!= front_dpt``).
        front_hw: the front grid ``(h, w)`` in pixels.
        floor: the patterns' lower bound, in (0, 1).
        cg_steps: conjugate-gradient steps of the front fit (>= 0).

    Returns:
        ``(front (C, h, w), back (C, H, W))`` in ``[floor, 1]``, ``color``'s dtype and device.
    """
    image_tensor("color", color, ndim=3, unit_range=True)
    c, hw = color.shape[0], tuple(color.shape[-2:])
    if not isinstance(depth_dpt, torch.Tensor) or tuple(depth_dpt.shape) != hw:
        raise ValueError(f"depth_dpt must be a tensor of shape {hw} (the colour's H, W)")
    if not torch.isfinite(depth_dpt).all() or (depth_dpt < 0).any():
        raise ValueError("depth_dpt must be finite and >= 0 (dpt)")
    d1 = real_number("front_dpt", front_dpt, nonnegative=True)
    d2 = real_number("back_dpt", back_dpt, nonnegative=True)
    if d1 == d2:
        raise ValueError(f"front_dpt and back_dpt must differ, both are {d1} dpt")
    if not 0 < real_number("floor", floor) < 1:
        raise ValueError(f"floor must lie in (0, 1), got {floor!r}")
    if isinstance(cg_steps, bool) or not isinstance(cg_steps, int) or cg_steps < 0:
        raise ValueError(f"cg_steps must be an int >= 0, got {cg_steps!r}")
    lo = tuple(int(v) for v in front_hw)
    col = color.clamp(floor, 1.0)
    share = ((depth_dpt.to(col) - d2) / (d1 - d2)).clamp(0.0, 1.0)
    t = col.pow(share)
    if lo == hw:
        front = t.clamp(floor, 1.0)
        return front, (col / front).clamp(floor, 1.0)

    def up(x):
        return torch.nn.functional.interpolate(x[None], size=hw, mode="bilinear", align_corners=False)[0]

    def up_adjoint(y):
        return torch.ops.aten.upsample_bilinear2d_backward(y[None], list(hw), [1, c, *lo], False)[0]

    front = torch.nn.functional.adaptive_avg_pool2d(t[None], lo)[0]
    res = up_adjoint(t - up(front))
    direction, rr = res.clone(), float((res * res).sum())
    for _ in range(cg_steps):
        if rr == 0.0:
            break
        normal = up_adjoint(up(direction))
        alpha = rr / float((direction * normal).sum())
        front = front + alpha * direction
        res = res - alpha * normal
        rr, previous = float((res * res).sum()), rr
        direction = res + (rr / previous) * direction
    front = front.clamp(floor, 1.0)
    return front, (col / up(front)).clamp(floor, 1.0)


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


def _check_weights(weights, n: int, device) -> torch.Tensor:
    w = torch.as_tensor(weights, dtype=torch.float64)
    if w.shape != (n,):
        raise ValueError(f"weights must have shape ({n},) like the stack's slices, got {tuple(w.shape)}")
    if not torch.isfinite(w).all() or (w < 0).any():
        raise ValueError(f"weights must be finite and >= 0, got {w.tolist()}")
    total = float(w.sum())
    if abs(total - 1.0) > 1e-4:
        raise ValueError(
            f"weights must sum to 1 (got {total:.6g}); normalise them first (weights / weights.sum())"
        )
    return w.to(device)


def _check_init(init, c: int, front_hw, back_hw, like: torch.Tensor, what: str = "init"):
    if not (isinstance(init, (tuple, list)) and len(init) == 2):
        raise ValueError(f"{what} must be a (front, back) pair of tensors")
    out = []
    for name, x, hw in ((f"{what} front", init[0], front_hw), (f"{what} back", init[1], back_hw)):
        if not isinstance(x, torch.Tensor) or tuple(x.shape) != (c, *hw):
            shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"{name} must have shape {(c, *hw)}, got {shape}")
        if not torch.isfinite(x).all() or x.min() < 0 or x.max() > 1:
            raise ValueError(f"{name} must be finite and in [0, 1] (clamp it first)")
        out.append(x.to(like))
    return out


def fit_cost(
    geometry: LayerGeometry,
    front_hw: tuple[int, int],
    back_hw: tuple[int, int],
    focus_dpt: Sequence[float],
    *,
    channels: int = 3,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    cell_px: float = FIT_CELL_PX,
    max_views_side: int | None = None,
    device_type: str = "cpu",
    coarse_iterations: int = 0,
    momentum: bool = False,
    line_search: bool = False,
) -> cost.Cost:
    """The memory :func:`ntf_steps` checks before it builds anything (bytes,
    :class:`gazelayer.cost.Cost`): :func:`gazelayer.cost.ntf_cost` of the fit on ``front_hw`` /
    ``back_hw`` pixels at ``focus_dpt`` (dpt, the slices of non-zero weight), plus, held at the
    same time, the half-resolution fit's (``coarse_iterations``) and the extrapolated try's one
    more set of a layer's views and one more stack (``momentum``), and the line search's one more
    set of a layer's views and three more stacks (``line_search``)."""
    kw = dict(
        channels=channels,
        accurate=sampling is PupilSampling.ACCURATE,
        cell_px=cell_px,
        max_views_side=max_views_side,
        device_type=device_type,
    )
    h, w = (int(v) for v in back_hw)
    needed = cost.ntf_cost(geometry, front_hw, back_hw, focus_dpt, **kw)
    if momentum or line_search:
        views = [
            cost.stack_model_cost(geometry, front_hw, back_hw, focus_dpt, kept_views=k, **kw).bytes
            for k in (3, 4)
        ]
        stack = 4 * len(focus_dpt) * channels * h * w
    if momentum:
        needed = needed + cost.Cost("the extrapolated try", views[1] - views[0] + stack)
    if line_search:
        needed = needed + cost.Cost("the line search", views[1] - views[0] + 3 * stack)
    if coarse_iterations:
        needed = needed + cost.ntf_cost(geometry, half_hw(front_hw), half_hw(back_hw), focus_dpt, **kw)
    return needed


def ntf_steps(
    stack: torch.Tensor,
    focus_dpt: torch.Tensor,
    weights: torch.Tensor,
    geometry: LayerGeometry,
    front_px: int | tuple[int, int],
    *,
    max_iterations: int = 30,
    tol: float = 1e-4,
    init: tuple[torch.Tensor, torch.Tensor] | None = None,
    update: Update = Update.RATIO_OF_SUMS,
    eps: float = 1e-6,
    max_views_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    cell_px: float = FIT_CELL_PX,
    max_bytes: int | None = None,
    candidates: Sequence[tuple[torch.Tensor, torch.Tensor]] = (),
    compare: Sequence[tuple[torch.Tensor, torch.Tensor]] = (),
    relaxation: float = 1.0,
    coarse_iterations: int = 0,
    momentum: bool = False,
    line_search: bool = False,
) -> Iterator[NTFStep]:
    """The NTF of :func:`ntf` one iteration at a time: an iterator of :class:`NTFStep`.

    It first yields the starting point (``iteration == 0``: ``init`` or transparent layers, or the
    best of ``candidates``), then one step per full (front then back) iteration, and stops after
    ``max_iterations`` or after the step whose objective changed by at most ``tol`` (relative;
    that step has ``converged``). The arguments are those of :func:`ntf` and are checked, and the
    forward model built, when this is called, not at the first ``next`` -- the memory too
    (:func:`gazelayer.cost.ntf_cost`, against ``max_bytes``). Closing the iterator early (e.g. a
    runtime abandoning a superseded job, Sec. 4) costs nothing further.

    ``candidates``: further ``(front, back)`` starting points in [0, 1] (issue 19: the previous
    patterns beside a fresh first pattern). The NTF starts from whichever of ``init`` and the
    candidates has the lowest objective (ties: the first); each costs one forward pass of the
    stack (the chosen one's is reused). Since the updates never increase the objective, every
    iterate is then at least as good as every candidate.

    ``compare``: ``(front, back)`` pairs whose objective is computed once (one forward pass
    each) and reported on every step (:attr:`NTFStep.compared`), never started from (e.g. a
    pattern already shown, that an iterate must beat before it is worth showing).

    ``relaxation`` ``ω`` in [1, 3] (issue 19): from the second iteration on, each update raises
    its ratio to the power ``ω``, ``p <- clamp(p * ratio^ω, 0, 1)`` (over-relaxed multiplicative
    updates; 1 is Eq. 4; the first iteration is Eq. 4's, which overshoots least from a far start).
    A full iteration with ``ω > 1`` is kept only if its objective is at most the previous one,
    else it is redone with ``ω = 1``, whose objective never increases: the iterates stay monotone,
    and an iteration costs twice when its relaxed try is refused (:attr:`NTFStep.relaxed` says
    which).

    ``coarse_iterations`` (>= 0; issue 19, coarse-to-fine): before the start is chosen, up to
    this many iterations (fewer when ``tol`` stops them) of the same NTF (same weights, update,
    ``relaxation``, sampling and ``cell_px``) on the display at half the resolution: the stack
    and ``init`` and the ``candidates`` reduced by 2x2 area means (:func:`downsample`; the
    coarse NTF starts from the best of them), the front grid ``ceil(h / 2) x ceil(w / 2)``,
    ``geometry`` (its field) unchanged. Its patterns, bilinearly upsampled and clamped
    (:func:`upsample`), are one more candidate (``start == len(candidates) + 1``), taken only
    when their objective is the lowest: one forward pass more, and the coarse fit's model is built
    beside the full one's (the memory check covers both). Only the full-resolution steps are
    yielded (:attr:`NTFStep.coarse_iterations` says how many coarse ones came first).

    ``momentum`` (issue 19): Nesterov's extrapolation with adaptive restart, in the log domain.
    With ``t_1 = 1``, ``t_{k+1} = (1 + sqrt(1 + 4 t_k^2)) / 2`` and ``beta_k = (t_k - 1) /
    t_{k+1}``, iteration ``k + 1`` (from the third on) first tries the update (with ``ω``) from
    ``y = clamp(p_k r^beta_k, 0, 1)`` for both layers, ``r = p_k / p_{k-1}`` clamped to
    ``[1/4, 4]`` (an exact zero stays zero), and keeps it if its objective is at most the last
    one; otherwise ``t`` restarts at 1 and the iteration makes the usual tries from ``p_k``. The
    iterates stay monotone; the extrapolated point costs one more operator and forward pass per
    iteration (and one more set of views and one stack of memory, which the check counts), and a
    refused try its whole update (:attr:`NTFStep.extrapolated` says which were kept).

    ``line_search`` (issue 19): an exact line search along each half-step's multiplicative
    direction (Eq. 4's, with ``ω``, from whichever point the try starts). With ``e = F p - r_hat``
    (the stack before the update) and ``F d = F p' - F p`` (the update's stack, no pass more),
    ``a* = -sum_n w_n <e_n, F_n d> / sum_n w_n ||F_n d||^2`` minimises the quadratic along ``d``;
    ``clamp(p + a d, 0, 1)`` with ``a = min(a*, LINE_SEARCH_MAX_STEP)`` (``a* > 0``; else ``a = 1``)
    is kept when its objective is at most ``p'``'s. Steps ``a < 1`` are allowed: measured on the
    two-plane scene, ``a*`` is 0.5-0.65 along the over-relaxed (``ω = 2``) direction after the first
    iteration, and ``p + a d`` (``0 <= a <= 1``) stays in the box. It costs the views of that point,
    and a forward pass unless the clamp changed nothing (then its stack is ``F p + a F d``), for
    every ``a != 1``. It needs ``momentum`` (refused alone: by itself it zig-zags, as exact line
    searches do, and ends 1.17-1.25 times the plain NTF's objective after 100-300 iterations with
    ``ω = 2``) and composes with it and with ``relaxation``: it rescales the step their update takes
    and never raises that update's objective, so their safeguards hold as before
    (:attr:`NTFStep.line_steps` says what was kept).
    """
    inits = dict(zip(("init_front", "init_back"), init)) if isinstance(init, (tuple, list)) else {}
    for what, pairs in (("candidate", candidates), ("compare", compare)):
        if not isinstance(pairs, (tuple, list)):
            raise ValueError(f"{what}s must be a sequence of (front, back) pairs, got {type(pairs).__name__}")
        for k, pair in enumerate(pairs):
            if isinstance(pair, (tuple, list)) and len(pair) == 2:
                inits.update({f"{what} {k} front": pair[0], f"{what} {k} back": pair[1]})
    without_grad("ntf", stack=stack, **inits)
    image_tensor("stack", stack, ndim=4, unit_range=True)
    n, c, h, w = stack.shape
    wts = _check_weights(weights, n, stack.device)
    focus = torch.as_tensor(focus_dpt, dtype=torch.float64)
    if focus.shape != (n,):
        raise ValueError(
            f"focus_dpt must have shape ({n},) like the stack's slices, got {tuple(focus.shape)}"
        )
    if not isinstance(geometry, LayerGeometry):
        raise ValueError(f"geometry must be a LayerGeometry, got {type(geometry).__name__}")
    front_hw = optics.front_hw((h, w), front_px)
    if isinstance(max_iterations, bool) or not (isinstance(max_iterations, int) and max_iterations >= 0):
        raise ValueError(f"max_iterations must be an int >= 0, got {max_iterations!r}")
    tol = real_number("tol", tol, nonnegative=True)
    eps = real_number("eps", eps, positive=True)
    if not isinstance(update, Update):
        raise ValueError(f"update must be an Update, got {update!r}")
    relaxation = real_number("relaxation", relaxation)
    if not 1.0 <= relaxation <= 3.0:
        raise ValueError(f"relaxation must lie in [1, 3], got {relaxation!r}")
    if isinstance(coarse_iterations, bool) or not (
        isinstance(coarse_iterations, int) and coarse_iterations >= 0
    ):
        raise ValueError(f"coarse_iterations must be an int >= 0, got {coarse_iterations!r}")
    if not isinstance(momentum, bool):
        raise ValueError(f"momentum must be a bool, got {momentum!r}")
    if not isinstance(line_search, bool):
        raise ValueError(f"line_search must be a bool, got {line_search!r}")
    if line_search and not momentum:
        raise ValueError(
            "line_search=True needs momentum=True (alone its exact steps zig-zag: measured 1.17-1.25 x "
            "the plain NTF's objective after 100-300 iterations with relaxation 2)"
        )

    active = (wts > 0).nonzero().flatten()
    target = stack[active]
    w_active = wts[active]
    w4 = w_active.to(stack.dtype)[:, None, None, None]
    needed = fit_cost(
        geometry,
        front_hw,
        (h, w),
        focus[active.cpu()].tolist(),
        channels=c,
        sampling=sampling,
        cell_px=cell_px,
        max_views_side=max_views_side,
        device_type=stack.device.type,
        coarse_iterations=coarse_iterations,
        momentum=momentum,
        line_search=line_search,
    )
    cost.check(needed, max_bytes)
    model = StackModel.create(
        geometry,
        front_hw,
        (h, w),
        focus[active.cpu()],
        max_views_side=max_views_side,
        sampling=sampling,
        cell_px=cell_px,
        device=stack.device,
        dtype=stack.dtype,
        max_bytes=max_bytes,
    )
    weighted = None  # the adjoint's input for the ratio of sums: w * target (written once), w * perceived
    if update is Update.RATIO_OF_SUMS:
        weighted = torch.empty((2, *target.shape), device=target.device, dtype=target.dtype)
        torch.mul(w4, target, out=weighted[0])

    if init is None:
        front = torch.ones((c, *front_hw), device=stack.device, dtype=stack.dtype)
        back = torch.ones((c, h, w), device=stack.device, dtype=stack.dtype)
    else:
        front, back = _check_init(init, c, front_hw, (h, w), stack)
    starts = [(front, back)] + [
        _check_init(cand, c, front_hw, (h, w), stack, f"candidate {k}") for k, cand in enumerate(candidates)
    ]
    compared_pairs = [
        _check_init(pair, c, front_hw, (h, w), stack, f"compare {k}") for k, pair in enumerate(compare)
    ]
    coarse = None
    if coarse_iterations:
        coarse = ntf_steps(
            downsample(stack),
            focus,
            wts,
            geometry,
            half_hw(front_hw),
            max_iterations=coarse_iterations,
            tol=tol,
            init=(downsample(front), downsample(back)),
            update=update,
            eps=eps,
            max_views_side=max_views_side,
            sampling=sampling,
            cell_px=cell_px,
            max_bytes=max_bytes,
            candidates=[(downsample(f), downsample(b)) for f, b in starts[1:]],
            relaxation=relaxation,
            momentum=momentum,
            line_search=line_search,
        )

    def step(op: LayerOperator, pattern: torch.Tensor, perceived: torch.Tensor, omega: float) -> torch.Tensor:
        """The multiplicative update of ``pattern`` through ``op`` (its layer -> the stack), its
        ratio raised to ``omega``."""
        if update is Update.RATIO_OF_SUMS:
            torch.mul(w4, perceived, out=weighted[1])
            num, den = op.adjoint(weighted)
            ratio = num.add_(eps).div_(den.add_(eps))
        else:
            num, den = op.adjoint_per_slice(torch.stack([target, perceived]))
            ratio = (w4 * (num + eps) / (den + eps)).sum(0)
        return (pattern * (ratio if omega == 1.0 else ratio.pow_(omega))).clamp_(0.0, 1.0)

    def start(front: torch.Tensor, back: torch.Tensor):
        """The operator of the front update, the perceived stack and the objective at a start."""
        a_front = model.operator(Layer.FRONT, model.layer_views(Layer.BACK, back))
        perceived = a_front.forward_views(a_front.views(front))
        return a_front, perceived, float(weighted_objective(target, perceived, w_active))

    def search(
        op: LayerOperator, p0: torch.Tensor, per0: torch.Tensor, p1: torch.Tensor, vp1, per1, vp0=None
    ):
        """The line search along ``d = p1 - p0`` (``per0``, ``per1``: their stacks; ``vp0``,
        ``vp1``: their views, ``vp0`` where known): the point kept, its views, its stack, its
        objective and the step ``a``. An unclamped point's views and stack are the linear
        combinations of the ends' (no transform, no forward pass)."""
        fd = per1 - per0
        den = float((w_active * (fd * fd).flatten(1).sum(1, dtype=torch.float64)).sum())
        num = float((w_active * ((target - per0) * fd).flatten(1).sum(1, dtype=torch.float64)).sum())
        a = min(num / den, LINE_SEARCH_MAX_STEP) if den > 0 and num > 0 else 1.0
        obj1 = float(weighted_objective(target, per1, w_active))
        if a == 1.0:
            return p1, vp1, per1, obj1, 1.0
        free = torch.lerp(p0, p1, a)
        p = free.clamp(0.0, 1.0)
        if torch.equal(p, free):
            vp = (None if vp0 is None else model.lerp_views(vp0, vp1, a)) or op.views(p)
            per = fd.mul_(a).add_(per0)
        else:
            vp = op.views(p)
            per = op.forward_views(vp)
        obj = float(weighted_objective(target, per, w_active))
        return (p, vp, per, obj, a) if obj <= obj1 else (p1, vp1, per1, obj1, 1.0)

    def extrapolate(p: torch.Tensor, earlier: torch.Tensor, beta: float) -> torch.Tensor:
        """Nesterov's point in the log domain: ``p (p / earlier)^beta``, the ratio clamped."""
        return (p * (p / earlier.clamp_min(1e-12)).clamp(0.25, 4.0).pow(beta)).clamp(0.0, 1.0)

    def iterate() -> Iterator[NTFStep]:
        # each half-step's operator keeps the fixed layer's views; the updated pattern's views
        # serve the perceive that follows and the next operator
        made = 0
        if coarse is not None:
            with contextlib.closing(coarse):
                for last in coarse:
                    made = last.iteration
            starts.append((upsample(last.front, front_hw), upsample(last.back, (h, w))))
        best = None
        for k, (f, b) in enumerate(starts):
            got = start(f, b)
            if best is None or got[2] < best[2][2]:
                best = (k, (f, b), got)
        chosen, (front, back), (a_front, perceived, prev) = best
        compared = tuple(start(f, b)[2] for f, b in compared_pairs)
        yield NTFStep(0, front, back, prev, False, chosen, compared, coarse_iterations=made)
        earlier, t = None, 1.0  # the iterate before (front, back); Nesterov's sequence
        for it in range(1, max_iterations + 1):
            tries = [(relaxation, True)] if relaxation != 1.0 and it > 1 else []  # (omega, from p_k)
            tries.append((1.0, True))
            if momentum and earlier is not None:
                t_next = (1.0 + math.sqrt(1.0 + 4.0 * t * t)) / 2.0
                beta, t = (t - 1.0) / t_next, t_next
                if beta > 0:
                    tries.insert(0, (relaxation, False))
            for k, (omega, plain) in enumerate(tries):
                if plain:
                    f0, b0, op, per = front, back, a_front, perceived
                else:
                    f0, b0 = extrapolate(front, earlier[0], beta), extrapolate(back, earlier[1], beta)
                    op = model.operator(Layer.FRONT, model.layer_views(Layer.BACK, b0))
                    per = op.forward_views(op.views(f0))
                f = step(op, f0, per, omega)
                vf = op.views(f)
                p = op.forward_views(vf)
                steps = ()
                if line_search:
                    f, vf, p, _, a = search(op, f0, per, f, vf, p)
                    steps = (a,)
                if k == len(tries) - 1:
                    perceived = per = None  # no retry from here: free the stack before the next passes
                a_back = model.operator(Layer.BACK, vf)
                b = step(a_back, b0, p, omega)
                vb = a_back.views(b)
                p1 = a_back.forward_views(vb)
                if line_search:  # op's fixed layer: b0's views
                    b, vb, p, cur, a = search(a_back, b0, p, b, vb, p1, op.fixed)
                    steps += (a,)
                else:
                    p, cur = p1, float(weighted_objective(target, p1, w_active))
                if k == len(tries) - 1 or cur <= prev:
                    break
            if plain and not tries[0][1]:
                t = 1.0  # the extrapolated try was refused: restart the sequence
            earlier = (front, back)
            front, back, perceived = f, b, p
            a_front = model.operator(Layer.FRONT, vb)
            converged = abs(prev - cur) <= tol * max(prev, 1e-30)
            yield NTFStep(
                it, front, back, cur, converged, chosen, compared, omega != 1.0, made, not plain, steps
            )
            if converged:
                return
            prev = cur

    return iterate()


def ntf(
    stack: torch.Tensor,
    focus_dpt: torch.Tensor,
    weights: torch.Tensor,
    geometry: LayerGeometry,
    front_px: int | tuple[int, int],
    *,
    max_iterations: int = 30,
    tol: float = 1e-4,
    init: tuple[torch.Tensor, torch.Tensor] | None = None,
    update: Update = Update.RATIO_OF_SUMS,
    eps: float = 1e-6,
    max_views_side: int | None = None,
    sampling: PupilSampling = PupilSampling.ACCURATE,
    cell_px: float = FIT_CELL_PX,
    candidates: Sequence[tuple[torch.Tensor, torch.Tensor]] = (),
    relaxation: float = 1.0,
    coarse_iterations: int = 0,
    momentum: bool = False,
    line_search: bool = False,
    callback: Callable[[int, torch.Tensor, torch.Tensor], None] | None = None,
    max_bytes: int | None = None,
) -> NTFResult:
    """Two attenuation patterns whose perceived images fit a weighted focal stack (Eq. 3-4), with the
    forward model of :mod:`gazelayer.layers` (by default the accurate eye, issue 13).

    Args:
        stack: target focal stack ``(N, C, H, W)`` in [0, 1] (the back grid; Sec. 3.3).
        focus_dpt: focus distance of each slice, ``(N,)`` in dpt.
        weights: slice weights ``w_n`` ``(N,)``, >= 0, summing to 1 (refused otherwise; slices of
            weight 0 are skipped).
        geometry: the layers' virtual-image distances (dpt), their field (rad) and the eye
            (its pupil, the eye box of Sec. 3.3): a :class:`gazelayer.layers.LayerGeometry`, e.g.
            ``LayerGeometry.of(display, front_dpt, back_dpt)``.
        front_px: front panel resolution: pixels across (an int; the height follows the back's
            aspect ratio, :func:`gazelayer.optics.front_hw`) or ``(h, w)``
            (``display.front_hw((H, W))``).
        max_iterations: cap on full (front then back) iterations (>= 0).
        tol: stop when the objective's relative change over one iteration is at most ``tol``.
        init: starting ``(front, back)`` in [0, 1] (e.g. the panel-aligned closed form of
            Sec. 3.5); default fully transparent (ones). Entries at exactly 0 stay 0 under
            multiplicative updates.
        update: :class:`Update` form of Eq. 4.
        eps: added to numerator and denominator of every ratio (no 0/0; keeps monotonicity).
        max_views_side: cap on the pupil grid's (or cells') side per slice (default: Eq. 1, or
            :func:`gazelayer.layers.cell_side`, exactly); an approximation that speeds up stacks
            with very large blurs (e.g. static layers far apart).
        sampling: the forward model fitted (:class:`gazelayer.layers.PupilSampling`): the
            accurate eye (default), or Eq. 1's fast grid, the paper's (patterns fitted with it
            lose 0.2-2.2 dB, 1.0 on average, under the accurate eye that judges results, issue 13).
        cell_px: the accurate eye's pupil-cell size (:func:`gazelayer.layers.cell_side`) for the
            fit: :data:`FIT_CELL_PX` = 1 px, twice the judging eye's. Measured (issue 13): under
            the judging eye as good as fitting with its own cells (the same or up to 0.2 dB
            better) at about half the time, 0.7-2 times Eq. 1's.
        candidates: further starting points; the NTF starts from the one (``init`` or a
            candidate) with the lowest objective (:func:`ntf_steps`).
        relaxation: the over-relaxation exponent ``ω`` in [1, 3] of the updates, safeguarded
            (:func:`ntf_steps`); 1 is Eq. 4.
        coarse_iterations: iterations at half the resolution whose upsampled patterns are one
            more candidate start (coarse-to-fine, :func:`ntf_steps`); 0: none.
        momentum: Nesterov's extrapolation with adaptive restart, safeguarded (:func:`ntf_steps`).
        line_search: an exact line search along each half-step's multiplicative direction,
            safeguarded (:func:`ntf_steps`).
        callback: called as ``callback(iteration, front, back)`` after each iteration (1-based),
            e.g. to show intermediate patterns at vsync; the tensors are not modified later.
            :func:`ntf_steps` gives the same iterates as an iterator.
        max_bytes: the memory limit, checked before the forward model is built
            (:func:`gazelayer.cost.ntf_cost`; default :func:`gazelayer.cost.default_max_bytes`):
            :class:`gazelayer.errors.CostError` when the fit would not fit (a slice far from both
            layers, e.g. ``focus_dpt = [1e3, 1, 2]``, needs blurs thousands of pixels wide).

    Returns:
        :class:`NTFResult` with the patterns, the objective per iteration and the count.
    """
    objective = []
    for s in ntf_steps(
        stack,
        focus_dpt,
        weights,
        geometry,
        front_px,
        max_iterations=max_iterations,
        tol=tol,
        init=init,
        update=update,
        eps=eps,
        max_views_side=max_views_side,
        sampling=sampling,
        cell_px=cell_px,
        max_bytes=max_bytes,
        candidates=candidates,
        relaxation=relaxation,
        coarse_iterations=coarse_iterations,
        momentum=momentum,
        line_search=line_search,
    ):
        objective.append(s.objective)
        if callback is not None and s.iteration > 0:
            callback(s.iteration, s.front, s.back)
    return NTFResult(s.front, s.back, torch.tensor(objective, dtype=torch.float64), s.iteration, s.converged)
