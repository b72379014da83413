"""The frame planner: the confidence-driven display's decision and work for one target (paper
Fig. 2, Sec. 3.1-3.5).

One implementation, used by :class:`gazelayer.displays.Ours` (and so by every study), by the
runtime's decomposition worker (:func:`gazelayer.runtime.make_decomposer`), by ``gazelayer demo``
and ``simulate`` and by the web viewer. It has two halves:

* **deciding** (cheap, no pixels; :mod:`gazelayer.decide`, its names importable from here):
  :class:`Planner` ``(display, config)`` turns a tracker :class:`Reading` into a
  :class:`gazelayer.fusion.Fused` (:meth:`Planner.estimate`, Sec. 3.1: the focus estimate and the
  volume and focus it gives on the display), that into a :class:`Target` (:meth:`Planner.target`,
  nothing recomputed), and a target into a :class:`Plan` (:meth:`Planner.plan`): the view volume
  on the display's reachable range (Sec. 3.2), the mode (:func:`gazelayer.focus.choose_mode`, or
  a mode forced by the configuration), the layer positions, the focal stack's focus distances and
  its slice weights (:func:`slice_weights`);
* **working**: :func:`steps` runs a plan on a scene as an iterator of :class:`Step` -- every
  intermediate pair of patterns, so that the runtime can present each at the next vsync (Sec. 4)
  -- and :func:`run` runs it to the end.

The modes (Sec. 3.2-3.5):

* :attr:`Mode.VARIFOCAL`: one plane at the inferred focus (clamped into the volume): the back
  layer shows the depth-of-field image focused there, the front is transparent (all ones); both
  layers sit at that plane. One step.
* :attr:`Mode.PANEL_ALIGNED` (Sec. 3.5): the focal stack is the two images focused on the two
  layers (the volume's ends); the closed form of Eq. 6 (order ``panel_aligned_order``, the paper's
  m = 10) is the first step, then ``panel_aligned_refine`` NTF iterations on the same two slices
  ("used as an initialization ... followed by a few iterative steps").
* :attr:`Mode.LAYERED` (Sec. 3.3-3.4): a focal stack every ``spacing_dpt`` (0.1 dpt) across the
  volume, weighted by U, decomposed by NTF (Eq. 4). What a new target shows first and where its
  NTF starts is ``layered_start`` (:class:`LayeredStart`, issue 19, chosen by measurement): by
  default the stack's slice nearest the focus is rendered first and shown at once as a varifocal
  image on the back layer (front transparent); the NTF starts from whichever of the closed form
  of Sec. 3.5 on the stack's end slices and the scene's depth split
  (:func:`gazelayer.decompose.depth_split`) fits the stack better, and its steps are shown once
  they fit the stack better than that image (the paper's start, transparent layers, and the
  varifocal image, the closed form or the depth split alone are the alternatives). The NTF runs
  with :class:`NTFSettings`' over-relaxation, momentum and line search by default
  (:meth:`NTFSettings.paper` is the paper's Eq. 4). With ``warm_start`` the previous patterns (the runtime's) are a second
  candidate start, clamped to ``[warm_floor, 1]`` because a multiplicative update can never lift
  an exact zero; the NTF takes the candidate with the lower objective
  (:func:`gazelayer.decompose.ntf_steps`), so a warm start is used when the volume moved little
  and ignored after a jump.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import torch

from gazelayer import cost, decide, decompose, render
from gazelayer.checks import int_at_least, real_number
from gazelayer.decide import (
    FIELD_SLACK_ACCURACIES,
    Plan,
    Reading,
    Target,
    check_depth,
    check_scene,
    diffraction_cut,
    gaze_in_field,
    slice_weights,
)
from gazelayer.decompose import NTFSettings
from gazelayer.focus import FocusEstimate, Mode, ModeThresholds
from gazelayer.fusion import Fused, FusionSettings
from gazelayer.layers import LayerGeometry
from gazelayer.opcache import OperatorCache
from gazelayer.optics import DisplaySpec
from gazelayer.panel_aligned import panel_aligned_closed_form
from gazelayer.scene import Scene

__all__ = [
    "LayeredStart",
    "max_steps",
    "NTFSettings",
    "PlannerConfig",
    "Reading",
    "Target",
    "Plan",
    "Step",
    "Planner",
    "slice_weights",
    "diffraction_cut",
    "gaze_in_field",
    "check_scene",
    "check_depth",
    "steps",
    "depth_split_start",
    "plan_cost",
    "fit_cost",
    "run",
    "FIELD_SLACK_ACCURACIES",
]

Callback = Callable[[int, torch.Tensor, torch.Tensor], None]


# ----------------------------------------------------------------------------------------------
# configuration


class LayeredStart(enum.Enum):
    """What a new layered target shows first, and where its NTF starts (issue 19; chosen by
    measurement, ``gazelayer bench --cases time_to_target``: README, Performance)."""

    #: the paper's: NTF from transparent layers; nothing new is shown before its first iteration.
    TRANSPARENT = "transparent"
    #: the stack's slice nearest the focus, rendered first and shown at once on the back layer
    #: (front transparent, the varifocal image); NTF starts from it.
    VARIFOCAL = "varifocal"
    #: the stack's two end slices rendered first, the closed form of Sec. 3.5 (Eq. 6, order
    #: ``panel_aligned_order``) shown at once; NTF starts from it (the paper's initialisation
    #: scheme of Sec. 3.5, applied to the layered stack).
    CLOSED_FORM = "closed_form"
    #: the varifocal image shown at once (as :attr:`VARIFOCAL`), NTF from the closed form (as
    #: :attr:`CLOSED_FORM`, which converges better than the varifocal image); each NTF step is
    #: published, but as the varifocal image again until its objective is below the varifocal
    #: image's, so that what is shown never gets worse. The default before the depth split.
    VARIFOCAL_THEN_CLOSED_FORM = "varifocal_then_closed_form"
    #: the depth split of the scene (:func:`gazelayer.decompose.depth_split`: each point's colour
    #: shared between the layers by its depth), computed without rendering and shown at once; NTF
    #: starts from it.
    DEPTH_SPLIT = "depth_split"
    #: as :attr:`VARIFOCAL_THEN_CLOSED_FORM`, but the NTF starts from whichever of the closed form
    #: and the depth split fits the stack better (one forward pass more). The default.
    VARIFOCAL_THEN_BEST = "varifocal_then_best"

    @property
    def hybrid(self) -> bool:
        """Whether the varifocal image is shown first and the NTF starts elsewhere, every NTF step
        (its start included) published, as that image until one fits better."""
        return self in (LayeredStart.VARIFOCAL_THEN_CLOSED_FORM, LayeredStart.VARIFOCAL_THEN_BEST)


@dataclass(frozen=True)
class PlannerConfig:
    """Every setting of the planner (one frozen value; see the module docstring).

    Attributes:
        thresholds: half-widths (dpt) between the varifocal, panel-aligned and layered modes
            (Sec. 5.2).
        mode: force this mode whatever the volume's width (the studies' "ours forced into a
            mode"); ``None``: by ``thresholds``. A two-layer mode needs two planes: a volume of
            zero width is shown varifocal even when a two-layer mode is forced.
        spacing_dpt: focal-stack spacing of the layered mode in dpt (0.1 dpt, Sec. 5.7).
        ntf: NTF settings of the layered mode (and the tolerance, update and view cap of the
            panel-aligned refinement).
        panel_aligned_order: order ``m`` of the closed form (Eq. 6; 10 in Sec. 5.6).
        panel_aligned_refine: NTF iterations after the closed form, on its two slices (>= 0).
        layered_start: what a new layered target shows first and where its NTF starts
            (:class:`LayeredStart`).
        warm_start: the patterns passed to :func:`steps` as ``init`` (the runtime passes the
            previous job's) are a second candidate start of the layered NTF, taken when their
            objective is lower than ``layered_start``'s.
        warm_floor: a start (warm, varifocal or the depth split) is clamped to
            ``[warm_floor, 1]`` (in (0, 1)).
        fusion: how the vergence and gaze sets become the view volume
            (:class:`gazelayer.fusion.FusionSettings`: the strategy, default the paper's, and an
            optional maximum volume size).
        max_gap_m: the largest physical separation of the panels behind the magnifier in m, the
            diffraction limit of Sec. 5.1 (e.g. ``gazelayer.evaluate.diffraction.max_gap_m(329,
            706)``, 2.07 mm on the prototype); a volume needing more is cut by
            :func:`diffraction_cut` before the mode is chosen. ``None``: no limit (the paper).
        max_bytes: the memory limit of a plan's work (:func:`plan_cost`, checked by :func:`steps`
            before any; bytes); ``None``: :func:`gazelayer.cost.default_max_bytes`.
    """

    thresholds: ModeThresholds = field(default_factory=ModeThresholds)
    mode: Mode | None = None
    spacing_dpt: float = 0.1
    ntf: NTFSettings = field(default_factory=NTFSettings)
    panel_aligned_order: int = 10
    panel_aligned_refine: int = 5
    layered_start: LayeredStart = LayeredStart.VARIFOCAL_THEN_BEST
    warm_start: bool = False
    warm_floor: float = 0.05
    fusion: FusionSettings = field(default_factory=FusionSettings)
    max_gap_m: float | None = None
    max_bytes: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.thresholds, ModeThresholds):
            raise ValueError(f"thresholds must be ModeThresholds, got {type(self.thresholds).__name__}")
        if self.mode is not None and not isinstance(self.mode, Mode):
            raise ValueError(f"mode must be a focus.Mode or None, got {self.mode!r}")
        real_number("spacing_dpt", self.spacing_dpt, positive=True)
        if not isinstance(self.ntf, NTFSettings):
            raise ValueError(f"ntf must be NTFSettings, got {type(self.ntf).__name__}")
        int_at_least("panel_aligned_order", self.panel_aligned_order, 1)
        int_at_least("panel_aligned_refine", self.panel_aligned_refine, 0)
        if not isinstance(self.layered_start, LayeredStart):
            raise ValueError(f"layered_start must be a planner.LayeredStart, got {self.layered_start!r}")
        if not isinstance(self.warm_start, bool):
            raise ValueError(f"warm_start must be a bool, got {self.warm_start!r}")
        if not 0 < real_number("warm_floor", self.warm_floor) < 1:
            raise ValueError(f"warm_floor must lie in (0, 1), got {self.warm_floor!r}")
        if not isinstance(self.fusion, FusionSettings):
            raise ValueError(f"fusion must be fusion.FusionSettings, got {type(self.fusion).__name__}")
        if self.max_gap_m is not None:
            real_number("max_gap_m", self.max_gap_m, positive=True)
        if self.max_bytes is not None:
            int_at_least("max_bytes", self.max_bytes, 1)

    @property
    def refine_settings(self) -> NTFSettings:
        """The NTF settings of the panel-aligned refinement."""
        return dataclasses.replace(self.ntf, max_iterations=self.panel_aligned_refine, coarse_iterations=0)


# ----------------------------------------------------------------------------------------------
# deciding (gazelayer.decide)


@dataclass(frozen=True)
class Planner:
    """The decisions of the confidence-driven display (Sec. 3.1-3.2) for one headset: the
    functions of :mod:`gazelayer.decide` bound to ``display`` and ``config``.

    Attributes:
        display: the headset (reachable range, panel grids, eye).
        config: the planner's settings.
    """

    display: DisplaySpec
    config: PlannerConfig = field(default_factory=PlannerConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.display, DisplaySpec):
            raise ValueError(f"display must be a DisplaySpec, got {type(self.display).__name__}")
        if not isinstance(self.config, PlannerConfig):
            raise ValueError(f"config must be a PlannerConfig, got {type(self.config).__name__}")

    def estimate(
        self,
        depth_dpt: torch.Tensor,
        reading: Reading | None,
        *,
        real_depth_dpt: torch.Tensor | None = None,
        scene_range: FocusEstimate | None = None,
    ) -> Fused:
        """:func:`gazelayer.decide.estimate` with this display and ``config.fusion``: the focus
        estimate of one reading (``None``: nothing fresh) on an ``(H, W)`` depth map (dpt) spanning
        the display's field, and the volume and focus it gives on the display (``scene_range``:
        the scene's whole-range estimate when the caller holds it)."""
        return decide.estimate(
            self.display,
            self.config.fusion,
            depth_dpt,
            reading,
            real_depth_dpt=real_depth_dpt,
            scene_range=scene_range,
        )

    def target(self, fused: Fused) -> Target:
        """The :class:`Target` :meth:`estimate` decided (:meth:`Target.from_fused`): its volume and
        focus as they are, nothing recomputed."""
        return Target.from_fused(fused)

    def plan(self, target: Target) -> Plan:
        """:func:`gazelayer.decide.plan` for this display and configuration: volume, mode, layers,
        focal stack and slice weights."""
        return decide.plan(self.display, self.config, target)

    def fixed(self, front_dpt: float, back_dpt: float) -> Plan:
        """:func:`gazelayer.decide.fixed`: a layered plan for two layers fixed at ``front_dpt`` >
        ``back_dpt`` (dpt) -- the static light-field display (Sec. 5.5)."""
        return decide.fixed(self.display, self.config, front_dpt, back_dpt)


# ----------------------------------------------------------------------------------------------
# what comes out


@dataclass(frozen=True, eq=False)
class Step:
    """One published pair of patterns of :func:`steps`.

    Attributes:
        count: 1-based index of this step within its plan.
        ntf_iterations: NTF iterations made so far (0 for the varifocal image and the closed form).
        front: front pattern ``(C, h, w)`` in [0, 1] (never modified afterwards).
        back: back pattern ``(C, H, W)`` in [0, 1] (never modified afterwards).
        final: the plan's last step.
        objectives: the NTF objective (Eq. 3, :func:`gazelayer.decompose.weighted_objective`) at
            the NTF's start and after each of its iterations so far; empty without NTF.
        coarse_iterations: the half-resolution NTF iterations made before the NTF's start
            (:attr:`NTFSettings.coarse_iterations`; 0 before the NTF and without it).
    """

    count: int
    ntf_iterations: int
    front: torch.Tensor
    back: torch.Tensor
    final: bool
    objectives: tuple[float, ...] = ()
    coarse_iterations: int = 0


# ----------------------------------------------------------------------------------------------
# working


def _geometry(plan: Plan, scene: Scene) -> LayerGeometry:
    """The plan's layers over the scene's field, seen by the display's eye."""
    return LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, plan.display.eye)


def depth_split_start(plan: Plan, scene: Scene) -> tuple[torch.Tensor, torch.Tensor]:
    """The depth split of ``scene`` onto ``plan``'s layers (:func:`gazelayer.decompose.depth_split`
    on the display's front grid, clamped to ``[plan.config.warm_floor, 1]``): the layered NTF's
    start candidate, and the start of the benchmarks' peers."""
    front_hw = plan.display.front_hw((scene.height, scene.width))
    return decompose.depth_split(
        scene.color, scene.depth_dpt, plan.front_dpt, plan.back_dpt, front_hw, floor=plan.config.warm_floor
    )


def _ntf(
    plan: Plan,
    scene: Scene,
    stack: torch.Tensor,
    init: tuple[torch.Tensor, torch.Tensor] | None,
    settings: NTFSettings,
    first: int,
    candidates: tuple = (),
    shown: bool = False,
    beat: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> Iterator[Step]:
    """NTF steps on ``stack`` from ``init`` (``None``: transparent layers) or the best of
    ``candidates``, numbered from ``first``. The starting point is published when the NTF takes a
    candidate, or when no iteration is allowed and ``init`` was not ``shown`` already. With
    ``beat`` (a pair already shown), ``init`` was not shown: every NTF step (the start included)
    is published, but as ``beat`` itself until one's objective is below ``beat``'s, so that what
    is shown never gets worse and a newer target can still take over after every iteration."""
    it = decompose.ntf_steps(
        stack,
        plan.stack_dpt,
        plan.weights,
        _geometry(plan, scene),
        plan.display.front_hw(tuple(stack.shape[-2:])),
        settings,
        init=init,
        candidates=candidates,
        compare=() if beat is None else (beat,),
        max_bytes=plan.config.max_bytes,
    )
    objectives: list[float] = []
    count = first
    with contextlib.closing(it):  # a superseded job closes this generator, and so the NTF
        for s in it:
            objectives.append(s.objective)
            final = s.converged or s.iteration == settings.max_iterations
            if beat is not None:
                if s.objective >= s.compared[0]:  # not better than what is shown: show it again
                    # (a step per iteration all the same, so that a newer target can take over)
                    yield Step(count, s.iteration, *beat, final, tuple(objectives), s.coarse_iterations)
                    count += 1
                    continue
                beat = None  # from here on every step is better than what was shown
                publish = True
            elif s.iteration == 0:
                publish = s.start > 0 or (not shown and final)
            else:
                publish = True
            if publish:
                yield Step(count, s.iteration, s.front, s.back, final, tuple(objectives), s.coarse_iterations)
                count += 1


def _work(plan: Plan, scene: Scene, init, operators: OperatorCache | None) -> Iterator[Step]:
    cfg, eye = plan.config, plan.display.eye
    if plan.mode is Mode.VARIFOCAL:
        back = render.dof_image(scene, plan.focus_dpt, eye, max_bytes=cfg.max_bytes)
        front = torch.ones(
            (back.shape[0], *plan.display.front_hw(tuple(back.shape[-2:]))),
            device=back.device,
            dtype=back.dtype,
        )
        yield Step(1, 0, front, back, True)
        return
    if plan.mode is Mode.LAYERED:
        yield from _layered(plan, scene, init, operators)
        return
    # panel-aligned: the two layer planes
    stack = render.focal_stack(scene, plan.stack_dpt, eye, max_bytes=cfg.max_bytes)
    front, back = panel_aligned_closed_form(
        stack[1],
        stack[0],
        _geometry(plan, scene),
        plan.display.front_hw((scene.height, scene.width)),
        order=cfg.panel_aligned_order,
        operators=operators,
    )
    yield Step(1, 0, front, back, cfg.panel_aligned_refine == 0)
    if cfg.panel_aligned_refine:
        yield from _ntf(plan, scene, stack, (front, back), cfg.refine_settings, 2)


def _layered(plan: Plan, scene: Scene, init, operators: OperatorCache | None) -> Iterator[Step]:
    """The layered mode: the first pattern of ``plan.config.layered_start``, then NTF."""
    cfg, eye = plan.config, plan.display.eye
    floor = cfg.warm_floor
    candidates = ()
    if cfg.warm_start and init is not None:
        candidates = ((init[0].clamp(floor, 1.0), init[1].clamp(floor, 1.0)),)
    depths = plan.stack_dpt
    n = len(depths)
    if cfg.layered_start is LayeredStart.TRANSPARENT or n < 2:
        # the paper's start; a warm start replaces it (as before issue 19)
        stack = render.focal_stack(scene, depths, eye, max_bytes=cfg.max_bytes)
        yield from _ntf(plan, scene, stack, candidates[0] if candidates else None, cfg.ntf, 1)
        return
    # the slices the first pattern needs are rendered first, the others after it is shown
    start_kind = cfg.layered_start
    hw = (scene.height, scene.width)
    front_hw = plan.display.front_hw(hw)

    def closed_form(near, far):
        return panel_aligned_closed_form(
            near, far, _geometry(plan, scene), front_hw, order=cfg.panel_aligned_order, operators=operators
        )

    first = {LayeredStart.CLOSED_FORM: [0, n - 1], LayeredStart.DEPTH_SPLIT: []}.get(
        start_kind, [int(torch.argmin((depths.double() - plan.focus_dpt).abs()))]
    )
    part = render.focal_stack(scene, depths[first], eye, max_bytes=cfg.max_bytes) if first else None
    if start_kind is LayeredStart.CLOSED_FORM:
        front, back = closed_form(part[1], part[0])
    elif start_kind is LayeredStart.DEPTH_SPLIT:
        front, back = depth_split_start(plan, scene)
    else:  # the varifocal image
        front, back = torch.ones((part.shape[1], *front_hw), device=part.device, dtype=part.dtype), part[0]
    yield Step(1, 0, front, back, cfg.ntf.max_iterations == 0)
    if cfg.ntf.max_iterations == 0:
        return
    stack = torch.empty((n, *scene.color.shape), device=scene.color.device, dtype=scene.color.dtype)
    rest = [i for i in range(n) if i not in first]
    if first:
        stack[first] = part
    if rest:
        stack[rest] = render.focal_stack(scene, depths[rest], eye, max_bytes=cfg.max_bytes)
    if start_kind is LayeredStart.VARIFOCAL:
        start = (front, back.clamp(floor, 1.0))
        yield from _ntf(plan, scene, stack, start, cfg.ntf, 2, candidates, shown=True)
    elif start_kind in (LayeredStart.CLOSED_FORM, LayeredStart.DEPTH_SPLIT):
        yield from _ntf(plan, scene, stack, (front, back), cfg.ntf, 2, candidates, shown=True)
    else:  # a hybrid
        closed = closed_form(stack[-1], stack[0])
        if start_kind is LayeredStart.VARIFOCAL_THEN_BEST:
            candidates = (depth_split_start(plan, scene), *candidates)
        yield from _ntf(plan, scene, stack, closed, cfg.ntf, 2, candidates, beat=(front, back))


def steps(
    plan: Plan,
    scene: Scene,
    init: tuple[torch.Tensor, torch.Tensor] | None = None,
    *,
    operators: OperatorCache | None = None,
) -> Iterator[Step]:
    """Run ``plan`` on ``scene``: an iterator of every intermediate :class:`Step` (Sec. 4).

    The scene must be sampled at the display's back pitch (its grid is the back layer's); the
    front grid follows the display's front/back ratio. Rendering and decomposition happen as the
    iterator is advanced; closing it early (a superseded job) stops the work.

    Args:
        plan: from :meth:`Planner.plan`.
        scene: the RGB-D scene.
        init: the previous ``(front, back)`` patterns, used by the layered mode when
            ``plan.config.warm_start`` is set (and ignored otherwise); shapes must match the
            patterns this plan makes.
        operators: a :class:`gazelayer.opcache.OperatorCache` the caller keeps across plans (the
            runtime's decomposer owns one): the panel-aligned systems and their spectra of the
            closed form (the panel-aligned mode's first step and the layered closed-form start)
            are taken from it for a geometry planned before, bit-identical to building them;
            ``None`` builds them afresh.
    """
    if not isinstance(plan, Plan):
        raise ValueError(f"plan must be a planner.Plan, got {type(plan).__name__}")
    check_scene(scene, plan.display)
    if init is not None:
        c, hw = scene.color.shape[0], (scene.height, scene.width)
        want = ((c, *plan.display.front_hw(hw)), (c, *hw))
        if not (isinstance(init, (tuple, list)) and len(init) == 2) or any(
            not isinstance(x, torch.Tensor) or tuple(x.shape) != s for x, s in zip(init, want)
        ):
            raise ValueError(f"init must be (front, back) tensors of shapes {want[0]} and {want[1]}")
    if operators is not None and not isinstance(operators, OperatorCache):
        raise ValueError(f"operators must be an OperatorCache or None, got {type(operators).__name__}")
    cost.check(plan_cost(plan, scene), plan.config.max_bytes)  # before any work
    return _work(plan, scene, init, operators)


def max_steps(plan: Plan) -> int:
    """The most :class:`Step` that :func:`steps` publishes for ``plan`` (fewer when the NTF's
    ``tol`` stops it; one more when a warm start is taken): one for a plane; the closed form and
    its ``panel_aligned_refine`` iterations; in the layered mode the start's first pattern (none
    for :attr:`LayeredStart.TRANSPARENT`), the NTF's start for the hybrids (they publish every
    NTF step, its start included) and ``max_iterations``."""
    if not isinstance(plan, Plan):
        raise ValueError(f"plan must be a planner.Plan, got {type(plan).__name__}")
    cfg = plan.config
    if plan.mode is Mode.VARIFOCAL:
        return 1
    if plan.mode is Mode.PANEL_ALIGNED:
        return 1 + cfg.panel_aligned_refine
    start = cfg.layered_start
    first = 0 if start is LayeredStart.TRANSPARENT else 2 if start.hybrid else 1
    return first + cfg.ntf.max_iterations


def plan_cost(plan: Plan, scene: Scene) -> cost.Cost:
    """The memory :func:`steps` will take for ``plan`` on ``scene`` (:mod:`gazelayer.cost`): the
    depth-of-field image (varifocal), or the focal stack and then, with the stack held, the NTF
    on it (:func:`gazelayer.decompose.fit_cost`, with the half-resolution fit and momentum's
    extrapolated try where set; panel-aligned: its refinement on two slices), whichever is
    larger."""
    if not isinstance(plan, Plan):
        raise ValueError(f"plan must be a planner.Plan, got {type(plan).__name__}")
    eye, hw = plan.display.eye, (scene.height, scene.width)
    focus = [plan.focus_dpt] if plan.mode is Mode.VARIFOCAL else plan.stack_dpt.tolist()
    rendering = cost.focal_stack_cost(hw, scene.depth_range_dpt, focus, scene.pitch_rad, eye)
    if plan.mode is Mode.VARIFOCAL:
        return rendering
    fit = fit_cost(plan, scene)
    if fit is None:
        return rendering
    stack = cost.Cost("the focal stack", 4 * len(focus) * scene.color.shape[0] * hw[0] * hw[1])
    return cost.Cost.peak(rendering, stack + fit)


def fit_cost(plan: Plan, scene: Scene) -> cost.Cost | None:
    """The NTF's memory in :func:`steps` for ``plan`` on ``scene``
    (:func:`gazelayer.decompose.fit_cost` on the slices of positive weight, with the layers as
    :func:`steps` sees them); ``None`` where no NTF runs (varifocal, panel-aligned without
    refinement). :func:`plan_cost` and the command line's time estimate both rest on it."""
    cfg = plan.config
    if plan.mode is Mode.VARIFOCAL or (plan.mode is Mode.PANEL_ALIGNED and cfg.panel_aligned_refine == 0):
        return None
    hw = (scene.height, scene.width)
    return decompose.fit_cost(
        _geometry(plan, scene),
        plan.display.front_hw(hw),
        hw,
        [f for f, w in zip(plan.stack_dpt.tolist(), plan.weights.tolist()) if w > 0],
        cfg.ntf if plan.mode is Mode.LAYERED else cfg.refine_settings,
        channels=scene.color.shape[0],
        device_type=scene.color.device.type,
    )


def run(
    plan: Plan, scene: Scene, *, callback: Callback | None = None, operators: OperatorCache | None = None
) -> Step:
    """:func:`steps` to the end (``operators`` as there); ``callback(count, front, back)`` sees
    every step. Returns the final step."""
    last = None
    for last in steps(plan, scene, operators=operators):
        if callback is not None:
            callback(last.count, last.front, last.back)
    return last
