"""The NTF iteration (Sec. 3.4, Eq. 3-4): :func:`ntf_steps` yields one :class:`NTFStep` per
iteration, :func:`ntf` is its last step. The update rules are :mod:`gazelayer.decompose.rules`;
the solver reaches the forward model only through :meth:`gazelayer.layers.StackModel.operator`
and the :class:`gazelayer.layers.LayerOperator` interface."""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import torch

from gazelayer import cost, optics, time_cost
from gazelayer.checks import image_tensor, without_grad
from gazelayer.decompose.rules import Fit, extrapolate, line_search, nesterov_step, update
from gazelayer.decompose.settings import NTFSettings
from gazelayer.decompose.starts import downsample, half_hw, upsample
from gazelayer.layers import Layer, LayerGeometry, LayerOperator, StackModel

__all__ = ["NTFResult", "NTFStep", "ntf", "ntf_steps", "fit_cost"]

Pair = tuple[torch.Tensor, torch.Tensor]

#: The settings the functions default to (frozen, so one value serves every call).
DEFAULT_SETTINGS = NTFSettings()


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
            ``len(candidates) + 1`` for the upsampled half-resolution fit (``settings.coarse_iterations``).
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


def _fit_model(geometry, front_hw, back_hw, focus_dpt, settings: NTFSettings) -> StackModel:
    """The model the fit builds (its layout only: nothing large allocated, no check)."""
    return StackModel.plan(
        geometry,
        front_hw,
        back_hw,
        focus_dpt,
        max_views_side=settings.max_views_side,
        sampling=settings.sampling,
        cell_px=settings.cell_px,
    )


def _plain_fit_cost(model: StackModel, channels: int, device_type: str) -> cost.Cost:
    """The model with three sets of one layer's kept views (the previous and the new pattern of the
    layer just updated, and the other layer's), two stacks mapped back at once (numerator and
    denominator), and the target, weighted target and perceived stacks."""
    c = model.cost(channels, stacks=2, kept_views=3, device_type=device_type, what="NTF")  # Eq. 1 keeps none
    h, w = model.back_hw
    stacks = 4 * 4 * len(model.focus_dpt) * channels * h * w  # float32
    return cost.Cost(c.what, c.bytes + int(cost.SLACK * stacks), c.counts, c.hint)


def fit_cost(
    geometry: LayerGeometry,
    front_hw: tuple[int, int],
    back_hw: tuple[int, int],
    focus_dpt: Sequence[float],
    settings: NTFSettings = DEFAULT_SETTINGS,
    *,
    channels: int = 3,
    device_type: str = "cpu",
) -> cost.Cost:
    """The memory :func:`ntf_steps` checks before it builds anything (bytes,
    :class:`gazelayer.cost.Cost`), composed from what its models report
    (:meth:`gazelayer.layers.StackModel.cost`) for the fit on ``front_hw`` / ``back_hw`` pixels at
    ``focus_dpt`` (dpt, the slices of non-zero weight): the model with three sets of kept views
    and two stacks mapped back at once, and the target, weighted target and perceived stacks;
    plus, held at the same time, the half-resolution fit's (``settings.coarse_iterations``) and
    the extrapolated try's one more set of a layer's views and one more stack
    (``settings.momentum``), and the line search's one more set of a layer's views and three more
    stacks (``settings.line_search``)."""
    if not isinstance(settings, NTFSettings):
        raise ValueError(f"settings must be an NTFSettings, got {type(settings).__name__}")
    model = _fit_model(geometry, front_hw, back_hw, focus_dpt, settings)
    needed = _plain_fit_cost(model, channels, device_type)
    if settings.momentum or settings.line_search:
        views = [model.cost(channels, kept_views=k, device_type=device_type).bytes for k in (3, 4)]
        stack = 4 * len(model.focus_dpt) * channels * model.back_hw[0] * model.back_hw[1]
    if settings.momentum:
        needed = needed + cost.Cost("the extrapolated try", views[1] - views[0] + stack)
    if settings.line_search:
        needed = needed + cost.Cost("the line search", views[1] - views[0] + 3 * stack)
    if settings.coarse_iterations:
        coarse = _fit_model(geometry, half_hw(front_hw), half_hw(back_hw), focus_dpt, settings)
        needed = needed + _plain_fit_cost(coarse, channels, device_type)
    return needed


@dataclass(frozen=True, eq=False)
class _Setup:
    """A checked NTF before its first iteration: the shared problem, the model, the starts (``init``
    or transparent first), the pairs to compare, the coarse fit's iterator (or ``None``)."""

    fit: Fit
    model: StackModel
    starts: list[Pair]
    compared: list[Pair]
    coarse: Iterator[NTFStep] | None


def _grad_free(stack: torch.Tensor, init, candidates, compare) -> None:
    """Refuse tensors that require grad by name (the updates write into buffers)."""
    inits = dict(zip(("init_front", "init_back"), init)) if isinstance(init, (tuple, list)) else {}
    for what, pairs in (("candidate", candidates), ("compare", compare)):
        if not isinstance(pairs, (tuple, list)):
            raise ValueError(f"{what}s must be a sequence of (front, back) pairs, got {type(pairs).__name__}")
        for k, pair in enumerate(pairs):
            if isinstance(pair, (tuple, list)) and len(pair) == 2:
                inits.update({f"{what} {k} front": pair[0], f"{what} {k} back": pair[1]})
    without_grad("ntf", stack=stack, **inits)


def _setup(
    stack, focus_dpt, weights, geometry, front_px, settings, init, candidates, compare, max_bytes
) -> _Setup:
    """Check everything, the memory first, then build the model and the starts."""
    if not isinstance(settings, NTFSettings):
        raise ValueError(f"settings must be an NTFSettings, got {type(settings).__name__}")
    _grad_free(stack, init, candidates, compare)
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
    active = (wts > 0).nonzero().flatten()
    slices = focus[active.cpu()]
    needed = fit_cost(
        geometry, front_hw, (h, w), slices.tolist(), settings, channels=c, device_type=stack.device.type
    )
    cost.check(cost.plus_patterns(needed, front_hw, (h, w), c), max_bytes)  # front_px=100000: CostError
    time_cost.check_seconds(time_cost.ntf_seconds(needed, settings.max_iterations, c))
    model = StackModel.plan(  # its memory is part of what was just checked
        geometry,
        front_hw,
        (h, w),
        slices,
        max_views_side=settings.max_views_side,
        sampling=settings.sampling,
        cell_px=settings.cell_px,
        device=stack.device,
        dtype=stack.dtype,
    )
    fit = Fit.create(stack[active], wts[active], settings)
    if init is None:
        front = torch.ones((c, *front_hw), device=stack.device, dtype=stack.dtype)
        back = torch.ones((c, h, w), device=stack.device, dtype=stack.dtype)
    else:
        front, back = _check_init(init, c, front_hw, (h, w), stack)
    starts = [(front, back)] + [
        _check_init(cand, c, front_hw, (h, w), stack, f"candidate {k}") for k, cand in enumerate(candidates)
    ]
    compared = [
        _check_init(pair, c, front_hw, (h, w), stack, f"compare {k}") for k, pair in enumerate(compare)
    ]
    coarse = None
    if settings.coarse_iterations:
        coarse = ntf_steps(
            downsample(stack),
            focus,
            wts,
            geometry,
            half_hw(front_hw),
            dataclasses.replace(settings, max_iterations=settings.coarse_iterations, coarse_iterations=0),
            init=(downsample(front), downsample(back)),
            candidates=[(downsample(f), downsample(b)) for f, b in starts[1:]],
            max_bytes=max_bytes,
        )
    return _Setup(fit, model, starts, compared, coarse)


def _start(
    setup: _Setup, front: torch.Tensor, back: torch.Tensor
) -> tuple[LayerOperator, torch.Tensor, float]:
    """The operator of the front update, the perceived stack and the objective at a start."""
    a_front = setup.model.operator(Layer.FRONT, back)
    perceived = a_front.forward_views(a_front.views(front))
    return a_front, perceived, setup.fit.objective(perceived)


@dataclass(eq=False)
class _Iterate:
    """The current iterate of one :func:`ntf_steps` generator (owned by it) and what the next
    iteration reuses: the front update's operator (the back's views kept), the perceived stack,
    the objective, the iterate before and Nesterov's ``t``."""

    front: torch.Tensor
    back: torch.Tensor
    a_front: LayerOperator
    perceived: torch.Tensor | None
    prev: float
    earlier: Pair | None = None
    t: float = 1.0


def _tries(settings: NTFSettings, s: _Iterate, it: int) -> tuple[list[tuple[float, bool]], float]:
    """The tries of iteration ``it``, ``(omega, from p_k)`` in order (the extrapolated one first,
    then the over-relaxed one, then Eq. 4's), and the momentum's ``beta``; advances ``s.t``."""
    tries = [(settings.relaxation, True)] if settings.relaxation != 1.0 and it > 1 else []
    tries.append((1.0, True))
    beta = 0.0
    if settings.momentum and s.earlier is not None:
        beta, s.t = nesterov_step(s.t)
        if beta > 0:
            tries.insert(0, (settings.relaxation, False))
    return tries, beta


def _iteration(setup: _Setup, s: _Iterate, it: int) -> tuple[float, float, bool, tuple[float, ...]]:
    """One full (front then back) iteration: each try in turn until one's objective is at most
    the last (the last try, Eq. 4's from ``p_k``, never raises it). Moves ``s`` on; returns the
    objective, the try's ``omega``, whether it started from ``p_k`` and the line-search steps."""
    fit, model, searching = setup.fit, setup.model, setup.fit.settings.line_search
    tries, beta = _tries(fit.settings, s, it)
    for k, (omega, plain) in enumerate(tries):
        if plain:
            f0, b0, op, per = s.front, s.back, s.a_front, s.perceived
        else:
            f0, b0 = extrapolate(s.front, s.earlier[0], beta), extrapolate(s.back, s.earlier[1], beta)
            op = model.operator(Layer.FRONT, b0)
            per = op.forward_views(op.views(f0))
        f = update(fit, op, f0, per, omega)
        vf = op.views(f)
        p = op.forward_views(vf)
        steps: tuple[float, ...] = ()
        if searching:
            f, vf, p, _, a = line_search(fit, op, (f0, per, None), (f, vf, p))
            steps = (a,)
        if k == len(tries) - 1:
            s.perceived = per = None  # no retry from here: free the stack before the next passes
        a_back = op.other(vf)
        b = update(fit, a_back, b0, p, omega)
        vb = a_back.views(b)
        p1 = a_back.forward_views(vb)
        if searching:  # op's fixed layer: b0's views
            b, vb, p, cur, a = line_search(fit, a_back, (b0, p, op.fixed), (b, vb, p1))
            steps += (a,)
        else:
            p, cur = p1, fit.objective(p1)
        if k == len(tries) - 1 or cur <= s.prev:
            break
    if plain and not tries[0][1]:
        s.t = 1.0  # the extrapolated try was refused: restart the sequence
    s.earlier = (s.front, s.back)
    s.front, s.back, s.perceived = f, b, p
    s.a_front = a_back.other(vb)
    return cur, omega, plain, steps


def _run(setup: _Setup) -> Iterator[NTFStep]:
    """The iterates: the best start, then one step per iteration until converged or the cap."""
    settings, made, starts = setup.fit.settings, 0, list(setup.starts)
    if setup.coarse is not None:
        with contextlib.closing(setup.coarse):
            for last in setup.coarse:
                made = last.iteration
        front_hw, back_hw = (tuple(x.shape[-2:]) for x in setup.starts[0])
        starts.append((upsample(last.front, front_hw), upsample(last.back, back_hw)))
    best = None
    for k, (f, b) in enumerate(starts):
        got = _start(setup, f, b)
        if best is None or got[2] < best[2][2]:
            best = (k, (f, b), got)
    chosen, (front, back), (a_front, perceived, prev) = best
    compared = tuple(_start(setup, f, b)[2] for f, b in setup.compared)
    yield NTFStep(0, front, back, prev, False, chosen, compared, coarse_iterations=made)
    s = _Iterate(front, back, a_front, perceived, prev)
    for it in range(1, settings.max_iterations + 1):
        cur, omega, plain, steps = _iteration(setup, s, it)
        converged = abs(s.prev - cur) <= settings.tol * max(s.prev, 1e-30)
        yield NTFStep(
            it, s.front, s.back, cur, converged, chosen, compared, omega != 1.0, made, not plain, steps
        )
        if converged:
            return
        s.prev = cur


def ntf_steps(
    stack: torch.Tensor,
    focus_dpt: torch.Tensor,
    weights: torch.Tensor,
    geometry: LayerGeometry,
    front_px: int | tuple[int, int],
    settings: NTFSettings = DEFAULT_SETTINGS,
    *,
    init: Pair | None = None,
    candidates: Sequence[Pair] = (),
    compare: Sequence[Pair] = (),
    max_bytes: int | None = None,
) -> Iterator[NTFStep]:
    """The NTF of :func:`ntf` one iteration at a time: an iterator of :class:`NTFStep`.

    It first yields the starting point (``iteration == 0``: ``init`` or transparent layers, or the
    best of ``candidates``), then one step per full (front then back) iteration, and stops after
    ``settings.max_iterations`` or after the step whose objective changed by at most ``settings.tol`` (relative;
    that step has ``converged``). The arguments are those of :func:`ntf` and are checked, and the
    forward model built, when this is called, not at the first ``next`` -- the memory too
    (:func:`fit_cost`, against ``max_bytes``). Closing the iterator early (e.g. a
    runtime abandoning a superseded job, Sec. 4) costs nothing further.

    ``candidates``: further ``(front, back)`` starting points in [0, 1] (issue 19: the previous
    patterns beside a fresh first pattern). The NTF starts from whichever of ``init`` and the
    candidates has the lowest objective (ties: the first); each costs one forward pass of the
    stack (the chosen one's is reused). Since the updates never increase the objective, every
    iterate is then at least as good as every candidate.

    ``compare``: ``(front, back)`` pairs whose objective is computed once (one forward pass
    each) and reported on every step (:attr:`NTFStep.compared`), never started from (e.g. a
    pattern already shown, that an iterate must beat before it is worth showing).

    ``settings.relaxation`` ``ω`` in [1, 3] (issue 19): from the second iteration on, each update raises
    its ratio to the power ``ω``, ``p <- clamp(p * ratio^ω, 0, 1)`` (over-relaxed multiplicative
    updates; 1 is Eq. 4; the first iteration is Eq. 4's, which overshoots least from a far start).
    A full iteration with ``ω > 1`` is kept only if its objective is at most the previous one,
    else it is redone with ``ω = 1``, whose objective never increases: the iterates stay monotone,
    and an iteration costs twice when its relaxed try is refused (:attr:`NTFStep.relaxed` says
    which).

    ``settings.coarse_iterations`` (>= 0; issue 19, coarse-to-fine): before the start is chosen, up to
    this many iterations (fewer when ``tol`` stops them) of the same NTF (same weights, update,
    ``relaxation``, sampling and ``cell_px``) on the display at half the resolution: the stack
    and ``init`` and the ``candidates`` reduced by 2x2 area means (:func:`downsample`; the
    coarse NTF starts from the best of them), the front grid ``ceil(h / 2) x ceil(w / 2)``,
    ``geometry`` (its field) unchanged. Its patterns, bilinearly upsampled and clamped
    (:func:`upsample`), are one more candidate (``start == len(candidates) + 1``), taken only
    when their objective is the lowest: one forward pass more, and the coarse fit's model is built
    beside the full one's (the memory check covers both). Only the full-resolution steps are
    yielded (:attr:`NTFStep.coarse_iterations` says how many coarse ones came first).

    ``settings.momentum`` (issue 19): Nesterov's extrapolation with adaptive restart, in the log domain.
    With ``t_1 = 1``, ``t_{k+1} = (1 + sqrt(1 + 4 t_k^2)) / 2`` and ``beta_k = (t_k - 1) /
    t_{k+1}``, iteration ``k + 1`` (from the third on) first tries the update (with ``ω``) from
    ``y = clamp(p_k r^beta_k, 0, 1)`` for both layers, ``r = p_k / p_{k-1}`` clamped to
    ``[1/4, 4]`` (an exact zero stays zero), and keeps it if its objective is at most the last
    one; otherwise ``t`` restarts at 1 and the iteration makes the usual tries from ``p_k``. The
    iterates stay monotone; the extrapolated point costs one more operator and forward pass per
    iteration (and one more set of views and one stack of memory, which the check counts), and a
    refused try its whole update (:attr:`NTFStep.extrapolated` says which were kept).

    ``settings.line_search`` (issue 19): an exact line search along each half-step's multiplicative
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
    return _run(
        _setup(stack, focus_dpt, weights, geometry, front_px, settings, init, candidates, compare, max_bytes)
    )


def ntf(
    stack: torch.Tensor,
    focus_dpt: torch.Tensor,
    weights: torch.Tensor,
    geometry: LayerGeometry,
    front_px: int | tuple[int, int],
    settings: NTFSettings = DEFAULT_SETTINGS,
    *,
    init: Pair | None = None,
    candidates: Sequence[Pair] = (),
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
        settings: how the NTF runs (:class:`NTFSettings`: iterations, tolerance, the form of
            Eq. 4, the eye fitted and its cells, over-relaxation, coarse-to-fine, momentum, line
            search); default ``NTFSettings()``, the planner's. ``NTFSettings.paper(tol=1e-4)`` is
            the paper's Eq. 4 run to a tight tolerance.
        init: starting ``(front, back)`` in [0, 1] (e.g. the panel-aligned closed form of
            Sec. 3.5); default fully transparent (ones). Entries at exactly 0 stay 0 under
            multiplicative updates.
        candidates: further starting points; the NTF starts from the one (``init`` or a
            candidate) with the lowest objective (:func:`ntf_steps`).
        callback: called as ``callback(iteration, front, back)`` after each iteration (1-based),
            e.g. to show intermediate patterns at vsync; the tensors are not modified later.
            :func:`ntf_steps` gives the same iterates as an iterator.
        max_bytes: the memory limit, checked before the forward model is built
            (:func:`fit_cost`; default :func:`gazelayer.cost.default_max_bytes`):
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
        settings,
        init=init,
        candidates=candidates,
        max_bytes=max_bytes,
    ):
        objective.append(s.objective)
        if callback is not None and s.iteration > 0:
            callback(s.iteration, s.front, s.back)
    return NTFResult(s.front, s.back, torch.tensor(objective, dtype=torch.float64), s.iteration, s.converged)
