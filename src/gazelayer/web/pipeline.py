"""One simulation of the viewer, in the two steps the page needs (paper Fig. 2):

1. :func:`decompose`: tracker reading -> focus interval -> view volume and mode -> the
   display's two patterns. Costly (a focal stack and the NTF); depends on the gaze, the tracker
   and the display only, so it is cached (:func:`decomposition_key`).
2. :func:`perceive`: what an eye accommodated at the true focus sees through those patterns
   (Eq. 2), against the ground truth, with PSNR/SSIM/FLIP. Cheap: the eye-focus slider scrubs it.

Only glue: every number comes from the project's modules (:mod:`gazelayer.tracking.sources`, the
frame planner :mod:`gazelayer.planner`, the registry of :mod:`gazelayer.displays`,
:mod:`gazelayer.render`, :mod:`gazelayer.metrics`); this module validates the request against the
scene, calls them in order, says what the display cannot do (:func:`notices`) and packs the
results for the page.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Hashable

import torch

from gazelayer import cost, displays, metrics, optics, planner
from gazelayer.displays import DisplayKind
from gazelayer.focus import DEPTH_QUANTUM_DPT, FocusEstimate, Mode
from gazelayer.fusion import FusionSettings
from gazelayer.optics import DisplaySpec
from gazelayer.render import disc_blur, dof_image
from gazelayer.scene import Scene
from gazelayer.tracking import uncertainty_dpt
from gazelayer.tracking.sources import synthetic_sample
from gazelayer.web.encode import png_data_url, ssim_map_png_data_url
from gazelayer.web.schemas import ComputeRequest

__all__ = [
    "Effort",
    "Reading",
    "Decomposition",
    "Perception",
    "Report",
    "uses_tracker",
    "has_modes",
    "read_tracker",
    "decomposition_key",
    "decompose",
    "perceive",
    "judge",
    "perceived_image",
    "request_cost",
    "notices",
    "depth_histogram",
    "pack",
    "pack_view",
    "describe_reading",
    "ssim_map_urls",
]

Report = Callable[[str, int, int], None]
"""``report(stage, done, total)``: progress of a decomposition; it may raise to stop the work."""


@dataclasses.dataclass(frozen=True)
class Effort:
    """How hard the layered architectures work for one simulation.

    Attributes:
        ntf: the NTF's iteration cap and pupil-grid cap (:class:`gazelayer.planner.NTFSettings`).
        spacing_dpt: focal-stack spacing in dpt (the paper's 0.1 dpt, Sec. 5.7).
        static_lf: another effort for the static light field (its fixed layers span 0.8-5 dpt,
            a volume no tracked display decomposes), or ``None``: this one
            (:meth:`for_kind`).
    """

    ntf: planner.NTFSettings = planner.NTFSettings()
    spacing_dpt: float = 0.1
    static_lf: Effort | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.ntf, planner.NTFSettings):
            raise ValueError(f"ntf must be a planner.NTFSettings, got {type(self.ntf).__name__}")
        if not (isinstance(self.spacing_dpt, (int, float)) and 0 < self.spacing_dpt <= 1):
            raise ValueError(f"spacing_dpt must lie in (0, 1] dpt, got {self.spacing_dpt!r}")
        if self.static_lf is not None and not isinstance(self.static_lf, Effort):
            raise ValueError(f"static_lf must be an Effort or None, got {type(self.static_lf).__name__}")

    def for_kind(self, kind: DisplayKind) -> Effort:
        """The effort display ``kind`` works at: :attr:`static_lf` for the static light field when
        set, else this one."""
        return self.static_lf if kind is DisplayKind.STATIC_LF and self.static_lf is not None else self

    @property
    def config(self) -> planner.PlannerConfig:
        """The frame planner's settings at this effort."""
        return planner.PlannerConfig(spacing_dpt=self.spacing_dpt, ntf=self.ntf)


def uses_tracker(kind: DisplayKind) -> bool:
    """Whether the display ``kind`` follows the eye tracker (ours, varifocal) or shows fixed
    planes whatever the eye does (static light field, conventional)."""
    return kind.uses_target


def has_modes(kind: DisplayKind) -> bool:
    """Whether the display ``kind`` is ours (by the volume's width or forced into a mode): the
    only displays with a mode and a view volume."""
    return kind is DisplayKind.OURS or kind.forced_mode is not None


def _planned_steps(arch, target: planner.Target) -> int:
    """Steps ``arch.show`` publishes at most for ``target`` (:func:`gazelayer.planner.steps`:
    one for a plane, the closed form and its refinement, or the layered start's first pattern and
    the NTF's iterations)."""
    if isinstance(arch, displays.Ours):
        plan = arch.plan(target)
    elif isinstance(arch, displays.StaticLightField):
        plan = planner.Planner(arch.display, arch.config).fixed(arch.front_dpt, arch.back_dpt)
    else:
        return 1
    return planner.max_steps(plan)


def _check_gaze(scene: Scene, req: ComputeRequest, name: str) -> tuple[float, float]:
    hx, hy = scene.half_field_rad
    for field, value, half in (("gaze_x_deg", req.gaze_x_deg, hx), ("gaze_y_deg", req.gaze_y_deg, hy)):
        if abs(math.radians(value)) > half * (1 + 1e-9):
            raise ValueError(
                f"{field}={value} lies outside the field of scene {name!r} "
                f"(|{field}| <= {math.degrees(half):.4g})"
            )
    return math.radians(req.gaze_x_deg), math.radians(req.gaze_y_deg)


@dataclasses.dataclass(frozen=True, eq=False)
class Reading:
    """One synthetic tracker reading and the focus interval estimated from it (Sec. 3.1).

    Attributes:
        gaze_rad: the true gaze ``(x, y)`` in rad.
        fixation_dpt: scene depth under the true gaze, in dpt: where both eyes verge.
        measured_gaze_rad: the tracker's gaze in rad, moved into the simulated field when it fell
            just outside (:func:`gazelayer.planner.gaze_in_field`).
        clamped: whether the tracker's gaze fell outside the field (if far outside, the estimate
            is the scene's whole depth range).
        vergence_dpt: the measured vergence (noise plus the systematic error, >= 0) in dpt.
        uncertainty_dpt: the tracker's focus uncertainty (Dunn's eq. 8) in dpt.
        estimate: the focus interval and V, W, U.
    """

    gaze_rad: tuple[float, float]
    fixation_dpt: float
    measured_gaze_rad: tuple[float, float]
    clamped: bool
    vergence_dpt: float
    uncertainty_dpt: float
    estimate: FocusEstimate


def read_tracker(scene: Scene, req: ComputeRequest, name: str = "") -> Reading:
    """The tracker's reading of an eye looking at ``req``'s gaze on ``scene`` (verged on the
    scene point there) and the focus interval from it.

    Raises:
        ValueError: the gaze lies outside the scene's field (naming the field of the request).
    """
    gaze_rad = _check_gaze(scene, req, name or scene.name)
    fixation = scene.depth_at(gaze_rad)
    sample = synthetic_sample(gaze_rad, fixation, req.accuracy_deg, seed=req.seed)
    vergence = max(0.0, sample.vergence_dpt + req.vergence_error_dpt)
    reading = planner.Reading(sample.gaze_rad, vergence, req.accuracy_deg)
    config = planner.PlannerConfig(fusion=FusionSettings(req.fusion))
    fused = planner.Planner(displays.display_for(scene), config).estimate(scene.depth_dpt, reading)
    moved = fused.gaze_rad  # the gaze checked against the field, once (gazelayer.fusion.fuse)
    measured = tuple(sample.gaze_rad) if moved is None else moved
    clamped = measured != tuple(sample.gaze_rad) or moved is None
    return Reading(
        gaze_rad, fixation, measured, clamped, vergence, uncertainty_dpt(req.accuracy_deg), fused.estimate
    )


def decomposition_key(
    scene_token: Hashable, size_px: int, preview: bool, req: ComputeRequest, kind: DisplayKind
):
    """What a decomposition depends on: the scene, its size, the effort, the display and, for
    displays that follow the tracker, the gaze and the tracker's settings. Not the true focus."""
    tracker = (
        (req.gaze_x_deg, req.gaze_y_deg, req.accuracy_deg, req.vergence_error_dpt, req.seed, req.fusion.value)
        if uses_tracker(kind)
        else None
    )
    return (scene_token, size_px, preview, kind.value, tracker)


@dataclasses.dataclass(frozen=True, eq=False)
class Decomposition:
    """A display's patterns for one reading.

    Attributes:
        kind: the display architecture.
        shown: the patterns on their layers (:class:`gazelayer.displays.Shown`).
        display: the headset reduced to the scene's grid (its reachable range, its eye).
        reading: the tracker reading it was made for (displays that ignore the tracker reuse
            their decomposition for every reading, so theirs is only the first one's).
        target: what the focus estimation handed the display (volume clamped to its range).
        seconds: wall time of the decomposition in s.
        pattern_urls: the front and back patterns as PNG data URLs (encoded once: a new eye
            focus shows the same patterns).
    """

    kind: DisplayKind
    shown: displays.Shown
    display: DisplaySpec
    reading: Reading
    target: planner.Target
    seconds: float
    pattern_urls: dict[str, str]


def decompose(
    scene: Scene,
    kind: DisplayKind,
    reading: Reading,
    *,
    effort: Effort = Effort(),
    report: Report | None = None,
) -> Decomposition:
    """The patterns of display ``kind`` on ``scene`` for ``reading``.

    Args:
        scene: the scene at the simulation's size.
        kind: the display architecture (:func:`gazelayer.displays.architecture` builds it).
        reading: from :func:`read_tracker`.
        effort: NTF settings and focal-stack spacing.
        report: called with ``(stage, done, total)`` before the work and after every published
            step of the planner (the closed form, each NTF iteration); it may raise (e.g.
            :class:`gazelayer.web.jobs.Cancelled`) to stop the work.
    """
    t0 = time.perf_counter()
    display = displays.display_for(scene)
    target = planner.Target.from_estimate(reading.estimate, display)
    arch = displays.architecture(kind, display, effort.for_kind(kind).config)
    total = _planned_steps(arch, target)
    if report is not None:
        report("rendering" if total == 1 else "focal stack", 0, total)

    def callback(step: int, _front, _back) -> None:
        if report is not None:
            report("decomposing", step, total)

    shown = arch.show(scene, target, callback=callback)
    urls = {"front": png_data_url(shown.front), "back": png_data_url(shown.back)}
    return Decomposition(kind, shown, display, reading, target, time.perf_counter() - t0, urls)


def request_cost(
    scene: Scene, kinds, reading: Reading, focus_dpt: float, *, effort: Effort = Effort(), cached=None
) -> cost.Cost:
    """The memory one request takes (:mod:`gazelayer.cost`, nothing computed): for every display
    of ``kinds``, its decomposition (unless ``cached``, a ``{kind: Decomposition}``, holds it) and
    perceiving it at ``focus_dpt``; and the ground truth there."""
    display = displays.display_for(scene)
    target = planner.Target.from_estimate(reading.estimate, display)
    cached = cached or {}
    parts = [
        displays.judging_cost(
            scene,
            display,
            cached[k].shown.front_dpt,
            cached[k].shown.back_dpt,
            [focus_dpt],
            one_plane=cached[k].shown.mode is Mode.VARIFOCAL,
        )
        if k in cached
        else displays.architecture(k, display, effort.for_kind(k).config).cost(scene, target, [focus_dpt])
        for k in kinds
    ]
    truth = cost.focal_stack_cost(
        (scene.height, scene.width), scene.depth_range_dpt, [focus_dpt], scene.pitch_rad, display.eye
    )
    return cost.Cost.peak(truth, *parts)


@dataclasses.dataclass(frozen=True, eq=False)
class Perception:
    """What the eye sees through a decomposition at one focus, against the ground truth.

    Attributes:
        focus_dpt: the eye's accommodation in dpt.
        image: the perceived image ``(3, H, W)`` in [0, 1].
        truth: the ground truth (depth-of-field image at ``focus_dpt``) ``(3, H, W)``.
        quality: ``psnr_db``, ``ssim``, ``flip``.
        seconds: wall time in s.
        stage_seconds: wall time of each stage in s: ``perceive`` (Eq. 2), ``ground_truth``
            (a cached one takes next to nothing), ``metrics`` (PSNR and SSIM), ``flip``.
    """

    focus_dpt: float
    image: torch.Tensor
    truth: torch.Tensor
    quality: dict[str, float]
    seconds: float
    stage_seconds: dict[str, float] = dataclasses.field(default_factory=dict)


def perceived_image(shown: displays.Shown, focus_dpt: float) -> torch.Tensor:
    """:meth:`gazelayer.displays.Shown.perceive` (Eq. 2, the accurate eye), computed directly for
    one-plane patterns: with the front layer transparent (all ones) Eq. 2 is the back pattern
    blurred by the true disc (the identity :func:`gazelayer.layers.perceive` states and
    ``tests/test_layers.py`` checks), clamped to [0, 1] like :meth:`~gazelayer.displays.Shown.perceive`."""
    if shown.mode is Mode.VARIFOCAL and bool((shown.front == 1).all()):
        pitch_rad = shown.fov_rad / shown.back.shape[-1]
        diameter_px = optics.coc_px(shown.back_dpt, focus_dpt, pitch_rad, shown.pupil_m)
        return disc_blur(shown.back, float(diameter_px)).clamp(0, 1)
    return shown.perceive(focus_dpt)


def judge(
    scene: Scene,
    dec: Decomposition,
    image: torch.Tensor,
    focus_dpt: float,
    ground_truth: Callable[[float], torch.Tensor] | None = None,
    perceive_seconds: float = 0.0,
    check: Callable[[], None] | None = None,
) -> Perception:
    """``image``, perceived through ``dec`` at ``focus_dpt`` dpt (:func:`perceived_image`),
    against the depth-of-field image (``ground_truth(focus_dpt)``, default
    :func:`gazelayer.render.dof_image` of ``scene``): PSNR, SSIM and FLIP, each stage timed
    (``perceive_seconds``: the time :func:`perceived_image` took). ``check`` is called between
    the stages; it may raise to stop the work (a newer request overtook this one)."""
    check = check or (lambda: None)
    t0 = time.perf_counter()
    truth = (
        dof_image(scene, focus_dpt, eye=dec.display.eye) if ground_truth is None else ground_truth(focus_dpt)
    )
    t1 = time.perf_counter()
    check()
    ppd = scene.width / math.degrees(scene.fov_rad)
    quality = {"psnr_db": metrics.psnr(image, truth), "ssim": metrics.ssim(image, truth)}
    t2 = time.perf_counter()
    check()
    quality["flip"] = metrics.flip(image, truth, ppd=ppd)
    t3 = time.perf_counter()
    stages = {"perceive": perceive_seconds, "ground_truth": t1 - t0, "metrics": t2 - t1, "flip": t3 - t2}
    return Perception(focus_dpt, image, truth, quality, perceive_seconds + t3 - t0, stages)


def perceive(
    scene: Scene,
    dec: Decomposition,
    focus_dpt: float,
    ground_truth: Callable[[float], torch.Tensor] | None = None,
) -> Perception:
    """The perceived image of ``dec`` for an eye accommodated at ``focus_dpt`` dpt (Eq. 2) and
    its PSNR/SSIM/FLIP against the depth-of-field image (:func:`judge`)."""
    t0 = time.perf_counter()
    image = perceived_image(dec.shown, focus_dpt).clamp(0, 1)
    return judge(scene, dec, image, focus_dpt, ground_truth, time.perf_counter() - t0)


def _fmt(x: float) -> str:
    return f"{x:.2f}"


def notices(scene: Scene, dec: Decomposition, focus_dpt: float) -> list[dict[str, str]]:
    """What the display cannot do for this view, in words: ``[{"kind", "text"}]``.

    Kinds: ``beyond_range`` (the focus interval reaches past the display's reachable range, so
    the volume is clamped), ``focus_outside`` (the eye accommodates so far outside the display's
    layers that their blur circle exceeds a pixel), ``gaze_clamped`` (the tracker's reading fell outside the simulated field).
    """
    out: list[dict[str, str]] = []
    lo, hi = dec.display.far_limit_dpt, dec.display.near_limit_dpt
    reach = f"{_fmt(lo)}–{_fmt(hi)} dpt"
    est, vol = dec.reading.estimate, dec.target.volume
    kind = dec.kind
    if uses_tracker(kind) and (est.near_dpt > hi + 1e-9 or est.far_dpt < lo - 1e-9):
        out.append(
            {
                "kind": "beyond_range",
                "text": f"The focus interval {_fmt(est.far_dpt)}–{_fmt(est.near_dpt)} dpt reaches beyond the "
                f"display's reachable range {reach}: the view volume is clamped to "
                f"{_fmt(vol.far_dpt)}–{_fmt(vol.near_dpt)} dpt, so depths outside it are shown blurred.",
            }
        )
    shown = dec.shown
    sharp_lo, sharp_hi = min(shown.back_dpt, shown.front_dpt), max(shown.back_dpt, shown.front_dpt)
    miss_dpt = max(sharp_lo - focus_dpt, focus_dpt - sharp_hi, 0.0)
    blur_px = dec.display.eye.pupil_m * miss_dpt / scene.pitch_rad  # circle of confusion, Sec. 3.3
    if blur_px > 1.0:  # sharper than a pixel counts as in focus
        where = (
            f"its one plane at {_fmt(shown.back_dpt)} dpt"
            if shown.mode is Mode.VARIFOCAL
            else f"its layers, {_fmt(sharp_lo)}–{_fmt(sharp_hi)} dpt"
        )
        beyond = "" if lo <= focus_dpt <= hi else f" (beyond the reachable range {reach})"
        out.append(
            {
                "kind": "focus_outside",
                "text": f"The eye accommodates at {_fmt(focus_dpt)} dpt{beyond}, {_fmt(miss_dpt)} dpt away from "
                f"{where}: the perceived image is out of focus there (blur circle {blur_px:.1f} px).",
            }
        )
    if uses_tracker(kind) and dec.reading.clamped:
        out.append(
            {
                "kind": "gaze_clamped",
                "text": "The tracker's gaze reading fell outside the simulated window; it was moved to its edge.",
            }
        )
    return out


def depth_histogram(scene: Scene) -> dict:
    """The scene's depth histogram on the focus estimation's 0.01 dpt bins, from 0 dpt to the
    nearest depth: ``{"bin_dpt", "counts"}`` (pixel counts; bin ``i`` holds depths that round to
    ``i * bin_dpt``)."""
    q = DEPTH_QUANTUM_DPT
    ks = torch.round(scene.depth_dpt.reshape(-1).to(torch.float64) / q).to(torch.int64).clamp_min(0)
    counts = torch.bincount(ks)
    return {"bin_dpt": q, "counts": counts.tolist()}


def _set(depths: torch.Tensor, weights: torch.Tensor) -> dict | None:
    if depths.numel() == 0:
        return None
    return {
        "depths_dpt": [round(v, 5) for v in depths.tolist()],
        "weights": [float(f"{v:.5g}") for v in weights],
    }


_DISPLAY_WORDS = {
    DisplayKind.OURS: "ours: two layers placed at the bounds of the view volume, mode by its width",
    DisplayKind.VARIFOCAL: "varifocal: one plane moved to the inferred focus",
    DisplayKind.STATIC_LF: "static light-field stereoscope: two fixed layers, one decomposition for all gazes",
    DisplayKind.CONVENTIONAL: "conventional: one fixed plane showing the all-in-focus image",
    DisplayKind.OURS_VARIFOCAL: "ours forced into the varifocal mode: one plane at the inferred focus",
    DisplayKind.OURS_PANEL_ALIGNED: "ours forced into the panel-aligned mode: the closed form on the volume's ends",
    DisplayKind.OURS_LAYERED: "ours forced into the layered mode: NTF of a focal stack across the volume",
}


_MODE_LINES = {
    DisplayKind.VARIFOCAL: "one plane, moved to the inferred focus",
    DisplayKind.STATIC_LF: "two layers at fixed depths, the same for every gaze",
    DisplayKind.CONVENTIONAL: "one fixed plane",
}
"""What a display without modes (not ours) does, for the page's mode line."""


def pack_view(scene: Scene, dec: Decomposition, focus_dpt: float, perceived_url: str) -> dict:
    """The JSON the page draws for one display, all but the quality (which may follow): its
    layers, mode (``None`` but for ours; ``mode_line`` says what the others do) and view volume
    (``None`` but for ours), the notices and the images as PNG data URLs."""
    shown, kind = dec.shown, dec.kind
    vol = dec.target.volume
    notes = notices(scene, dec, focus_dpt)
    return {
        "architecture": kind.value,
        "display": _DISPLAY_WORDS[kind],
        "uses_tracker": uses_tracker(kind),
        "reachable_dpt": [dec.display.far_limit_dpt, dec.display.near_limit_dpt],
        "mode": shown.mode.value if has_modes(kind) else None,
        "mode_line": None if has_modes(kind) else _MODE_LINES[kind],
        "volume": (
            {
                "near_dpt": vol.near_dpt,
                "far_dpt": vol.far_dpt,
                "half_width_dpt": vol.half_width_dpt,
                "center_dpt": vol.center_dpt,
                "clamped": any(n["kind"] == "beyond_range" for n in notes),
            }
            if has_modes(kind)
            else None
        ),
        "layers": {
            "front_dpt": shown.front_dpt,
            "back_dpt": shown.back_dpt,
            "front_transparent": shown.mode is Mode.VARIFOCAL,
        },
        "iterations": shown.iterations,
        "decompose_seconds": dec.seconds,
        "notices": notes,
        "images": {"perceived": perceived_url, **dec.pattern_urls},
    }


def pack(scene: Scene, dec: Decomposition, seen: Perception) -> dict:
    """:func:`pack_view` with the quality: the JSON the page draws for one display."""
    out = pack_view(scene, dec, seen.focus_dpt, png_data_url(seen.image))
    out["metrics"] = seen.quality
    return out


def describe_reading(reading: Reading) -> dict:
    """The tracker reading and focus interval as JSON (for the readout and the depth strip)."""
    est = reading.estimate
    return {
        "gaze_deg": [math.degrees(g) for g in reading.gaze_rad],
        "fixation_dpt": reading.fixation_dpt,
        "measured_gaze_deg": [math.degrees(g) for g in reading.measured_gaze_rad],
        "measured_gaze_clamped": reading.clamped,
        "measured_vergence_dpt": reading.vergence_dpt,
        "uncertainty_dpt": reading.uncertainty_dpt,
        "focus": {
            "focus_dpt": est.focus_dpt,
            "near_dpt": est.near_dpt,
            "far_dpt": est.far_dpt,
            "source": est.source.value,
        },
        "sets": {
            "V": _set(est.v_depths_dpt, est.v_weights),
            "W": _set(est.w_depths_dpt, est.w_weights),
            "U": _set(est.depths_dpt, est.weights),
        },
    }


def ssim_map_urls(seen: list[Perception]) -> tuple[list[str], float]:
    """The per-pixel SSIM maps of perceived images against their ground truths, as PNG data URLs
    on one shared scale ``[lo, 1]`` (``lo``: the lowest value of the maps rounded down to 0.05,
    at most 0.95, so small differences stay visible); returns the URLs and ``lo``."""
    maps = [metrics.ssim_map(p.image, p.truth) for p in seen]
    lo = min(0.95, math.floor(min(float(m.min()) for m in maps) * 20) / 20)
    return [ssim_map_png_data_url(m, lo) for m in maps], lo
