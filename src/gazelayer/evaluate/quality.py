"""Image quality of the compared displays (paper Sec. 5.3, Table 1; Figs. 9 and 10, on the same
windows and cases, are in :mod:`gazelayer.evaluate.pictures`).

Method (Table 1). For every scene -- the built-in (a) ``hall``, (b) ``shelf``, (c) ``candle`` and,
beyond the paper, the real Middlebury *Motorcycle* scene (as a miniature at scale 0.25, so that it
spans 0.8-1.9 dpt) -- three true focus distances are taken from the **whole** scene's depth: the
front (95th percentile of the depth in dpt), the back (5th percentile) and the centre of that
range, clamped to the display's reachable range (:mod:`.windows`). For each focus the gaze goes to
a textured surface at that depth, preferably beside a depth edge (a ``gaze_px`` window picked by
:func:`gazelayer.evaluate.windows.pick_window`); the true focus is the depth of that surface and
the study runs on the ``n_px``-pixel window of the full field centred on the gaze, at the
display's pitch (``--quick``: 160 px, and a second table at 64 px; ``--full``: the whole
1440-pixel image, as the paper measures; the Middlebury miniature is at most 500 px high, so its
window is at most that). Every row carries its window size (``window_px``).

The rows (:class:`Row`):

* ``ours`` -- the paper's test: for each uncertainty ``sigma`` (0.3 / 0.6 / 0.9 dpt) the inferred
  focus is ``D_i = D_t + eps`` for offsets ``eps`` evenly in ``[-sigma, sigma]`` (Table 1's
  caption), the given volume ``2 sigma`` centred on ``D_i``, uniform slice weights; the frame
  planner picks the mode by the thresholds.
* ``ours_tracked`` -- the confidence-driven display as the runtime runs it: a simulated binocular
  tracker (:class:`gazelayer.tracking.model.TrackerModel`, 1 / 2 / 3 deg accuracy for the three
  ``sigma``; its ``uncertainty_dpt`` is 0.28 / 0.55 / 0.83 dpt) looks at the gazed surface for
  ``smoothing_s`` (its samples median-filtered as the runtime's frame loop does), and the frame
  planner turns the reading into the focus estimate on the whole field's depth map (U, its
  weights, the 95 % volume, Sec. 3.1-3.2), the target, the mode and the patterns. One fixation
  error drawn per offset slot (seeded, reproducible); the true focus can fall outside the volume.
* ``ours_clamped``, ``ours_tracked_clamped`` -- the same with the planner's diffraction limit on
  (``PlannerConfig.max_gap_m`` = :func:`gazelayer.evaluate.diffraction.max_gap_m` of the display):
  the volume is cut to the size at which diffraction keeps the back layer's resolution (Sec. 5.1;
  the paper's 0.6-1.8 dpt volumes exceed it).
* ``varifocal`` (its plane at ``D_i``), ``static_lf`` (layers at 5 and 0.8 dpt) and
  ``conventional`` (0.5 dpt): the other architectures.

The eye, focused at ``D_t``, sees :meth:`gazelayer.displays.Shown.perceive`, compared with the
depth-of-field ground truth :func:`gazelayer.render.dof_image` at ``D_t`` by MSE (0-255 scale),
SSIM, PSNR and FLIP (:mod:`gazelayer.metrics`, FLIP at the display's pixels per degree); each
table cell averages the offsets (PSNR: computed from the cell's mean MSE, since a varifocal
display at zero offset is exact and a mean of dB values with an infinite one is meaningless).

The paper's claim (Sec. 5.3: "our approach yields superior results throughout all test cases") is
checked cell by cell by :func:`ordering`: in how many of the cells (scene x focus x ``sigma``) ours
has the lowest MSE and the highest SSIM, and every cell where it does not, with its numbers.
Differences from the paper, by construction: the static light-field and conventional displays
ignore the inferred focus, and we hold the *true* focus fixed, so their rows do not change with
``sigma`` (the paper's do, slightly: it seems to have held the inferred focus fixed instead).

Fig. 9 (:func:`gazelayer.evaluate.pictures.picture_sheet`): perceived images and per-pixel SSIM maps of every display for
three offsets, *ours best* (half-width = the offset: the true focus lies on a layer) and *ours
worst* (half-width = half the offset: the true focus lies outside the volume). Fig. 10
(:func:`gazelayer.evaluate.pictures.offset_curves`): PSNR / SSIM / FLIP versus offset for several volume sizes (scene (c),
true focus 1 dpt: the window of a surface at 1 dpt).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import json
import math
import statistics
import zlib
from dataclasses import dataclass

import numpy as np
import torch

from gazelayer import decompose, displays, metrics, planner, render
from gazelayer import scene as scene_mod
from gazelayer.certify import Solver
from gazelayer.checks import real_number
from gazelayer.displays import Shown, Target
from gazelayer.evaluate import convergence, diffraction
from gazelayer.evaluate.paper_table1 import FOCI, PAPER_TABLE1
from gazelayer.evaluate.setup import (
    DisplayKind,
    StudySize,
    offsets_dpt,
    spec_from_dict,
    spec_to_dict,
)
from gazelayer.evaluate.sweep import run_cases
from gazelayer.evaluate.windows import (
    MIDDLEBURY_SCALE,
    FocusWindow,
    crop,
    focus_windows,
    full_field_scene,
    pick_window,
)
from gazelayer.focus import DEPTH_QUANTUM_DPT, Mode, ModeThresholds, ViewVolume
from gazelayer.layers import LayerGeometry
from gazelayer.optics import IPD_M, DisplaySpec, prototype
from gazelayer.scene import Scene
from gazelayer.tracking import uncertainty_dpt
from gazelayer.tracking.model import TrackerModel

__all__ = [
    "PAPER_TABLE1",
    "SCENE_LABELS",
    "CASE_VERSION",
    "Row",
    "PAPER_ROWS",
    "QUICK_ROWS",
    "QualityConfig",
    "scene_windows",
    "window_at",
    "window_origin",
    "tracked_reading",
    "quality_case",
    "table1",
    "ordering",
    "claim_summary",
    "markdown_table",
]

#: Paper's scene letters for our scenes.
SCENE_LABELS = {"hall": "(a) hall", "shelf": "(b) shelf", "candle": "(c) candle", "middlebury": "Middlebury"}


class Row(enum.Enum):
    """The rows of Table 1 (see the module docstring)."""

    OURS = "ours"
    OURS_TRACKED = "ours_tracked"
    OURS_CLAMPED = "ours_clamped"
    OURS_TRACKED_CLAMPED = "ours_tracked_clamped"
    VARIFOCAL = "varifocal"
    STATIC_LF = "static_lf"
    CONVENTIONAL = "conventional"

    @property
    def kind(self) -> DisplayKind:
        """The registry's architecture behind this row."""
        return DisplayKind.OURS if self.value.startswith("ours") else DisplayKind(self.value)

    @property
    def tracked(self) -> bool:
        """Whether the target comes from the simulated tracker through the planner."""
        return self in (Row.OURS_TRACKED, Row.OURS_TRACKED_CLAMPED)

    @property
    def clamped(self) -> bool:
        """Whether the planner cuts the volume to the diffraction limit."""
        return self in (Row.OURS_CLAMPED, Row.OURS_TRACKED_CLAMPED)

    @property
    def label(self) -> str:
        return _LABELS[self]


_LABELS = {
    Row.OURS: "Ours",
    Row.OURS_TRACKED: "Ours, tracked",
    Row.OURS_CLAMPED: "Ours, diffraction-limited",
    Row.OURS_TRACKED_CLAMPED: "Ours, tracked, diffraction-limited",
    Row.VARIFOCAL: "Varifocal",
    Row.STATIC_LF: "Static LF",
    Row.CONVENTIONAL: "Conventional",
}

#: The paper's four rows.
PAPER_ROWS = (Row.OURS, Row.VARIFOCAL, Row.STATIC_LF, Row.CONVENTIONAL)
#: The quick size's 160-px rows: the paper's and the tracked one (the diffraction-limited rows,
#: whose volumes are cut and so cost less to show but as much to plan, run on the 64-px windows
#: of :meth:`QualityConfig.quick_small`, which keeps the 2-core quick report under the hour).
QUICK_ROWS = (Row.OURS, Row.OURS_TRACKED, Row.VARIFOCAL, Row.STATIC_LF, Row.CONVENTIONAL)
#: The architectures ours is compared with.
OTHERS = (Row.VARIFOCAL, Row.STATIC_LF, Row.CONVENTIONAL)


@dataclass(frozen=True)
class QualityConfig:
    """The Table 1 grid.

    Attributes:
        scenes: scene names (built-ins and ``"middlebury"``).
        uncertainties_dpt: the ``sigma`` values in dpt (Table 1: 0.3, 0.6, 0.9).
        tracker_accuracy_deg: the simulated tracker's accuracy (deg) for each ``sigma`` of the
            tracked rows (the paper's 1 / 2 / 3 deg).
        size: decomposition settings; ``size.n_px`` is the evaluated window's side in pixels and
            ``size.n_offsets`` the offsets in ``[-sigma, sigma]`` (and tracker draws).
        gaze_px: side of the window (px) in which the gazed surface is looked for.
        thresholds: our mode thresholds (default: the paper's).
        foci: which of the focus distances ``"front"``, ``"center"``, ``"back"`` to run.
        rows: which rows (:class:`Row`) to run.
        smoothing_s: the tracked rows' samples of this many seconds are median-filtered (the
            runtime's ``RuntimeConfig.smoothing_s``).
        seed: seed of the tracker draws.
        middlebury_scale: scale of the Middlebury miniature (every dpt x 1/scale; 0.25: 0.8-1.9 dpt).
        reference_iterations: the cap on each stage of the reference solve of a checked fit
            (:class:`gazelayer.certify.ReferenceSettings.max_iterations`; smaller only to test).
    """

    scenes: tuple = ("hall", "shelf", "candle", "middlebury")
    uncertainties_dpt: tuple = (0.3, 0.6, 0.9)
    tracker_accuracy_deg: tuple = (1.0, 2.0, 3.0)
    size: StudySize = StudySize(n_px=160, ntf_iterations=30, max_views_side=7, n_offsets=3)
    gaze_px: int = 160
    thresholds: ModeThresholds = ModeThresholds()
    foci: tuple = FOCI
    rows: tuple = tuple(Row)
    smoothing_s: float = 0.1
    seed: int = 0
    middlebury_scale: float = MIDDLEBURY_SCALE
    reference_iterations: int = convergence.REFERENCE.max_iterations

    def __post_init__(self) -> None:
        if isinstance(self.reference_iterations, bool) or not (
            isinstance(self.reference_iterations, int) and self.reference_iterations >= 1
        ):
            raise ValueError(f"reference_iterations must be an int >= 1, got {self.reference_iterations!r}")
        known = set(scene_mod.names())
        bad = [s for s in self.scenes if s not in known]
        if bad or not self.scenes:
            raise ValueError(f"scenes must be among {sorted(known)}, got {list(self.scenes)}")
        if not self.uncertainties_dpt or any(
            not (math.isfinite(u) and u > 0) for u in self.uncertainties_dpt
        ):
            raise ValueError(f"uncertainties_dpt must be positive dpt values, got {self.uncertainties_dpt!r}")
        if len(self.tracker_accuracy_deg) != len(self.uncertainties_dpt) or any(
            not (math.isfinite(a) and a > 0) for a in self.tracker_accuracy_deg
        ):
            raise ValueError(
                f"tracker_accuracy_deg must give one positive accuracy (deg) per uncertainty, got "
                f"{self.tracker_accuracy_deg!r} for {self.uncertainties_dpt!r}"
            )
        if not self.foci or any(f not in FOCI for f in self.foci):
            raise ValueError(f"foci must be among {FOCI}, got {self.foci!r}")
        if not self.rows or any(not isinstance(r, Row) for r in self.rows):
            raise ValueError(f"rows must be quality.Row values, got {self.rows!r}")
        if not (isinstance(self.gaze_px, int) and self.gaze_px >= 3):
            raise ValueError(f"gaze_px must be an int >= 3, got {self.gaze_px!r}")
        if not (math.isfinite(self.middlebury_scale) and self.middlebury_scale > 0):
            raise ValueError(f"middlebury_scale must be > 0, got {self.middlebury_scale!r}")
        if not (math.isfinite(self.smoothing_s) and self.smoothing_s > 0):
            raise ValueError(f"smoothing_s must be > 0 s, got {self.smoothing_s!r}")
        object.__setattr__(self, "scenes", tuple(self.scenes))
        object.__setattr__(self, "uncertainties_dpt", tuple(float(u) for u in self.uncertainties_dpt))
        object.__setattr__(self, "tracker_accuracy_deg", tuple(float(a) for a in self.tracker_accuracy_deg))
        object.__setattr__(self, "foci", tuple(f for f in FOCI if f in self.foci))
        object.__setattr__(self, "rows", tuple(r for r in Row if r in self.rows))

    @staticmethod
    def quick() -> QualityConfig:
        """160-px windows, the rows of :data:`QUICK_ROWS`; the runtime's NTF settings (at most 30
        iterations, 5e-3 tolerance) from the paper's transparent start, at most 7 pupil cells per
        side."""
        return QualityConfig(rows=QUICK_ROWS)

    @staticmethod
    def quick_small() -> QualityConfig:
        """The second window size of the quick report: 64 px, every row (how much the window
        matters, and the diffraction-limited rows)."""
        return dataclasses.replace(QualityConfig(), size=dataclasses.replace(QualityConfig().size, n_px=64))

    @staticmethod
    def full() -> QualityConfig:
        """Whole 1440-px images (the paper's), uncapped decompositions: for a GPU."""
        return QualityConfig(size=StudySize(n_px=1440, ntf_iterations=100, max_views_side=None, n_offsets=5))

    @staticmethod
    def tiny() -> QualityConfig:
        return QualityConfig(
            scenes=("shelf", "candle"),
            uncertainties_dpt=(0.3,),
            tracker_accuracy_deg=(1.0,),
            foci=("front", "back"),
            size=StudySize(n_px=24, ntf_iterations=6, max_views_side=5, n_offsets=3),
            gaze_px=24,
            reference_iterations=100,
        )


@functools.lru_cache(maxsize=32)
def scene_windows(
    name: str, display: DisplaySpec, n_px: int, middlebury_scale: float = MIDDLEBURY_SCALE
) -> dict[str, FocusWindow]:
    """Table 1's three gaze windows (``"front"``, ``"center"``, ``"back"``) of scene ``name`` for
    ``display``: :func:`gazelayer.evaluate.windows.focus_windows` of its full field (cached)."""
    return focus_windows(_full(name, display, middlebury_scale), n_px, display)


@functools.lru_cache(maxsize=32)
def window_at(
    name: str, display: DisplaySpec, n_px: int, target_dpt: float, middlebury_scale: float = MIDDLEBURY_SCALE
) -> FocusWindow:
    """The gaze window of scene ``name`` on a surface at ``target_dpt`` (dpt), for Figs. 9-11
    (:func:`gazelayer.evaluate.windows.pick_window`, cached)."""
    return pick_window(_full(name, display, middlebury_scale), n_px, float(target_dpt))


def window_origin(gaze: FocusWindow, n_px: int, height_px: int, width_px: int) -> tuple[int, int, int]:
    """The evaluated window around a gaze window: ``(row_px, col_px, side_px)`` of the square of
    side ``min(n_px, height_px, width_px)`` centred on the gaze window's centre, moved inside the
    ``height_px x width_px`` field."""
    side = min(n_px, height_px, width_px)
    cr, cc = gaze.row_px + gaze.n_px // 2, gaze.col_px + gaze.n_px // 2
    r = min(max(cr - side // 2, 0), height_px - side)
    c = min(max(cc - side // 2, 0), width_px - side)
    return r, c, side


def _full(name: str, display: DisplaySpec, middlebury_scale: float = MIDDLEBURY_SCALE):
    return full_field_scene(name, display.back.n_px, display.back.pitch_rad, middlebury_scale)


def window_scene(
    name: str,
    display: DisplaySpec,
    window: tuple[int, int],
    n_px: int,
    middlebury_scale: float = MIDDLEBURY_SCALE,
):
    """The ``n_px`` window at ``window`` (row, column in px) of scene ``name``'s whole field on
    ``display``'s back grid (the Middlebury scene at ``middlebury_scale``)."""
    return crop(_full(name, display, middlebury_scale), window[0], window[1], n_px)


@functools.lru_cache(maxsize=64)
def window_ground_truth(
    name: str,
    display: DisplaySpec,
    window: tuple[int, int],
    n_px: int,
    focus_dpt: float,
    middlebury_scale: float = MIDDLEBURY_SCALE,
) -> torch.Tensor:
    """The depth-of-field image (:func:`gazelayer.render.dof_image`, clamped to [0, 1]) of
    :func:`window_scene` with the eye focused at ``focus_dpt`` dpt; the last 64 kept."""
    sc = window_scene(name, display, window, n_px, middlebury_scale)
    return render.dof_image(sc, focus_dpt, display.eye).clamp(0, 1)


def _measure(perceived: torch.Tensor, gt: torch.Tensor, ppd: float) -> dict:
    p = perceived.clamp(0, 1)
    return {
        "mse": metrics.mse255(p, gt),
        "ssim": metrics.ssim(p, gt),
        "psnr": metrics.psnr(p, gt),
        "flip": metrics.flip(p, gt, ppd=ppd),
    }


def tracked_reading(
    accuracy_deg: float,
    true_gaze_rad: tuple[float, float],
    true_dpt: float,
    seed: int,
    smoothing_s: float = 0.1,
    ipd_m: float = IPD_M,
) -> planner.Reading:
    """What the runtime's frame loop hands the planner after a fixation of ``smoothing_s`` s on a
    point at ``true_dpt`` (dpt) along ``true_gaze_rad`` (rad): the samples of a
    :class:`gazelayer.tracking.model.TrackerModel` of ``accuracy_deg`` (one fixation error, drawn
    from ``seed``), median-filtered per component (the vergence over the samples that have one)."""
    model = TrackerModel(accuracy_deg, ipd_m=ipd_m)
    rng = np.random.default_rng(seed)
    samples = model.fixation(true_gaze_rad, true_dpt, smoothing_s, rng)
    gx = statistics.median(s.gaze_rad[0] for s in samples)
    gy = statistics.median(s.gaze_rad[1] for s in samples)
    verg = [s.vergence_dpt for s in samples if s.vergence_dpt is not None]
    return planner.Reading((gx, gy), statistics.median(verg) if verg else None, accuracy_deg, ipd_m)


def _prepare(case: dict):
    """The display, window, scene, architecture and target of a :func:`quality_case` case."""
    size = StudySize.from_dict(case["size"])
    full = spec_from_dict(case["spec"])
    n_px = int(case.get("n_px", size.n_px))
    spec = full.window(n_px)
    window = (int(case["window"][0]), int(case["window"][1]))
    scale = float(case.get("middlebury_scale", MIDDLEBURY_SCALE))
    sc = window_scene(case["scene"], full, window, n_px, scale)
    row = Row(case["row"])
    config = size.planner_config(ModeThresholds(*case["thresholds"]))
    if case.get("max_gap_m") is not None:
        config = dataclasses.replace(config, max_gap_m=float(case["max_gap_m"]))
    arch = displays.architecture(row.kind, spec, config)
    tracker = case.get("tracker")
    if tracker is not None:
        reading = tracked_reading(
            tracker["accuracy_deg"],
            tuple(tracker["gaze_rad"]),
            float(case["true_dpt"][0]),
            int(tracker["seed"]),
            float(tracker["smoothing_s"]),
        )
        depth = _full(case["scene"], full, scale).depth_dpt
        # the planner on the field the depth map spans (Middlebury's is narrower than the display's)
        whole = planner.Planner(full.window(int(depth.shape[-1])), config)
        target = whole.target(whole.estimate(depth, reading))
    else:
        d_i = max(0.0, case["inferred_dpt"])
        target = Target(d_i, ViewVolume.around(d_i, case["half_width_dpt"]))
    return full, window, n_px, scale, sc, arch, target


def case_plan(case: dict) -> tuple[planner.Plan | None, Scene]:
    """The plan a :func:`quality_case` case's display runs (``None``: no fit, a single plane) and
    the window's scene it runs on (for tracing its fit, e.g. ``benchmarks/bench_certify.py``)."""
    _, _, _, _, sc, arch, target = _prepare(case)
    plan = arch.plan(target) if isinstance(arch, displays.Ours) else convergence.fixed_plan(arch)
    return plan, sc


def single_slice_ceiling(plan: planner.Plan, scene: Scene, true_dpt: float) -> tuple[Shown, int] | None:
    """The physical ceiling of a plan's layers for an eye focused at ``true_dpt`` (dpt): the two
    layers fitted to the single slice the eye sees (Eq. 3 with one slice at ``true_dpt``, weight 1),
    by the studies' converged budget (the accelerated NTF to
    :data:`gazelayer.evaluate.convergence.CONVERGED_TOL`, at most
    :data:`~gazelayer.evaluate.convergence.CONVERGED_ITERATIONS`, the plan's view cap). No
    decomposition onto these layers shows that eye more: every other slice a volume holds only
    costs it. Returns the patterns (as :class:`gazelayer.displays.Shown`) and the iterations, or
    ``None`` for a varifocal plan (one plane: nothing to fit)."""
    if plan.mode is Mode.VARIFOCAL:
        return None
    d_t = real_number("true_dpt", true_dpt, nonnegative=True)
    eye = plan.display.eye
    focus = torch.tensor([d_t], dtype=torch.float64)
    stack = render.focal_stack(scene, focus, eye, max_bytes=plan.config.max_bytes)
    geometry = LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, eye)
    front_hw = tuple(int(v) for v in plan.display.front_hw((scene.height, scene.width)))
    settings = convergence.ntf_settings(
        Solver.NTF,
        convergence.CONVERGED_ITERATIONS,
        convergence.CONVERGED_TOL,
        plan.config.ntf.max_views_side,
    )
    res = decompose.ntf(stack, focus, torch.ones(1, dtype=torch.float64), geometry, front_hw, settings)
    shown = Shown(res.front, res.back, plan.front_dpt, plan.back_dpt, plan.mode, scene.fov_rad, eye.pupil_m)
    return shown, int(res.iterations)


def quality_case(case: dict) -> dict:
    """One row's display showing one scene window for one target, seen at the true focus (a sweep
    case).

    ``case``: ``{"scene", "window": [row_px, col_px], "n_px", "row", "spec", "size",
    "thresholds": [v, p], "true_dpt": [...], "inferred_dpt", "half_width_dpt", "max_gap_m",
    "tracker"}`` (dpt); ``spec`` is the whole display, ``window`` the top-left pixel of the
    ``n_px`` window of its field that the scene is cut to; ``max_gap_m`` the planner's diffraction
    limit or ``None``; ``tracker`` ``{"accuracy_deg", "seed", "gaze_rad", "smoothing_s"}`` for a
    tracked row (then the target comes from :func:`tracked_reading` through the planner on the
    whole field, and ``inferred_dpt`` / ``half_width_dpt`` are not used) or ``None``.

    With ``case["check"]`` the fit is also checked against the reference optimum
    (:mod:`gazelayer.evaluate.convergence`).

    Returns:
        ``{"metrics": [{"mse", "ssim", "psnr", "flip"} per true focus], "mode", "iterations",
        "volume_dpt": [near, far] (ours), "inside": [true focus inside the volume (within half a
        bin of U's depth grid), per true focus], "certificate" (the fit's, ``None`` without
        one), "ceiling" (with ``case["ceiling"]``: the metrics at the first true focus of
        :func:`single_slice_ceiling` and its ``"iterations"``; ``None`` otherwise or without a
        fit)}``.
    """
    full, window, n_px, scale, sc, arch, target = _prepare(case)
    pitch = full.window(n_px).back.pitch_rad
    shown = arch.show(sc, target)
    plan = arch.plan(target) if isinstance(arch, displays.Ours) else convergence.fixed_plan(arch)
    cert = None
    if plan is not None:
        reference = dataclasses.replace(
            convergence.REFERENCE,
            max_iterations=int(case.get("reference_iterations", convergence.REFERENCE.max_iterations)),
        )
        cert = convergence.fit_certificate(
            plan, sc, shown.front, shown.back, check=bool(case.get("check")), reference=reference
        )
    ppd = 1.0 / math.degrees(pitch)
    out = [
        _measure(
            shown.perceive(d_t),
            window_ground_truth(case["scene"], full, window, n_px, float(d_t), scale),
            ppd,
        )
        for d_t in case["true_dpt"]
    ]
    ceiling = None
    if case.get("ceiling") and plan is not None:
        got = single_slice_ceiling(plan, sc, float(case["true_dpt"][0]))
        if got is not None:
            d_t = float(case["true_dpt"][0])
            gt = window_ground_truth(case["scene"], full, window, n_px, d_t, scale)
            ceiling = dict(_measure(got[0].perceive(d_t), gt, ppd), iterations=got[1])
    lo, hi = min(shown.front_dpt, shown.back_dpt), max(shown.front_dpt, shown.back_dpt)
    return {
        "metrics": out,
        "mode": shown.mode.value,
        "iterations": shown.iterations,
        "volume_dpt": [hi, lo],
        "inside": [lo - _HALF_BIN <= d_t <= hi + _HALF_BIN for d_t in case["true_dpt"]],
        "certificate": cert,
        "ceiling": ceiling,
    }


#: U's depths are bins of DEPTH_QUANTUM_DPT: a true focus within half a bin of the volume is inside it.
_HALF_BIN = DEPTH_QUANTUM_DPT / 2 + 1e-9

#: Cache tag of :func:`quality_case` results in sweeps (bump when they change).
CASE_VERSION = "quality-5"


def case_base(config: QualityConfig, display: DisplaySpec) -> dict:
    th = config.thresholds
    return {
        "spec": spec_to_dict(display),
        "size": config.size.to_dict(),
        "thresholds": [th.varifocal_below_dpt, th.panel_aligned_below_dpt],
        "max_gap_m": None,
        "tracker": None,
        "middlebury_scale": config.middlebury_scale,
        "reference_iterations": config.reference_iterations,
    }


def _seed(config: QualityConfig, *key) -> int:
    return zlib.crc32(json.dumps([config.seed, *key]).encode())


def table1_cases(display: DisplaySpec, config: QualityConfig) -> tuple[list[dict], list[tuple], dict]:
    """Table 1's sweep cases (:func:`quality_case`), each one's ``(scene, row, sigma or None,
    focus)`` key, and the gaze windows ``{scene: {focus: FocusWindow}}``."""
    size = config.size
    base = case_base(config, display)
    gap = diffraction.max_gap_m(display.front.ppi, display.back.ppi)
    scale = config.middlebury_scale
    gazes = {name: scene_windows(name, display, config.gaze_px, scale) for name in config.scenes}
    cases, meta = [], []
    for name in config.scenes:
        full = _full(name, display, scale)
        for f in config.foci:
            g = gazes[name][f]
            r0, c0, side = window_origin(g, size.n_px, full.height, full.width)
            at = dict(base, scene=name, window=[r0, c0], n_px=side, true_dpt=[g.focus_dpt])
            for row in (Row.STATIC_LF, Row.CONVENTIONAL):  # independent of the target
                if row in config.rows:
                    cases.append(dict(at, row=row.value, inferred_dpt=g.focus_dpt, half_width_dpt=0.0))
                    meta.append((name, row, None, f))
            for s, acc in zip(config.uncertainties_dpt, config.tracker_accuracy_deg):
                for i, e in enumerate(offsets_dpt(s, size.n_offsets, 1.0)):
                    for row in config.rows:
                        if row in (Row.STATIC_LF, Row.CONVENTIONAL):
                            continue
                        case = dict(at, row=row.value, inferred_dpt=g.focus_dpt + e, half_width_dpt=s)
                        if row.clamped:
                            case["max_gap_m"] = gap
                        if row.tracked:
                            case["tracker"] = {
                                "accuracy_deg": acc,
                                "seed": _seed(config, name, f, s, i),
                                "gaze_rad": list(g.gaze_rad),
                                "smoothing_s": config.smoothing_s,
                            }
                            case["inferred_dpt"] = case["half_width_dpt"] = None
                        cases.append(case)
                        meta.append((name, row, s, f))
    return cases, meta, gazes


def table1(
    display: DisplaySpec | None = None,
    config: QualityConfig | None = None,
    *,
    scheduler: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Table 1: metrics per scene x focus x uncertainty x row, averaged over the offsets (or the
    tracker draws).

    Returns:
        ``{"rows": [{"scene", "focus", "focus_dpt", "target_dpt", "gaze_deg", "window_px" (the
        evaluated window's side), "window_origin_px", "uncertainty_dpt", "display" (a
        :class:`Row` value), "mse", "ssim", "psnr", "flip", "modes", "volume_dpt" (mean near -
        far), "inside" (fraction of offsets / draws with the true focus inside the volume),
        "accuracy_deg" (tracked rows), "per_offset": {"mse", "ssim"} (per offset or draw),
        "paper_mse", "paper_ssim"}], "convergence", "verdict" (:func:`gazelayer.evaluate.
        convergence.certify_sweep`), "ordering": {ours row: ordering(rows, ours row)},
        "windows", "max_gap_m", "config"}`` (``focus_dpt``: the true focus, the depth of the
        gazed surface; ``target_dpt``: the percentile it was looked for at).
    """
    display = display or prototype()
    config = config or QualityConfig.quick()
    size = config.size
    base = case_base(config, display)
    gap = diffraction.max_gap_m(display.front.ppi, display.back.ppi)
    scale = config.middlebury_scale
    cases, meta, gazes = table1_cases(display, config)
    sweep = dict(
        cache_dir=cache_dir, scheduler=scheduler, workers=workers, version=CASE_VERSION, progress=progress
    )
    results = run_cases(quality_case, cases, desc=f"table 1 ({size.n_px} px)", **sweep)
    # the checked sample, among the cases that turned out to fit (a mode may be varifocal): rerun
    # with the reference (the rest are cached, or were just computed)
    certified = convergence.certify_sweep(
        quality_case, cases, results, Solver(size.solver), desc="table 1: certificates", **sweep
    )
    rows = []
    for name in config.scenes:
        for s, acc in zip(config.uncertainties_dpt, config.tracker_accuracy_deg):
            for f in config.foci:
                g = gazes[name][f]
                full = _full(name, display, scale)
                r0, c0, side = window_origin(g, size.n_px, full.height, full.width)
                for row in config.rows:
                    fixed = row in (Row.STATIC_LF, Row.CONVENTIONAL)
                    rs = [r for m, r in zip(meta, results) if m == (name, row, None if fixed else s, f)]
                    ms = [r["metrics"][0] for r in rs]
                    out = {
                        "scene": name,
                        "focus": f,
                        "focus_dpt": g.focus_dpt,
                        "target_dpt": g.target_dpt,
                        "gaze_deg": [math.degrees(a) for a in g.gaze_rad],
                        "window_px": side,
                        "window_origin_px": [r0, c0],
                        "uncertainty_dpt": s,
                        "display": row.value,
                    }
                    for key in ("mse", "ssim", "flip"):
                        out[key] = sum(m[key] for m in ms) / len(ms)
                    out["per_offset"] = {key: [m[key] for m in ms] for key in ("mse", "ssim")}
                    # PSNR of the cell from its mean MSE (a mean in dB is undefined once one offset is exact)
                    out["psnr"] = math.inf if out["mse"] == 0 else 10 * math.log10(255.0**2 / out["mse"])
                    out["modes"] = {
                        m: sum(r["mode"] == m for r in rs) for m in sorted({r["mode"] for r in rs})
                    }
                    out["volume_dpt"] = statistics.fmean(r["volume_dpt"][0] - r["volume_dpt"][1] for r in rs)
                    out["inside"] = statistics.fmean(float(r["inside"][0]) for r in rs)
                    if row.tracked:
                        out["accuracy_deg"] = acc
                        out["tracker_uncertainty_dpt"] = uncertainty_dpt(acc)
                    paper = PAPER_TABLE1.get((s, name, f, row.value))
                    out["paper_mse"] = paper["mse"] if paper else None
                    out["paper_ssim"] = paper["ssim"] if paper else None
                    rows.append(out)
    return {
        "rows": rows,
        **certified,
        "ordering": {r.value: ordering(rows, r.value) for r in config.rows if r.kind is DisplayKind.OURS},
        "windows": {name: {f: gazes[name][f].to_dict() for f in config.foci} for name in config.scenes},
        "max_gap_m": gap,
        "config": {
            "scenes": list(config.scenes),
            "foci": list(config.foci),
            "uncertainties_dpt": list(config.uncertainties_dpt),
            "tracker_accuracy_deg": list(config.tracker_accuracy_deg),
            "rows": [r.value for r in config.rows],
            "size": size.to_dict(),
            "gaze_px": config.gaze_px,
            "thresholds": base["thresholds"],
            "smoothing_s": config.smoothing_s,
            "seed": config.seed,
            "middlebury_scale": scale,
        },
    }


def ordering(rows: list[dict], ours: str = "ours") -> dict:
    """The paper's claim on ``rows``, cell by cell (scene x focus x uncertainty x window size):
    does row ``ours`` have the lowest MSE and the highest SSIM of the architectures present
    (varifocal, static light field, conventional)?

    Returns:
        ``{"ours", "cells", "best_mse", "best_ssim", "best_both" (cell counts), "versus": {other:
        {"mse", "ssim"} (cells where ours is at least as good)}, "exceptions": [{"scene", "focus",
        "uncertainty_dpt", "window_px", "metric", "versus", "ours", "other"}]}``.
    """
    cells: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        key = (r["scene"], r["focus"], r["uncertainty_dpt"], r.get("window_px"))
        cells.setdefault(key, {})[r["display"]] = r
    cells = {k: c for k, c in cells.items() if ours in c}
    others = [o.value for o in OTHERS]
    out = {"ours": ours, "cells": len(cells), "best_mse": 0, "best_ssim": 0, "best_both": 0, "exceptions": []}
    out["versus"] = {o: {"mse": 0, "ssim": 0} for o in others}
    for key, c in cells.items():
        good = {"mse": True, "ssim": True}
        for o in others:
            if o not in c:
                continue
            for metric, better in (("mse", lambda a, b: a <= b), ("ssim", lambda a, b: a >= b)):
                ok = better(c[ours][metric], c[o][metric])
                out["versus"][o][metric] += ok
                good[metric] &= ok
                if not ok:
                    out["exceptions"].append(
                        {
                            "scene": key[0],
                            "focus": key[1],
                            "uncertainty_dpt": key[2],
                            "window_px": key[3],
                            "metric": metric,
                            "versus": o,
                            "ours": c[ours][metric],
                            "other": c[o][metric],
                        }
                    )
        out["best_mse"] += good["mse"]
        out["best_ssim"] += good["ssim"]
        out["best_both"] += good["mse"] and good["ssim"]
    return out


def markdown_table(rows: list[dict], metrics_pair=("mse", "ssim"), with_paper: bool = True) -> str:
    """Table 1 in the paper's layout (uncertainty > scene > display > window size; front / center
    / back for two metrics), each cell ``ours (paper)`` where the paper has a value. Rows of
    several window sizes make one table, the sizes side by side in the ``window`` column."""
    fmt = {"mse": "{:.2f}", "ssim": "{:.3f}", "psnr": "{:.2f}", "flip": "{:.4f}"}
    arrow = {"mse": "MSE ↓", "ssim": "SSIM ↑", "psnr": "PSNR ↑", "flip": "FLIP ↓"}
    a, b = metrics_pair
    head = (
        "| σ | scene | display | window | "
        + " | ".join(f"{arrow[a]} {f}" for f in FOCI)
        + " | "
        + " | ".join(f"{arrow[b]} {f}" for f in FOCI)
        + " |"
    )
    lines = [head, "|" + "---|" * (4 + 2 * len(FOCI))]
    index = {
        (r["uncertainty_dpt"], r["scene"], r["focus"], r["display"], r.get("window_px")): r for r in rows
    }
    sigmas = sorted({r["uncertainty_dpt"] for r in rows})
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    order = {row.value: i for i, row in enumerate(Row)}
    names = sorted(dict.fromkeys(r["display"] for r in rows), key=lambda d: order.get(d, len(order)))
    for s in sigmas:
        for sc in scenes:
            for d in names:
                sizes = sorted(
                    {r.get("window_px") for r in rows if r["scene"] == sc and r["display"] == d},
                    key=lambda x: -(x or 0),
                )
                for size in sizes:
                    cells = []
                    for m in (a, b):
                        for f in FOCI:
                            r = index.get((s, sc, f, d, size))
                            if r is None:
                                cells.append("–")
                                continue
                            txt = fmt[m].format(r[m])
                            paper = r.get(f"paper_{m}") if with_paper else None
                            cells.append(f"{txt} ({fmt[m].format(paper)})" if paper is not None else txt)
                    label = Row(d).label if d in order else d
                    lines.append(
                        f"| {s:g} dpt | {SCENE_LABELS.get(sc, sc)} | {label} | {size} px | "
                        + " | ".join(cells)
                        + " |"
                    )
    return "\n".join(lines)


def claim_summary(o: dict) -> str:
    """One line of :func:`ordering`'s result: how often the row is best, per competitor."""
    vs = ", ".join(
        f"{k}: MSE {v['mse']}/{o['cells']}, SSIM {v['ssim']}/{o['cells']}" for k, v in o["versus"].items()
    )
    return (
        f"{o['ours']}: lowest MSE in {o['best_mse']}/{o['cells']} cells, highest SSIM in {o['best_ssim']}/"
        f"{o['cells']}, both in {o['best_both']}/{o['cells']} (at least as good as {vs})"
    )
