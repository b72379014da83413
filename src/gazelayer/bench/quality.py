"""Time to a pattern for a new target (issue 19) and to a good one (issue 28): the planner's steps
timed from the target, each judged against the plan's focal stack under the judging eye, beside
the converged patterns' quality."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import torch

from gazelayer import decompose, layers, planner, render
from gazelayer.bench.measure import fit_model, nbytes, ntf_bytes, render_bytes
from gazelayer.focus import Mode
from gazelayer.opcache import OperatorCache
from gazelayer.scene import Scene
from gazelayer.timing import sync

__all__ = [
    "WITHIN_DB",
    "ENOUGH_DB",
    "TargetRun",
    "Reference",
    "psnr_db",
    "time_targets",
    "time_to_target",
    "converged_patterns",
    "step_bytes",
]

#: "within ``WITHIN_DB`` of the converged PSNR" is a good pattern
WITHIN_DB = 1.0
#: ... or one at this PSNR or above (time to quality: issue 19 showed that "within 1 dB" alone is
#: ill-posed where the display shows a scene exactly)
ENOUGH_DB = 40.0
_CONVERGED = decompose.NTFSettings(max_iterations=100, tol=1e-4, relaxation=1.0)


@dataclass(frozen=True)
class TargetRun:
    """The timed runs of a new target through :func:`gazelayer.planner.steps`.

    Attributes:
        step_ms: per published step, the wall time from the target (before planning) to it (ms;
            the minimum over the repeats).
        psnr_db: per step, the PSNR of its patterns under the judging eye against the plan's
            focal stack, slice-weighted (dB).
        converged_db: the converged pattern's PSNR (dB).
        ntf_iterations: per step, the NTF iterations made.
        floor_bytes: per step, the bytes the work up to it must touch (:func:`pass_bytes`);
            empty for a run not made by the planner (the peer).
        step_cpu_ms: per step, the process's CPU time from the target to it (ms; minimum over
            the repeats).
        step_spread: per step, ``(max - min) / min`` of its wall times over the repeats.
    """

    step_ms: tuple[float, ...]
    psnr_db: tuple[float, ...]
    converged_db: float
    ntf_iterations: tuple[int, ...]
    floor_bytes: tuple[int, ...]
    step_cpu_ms: tuple[float, ...] = ()
    step_spread: tuple[float, ...] = ()

    def within(self, db: float = WITHIN_DB, enough_db: float | None = None) -> int | None:
        """The first step within ``db`` dB of the converged PSNR or, with ``enough_db``, at
        ``enough_db`` or above (whichever comes first); ``None`` if none is."""
        bar = self.converged_db - db if enough_db is None else min(self.converged_db - db, enough_db)
        return next((k for k, p in enumerate(self.psnr_db) if p >= bar), None)


def psnr_db(model: layers.StackModel | None, stack, weights, front, back) -> float:
    """The slice-weighted PSNR (dB) of ``front, back`` seen by ``model`` (``None``: the back
    pattern alone, a plane) against ``stack``."""
    perceived = model.perceive(front, back).clamp(0, 1) if model is not None else back[None].clamp(0, 1)
    mse = float(decompose.weighted_objective(stack, perceived, weights))
    return math.inf if mse == 0 else -10 * math.log10(mse)


@dataclass(frozen=True, eq=False)
class Reference:
    """What the steps of a target are judged against (:func:`time_to_target`), the same for every
    start and option of one target on one scene.

    Attributes:
        stack: the plan's focal stack ``(N, C, H, W)`` (the varifocal mode: its image, ``N = 1``).
        weights: its slice weights ``(N,)``.
        judge: the judging eye's model (the accurate eye's default cells); ``None`` in the
            varifocal mode, whose only step is its target.
        converged_db: the best PSNR of the converged patterns (:func:`converged_patterns`), dB.
    """

    stack: torch.Tensor
    weights: torch.Tensor
    judge: layers.StackModel | None
    converged_db: float

    @staticmethod
    def of(scene: Scene, plan: planner.Plan, device=None) -> Reference:
        """The reference of ``plan``'s target on ``scene`` (the converged patterns computed)."""
        device = scene.color.device if device is None else torch.device(device)
        eye = plan.display.eye
        if plan.mode is Mode.VARIFOCAL:
            image = render.dof_image(scene, plan.focus_dpt, eye)[None]
            return Reference(image, torch.ones(1, dtype=torch.float64), None, math.inf)
        stack = render.focal_stack(scene, plan.stack_dpt, eye)
        hw = (scene.height, scene.width)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, eye)
        judge = layers.StackModel.create(
            geometry, plan.display.front_hw(hw), hw, plan.stack_dpt, device=device
        )
        best = max(psnr_db(judge, stack, plan.weights, *ref) for ref in converged_patterns(scene, plan))
        return Reference(stack, plan.weights, judge, best)


#: what makes the steps of one run: ``(plan, scene, init) -> steps``
StepsFn = Callable[[planner.Plan, Scene, "tuple[torch.Tensor, torch.Tensor] | None"], Iterator[planner.Step]]


def _timed_steps(maker: planner.Planner, plan: planner.Plan, scene: Scene, init, device, steps_fn: StepsFn):
    """One run of ``plan``'s target (the plan made again from it) with every step's wall and CPU
    time from the target."""
    sync(device)
    c0, t0 = time.process_time(), time.perf_counter()
    out = []
    for s in steps_fn(maker.plan(plan.target), scene, init):
        sync(device)
        out.append(((time.perf_counter() - t0) * 1e3, (time.process_time() - c0) * 1e3, s))
    return out


def time_targets(
    scene: Scene,
    runs: Sequence[tuple[planner.Plan, tuple[torch.Tensor, torch.Tensor] | None]],
    *,
    repeats: int = 3,
    device=None,
    references: Sequence[Reference | None] | None = None,
    operators: OperatorCache | None = None,
    steps_fns: Sequence[StepsFn | None] | None = None,
) -> list[TargetRun]:
    """Time every ``(plan, init)`` of ``runs`` on ``scene`` (a new target each, see
    :func:`time_to_target`) interleaved: one warm-up run of each, then ``repeats`` rounds of one
    run of each in order, so that the load falls on them alike; per step the minimum over the
    repeats. Each run is judged after the timing against its reference (``references[k]``, or
    :meth:`Reference.of` its plan where ``None``). ``operators`` is passed to
    :func:`gazelayer.planner.steps` (``None``: every run builds its operators, as a new target
    does). ``steps_fns[k]`` makes run ``k``'s steps instead of the planner (e.g. the autograd peer,
    :func:`gazelayer.bench.peer.adam_steps`); such a run's ``floor_bytes`` is empty."""
    if not (isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"repeats must be an int >= 1, got {repeats!r}")
    device = scene.color.device if device is None else torch.device(device)
    references = [None] * len(runs) if references is None else list(references)
    custom = [None] * len(runs) if steps_fns is None else list(steps_fns)
    if len(references) != len(runs) or len(custom) != len(runs):
        raise ValueError(f"references and steps_fns must have one entry per run ({len(runs)})")

    def planned(plan, scene, init):
        return planner.steps(plan, scene, init, operators=operators)

    fns = [planned if f is None else f for f in custom]
    makers = [planner.Planner(plan.display, plan.config) for plan, _ in runs]
    for maker, (plan, init), fn in zip(makers, runs, fns):
        _timed_steps(maker, plan, scene, init, device, fn)  # the warm-up
    references = [Reference.of(scene, p, device) if r is None else r for r, (p, _) in zip(references, runs)]
    timed: list[list] = [[] for _ in runs]  # per run and repeat: (wall, cpu) per step
    judged: list[tuple] = [() for _ in runs]  # per run: PSNRs, iterations and bytes of its steps
    for r in range(repeats):
        for k, (maker, (plan, init), own, ref) in enumerate(zip(makers, runs, custom, references)):
            got = _timed_steps(maker, plan, scene, init, device, fns[k])
            timed[k].append([(w, c) for w, c, _ in got])
            if r == 0:  # judged now (untimed), so that only one run's patterns are held at a time
                steps = [st for _, _, st in got]
                judged[k] = (
                    tuple(psnr_db(ref.judge, ref.stack, ref.weights, st.front, st.back) for st in steps),
                    tuple(st.ntf_iterations for st in steps),
                    step_bytes(scene, plan, steps, init) if own is None else (),
                )
    out = []
    for reps, (psnr, iterations, n_bytes), ref in zip(timed, judged, references):
        if len({len(r) for r in reps}) != 1:
            raise RuntimeError("the steps of one plan differ between runs")
        n = len(reps[0])
        wall = [[r[k][0] for r in reps] for k in range(n)]
        out.append(
            TargetRun(
                tuple(min(w) for w in wall),
                psnr,
                ref.converged_db,
                iterations,
                n_bytes,
                tuple(min(r[k][1] for r in reps) for k in range(n)),
                tuple((max(w) - min(w)) / min(w) if min(w) > 0 else math.inf for w in wall),
            )
        )
    return out


def time_to_target(
    scene: Scene,
    plan: planner.Plan,
    init: tuple[torch.Tensor, torch.Tensor] | None = None,
    *,
    repeats: int = 3,
    device=None,
    reference: Reference | None = None,
) -> TargetRun:
    """Time ``plan`` (a new target, see the package docstring) on ``scene`` through
    :func:`gazelayer.planner.steps` from ``init`` (the previous patterns, or ``None``): one
    warm-up run, then ``repeats`` timed runs (the plan is made again inside each, from its
    target); every step's patterns are judged after the timing, against ``reference``
    (:meth:`Reference.of` the plan when ``None``). :func:`time_targets` of one run."""
    return time_targets(scene, [(plan, init)], repeats=repeats, device=device, references=[reference])[0]


def converged_patterns(scene: Scene, plan: planner.Plan) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """Candidates for the converged patterns of ``plan``'s target, each run to a relative change
    of 1e-4 (at most 100 iterations): the paper's decomposition (transparent start, or the closed
    form in the panel-aligned mode, Eq. 4 as printed in its ratio-of-sums form) and the same
    from the closed form with over-relaxed updates (:attr:`gazelayer.decompose.NTFSettings.relaxation`
    2), which reaches a better optimum where Eq. 4's steps crawl (the two-plane scene), and that
    with momentum (:attr:`gazelayer.decompose.NTFSettings.momentum`), better still there, and that
    with the line search (:attr:`gazelayer.decompose.NTFSettings.line_search`), and the last from
    the depth split (:func:`gazelayer.decompose.depth_split`), the best there.
    :meth:`Reference.of` takes the one the judging eye rates best."""
    out = []
    for start, relaxation, momentum, line_search in (
        (planner.LayeredStart.TRANSPARENT, 1.0, False, False),
        (planner.LayeredStart.CLOSED_FORM, 2.0, False, False),
        (planner.LayeredStart.CLOSED_FORM, 2.0, True, False),
        (planner.LayeredStart.CLOSED_FORM, 2.0, True, True),
        (planner.LayeredStart.DEPTH_SPLIT, 2.0, True, True),
    ):
        ntf = dataclasses.replace(
            _CONVERGED, relaxation=relaxation, momentum=momentum, line_search=line_search
        )
        config = dataclasses.replace(
            plan.config,
            ntf=ntf,
            panel_aligned_refine=_CONVERGED.max_iterations,
            layered_start=start,
            warm_start=False,
        )
        ref = planner.run(planner.Planner(plan.display, config).plan(plan.target), scene)
        out.append((ref.front, ref.back))
    return out


def step_bytes(scene: Scene, plan: planner.Plan, steps, init) -> tuple[int, ...]:
    """Per step, the bytes the work up to it must touch: the slices rendered so far (all of them
    before an NTF iteration), the closed form's and the depth split's inputs and outputs where
    they ran, and the NTF's passes (:func:`ntf_bytes`, one start pass per candidate), the
    half-resolution fit's first where there is one (``coarse_iterations``)."""
    if plan.mode is Mode.VARIFOCAL:
        return (render_bytes(scene, 1),)
    Start = planner.LayeredStart
    c, n = scene.color.shape[0], len(plan.stack_dpt)
    kind = plan.config.layered_start if plan.mode is Mode.LAYERED else None
    hybrid = kind is not None and kind.hybrid
    pair = nbytes(steps[0].front, steps[0].back)
    closed = 2 * pair if kind in (None, Start.CLOSED_FORM) or hybrid else 0  # 2 slices in, 2 out
    split = 0
    if kind in (Start.DEPTH_SPLIT, Start.VARIFOCAL_THEN_BEST):  # colour and depth in, a pair out
        split = nbytes(scene.color, scene.depth_dpt) + pair
    shown_first = kind is not Start.TRANSPARENT
    first_slices = {None: 2, Start.CLOSED_FORM: 2, Start.DEPTH_SPLIT: 0}.get(kind, 1)
    geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, plan.display.eye)
    model = fit_model(geometry, steps[0].front.shape[-2:], steps[0].back.shape[-2:], plan.stack_dpt)
    warm = plan.config.warm_start and init is not None and kind is not None
    starts = 1 + (warm and kind is not Start.TRANSPARENT)
    coarse_model, coarse_starts = None, starts
    if kind is not None and plan.config.ntf.coarse_iterations:  # the half-resolution fit first
        half = [decompose.half_hw(x.shape[-2:]) for x in (steps[0].front, steps[0].back)]
        coarse_model = fit_model(geometry, *half, plan.stack_dpt)
        starts += 1  # its upsampled patterns are one more candidate
    starts += hybrid + (kind is Start.VARIFOCAL_THEN_BEST)  # the shown image's objective, the split
    out = []
    for k, s in enumerate(steps):
        if k == 0 and shown_first:
            out.append(render_bytes(scene, first_slices) + (0 if hybrid else closed + split))
        else:
            coarse = (
                0 if coarse_model is None else ntf_bytes(coarse_model, c, s.coarse_iterations, coarse_starts)
            )
            out.append(
                render_bytes(scene, n)
                + closed
                + split
                + coarse
                + ntf_bytes(model, c, s.ntf_iterations, starts)
            )
    return tuple(out)
