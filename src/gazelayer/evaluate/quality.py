"""Image quality of the compared displays (paper Sec. 5.3, Table 1, Figs. 9 and 10).

Method (Table 1). For every scene -- the built-in (a) ``hall``, (b) ``shelf``, (c) ``candle`` and,
beyond the paper, the real Middlebury *Motorcycle* scene (as a miniature at scale 0.25, so that it
spans 0.8-1.9 dpt) -- three true focus distances are taken from the **whole** scene's depth: the
front (95th percentile of the depth in dpt), the back (5th percentile) and the centre of that
range, clamped to the display's reachable range (:mod:`.windows`). For each focus the gaze goes to
a textured surface at that depth, preferably beside a depth edge, and the study runs on the
``n_px``-pixel window of the full field around it, at the display's pitch; the true focus is the
depth of that surface. For each uncertainty ``sigma`` (0.3 / 0.6 / 0.9 dpt: 1 / 2 / 3 deg)
the inferred focus is ``D_i = D_t + eps`` for offsets ``eps`` evenly in ``[-sigma, sigma]``
(Table 1's caption); *ours* gets the volume ``2 sigma`` centred on ``D_i`` and picks its mode by
the thresholds, the varifocal display its plane at ``D_i``. The eye, focused at ``D_t``, sees
:meth:`gazelayer.displays.Shown.perceive`, compared with the depth-of-field ground truth
:func:`gazelayer.render.dof_image` at ``D_t`` by MSE (0-255 scale), SSIM, PSNR and FLIP
(:mod:`gazelayer.metrics`, FLIP at the display's pixels per degree); each table cell averages
the offsets (PSNR: computed from the cell's mean MSE, since a varifocal display at zero offset is
exact and a mean of dB values with an infinite one is meaningless).

Differences from the paper, by construction: the static light-field and conventional displays
ignore the inferred focus, and we hold the *true* focus fixed, so their rows do not change with
``sigma`` (the paper's do, slightly: it seems to have held the inferred focus fixed instead).
Quick sizes use small windows of the field at the prototype's pitch (MSE over a window around the
gaze, not over the whole 1440-pixel image as in the paper, so absolute values differ) and capped
decompositions (:class:`gazelayer.evaluate.setup.StudySize`); the ordering of the displays is what
the tests check.

Fig. 9 (:func:`picture_sheet`): perceived images and per-pixel SSIM maps of every display for
three offsets, *ours best* (half-width = the offset: the true focus lies on a layer) and *ours
worst* (half-width = half the offset: the true focus lies outside the volume). Fig. 10
(:func:`offset_curves`): PSNR / SSIM / FLIP versus offset for several volume sizes (scene (c),
true focus 1 dpt: the window of a surface at 1 dpt).
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
from dataclasses import dataclass

import torch

from gazelayer import metrics, render
from gazelayer import scene as scene_mod
from gazelayer.cli import options
from gazelayer.displays import Target
from gazelayer.evaluate.setup import (
    ARCHITECTURES,
    DisplayKind,
    StudySize,
    make_architecture,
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
from gazelayer.focus import ModeThresholds, ViewVolume
from gazelayer.optics import DisplaySpec, prototype

__all__ = [
    "PAPER_TABLE1",
    "SCENE_LABELS",
    "CASE_VERSION",
    "QualityConfig",
    "scene_windows",
    "window_at",
    "quality_case",
    "table1",
    "ordering",
    "markdown_table",
    "picture_sheet",
    "offset_curves",
    "plot_fig10",
    "register_cli",
]

#: Paper's scene letters for our scenes.
SCENE_LABELS = {"hall": "(a) hall", "shelf": "(b) shelf", "candle": "(c) candle", "middlebury": "Middlebury"}
FOCI = ("front", "center", "back")

_P = {  # Table 1 transcribed: sigma -> scene -> display -> (MSE front/center/back, SSIM front/center/back)
    0.3: {
        "hall": {
            "ours": ((17.50, 6.56, 264.67), (0.989, 0.997, 0.985)),
            "varifocal": ((23.83, 14.59, 288.69), (0.989, 0.995, 0.942)),
            "static_lf": ((64.27, 25.99, 506.33), (0.949, 0.964, 0.897)),
            "conventional": ((323.66, 113.03, 489.36), (0.870, 0.947, 0.903)),
        },
        "shelf": {
            "ours": ((11.40, 49.91, 116.58), (0.988, 0.981, 0.992)),
            "varifocal": ((11.49, 62.39, 269.00), (0.988, 0.978, 0.985)),
            "static_lf": ((89.42, 359.53, 396.32), (0.921, 0.886, 0.888)),
            "conventional": ((78.57, 94.36, 193.30), (0.928, 0.964, 0.985)),
        },
        "candle": {
            "ours": ((20.25, 118.18, 32.32), (0.981, 0.964, 0.980)),
            "varifocal": ((22.80, 140.84, 171.52), (0.978, 0.957, 0.882)),
            "static_lf": ((127.81, 982.28, 362.75), (0.891, 0.759, 0.792)),
            "conventional": ((177.01, 235.49, 262.94), (0.867, 0.932, 0.816)),
        },
    },
    0.6: {
        "hall": {
            "ours": ((23.94, 12.35, 267.04), (0.986, 0.994, 0.962)),
            "varifocal": ((37.25, 17.55, 500.89), (0.981, 0.992, 0.897)),
            "static_lf": ((76.47, 35.63, 581.41), (0.942, 0.960, 0.882)),
            "conventional": ((325.47, 115.17, 597.42), (0.871, 0.947, 0.879)),
        },
        "shelf": {
            "ours": ((11.65, 48.57, 56.72), (0.988, 0.980, 0.985)),
            "varifocal": ((19.35, 92.48, 114.82), (0.980, 0.965, 0.980)),
            "static_lf": ((90.49, 426.37, 478.87), (0.920, 0.868, 0.910)),
            "conventional": ((80.26, 112.38, 112.10), (0.927, 0.957, 0.983)),
        },
        "candle": {
            "ours": ((20.94, 113.78, 91.60), (0.979, 0.963, 0.938)),
            "varifocal": ((33.43, 220.79, 271.49), (0.968, 0.934, 0.805)),
            "static_lf": ((132.23, 1193.05, 349.55), (0.888, 0.722, 0.792)),
            "conventional": ((177.63, 279.53, 316.82), (0.867, 0.919, 0.773)),
        },
    },
    0.9: {
        "hall": {
            "ours": ((32.03, 16.14, 383.53), (0.982, 0.992, 0.962)),
            "varifocal": ((51.34, 25.66, 687.87), (0.974, 0.988, 0.897)),
            "static_lf": ((85.64, 43.71, 657.11), (0.937, 0.957, 0.897)),
            # printed "/14.58": an OCR slip for 714.58
            "conventional": ((327.50, 118.21, 714.58), (0.871, 0.946, 0.879)),
        },
        "shelf": {
            "ours": ((14.10, 55.08, 87.23), (0.985, 0.977, 0.977)),
            "varifocal": ((26.04, 121.69, 179.03), (0.974, 0.953, 0.963)),
            "static_lf": ((92.84, 458.69, 402.08), (0.919, 0.856, 0.918)),
            "conventional": ((82.43, 130.62, 143.91), (0.927, 0.949, 0.975)),
        },
        "candle": {
            "ours": ((24.87, 130.29, 158.27), (0.975, 0.957, 0.891)),
            "varifocal": ((40.81, 292.49, 349.69), (0.961, 0.912, 0.747)),
            "static_lf": ((130.73, 1291.82, 381.59), (0.889, 0.702, 0.780)),
            "conventional": ((178.39, 323.95, 366.50), (0.867, 0.904, 0.734)),
        },
    },
}

#: The paper's Table 1: ``PAPER_TABLE1[(sigma, scene, focus, display)] = {"mse": ..., "ssim": ...}``.
PAPER_TABLE1 = {
    (s, sc, FOCI[i], d): {"mse": v[0][i], "ssim": v[1][i]}
    for s, scenes in _P.items()
    for sc, ds in scenes.items()
    for d, v in ds.items()
    for i in range(3)
}


@dataclass(frozen=True)
class QualityConfig:
    """The Table 1 grid.

    Attributes:
        scenes: scene names (built-ins and ``"middlebury"``).
        uncertainties_dpt: the ``sigma`` values in dpt.
        size: scene size and decomposition settings; ``size.n_offsets`` offsets in ``[-sigma, sigma]``.
        thresholds: our mode thresholds (default: the paper's).
        foci: which of the focus distances ``"front"``, ``"center"``, ``"back"`` to run.
        middlebury_scale: scale of the Middlebury miniature (every dpt x 1/scale; 0.25: 0.8-1.9 dpt).
    """

    scenes: tuple = ("hall", "shelf", "candle", "middlebury")
    uncertainties_dpt: tuple = (0.3, 0.6, 0.9)
    size: StudySize = StudySize()
    thresholds: ModeThresholds = ModeThresholds()
    foci: tuple = FOCI
    middlebury_scale: float = MIDDLEBURY_SCALE

    def __post_init__(self) -> None:
        known = set(scene_mod.names())
        bad = [s for s in self.scenes if s not in known]
        if bad or not self.scenes:
            raise ValueError(f"scenes must be among {sorted(known)}, got {list(self.scenes)}")
        if not self.uncertainties_dpt or any(
            not (math.isfinite(u) and u > 0) for u in self.uncertainties_dpt
        ):
            raise ValueError(f"uncertainties_dpt must be positive dpt values, got {self.uncertainties_dpt!r}")
        if not self.foci or any(f not in FOCI for f in self.foci):
            raise ValueError(f"foci must be among {FOCI}, got {self.foci!r}")
        if not (math.isfinite(self.middlebury_scale) and self.middlebury_scale > 0):
            raise ValueError(f"middlebury_scale must be > 0, got {self.middlebury_scale!r}")
        object.__setattr__(self, "scenes", tuple(self.scenes))
        object.__setattr__(self, "uncertainties_dpt", tuple(float(u) for u in self.uncertainties_dpt))
        object.__setattr__(self, "foci", tuple(f for f in FOCI if f in self.foci))

    @staticmethod
    def quick() -> QualityConfig:
        return QualityConfig(size=StudySize(n_px=48, ntf_iterations=60, max_views_side=7, n_offsets=3))

    @staticmethod
    def full() -> QualityConfig:
        return QualityConfig(size=StudySize(n_px=256, ntf_iterations=100, max_views_side=None, n_offsets=5))

    @staticmethod
    def tiny() -> QualityConfig:
        return QualityConfig(
            scenes=("shelf", "candle"),
            uncertainties_dpt=(0.3,),
            foci=("front", "back"),
            size=StudySize(n_px=24, ntf_iterations=6, max_views_side=5, n_offsets=3),
        )


@functools.lru_cache(maxsize=32)
def scene_windows(
    name: str, display: DisplaySpec, n_px: int, middlebury_scale: float = MIDDLEBURY_SCALE
) -> dict[str, FocusWindow]:
    """Table 1's three gaze windows (``"front"``, ``"center"``, ``"back"``) of scene ``name`` for
    ``display``: :func:`gazelayer.evaluate.windows.focus_windows` of its full field (cached)."""
    full = full_field_scene(name, display.back.n_px, display.back.pitch_rad, middlebury_scale)
    return focus_windows(full, n_px, display)


@functools.lru_cache(maxsize=32)
def window_at(
    name: str, display: DisplaySpec, n_px: int, target_dpt: float, middlebury_scale: float = MIDDLEBURY_SCALE
) -> FocusWindow:
    """The gaze window of scene ``name`` on a surface at ``target_dpt`` (dpt), for Figs. 9-11
    (:func:`gazelayer.evaluate.windows.pick_window`, cached)."""
    full = full_field_scene(name, display.back.n_px, display.back.pitch_rad, middlebury_scale)
    return pick_window(full, n_px, float(target_dpt))


def _window_scene(
    name: str,
    display: DisplaySpec,
    window: tuple[int, int],
    n_px: int,
    middlebury_scale: float = MIDDLEBURY_SCALE,
):
    full = full_field_scene(name, display.back.n_px, display.back.pitch_rad, middlebury_scale)
    return crop(full, window[0], window[1], n_px)


@functools.lru_cache(maxsize=64)
def _ground_truth(
    name: str,
    display: DisplaySpec,
    window: tuple[int, int],
    n_px: int,
    focus_dpt: float,
    middlebury_scale: float = MIDDLEBURY_SCALE,
) -> torch.Tensor:
    sc = _window_scene(name, display, window, n_px, middlebury_scale)
    return render.dof_image(sc, focus_dpt, display.eye).clamp(0, 1)


def _measure(perceived: torch.Tensor, gt: torch.Tensor, ppd: float) -> dict:
    p = perceived.clamp(0, 1)
    return {
        "mse": metrics.mse255(p, gt),
        "ssim": metrics.ssim(p, gt),
        "psnr": metrics.psnr(p, gt),
        "flip": metrics.flip(p, gt, ppd=ppd),
    }


def quality_case(case: dict) -> dict:
    """One display showing one scene for one target, seen at one or more true focus distances
    (a sweep case).

    ``case``: ``{"scene", "window": [row_px, col_px], "kind", "spec", "size", "thresholds": [v, p],
    "true_dpt": [...], "inferred_dpt", "half_width_dpt"}`` (dpt); ``spec`` is the whole display,
    ``window`` the top-left pixel of the ``size.n_px`` window of its field that the scene is cut to.

    Returns:
        ``{"metrics": [{"mse", "ssim", "psnr", "flip"} per true focus], "mode", "iterations"}``.
    """
    size = StudySize.from_dict(case["size"])
    full = spec_from_dict(case["spec"])
    spec = full.window(size.n_px)
    pitch = spec.back.pitch_rad
    window = (int(case["window"][0]), int(case["window"][1]))
    scale = float(case.get("middlebury_scale", MIDDLEBURY_SCALE))
    sc = _window_scene(case["scene"], full, window, size.n_px, scale)
    arch = make_architecture(DisplayKind(case["kind"]), spec, size, ModeThresholds(*case["thresholds"]))
    d_i = max(0.0, case["inferred_dpt"])
    target = Target(d_i, ViewVolume.around(d_i, case["half_width_dpt"]))
    shown = arch.show(sc, target)
    ppd = 1.0 / math.degrees(pitch)
    out = [
        _measure(
            shown.perceive(d_t), _ground_truth(case["scene"], full, window, size.n_px, float(d_t), scale), ppd
        )
        for d_t in case["true_dpt"]
    ]
    return {"metrics": out, "mode": shown.mode.value, "iterations": shown.iterations}


#: Cache tag of :func:`quality_case` results in sweeps (bump when they change).
CASE_VERSION = "quality-2"


def case_base(config: QualityConfig, display: DisplaySpec) -> dict:
    th = config.thresholds
    return {
        "spec": spec_to_dict(display),
        "size": config.size.to_dict(),
        "thresholds": [th.varifocal_below_dpt, th.panel_aligned_below_dpt],
        "middlebury_scale": config.middlebury_scale,
    }


def table1(
    display: DisplaySpec | None = None,
    config: QualityConfig | None = None,
    *,
    scheduler: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Table 1: metrics per scene x focus x uncertainty x display, averaged over the offsets.

    Returns:
        ``{"rows": [{"scene", "focus", "focus_dpt", "target_dpt", "gaze_deg", "window_px",
        "uncertainty_dpt", "display", "mse", "ssim", "psnr", "flip", "paper_mse", "paper_ssim"}],
        "ordering": ordering(rows), "config": ...}`` (``focus_dpt``: the true focus, the depth of
        the gazed surface; ``target_dpt``: the percentile it was looked for at; ``window_px``:
        the window's top-left pixel in the full field).
    """
    display = display or prototype()
    config = config or QualityConfig.quick()
    size = config.size
    base = case_base(config, display)
    windows = {
        name: scene_windows(name, display, size.n_px, config.middlebury_scale) for name in config.scenes
    }
    cases, meta = [], []
    for name in config.scenes:
        for f in config.foci:
            w = windows[name][f]
            at = dict(base, scene=name, window=[w.row_px, w.col_px], true_dpt=[w.focus_dpt])
            for kind in (DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL):  # independent of the target
                cases.append(dict(at, kind=kind.value, inferred_dpt=w.focus_dpt, half_width_dpt=0.0))
                meta.append((name, kind.value, None, f))
            for s in config.uncertainties_dpt:
                for e in offsets_dpt(s, size.n_offsets, 1.0):
                    for kind in (DisplayKind.OURS, DisplayKind.VARIFOCAL):
                        cases.append(
                            dict(at, kind=kind.value, inferred_dpt=w.focus_dpt + e, half_width_dpt=s)
                        )
                        meta.append((name, kind.value, s, f))
    results = run_cases(
        quality_case,
        cases,
        cache_dir=cache_dir,
        scheduler=scheduler,
        workers=workers,
        version=CASE_VERSION,
        desc="table 1",
        progress=progress,
    )
    rows = []
    for name in config.scenes:
        for s in config.uncertainties_dpt:
            for f in config.foci:
                w = windows[name][f]
                for kind in ARCHITECTURES:
                    fixed = kind in (DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL)
                    ms = [
                        r["metrics"][0]
                        for m, r in zip(meta, results)
                        if m == (name, kind.value, None if fixed else s, f)
                    ]
                    row = {
                        "scene": name,
                        "focus": f,
                        "focus_dpt": w.focus_dpt,
                        "target_dpt": w.target_dpt,
                        "gaze_deg": [math.degrees(a) for a in w.gaze_rad],
                        "window_px": [w.row_px, w.col_px],
                        "uncertainty_dpt": s,
                        "display": kind.value,
                    }
                    for key in ("mse", "ssim", "flip"):
                        row[key] = sum(m[key] for m in ms) / len(ms)
                    # PSNR of the cell from its mean MSE (a mean in dB is undefined once one offset is exact)
                    row["psnr"] = math.inf if row["mse"] == 0 else 10 * math.log10(255.0**2 / row["mse"])
                    paper = PAPER_TABLE1.get((s, name, f, kind.value))
                    row["paper_mse"] = paper["mse"] if paper else None
                    row["paper_ssim"] = paper["ssim"] if paper else None
                    rows.append(row)
    return {
        "rows": rows,
        "ordering": ordering(rows),
        "windows": {name: {f: windows[name][f].to_dict() for f in config.foci} for name in config.scenes},
        "config": {
            "scenes": list(config.scenes),
            "foci": list(config.foci),
            "uncertainties_dpt": list(config.uncertainties_dpt),
            "size": size.to_dict(),
            "thresholds": base["thresholds"],
        },
    }


def ordering(rows: list[dict]) -> dict:
    """Table 1's finding on ``rows``: per cell (scene, focus, uncertainty), is *ours*' MSE lower
    than the static light field's and the conventional display's, and at most the varifocal's?

    Returns:
        ``{"cells", "ours_below_static_lf", "ours_below_conventional", "ours_at_most_varifocal"
        (fractions of cells), "exceptions": [...]}``.
    """
    cells: dict[tuple, dict[str, float]] = {}
    for r in rows:
        cells.setdefault((r["scene"], r["focus"], r["uncertainty_dpt"]), {})[r["display"]] = r["mse"]
    n = len(cells)
    out = {"cells": n, "exceptions": []}
    for other, name, strict in (
        ("static_lf", "ours_below_static_lf", True),
        ("conventional", "ours_below_conventional", True),
        ("varifocal", "ours_at_most_varifocal", False),
    ):
        good = 0
        for key, c in cells.items():
            ok = c["ours"] < c[other] if strict else c["ours"] <= c[other]
            good += ok
            if not ok:
                out["exceptions"].append(
                    {
                        "scene": key[0],
                        "focus": key[1],
                        "uncertainty_dpt": key[2],
                        "versus": other,
                        "ours_mse": c["ours"],
                        "other_mse": c[other],
                    }
                )
        out[name] = good / n if n else float("nan")
    return out


_DISPLAY_NAMES = {
    "ours": "Ours",
    "varifocal": "Varifocal",
    "static_lf": "Static LF",
    "conventional": "Conventional",
}


def markdown_table(rows: list[dict], metrics_pair=("mse", "ssim"), with_paper: bool = True) -> str:
    """Table 1 in the paper's layout (uncertainty > scene > display; front / center / back for two
    metrics), each cell ``ours (paper)`` where the paper has a value."""
    fmt = {"mse": "{:.2f}", "ssim": "{:.3f}", "psnr": "{:.2f}", "flip": "{:.4f}"}
    arrow = {"mse": "MSE ↓", "ssim": "SSIM ↑", "psnr": "PSNR ↑", "flip": "FLIP ↓"}
    a, b = metrics_pair
    head = (
        "| σ | scene | display | "
        + " | ".join(f"{arrow[a]} {f}" for f in FOCI)
        + " | "
        + " | ".join(f"{arrow[b]} {f}" for f in FOCI)
        + " |"
    )
    lines = [head, "|" + "---|" * (3 + 2 * len(FOCI))]
    index = {(r["uncertainty_dpt"], r["scene"], r["focus"], r["display"]): r for r in rows}
    sigmas = sorted({r["uncertainty_dpt"] for r in rows})
    scenes = list(dict.fromkeys(r["scene"] for r in rows))
    displays = list(dict.fromkeys(r["display"] for r in rows))
    for s in sigmas:
        for sc in scenes:
            for d in displays:
                cells = []
                for m in (a, b):
                    for f in FOCI:
                        r = index.get((s, sc, f, d))
                        if r is None:
                            cells.append("–")
                            continue
                        txt = fmt[m].format(r[m])
                        paper = r.get(f"paper_{m}") if with_paper else None
                        cells.append(f"{txt} ({fmt[m].format(paper)})" if paper is not None else txt)
                lines.append(
                    f"| {s:g} dpt | {SCENE_LABELS.get(sc, sc)} | {_DISPLAY_NAMES.get(d, d)} | "
                    + " | ".join(cells)
                    + " |"
                )
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------
# Fig. 9 and Fig. 10


def picture_sheet(
    path,
    scene_name: str = "candle",
    true_dpt: float | None = None,
    offsets=(0.1, 0.3, 0.6),
    display: DisplaySpec | None = None,
    size: StudySize | None = None,
    thresholds: ModeThresholds = ModeThresholds(),
) -> dict:
    """Fig. 9 as a PNG: ground truth and, for each offset (dpt), the perceived image of every
    display and its per-pixel SSIM map; *ours best* has the half-width equal to the offset, *ours
    worst* half of it (the true focus outside the volume). The eye looks at the scene's Table 1
    front window, or at a surface at ``true_dpt`` (dpt) when given (:func:`window_at`); the true
    focus is that surface's depth.

    Returns:
        ``{"scene", "true_dpt", "window", "offsets_dpt", "ssim": {display: [per offset]}}``.
    """
    from matplotlib.figure import Figure

    display = display or prototype()
    size = size or QualityConfig.quick().size
    win = display.window(size.n_px)
    w = (
        scene_windows(scene_name, display, size.n_px)["front"]
        if true_dpt is None
        else window_at(scene_name, display, size.n_px, float(true_dpt))
    )
    sc = _window_scene(scene_name, display, (w.row_px, w.col_px), size.n_px)
    d_t = w.focus_dpt
    gt = _ground_truth(scene_name, display, (w.row_px, w.col_px), size.n_px, d_t)
    columns = [
        ("conventional", DisplayKind.CONVENTIONAL, None),
        ("varifocal", DisplayKind.VARIFOCAL, None),
        ("static_lf", DisplayKind.STATIC_LF, None),
        ("ours best", DisplayKind.OURS, 1.0),
        ("ours worst", DisplayKind.OURS, 0.5),
    ]
    images, maps, scores = {}, {}, {c[0]: [] for c in columns}
    static_cache = {}
    for e in offsets:
        d_i = d_t + e
        for label, kind, frac in columns:
            half = abs(e) * frac if frac is not None else 0.0
            if kind in (DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL) and kind in static_cache:
                shown = static_cache[kind]
            else:
                shown = make_architecture(kind, win, size, thresholds).show(
                    sc, Target(d_i, ViewVolume.around(d_i, half))
                )
                static_cache[kind] = shown
            p = shown.perceive(d_t).clamp(0, 1)
            images[(label, e)] = p
            maps[(label, e)] = metrics.ssim_map(p, gt)
            scores[label].append(metrics.ssim(p, gt))
    n_rows, n_cols = 2 * len(offsets), len(columns) + 1
    fig = Figure(figsize=(1.8 * n_cols, 1.9 * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, n_cols)
    for i, e in enumerate(offsets):
        for j, (label, _, _) in enumerate(columns):
            ax = axes[2 * i, j]
            ax.imshow(scene_mod.linear_to_srgb(images[(label, e)]).permute(1, 2, 0).cpu().numpy())
            ax.set_title(f"{label}\nε={e:g} dpt", fontsize=7)
            ax2 = axes[2 * i + 1, j]
            im = ax2.imshow(maps[(label, e)].cpu().numpy(), vmin=0, vmax=1, cmap="viridis")
            ax2.set_title(f"SSIM {scores[label][i]:.3f}", fontsize=7)
        axes[2 * i, -1].imshow(scene_mod.linear_to_srgb(gt).permute(1, 2, 0).cpu().numpy())
        axes[2 * i, -1].set_title(f"ground truth\nfocus {d_t:.2f} dpt", fontsize=7)
        axes[2 * i + 1, -1].axis("off")
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.colorbar(im, ax=axes[:, -1].tolist(), shrink=0.5, label="SSIM")
    fig.savefig(path, dpi=110)
    return {
        "scene": scene_name,
        "true_dpt": d_t,
        "window": w.to_dict(),
        "offsets_dpt": list(offsets),
        "ssim": scores,
    }


def offset_curves(
    display: DisplaySpec | None = None,
    scene_name: str = "candle",
    true_dpt: float = 1.0,
    half_widths_dpt=(0.1, 0.3, 0.5),
    offsets=(-0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6),
    size: StudySize | None = None,
    thresholds: ModeThresholds = ModeThresholds(),
    *,
    scheduler: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Fig. 10: PSNR / SSIM / FLIP of *ours* versus the offset of the volume's centre from the true
    focus, for several volume half-widths (dpt), scene (c) at 1 dpt: the eye looks at a surface
    at ``true_dpt`` (:func:`window_at`), whose depth is the true focus.

    Returns:
        ``{"scene", "true_dpt", "window", "curves": [{"half_width_dpt", "offset_dpt": [...],
        "psnr": [...], "ssim": [...], "flip": [...], "mse": [...]}]}``.
    """
    display = display or prototype()
    size = size or QualityConfig.quick().size
    config = QualityConfig(scenes=(scene_name,), size=size, thresholds=thresholds)
    base = case_base(config, display)
    w = window_at(scene_name, display, size.n_px, float(true_dpt))
    d_t = w.focus_dpt
    cases = [
        dict(
            base,
            scene=scene_name,
            window=[w.row_px, w.col_px],
            kind="ours",
            true_dpt=[d_t],
            inferred_dpt=d_t + e,
            half_width_dpt=h,
        )
        for h in half_widths_dpt
        for e in offsets
    ]
    res = run_cases(
        quality_case,
        cases,
        cache_dir=cache_dir,
        scheduler=scheduler,
        workers=workers,
        version=CASE_VERSION,
        desc="fig 10",
        progress=progress,
    )
    curves = []
    for i, h in enumerate(half_widths_dpt):
        chunk = [r["metrics"][0] for r in res[i * len(offsets) : (i + 1) * len(offsets)]]
        curves.append(
            {
                "half_width_dpt": h,
                "offset_dpt": list(offsets),
                **{k: [m[k] for m in chunk] for k in ("psnr", "ssim", "flip", "mse")},
            }
        )
    return {"scene": scene_name, "true_dpt": d_t, "window": w.to_dict(), "curves": curves}


def plot_fig10(result: dict, path) -> None:
    """Fig. 10 as a PNG: PSNR, SSIM and FLIP versus offset, one line per volume size."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.3), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, key, label in zip(axes, ("psnr", "ssim", "flip"), ("PSNR (dB) ↑", "SSIM ↑", "FLIP ↓")):
        for c in result["curves"]:
            ax.plot(c["offset_dpt"], c[key], "o-", ms=3, label=f"volume {2 * c['half_width_dpt']:.1f} dpt")
            ax.axvspan(-c["half_width_dpt"], c["half_width_dpt"], alpha=0.05, color="k")
        ax.set_xlabel("focus offset (dpt)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"scene {result['scene']}, true focus {result['true_dpt']:.2f} dpt", fontsize=9)
    fig.savefig(path, dpi=110)


def _run(args: argparse.Namespace) -> int:
    from gazelayer.evaluate.contrast import ContrastConfig, derived_thresholds

    out = options.report_stream(args)
    config = {"quick": QualityConfig.quick, "full": QualityConfig.full, "tiny": QualityConfig.tiny}[
        args.size
    ]()
    config = dataclasses.replace(config, middlebury_scale=options.middlebury_scale(args))
    if args.derived_thresholds:
        config = dataclasses.replace(
            config, thresholds=derived_thresholds(prototype(), ContrastConfig.quick(), args.cache)
        )
    res = table1(None, config, scheduler=args.scheduler, cache_dir=args.cache, workers=args.workers)
    print(markdown_table(res["rows"]), file=out)
    print(file=out)
    print(markdown_table(res["rows"], ("psnr", "flip"), with_paper=False), file=out)
    o = res["ordering"]
    print(
        f"\nours < static LF in {o['ours_below_static_lf']:.0%} of {o['cells']} cells, < conventional in "
        f"{o['ours_below_conventional']:.0%}, <= varifocal in {o['ours_at_most_varifocal']:.0%}",
        file=out,
    )
    options.write_json(options.json_target(args), res)
    if args.plot:
        picture_sheet(options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``quality`` to ``gazelayer evaluate``."""
    from gazelayer.evaluate.setup import add_sweep_arguments

    p = options.add_command(
        subparsers,
        "quality",
        help="image quality per architecture (Table 1, Figs. 9, 10)",
        description="MSE (0-255), SSIM, PSNR and FLIP of every display on the built-in and Middlebury "
        "scenes, three focus distances and three uncertainties (Table 1), beside the paper's "
        "numbers; --plot writes the Fig. 9 picture sheet.",
    )
    add_sweep_arguments(p)
    p.add_argument(
        "--derived-thresholds",
        action="store_true",
        help="use the mode thresholds derived by the contrast study instead of the paper's",
    )
    options.add_middlebury_scale(p)
    p.set_defaults(func=_run)
