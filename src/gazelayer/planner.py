"""The frame planner: the confidence-driven display's decision and work for one target (paper
Fig. 2, Sec. 3.1-3.5).

One implementation, used by :class:`gazelayer.displays.Ours` (and so by every study), by the
runtime's decomposition worker (:func:`gazelayer.runtime.make_decomposer`), by ``gazelayer demo``
and ``simulate`` and by the web viewer. It has two halves:

* **deciding** (cheap, no pixels): :class:`Planner` ``(display, config)`` turns a tracker
  :class:`Reading` into a focus estimate (:meth:`Planner.estimate`, Sec. 3.1), the estimate into
  a :class:`Target` (:meth:`Planner.target`), and a target into a :class:`Plan`
  (:meth:`Planner.plan`): the view volume clamped to the display's reachable range (Sec. 3.2), the
  mode (:func:`gazelayer.focus.choose_mode`, or a mode forced by the configuration), the layer
  positions, the focal stack's focus distances and its slice weights (:func:`slice_weights`);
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

Slice weights (Sec. 3.4): U's candidate depths are spread onto the slices by linear
interpolation -- each depth's weight is split between its two neighbouring slices in proportion to
its distance from them (the adjoint of linear interpolation), which conserves U's total weight and
its mean; then normalised to one. The paper's sentence ("we perform a linear interpolation on the
weights of the two adjacent depth values") could also be read as sampling U's weight function at
each slice; that reading ignores the candidates between two slices (nine of every ten on U's
0.01 dpt grid) and spreads a surface lying between two slices over the whole stack. The split
used here is the quadrature of the expected error ``E_U ||r_hat(D) - r(D)||^2`` with the error
interpolated linearly between slices, i.e. what Eq. 3 approximates. A target without U (a study's
``Target(focus, volume)``) weighs every slice the same.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import torch

from gazelayer import cost, decompose, render
from gazelayer.checks import real_number
from gazelayer.decompose import NTFSettings
from gazelayer.focus import (
    FocusEstimate,
    Mode,
    ModeThresholds,
    ViewVolume,
    choose_mode,
)
from gazelayer.fusion import FusionSettings, limit_extent
from gazelayer.fusion import Reading as FusionReading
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
    "plan_cost",
    "run",
    "FIELD_SLACK_ACCURACIES",
]

FIELD_SLACK_ACCURACIES = 2.0
"""A measured gaze up to this many tracker accuracies outside the field is taken to look at the
field's nearest point (the noise of an eye looking near the edge); farther out it says nothing
about the scene, and the estimate covers the scene's whole depth range."""

Callback = Callable[[int, torch.Tensor, torch.Tensor], None]


# ----------------------------------------------------------------------------------------------
# configuration


def _int_at_least(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    return value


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
        _int_at_least("panel_aligned_order", self.panel_aligned_order, 1)
        _int_at_least("panel_aligned_refine", self.panel_aligned_refine, 0)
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
            _int_at_least("max_bytes", self.max_bytes, 1)

    @property
    def refine_settings(self) -> NTFSettings:
        """The NTF settings of the panel-aligned refinement."""
        return dataclasses.replace(self.ntf, max_iterations=self.panel_aligned_refine, coarse_iterations=0)


# ----------------------------------------------------------------------------------------------
# what goes in


@dataclass(frozen=True)
class Reading:
    """One (smoothed) eye-tracker reading (Sec. 3.1).

    Attributes:
        gaze_rad: measured gaze ``(x, y)`` in rad (x right, y down, 0 at the field centre).
        vergence_dpt: measured vergence distance in dpt, or ``None`` when unknown.
        accuracy_deg: the tracker's angular accuracy in degrees (> 0).
        ipd_m: inter-pupillary distance in m (> 0).
    """

    gaze_rad: tuple[float, float]
    vergence_dpt: float | None
    accuracy_deg: float
    ipd_m: float = 0.063

    def __post_init__(self) -> None:
        if not (isinstance(self.gaze_rad, (tuple, list)) and len(self.gaze_rad) == 2):
            raise ValueError(f"gaze_rad must be (x, y) in rad, got {self.gaze_rad!r}")
        gaze = (real_number("gaze_rad[0]", self.gaze_rad[0]), real_number("gaze_rad[1]", self.gaze_rad[1]))
        object.__setattr__(self, "gaze_rad", gaze)
        if self.vergence_dpt is not None:
            object.__setattr__(
                self, "vergence_dpt", real_number("vergence_dpt", self.vergence_dpt, nonnegative=True)
            )
        real_number("accuracy_deg", self.accuracy_deg, positive=True)
        real_number("ipd_m", self.ipd_m, positive=True)


@dataclass(frozen=True, eq=False)
class Target:
    """What the focus estimation hands the display (Sec. 3.1-3.2).

    Attributes:
        focus_dpt: the inferred focus distance in dpt (>= 0).
        volume: the view volume (the layers' bounds), in dpt.
        depths_dpt: U's candidate depths ``(K,)`` in dpt, or ``None`` (uniform slice weights).
        weights: U's weights ``(K,)`` (>= 0), or ``None``.
    """

    focus_dpt: float
    volume: ViewVolume
    depths_dpt: torch.Tensor | None = None
    weights: torch.Tensor | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "focus_dpt", real_number("focus_dpt", self.focus_dpt, nonnegative=True))
        if not isinstance(self.volume, ViewVolume):
            raise ValueError(f"volume must be a ViewVolume, got {type(self.volume).__name__}")
        if (self.depths_dpt is None) != (self.weights is None):
            raise ValueError("depths_dpt and weights must be given together (or both None)")
        if self.depths_dpt is not None:
            d, w = torch.as_tensor(self.depths_dpt), torch.as_tensor(self.weights)
            if d.ndim != 1 or d.shape != w.shape or d.numel() == 0:
                raise ValueError(
                    f"depths_dpt and weights must be 1-D of equal, non-zero length, got "
                    f"{tuple(d.shape)} and {tuple(w.shape)}"
                )
            if not (torch.isfinite(d).all() and torch.isfinite(w).all()) or (w < 0).any() or not w.sum() > 0:
                raise ValueError("depths_dpt and weights must be finite, weights >= 0 with a positive sum")

    @staticmethod
    def from_estimate(estimate: FocusEstimate, display: DisplaySpec) -> Target:
        """The target for ``display`` from a :class:`gazelayer.focus.FocusEstimate`: its interval
        clamped to the display's reachable range, the focus clamped into that volume, U's set."""
        if not isinstance(estimate, FocusEstimate):
            raise ValueError(f"estimate must be a FocusEstimate, got {type(estimate).__name__}")
        volume = estimate.volume.clamp(display)
        focus = min(max(estimate.focus_dpt, volume.far_dpt), volume.near_dpt)
        return Target(focus, volume, estimate.depths_dpt, estimate.weights)


# ----------------------------------------------------------------------------------------------
# what comes out


@dataclass(frozen=True, eq=False)
class Plan:
    """The decision for one target: everything :func:`steps` needs besides the scene's pixels.

    Attributes:
        display: the headset.
        config: the planner's settings.
        target: the target it was made for.
        volume: the view volume clamped to the display's reachable range (dpt).
        mode: the display mode.
        focus_dpt: the inferred focus clamped into ``volume`` (dpt).
        front_dpt: the front layer's position (dpt): the volume's near end, or the focus plane
            in varifocal mode.
        back_dpt: the back layer's position (dpt): the volume's far end, or the focus plane.
        stack_dpt: ``(N,)`` focus distances of the focal stack, ascending (dpt); ``None`` in
            varifocal mode.
        weights: ``(N,)`` float64 slice weights summing to 1; ``None`` in varifocal mode.
    """

    display: DisplaySpec
    config: PlannerConfig
    target: Target
    volume: ViewVolume
    mode: Mode
    focus_dpt: float
    front_dpt: float
    back_dpt: float
    stack_dpt: torch.Tensor | None
    weights: torch.Tensor | None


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
# helpers


def slice_weights(
    stack_dpt: torch.Tensor, depths_dpt: torch.Tensor | None = None, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Slice weights ``w_n`` of a focal stack from U (Sec. 3.4; the rule is argued in the module
    docstring): each candidate depth (clamped into the stack's span) gives its weight to its two
    neighbouring slices, in proportion ``1 - t`` and ``t`` of its position ``t`` between them;
    the result is normalised to sum to 1. This conserves U's weight and its mean depth.

    Args:
        stack_dpt: ``(N,)`` the slices' focus distances in dpt, strictly ascending.
        depths_dpt: U's depths ``(K,)`` in dpt, or ``None`` for uniform weights.
        weights: U's weights ``(K,)`` (>= 0, positive sum), or ``None``.

    Returns:
        ``(N,)`` float64 on the CPU, summing to 1.
    """
    f = torch.as_tensor(stack_dpt, dtype=torch.float64).reshape(-1).cpu()
    n = f.numel()
    if n == 0 or not bool(torch.isfinite(f).all()) or (n > 1 and not bool((f[1:] > f[:-1]).all())):
        raise ValueError(f"stack_dpt must be finite and strictly ascending, got {f.tolist()}")
    if (depths_dpt is None) != (weights is None):
        raise ValueError("depths_dpt and weights must be given together (or both None)")
    if depths_dpt is None:
        return torch.full((n,), 1.0 / n, dtype=torch.float64)
    if n == 1:
        return torch.ones(1, dtype=torch.float64)
    d = torch.as_tensor(depths_dpt, dtype=torch.float64).reshape(-1).cpu().clamp(float(f[0]), float(f[-1]))
    w = torch.as_tensor(weights, dtype=torch.float64).reshape(-1).cpu()
    if d.shape != w.shape:
        raise ValueError(f"depths_dpt and weights must match, got {tuple(d.shape)} and {tuple(w.shape)}")
    i = torch.searchsorted(f, d, right=True).clamp(1, n - 1)
    f0, f1 = f[i - 1], f[i]
    t = ((d - f0) / (f1 - f0)).clamp(0.0, 1.0)
    out = torch.zeros(n, dtype=torch.float64)
    out.index_add_(0, i - 1, w * (1 - t))
    out.index_add_(0, i, w * t)
    total = float(out.sum())
    if not (math.isfinite(total) and total > 0):
        raise ValueError("U's weights vanish over the whole focal stack: no slice to fit")
    return out / total


def diffraction_cut(
    volume: ViewVolume,
    focus_dpt: float,
    magnifier_f_m: float,
    max_gap_m: float,
    depths_dpt: torch.Tensor | None = None,
    weights: torch.Tensor | None = None,
    step_dpt: float = 0.005,
) -> ViewVolume:
    """``volume`` cut so that its layers' panels lie at most ``max_gap_m`` apart (Sec. 5.1).

    A layer whose virtual image is at ``D`` dpt sits ``1 / (D + 1/f)`` m behind the magnifier
    (:func:`gazelayer.optics.panel_m_from_image_dpt`), so a front layer at ``D1`` allows a back
    layer down to ``D2(D1) = 1 / (1/(D1 + 1/f) + gap) - 1/f`` dpt (not below 0). A volume that
    needs more is replaced by the window ``[D2(D1), D1]`` inside it (``D1`` on a ``step_dpt``
    grid, and the volume's near end) holding the most of U's weight -- the farthest such window
    on a tie -- or, without U, the one whose centre lies nearest ``focus_dpt``.

    Args:
        volume: the (clamped) view volume in dpt.
        focus_dpt: the inferred focus in dpt.
        magnifier_f_m: the magnifier's focal length in m.
        max_gap_m: the largest panel separation in m (> 0).
        depths_dpt, weights: U's candidate depths (dpt) and weights, or ``None``.
        step_dpt: the grid of candidate front positions in dpt.
    """
    gap = real_number("max_gap_m", max_gap_m, positive=True)
    inv_f = 1.0 / real_number("magnifier_f_m", magnifier_f_m, positive=True)

    def far_end(near: torch.Tensor) -> torch.Tensor:
        return (1.0 / (1.0 / (near + inv_f) + gap) - inv_f).clamp_min(0.0)

    near, far = volume.near_dpt, volume.far_dpt
    if float(far_end(torch.tensor(near, dtype=torch.float64))) <= far + 1e-12:
        return volume
    # the lowest front position whose window still lies inside the volume
    s_back = 1.0 / (far + inv_f)
    lowest = 1.0 / max(s_back - gap, 1e-12) - inv_f
    n = max(1, math.ceil((near - lowest) / step_dpt))
    d1 = torch.cat(
        [torch.arange(n, dtype=torch.float64) * step_dpt + lowest, torch.tensor([near], dtype=torch.float64)]
    )
    d1 = d1[d1 <= near]
    d2 = far_end(d1).clamp_min(far)
    if depths_dpt is not None:
        d = torch.as_tensor(depths_dpt, dtype=torch.float64).reshape(-1).cpu()
        w = torch.as_tensor(weights, dtype=torch.float64).reshape(-1).cpu()
        inside = (d[None, :] >= d2[:, None] - 1e-9) & (d[None, :] <= d1[:, None] + 1e-9)
        best = int(torch.argmax((inside * w[None, :]).sum(1)))
    else:
        best = int(torch.argmin(((d1 + d2) / 2 - focus_dpt).abs()))
    return ViewVolume(float(d1[best]), float(d2[best]))


def gaze_in_field(
    gaze_rad: tuple[float, float], fov_rad: float, shape_hw: tuple[int, int], accuracy_deg: float
) -> tuple[float, float] | None:
    """A measured gaze (rad) moved into a field ``fov_rad`` wide (rad) over ``shape_hw`` pixels,
    if it lies at most :data:`FIELD_SLACK_ACCURACIES` tracker accuracies (deg) outside; ``None``
    when farther out (nothing in the field is looked at) or not a finite direction."""
    half_x = fov_rad / 2
    half_y = half_x * shape_hw[0] / shape_hw[1]
    slack = FIELD_SLACK_ACCURACIES * math.radians(accuracy_deg)
    x, y = gaze_rad
    if not (abs(x) <= half_x + slack and abs(y) <= half_y + slack):  # NaN compares False
        return None
    return min(max(x, -half_x), half_x), min(max(y, -half_y), half_y)


def check_scene(scene: Scene, display: DisplaySpec) -> None:
    """Refuse a scene that is not sampled at the display's back pitch (its grid is the back
    layer's), naming both pitches."""
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    pitch = display.back.pitch_rad
    if not math.isclose(scene.pitch_rad, pitch, rel_tol=1e-6):
        raise ValueError(
            f"scene pitch {scene.pitch_rad:.6g} rad (fov {scene.fov_rad:.6g} rad over {scene.width} px) differs "
            f"from the display's back pitch {pitch:.6g} rad; use display.window({scene.width}) or a scene at its pitch"
        )


def check_depth(depth_dpt: torch.Tensor, display: DisplaySpec) -> None:
    """Refuse a depth map that is not an ``(H, W)`` tensor or whose width at the display's back
    pitch does not span the display's field (the planner looks the gaze up on the back grid; a
    narrower map, e.g. a window of the field, needs ``display.window(W)``, else the gaze would be
    looked up at the wrong pixels), naming ``depth_dpt``, both fields and the fix."""
    if not isinstance(depth_dpt, torch.Tensor) or depth_dpt.ndim != 2:
        raise ValueError(
            f"depth_dpt must be an (H, W) tensor in dpt, got {getattr(depth_dpt, 'shape', depth_dpt)!r}"
        )
    width = int(depth_dpt.shape[-1])
    span_rad = width * display.back.pitch_rad
    if not math.isclose(span_rad, display.fov_rad, rel_tol=1e-6):
        raise ValueError(
            f"depth_dpt is {width} px wide, {span_rad:.6g} rad at the display's back pitch, but the "
            f"display's field is {display.fov_rad:.6g} rad ({display.back.n_px} px); use "
            f"display.window({width}) or a depth map on the back grid"
        )


# ----------------------------------------------------------------------------------------------
# deciding


@dataclass(frozen=True)
class Planner:
    """The decisions of the confidence-driven display (Sec. 3.1-3.2) for one headset.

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
        self, depth_dpt: torch.Tensor, reading: Reading | None, *, real_depth_dpt: torch.Tensor | None = None
    ) -> FocusEstimate:
        """The focus interval of Sec. 3.1 for one reading on a depth map spanning the display's
        field (``display.fov_rad`` across its width), combined by the configured fusion strategy
        (:func:`gazelayer.fusion.fuse`; the paper's: exactly :func:`gazelayer.focus.estimate_focus`).

        The gaze is moved into the field when it lies at most :data:`FIELD_SLACK_ACCURACIES`
        accuracies outside (:func:`gaze_in_field`). With no reading (``None``: nothing fresh) or
        a gaze farther outside, the estimate covers the scene's whole depth range
        (:func:`gazelayer.focus.scene_range_estimate`, source ``SCENE_RANGE``).

        Args:
            depth_dpt: ``(H, W)`` depth map in dpt.
            reading: the tracker reading, or ``None``.
            real_depth_dpt: optional ``(H, W)`` real-world depth in dpt (nearer surface wins).

        Raises:
            ValueError: naming ``depth_dpt``, when it does not span the display's field
                (:func:`check_depth`).
        """
        check_depth(depth_dpt, self.display)
        fov = self.display.fov_rad
        gaze = None
        if reading is not None:
            if not isinstance(reading, Reading):
                raise ValueError(f"reading must be a planner.Reading or None, got {type(reading).__name__}")
            gaze = gaze_in_field(reading.gaze_rad, fov, tuple(depth_dpt.shape[-2:]), reading.accuracy_deg)
        if gaze is None:  # the scene's range (fusion: neither gaze nor vergence)
            fused_reading, accuracy, ipd = FusionReading(None, None), 1.0, 0.063
        else:
            fused_reading = FusionReading(gaze, reading.vergence_dpt)
            accuracy, ipd = reading.accuracy_deg, reading.ipd_m
        fused = self.config.fusion.fuse(
            depth_dpt, fused_reading, accuracy, fov, self.display, ipd_m=ipd, real_depth_dpt=real_depth_dpt
        )
        return fused.estimate

    def target(self, estimate: FocusEstimate) -> Target:
        """:meth:`Target.from_estimate` for this display, cut to the fusion settings' maximum
        volume size if there is one (:func:`gazelayer.fusion.limit_extent`)."""
        target = Target.from_estimate(estimate, self.display)
        cap = self.config.fusion.max_extent_dpt
        if cap is None:
            return target
        volume = limit_extent(target.volume, estimate, cap)
        focus = min(max(target.focus_dpt, volume.far_dpt), volume.near_dpt)
        return Target(focus, volume, target.depths_dpt, target.weights)

    def plan(self, target: Target) -> Plan:
        """The plan for ``target``: clamped volume (cut to the diffraction limit when
        ``config.max_gap_m`` is set), mode, layers, focal stack and slice weights."""
        if not isinstance(target, Target):
            raise ValueError(f"target must be a planner.Target, got {type(target).__name__}")
        cfg = self.config
        volume = target.volume.clamp(self.display)
        if cfg.max_gap_m is not None:
            volume = diffraction_cut(
                volume,
                target.focus_dpt,
                self.display.magnifier_f_m,
                cfg.max_gap_m,
                target.depths_dpt,
                target.weights,
            )
        near, far = volume.near_dpt, volume.far_dpt
        focus = min(max(target.focus_dpt, far), near)
        forced = cfg.mode is not None and (cfg.mode is Mode.VARIFOCAL or near > far)
        mode = cfg.mode if forced else choose_mode(volume, cfg.thresholds)
        if mode is Mode.VARIFOCAL:
            return Plan(self.display, cfg, target, volume, mode, focus, focus, focus, None, None)
        if mode is Mode.PANEL_ALIGNED:
            stack = torch.tensor([far, near], dtype=torch.float64)
        else:
            stack = render.stack_depths(near, far, cfg.spacing_dpt)
        weights = slice_weights(stack, target.depths_dpt, target.weights)
        return Plan(self.display, cfg, target, volume, mode, focus, near, far, stack, weights)

    def fixed(self, front_dpt: float, back_dpt: float) -> Plan:
        """A layered plan for two layers fixed at ``front_dpt`` > ``back_dpt`` (dpt, not clamped
        to the reachable range): a stack every ``spacing_dpt`` over their span, uniform weights --
        the static light-field display (Sec. 5.5)."""
        front = real_number("front_dpt", front_dpt)
        back = real_number("back_dpt", back_dpt, nonnegative=True)
        if not back < front:
            raise ValueError(f"need back_dpt < front_dpt, got back {back_dpt!r}, front {front_dpt!r}")
        volume = ViewVolume(front, back)
        stack = render.stack_depths(front, back, self.config.spacing_dpt)
        target = Target(volume.center_dpt, volume)
        return Plan(
            self.display,
            self.config,
            target,
            volume,
            Mode.LAYERED,
            target.focus_dpt,
            front,
            back,
            stack,
            slice_weights(stack),
        )


# ----------------------------------------------------------------------------------------------
# working


def _geometry(plan: Plan, scene: Scene) -> LayerGeometry:
    """The plan's layers over the scene's field, seen by the display's eye."""
    return LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, plan.display.eye)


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

    def split():
        return decompose.depth_split(
            scene.color, scene.depth_dpt, plan.front_dpt, plan.back_dpt, front_hw, floor=floor
        )

    first = {LayeredStart.CLOSED_FORM: [0, n - 1], LayeredStart.DEPTH_SPLIT: []}.get(
        start_kind, [int(torch.argmin((depths.double() - plan.focus_dpt).abs()))]
    )
    part = render.focal_stack(scene, depths[first], eye, max_bytes=cfg.max_bytes) if first else None
    if start_kind is LayeredStart.CLOSED_FORM:
        front, back = closed_form(part[1], part[0])
    elif start_kind is LayeredStart.DEPTH_SPLIT:
        front, back = split()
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
            candidates = (split(), *candidates)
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
    cfg = plan.config
    settings = cfg.ntf if plan.mode is Mode.LAYERED else cfg.refine_settings
    if plan.mode is Mode.PANEL_ALIGNED and cfg.panel_aligned_refine == 0:
        return rendering
    fit = decompose.fit_cost(
        _geometry(plan, scene),
        plan.display.front_hw(hw),
        hw,
        [f for f, w in zip(focus, plan.weights.tolist()) if w > 0],
        settings,
        channels=scene.color.shape[0],
        device_type=scene.color.device.type,
    )
    stack = cost.Cost("the focal stack", 4 * len(focus) * scene.color.shape[0] * hw[0] * hw[1])
    return cost.Cost.peak(rendering, stack + fit)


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
