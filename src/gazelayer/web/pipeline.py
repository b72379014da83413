"""One simulation of the viewer: tracker reading -> focus interval -> view volume and mode ->
the display's patterns -> what the eye sees, against the ground truth (paper Fig. 2).

Only glue: every number comes from the project's modules (:mod:`gazelayer.tracking.sources`, the
frame planner :mod:`gazelayer.planner`, the registry of :mod:`gazelayer.displays`,
:mod:`gazelayer.render`, :mod:`gazelayer.metrics`); this module validates the request against the
scene, calls them in order and packs the results for the page.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable

import torch

from gazelayer import displays, metrics
from gazelayer.optics import EyeModel
from gazelayer.planner import NTFSettings, Planner, PlannerConfig, Reading, gaze_in_field
from gazelayer.render import dof_image
from gazelayer.scene import Scene
from gazelayer.tracking import uncertainty_dpt
from gazelayer.tracking.sources import synthetic_sample
from gazelayer.web.encode import png_data_url, weight_histogram
from gazelayer.web.schemas import ComputeRequest

__all__ = ["Effort", "Superseded", "simulate", "HISTOGRAM_BINS"]

HISTOGRAM_BINS = 60
"""Bins of the depth strip's histograms."""


@dataclasses.dataclass(frozen=True)
class Effort:
    """How hard the layered architectures work for one simulation.

    Attributes:
        ntf: the NTF's iteration cap and pupil-grid cap (:class:`gazelayer.planner.NTFSettings`).
        spacing_dpt: focal-stack spacing in dpt (the paper's 0.1 dpt, Sec. 5.7).
    """

    ntf: NTFSettings = NTFSettings()
    spacing_dpt: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.ntf, NTFSettings):
            raise ValueError(f"ntf must be a planner.NTFSettings, got {type(self.ntf).__name__}")
        if not (isinstance(self.spacing_dpt, (int, float)) and 0 < self.spacing_dpt <= 1):
            raise ValueError(f"spacing_dpt must lie in (0, 1] dpt, got {self.spacing_dpt!r}")

    @property
    def config(self) -> PlannerConfig:
        """The frame planner's settings at this effort."""
        return PlannerConfig(spacing_dpt=self.spacing_dpt, ntf=self.ntf)


def _check_gaze(scene: Scene, req: ComputeRequest) -> tuple[float, float]:
    hx, hy = scene.half_field_rad
    for name, value, half in (("gaze_x_deg", req.gaze_x_deg, hx), ("gaze_y_deg", req.gaze_y_deg, hy)):
        if abs(math.radians(value)) > half * (1 + 1e-9):
            raise ValueError(
                f"{name}={value} lies outside the field of scene {req.scene!r} "
                f"(|{name}| <= {math.degrees(half):.4g})"
            )
    return math.radians(req.gaze_x_deg), math.radians(req.gaze_y_deg)


def _set_dict(depths: torch.Tensor, weights: torch.Tensor, edges: torch.Tensor) -> list[float] | None:
    if depths.numel() == 0:
        return None
    return weight_histogram(depths, weights, edges)


class Superseded(Exception):
    """A newer request arrived while this one was being computed."""


def simulate(
    scene: Scene,
    req: ComputeRequest,
    *,
    effort: Effort = Effort(),
    preview: bool = False,
    is_stale: Callable[[], bool] | None = None,
    ground_truth: Callable[[float, EyeModel], torch.Tensor] | None = None,
) -> dict:
    """Run the pipeline of Fig. 2 for one request on ``scene`` and pack it for the page.

    Args:
        scene: the scene at the simulation's size.
        req: the validated request.
        effort: NTF settings and focal-stack spacing.
        preview: whether this is a reduced-size preview (reported back).
        is_stale: polled at every NTF iteration; when it returns true the computation stops
            with :class:`Superseded`.
        ground_truth: ``(focus_dpt, eye) -> (3, H, W)``, the depth-of-field image of ``scene``
            (a cache of :func:`gazelayer.render.dof_image`); default: rendered here.

    Raises:
        ValueError: the gaze lies outside the scene's field (or a module refuses its input).
        Superseded: ``is_stale`` said so.
    """
    t0 = time.perf_counter()
    gaze_rad = _check_gaze(scene, req)
    true_focus = scene.depth_at(gaze_rad) if req.true_focus_dpt is None else float(req.true_focus_dpt)

    sample = synthetic_sample(gaze_rad, true_focus, req.accuracy_deg, seed=req.seed)
    vergence = max(0.0, sample.vergence_dpt + req.vergence_error_dpt)
    display = displays.display_for(scene)
    planner = Planner(display, effort.config)
    reading = Reading(sample.gaze_rad, vergence, req.accuracy_deg)
    est = planner.estimate(scene.depth_dpt, reading)
    used_gaze = gaze_in_field(sample.gaze_rad, scene.fov_rad, (scene.height, scene.width), req.accuracy_deg)
    measured_gaze = sample.gaze_rad if used_gaze is None else used_gaze
    clamped = measured_gaze != tuple(sample.gaze_rad)
    target = planner.target(est)

    def callback(_iteration, _front, _back) -> None:
        if is_stale is not None and is_stale():
            raise Superseded

    arch = displays.architecture(req.architecture, display, effort.config)
    shown = arch.show(scene, target, callback=callback)
    perceived = shown.perceive(true_focus).clamp(0, 1)
    truth = (
        dof_image(scene, true_focus, eye=display.eye)
        if ground_truth is None
        else ground_truth(true_focus, display.eye)
    )
    ppd = scene.width / math.degrees(scene.fov_rad)
    quality = {
        "psnr_db": metrics.psnr(perceived, truth),
        "ssim": metrics.ssim(perceived, truth),
        "flip": metrics.flip(perceived, truth, ppd=ppd),
    }

    far, near = scene.depth_range_dpt
    marks = [
        far,
        near,
        true_focus,
        est.far_dpt,
        est.near_dpt,
        shown.front_dpt,
        shown.back_dpt,
        target.volume.far_dpt,
        target.volume.near_dpt,
    ]
    for depths in (est.v_depths_dpt, est.w_depths_dpt):
        if depths.numel():
            marks += [float(depths.min()), float(depths.max())]
    lo, hi = max(0.0, min(marks) - 0.1), max(marks) + 0.1
    edges = torch.linspace(lo, hi, HISTOGRAM_BINS + 1, dtype=torch.float64)

    return {
        "stale": False,
        "request_id": req.request_id,
        "scene": req.scene,
        "architecture": req.architecture.value,
        "size_px": scene.width,
        "preview": preview,
        "gaze_deg": [req.gaze_x_deg, req.gaze_y_deg],
        "true_focus_dpt": true_focus,
        "measured_gaze_deg": [math.degrees(g) for g in measured_gaze],
        "measured_gaze_clamped": clamped,
        "measured_vergence_dpt": vergence,
        "uncertainty_dpt": uncertainty_dpt(req.accuracy_deg),
        "focus": {
            "focus_dpt": est.focus_dpt,
            "near_dpt": est.near_dpt,
            "far_dpt": est.far_dpt,
            "source": est.source.value,
        },
        "volume": {
            "near_dpt": target.volume.near_dpt,
            "far_dpt": target.volume.far_dpt,
            "half_width_dpt": target.volume.half_width_dpt,
            "center_dpt": target.volume.center_dpt,
        },
        "mode": shown.mode.value,
        "layers": {"front_dpt": shown.front_dpt, "back_dpt": shown.back_dpt},
        "histogram": {"edges_dpt": edges.tolist(), "counts": weight_histogram(scene.depth_dpt, None, edges)},
        "sets": {
            "V": _set_dict(est.v_depths_dpt, est.v_weights, edges),
            "W": _set_dict(est.w_depths_dpt, est.w_weights, edges),
            "U": _set_dict(est.depths_dpt, est.weights, edges),
        },
        "metrics": quality,
        "images": {
            "perceived": png_data_url(perceived),
            "ground_truth": png_data_url(truth),
            "front": png_data_url(shown.front),
            "back": png_data_url(shown.back),
        },
        "iterations": shown.iterations,
        "seconds": time.perf_counter() - t0,
    }
