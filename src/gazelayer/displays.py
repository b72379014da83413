"""The compared display architectures behind one interface, and their registry (paper Sec.
3.2-3.5, 5.2-5.5).

Every architecture is a small frozen dataclass with ``show(scene, target) -> Shown``: it places its
layers, renders what it needs from the RGB-D scene (:mod:`gazelayer.render`) and computes the two
attenuation patterns; ``Shown.perceive(focus_dpt)`` is then what an eye focused at any true
distance sees (Eq. 2, :mod:`gazelayer.layers`). A transparent layer is all ones.

* :class:`Conventional`: one fixed plane at 0.5 dpt showing the all-in-focus image (Sec. 5.3).
* :class:`Varifocal`: one plane moved to the inferred focus, showing the depth-of-field image for
  that focus.
* :class:`StaticLightField`: two fixed layers (5 and 0.8 dpt as in Sec. 5.5, after Huang et al.),
  NTF of a focal stack over their span with uniform weights.
* :class:`Ours`: the confidence-driven display, i.e. the frame planner
  (:mod:`gazelayer.planner`) run to the end: the view volume clamped to the display's range, the
  mode by its half-width, and the varifocal image, the panel-aligned closed form with its
  refinement, or the layered NTF. The runtime publishes the same planner's steps, so what the
  studies evaluate is what ``gazelayer run`` drives.

The registry: :class:`DisplayKind` names every architecture the project compares -- the four of
the paper and ours forced into each of its modes -- and :func:`architecture` builds one by name.
Every command, the web API and the report use these names.

Patterns live on the display's grids: the back panel's resolution is the scene's (the retina), the
front's follows the display's front/back ratio. The scene must be sampled at the display's back
pitch (``DisplaySpec.window(W)`` for a ``W``-pixel scene at the prototype's pitch, or
:func:`display_for`).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import torch

from gazelayer import cost, layers, planner, render
from gazelayer.focus import Mode, ViewVolume
from gazelayer.optics import DisplaySpec, EyeModel, PanelSpec, prototype
from gazelayer.planner import LayeredStart, NTFSettings, PlannerConfig, Target, check_scene
from gazelayer.scene import Scene

__all__ = [
    "Target",
    "Shown",
    "Architecture",
    "Conventional",
    "Varifocal",
    "StaticLightField",
    "Ours",
    "NTFSettings",
    "PlannerConfig",
    "display_for",
    "judging_cost",
    "display_for_field",
    "DisplayKind",
    "COMPARED",
    "architecture",
]

Callback = Callable[[int, torch.Tensor, torch.Tensor], None]


# ----------------------------------------------------------------------------------------------
# what comes out


@dataclass(frozen=True, eq=False)
class Shown:
    """Two attenuation patterns on their layers: what a display shows.

    Attributes:
        front: front pattern ``(C, h, w)`` in [0, 1] (all ones = transparent).
        back: back pattern ``(C, H, W)`` in [0, 1]; the retina is sampled on its grid.
        front_dpt: the front layer's virtual-image distance in dpt.
        back_dpt: the back layer's virtual-image distance in dpt.
        mode: how the layers are used: :attr:`Mode.VARIFOCAL` for one plane (front transparent;
            also the conventional display), else the decomposition that produced the patterns.
        fov_rad: field of both layers across the width in rad.
        pupil_m: pupil diameter in m the patterns were computed for.
        iterations: NTF iterations spent (0 without NTF).
        seconds: wall time of :meth:`Architecture.show` (rendering and decomposition), in s.
        objective: NTF objective per iteration (``None`` without NTF).
    """

    front: torch.Tensor
    back: torch.Tensor
    front_dpt: float
    back_dpt: float
    mode: Mode
    fov_rad: float
    pupil_m: float
    iterations: int = 0
    seconds: float = 0.0
    objective: torch.Tensor | None = None

    def perceive(self, focus_dpt: float) -> torch.Tensor:
        """What an eye focused at ``focus_dpt`` (dpt) sees: ``(C, H, W)`` (Eq. 2, by the accurate eye of
        :mod:`gazelayer.layers`, the one that judges every result), clamped to [0, 1] like the
        ground truth of :mod:`gazelayer.render` (the true disc rings by up to about 1e-3 at sharp
        edges)."""
        return layers.perceive(self.front, self.back, self.geometry, focus_dpt).clamp(0, 1)

    def perceive_stack(self, focus_dpt: torch.Tensor) -> torch.Tensor:
        """:meth:`perceive` for each of ``focus_dpt`` ``(N,)`` (dpt): ``(N, C, H, W)``."""
        return layers.perceive_stack(self.front, self.back, self.geometry, focus_dpt).clamp(0, 1)

    @property
    def geometry(self) -> layers.LayerGeometry:
        """The layers as :mod:`gazelayer.layers` sees them: distances, field and this pupil."""
        return layers.LayerGeometry(
            self.front_dpt, self.back_dpt, self.fov_rad, EyeModel(pupil_m=self.pupil_m)
        )


@runtime_checkable
class Architecture(Protocol):
    """A display architecture: ``show(scene, target) -> Shown``."""

    display: DisplaySpec

    def show(self, scene: Scene, target: Target, *, callback: Callback | None = None) -> Shown: ...

    def cost(self, scene: Scene, target: Target, perceive_dpt=()) -> cost.Cost:
        """The memory :meth:`show` will take, and :meth:`Shown.perceive` at ``perceive_dpt``
        (:mod:`gazelayer.cost`; nothing is computed)."""
        ...


# ----------------------------------------------------------------------------------------------
# helpers


def display_for(scene: Scene, base: DisplaySpec | None = None) -> DisplaySpec:
    """The headset ``base`` (default the prototype, Sec. 4) with its panels cut to the scene's
    grid: the back panel has the scene's pixels across its field, the front keeps ``base``'s
    front/back resolution ratio. At the prototype's pitch this is ``base.window(scene.width)``."""
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    return display_for_field(scene.width, scene.fov_rad, base)


def display_for_field(back_px: int, fov_rad: float, base: DisplaySpec | None = None) -> DisplaySpec:
    """:func:`display_for` for a grid of ``back_px`` pixels across ``fov_rad`` (rad)."""
    base = prototype() if base is None else base
    front_px = max(1, round(back_px * base.front.n_px / base.back.n_px))
    back = PanelSpec(back_px, fov_rad, base.back.refresh_hz, base.back.ppi)
    front = PanelSpec(front_px, fov_rad, base.front.refresh_hz, base.front.ppi)
    return dataclasses.replace(base, front=front, back=back)


def _check_target(target: Target) -> None:
    if not isinstance(target, Target):
        raise ValueError(f"target must be a displays.Target, got {type(target).__name__}")


def _single_plane(
    scene: Scene, display: DisplaySpec, plane_dpt: float, image: torch.Tensor, start: float
) -> Shown:
    front = torch.ones((image.shape[0], *display.front_hw(tuple(image.shape[1:]))), device=image.device)
    return Shown(
        front,
        image,
        plane_dpt,
        plane_dpt,
        Mode.VARIFOCAL,
        scene.fov_rad,
        display.eye.pupil_m,
        seconds=time.perf_counter() - start,
    )


def judging_cost(
    scene: Scene,
    display: DisplaySpec,
    front_dpt: float,
    back_dpt: float,
    focus_dpt=(),
    *,
    one_plane: bool = False,
) -> cost.Cost:
    """The memory of :meth:`Shown.perceive` at each of ``focus_dpt`` (dpt) for patterns at
    ``front_dpt``/``back_dpt`` on ``scene``'s grid (the accurate eye; :mod:`gazelayer.cost`);
    ``one_plane``: the front is transparent (a one-plane display)."""
    hw = (scene.height, scene.width)
    costs = [
        cost.stack_model_cost(
            layers.LayerGeometry(front_dpt, back_dpt, scene.fov_rad, display.eye),
            display.front_hw(hw),
            hw,
            [f],
            flat_front=one_plane,
        )
        for f in focus_dpt
    ]
    return cost.Cost.peak(cost.Cost("perceive", 0), *costs)


# ----------------------------------------------------------------------------------------------
# the architectures


@dataclass(frozen=True)
class Conventional:
    """A conventional HMD: one fixed plane at ``plane_dpt`` (0.5 dpt, Sec. 5.3) showing the
    all-in-focus image (the scene's colour); the front layer is transparent; the target is ignored.

    Attributes:
        display: the headset (its back grid and eye).
        plane_dpt: the plane's virtual-image distance in dpt.
    """

    display: DisplaySpec = field(default_factory=prototype)
    plane_dpt: float = 0.5

    def show(self, scene: Scene, target: Target | None = None, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` (``target`` is not used)."""
        start = time.perf_counter()
        check_scene(scene, self.display)
        return _single_plane(scene, self.display, self.plane_dpt, scene.color, start)

    def cost(self, scene: Scene, target: Target | None = None, perceive_dpt=()) -> cost.Cost:
        """The memory of :meth:`show` (the image itself) and of perceiving at ``perceive_dpt``."""
        shown = cost.Cost("conventional", 8 * scene.color.numel())
        return cost.Cost.peak(
            shown,
            judging_cost(scene, self.display, self.plane_dpt, self.plane_dpt, perceive_dpt, one_plane=True),
        )


@dataclass(frozen=True)
class Varifocal:
    """A varifocal HMD: one plane moved to the inferred focus (clamped to the display's range),
    showing the depth-of-field image for that focus; the front layer is transparent.

    Attributes:
        display: the headset.
    """

    display: DisplaySpec = field(default_factory=prototype)

    def show(self, scene: Scene, target: Target, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` at ``target.focus_dpt``."""
        start = time.perf_counter()
        check_scene(scene, self.display)
        _check_target(target)
        focus = self._plane(target)
        return _single_plane(
            scene, self.display, focus, render.dof_image(scene, focus, self.display.eye), start
        )

    def _plane(self, target: Target) -> float:
        return ViewVolume.reachable(self.display).clip(target.focus_dpt)

    def cost(self, scene: Scene, target: Target, perceive_dpt=()) -> cost.Cost:
        """The memory of :meth:`show` (its depth-of-field image) and of perceiving at ``perceive_dpt``."""
        _check_target(target)
        focus = self._plane(target)
        shown = cost.focal_stack_cost(
            (scene.height, scene.width),
            scene.depth_range_dpt,
            [focus],
            scene.pitch_rad,
            self.display.eye,
        )
        return cost.Cost.peak(
            shown, judging_cost(scene, self.display, focus, focus, perceive_dpt, one_plane=True)
        )


@dataclass(frozen=True)
class StaticLightField:
    """A static two-layer light-field display (Huang et al.'s stereoscope; layers at 5 and 0.8 dpt
    as in Sec. 5.5): NTF of a focal stack every ``spacing_dpt`` over the layers' span, uniform
    weights; the target is ignored.

    Attributes:
        display: the headset.
        front_dpt: the front layer's fixed distance in dpt.
        back_dpt: the back layer's fixed distance in dpt.
        spacing_dpt: focal-stack spacing in dpt.
        ntf: NTF settings (large blurs: consider ``max_views_side``).
    """

    display: DisplaySpec = field(default_factory=prototype)
    front_dpt: float = 5.0
    back_dpt: float = 0.8
    spacing_dpt: float = 0.1
    ntf: NTFSettings = field(default_factory=NTFSettings)

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.back_dpt)
            and 0 <= self.back_dpt < self.front_dpt
            and math.isfinite(self.front_dpt)
        ):
            raise ValueError(
                f"need 0 <= back_dpt < front_dpt, got back {self.back_dpt!r}, front {self.front_dpt!r}"
            )

    @property
    def config(self) -> PlannerConfig:
        """The planner settings of its decomposition (its spacing and NTF, from the paper's
        transparent start: the static display of Sec. 5.5 shows one decomposition, no new targets)."""
        return PlannerConfig(
            spacing_dpt=self.spacing_dpt, ntf=self.ntf, layered_start=LayeredStart.TRANSPARENT
        )

    def show(self, scene: Scene, target: Target | None = None, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` (``target`` is not used); ``callback(iteration, front,
        back)`` sees every NTF iteration."""
        plan = planner.Planner(self.display, self.config).fixed(self.front_dpt, self.back_dpt)
        return _run(plan, scene, callback)

    def cost(self, scene: Scene, target: Target | None = None, perceive_dpt=()) -> cost.Cost:
        """The memory of :meth:`show` (:func:`gazelayer.planner.plan_cost`) and of perceiving at
        ``perceive_dpt``."""
        plan = planner.Planner(self.display, self.config).fixed(self.front_dpt, self.back_dpt)
        return cost.Cost.peak(
            planner.plan_cost(plan, scene),
            judging_cost(scene, self.display, self.front_dpt, self.back_dpt, perceive_dpt),
        )


def _run(plan: planner.Plan, scene: Scene, callback: Callback | None) -> Shown:
    start = time.perf_counter()
    last = planner.run(plan, scene, callback=callback)
    return Shown(
        last.front,
        last.back,
        plan.front_dpt,
        plan.back_dpt,
        plan.mode,
        scene.fov_rad,
        plan.display.eye.pupil_m,
        last.ntf_iterations,
        time.perf_counter() - start,
        torch.tensor(last.objectives, dtype=torch.float64) if last.objectives else None,
    )


@dataclass(frozen=True)
class Ours:
    """The confidence-driven display (Sec. 3.2-3.5): the frame planner run to the end.

    Attributes:
        display: the headset (reachable range, grids, eye).
        config: the planner's settings (mode thresholds or a forced mode, stack spacing, NTF,
            panel-aligned order and refinement).
    """

    display: DisplaySpec = field(default_factory=prototype)
    config: PlannerConfig = field(default_factory=PlannerConfig)

    @property
    def planner(self) -> planner.Planner:
        """The :class:`gazelayer.planner.Planner` of this display."""
        return planner.Planner(self.display, self.config)

    def plan(self, target: Target) -> planner.Plan:
        """The planner's decision for ``target`` (no pixels computed)."""
        _check_target(target)
        return self.planner.plan(target)

    def mode_for(self, target: Target) -> tuple[Mode, ViewVolume]:
        """The mode and the (clamped) view volume this display uses for ``target``."""
        plan = self.plan(target)
        return plan.mode, plan.volume

    def show(self, scene: Scene, target: Target, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` and ``target``; ``callback(step, front, back)`` sees every
        published step (:func:`gazelayer.planner.steps`)."""
        return _run(self.plan(target), scene, callback)

    def cost(self, scene: Scene, target: Target, perceive_dpt=()) -> cost.Cost:
        """The memory of :meth:`show` (:func:`gazelayer.planner.plan_cost`) and of perceiving at
        ``perceive_dpt``."""
        plan = self.plan(target)
        return cost.Cost.peak(
            planner.plan_cost(plan, scene),
            judging_cost(
                scene,
                self.display,
                plan.front_dpt,
                plan.back_dpt,
                perceive_dpt,
                one_plane=plan.mode is Mode.VARIFOCAL,
            ),
        )


# ----------------------------------------------------------------------------------------------
# the registry


class DisplayKind(enum.Enum):
    """Every architecture the project compares, by the one name used everywhere (the CLI, the
    web API, the studies' JSON and the report)."""

    OURS = "ours"
    VARIFOCAL = "varifocal"
    STATIC_LF = "static_lf"
    CONVENTIONAL = "conventional"
    OURS_VARIFOCAL = "ours_varifocal"
    OURS_PANEL_ALIGNED = "ours_panel_aligned"
    OURS_LAYERED = "ours_layered"

    @property
    def forced_mode(self) -> Mode | None:
        """The mode an ``OURS_*`` kind is forced into (``None`` otherwise)."""
        return _FORCED.get(self)

    @property
    def uses_target(self) -> bool:
        """Whether the architecture looks at the target at all (the static ones do not)."""
        return self not in (DisplayKind.CONVENTIONAL, DisplayKind.STATIC_LF)

    @property
    def label(self) -> str:
        """A human-readable name (plots, tables)."""
        return _LABELS[self]


_FORCED = {
    DisplayKind.OURS_VARIFOCAL: Mode.VARIFOCAL,
    DisplayKind.OURS_PANEL_ALIGNED: Mode.PANEL_ALIGNED,
    DisplayKind.OURS_LAYERED: Mode.LAYERED,
}
_LABELS = {
    DisplayKind.OURS: "ours",
    DisplayKind.VARIFOCAL: "varifocal",
    DisplayKind.STATIC_LF: "static light field",
    DisplayKind.CONVENTIONAL: "conventional",
    DisplayKind.OURS_VARIFOCAL: "ours, varifocal mode",
    DisplayKind.OURS_PANEL_ALIGNED: "ours, panel-aligned mode",
    DisplayKind.OURS_LAYERED: "ours, layered mode",
}

#: The four architectures of Table 1 and Fig. 8, in the paper's order.
COMPARED = (DisplayKind.OURS, DisplayKind.VARIFOCAL, DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL)


def architecture(
    kind: DisplayKind,
    display: DisplaySpec,
    config: PlannerConfig = PlannerConfig(),
    *,
    static_dpt: tuple[float, float] = (5.0, 0.8),
) -> Architecture:
    """The architecture named ``kind`` on ``display``.

    Args:
        kind: which architecture.
        display: the headset (its grids at the scene's pitch).
        config: the settings of the decompositions: ours uses all of it (a forced kind with its
            ``mode`` replaced), the static light field its ``spacing_dpt`` and ``ntf``; the
            one-plane displays none.
        static_dpt: the static light-field display's (front, back) layer positions in dpt.
    """
    if not isinstance(kind, DisplayKind):
        raise ValueError(f"kind must be a DisplayKind, got {kind!r}")
    if not isinstance(config, PlannerConfig):
        raise ValueError(f"config must be a PlannerConfig, got {type(config).__name__}")
    if kind is DisplayKind.CONVENTIONAL:
        return Conventional(display)
    if kind is DisplayKind.VARIFOCAL:
        return Varifocal(display)
    if kind is DisplayKind.STATIC_LF:
        return StaticLightField(display, static_dpt[0], static_dpt[1], config.spacing_dpt, config.ntf)
    if kind is DisplayKind.OURS:
        return Ours(display, config)
    return Ours(display, dataclasses.replace(config, mode=kind.forced_mode))
