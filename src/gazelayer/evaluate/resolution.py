"""Impact of the front layer's resolution (paper Sec. 5.4, Fig. 11).

*Ours* shows scene (c) for a true focus of 1 dpt (the window of a surface at 1 dpt,
:func:`gazelayer.evaluate.quality.window_at`) with the view volume centred at ``1 + eps`` dpt,
for two volume sizes and several offsets ``eps``, while the front panel's resolution varies as a
fraction of the back panel's (the prototype has 1/2; an LCOS front panel, free of the diffraction
limit of Sec. 5.1, could have more). The PSNR of the perceived image against the depth-of-field
ground truth is reported per front resolution (the same cases as :mod:`.quality`, run through
:func:`gazelayer.evaluate.quality.quality_case`).
"""

from __future__ import annotations

import dataclasses

from gazelayer import atomic
from gazelayer.certify import Solver
from gazelayer.evaluate import convergence
from gazelayer.evaluate.quality import CASE_VERSION, QualityConfig, case_base, quality_case, window_at
from gazelayer.evaluate.setup import StudySize
from gazelayer.evaluate.sweep import run_cases
from gazelayer.focus import ModeThresholds
from gazelayer.optics import DisplaySpec, PanelSpec, prototype

__all__ = ["with_front_ratio", "resolution_study", "plot_fig11"]


def with_front_ratio(display: DisplaySpec, ratio: float) -> DisplaySpec:
    """``display`` with a front panel of ``ratio`` times the back panel's pixels across (same field;
    the pixel density scales alike)."""
    if not (0 < ratio <= 4):
        raise ValueError(f"ratio must lie in (0, 4], got {ratio!r}")
    n = max(1, round(display.back.n_px * ratio))
    f = display.front
    front = PanelSpec(n, f.fov_rad, f.refresh_hz, display.back.ppi * ratio)
    return dataclasses.replace(display, front=front)


def resolution_study(
    display: DisplaySpec | None = None,
    ratios=(0.25, 0.5, 0.75, 1.0),
    half_widths_dpt=(0.15, 0.3),
    offsets=(0.0, 0.15, 0.3),
    scene_name: str = "candle",
    true_dpt: float = 1.0,
    size: StudySize | None = None,
    *,
    scheduler: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Fig. 11: PSNR of *ours* versus front resolution (fraction of the back panel's) for each
    volume half-width (dpt) and offset (dpt).

    Returns:
        ``{"scene", "true_dpt", "ratios", "curves": [{"half_width_dpt", "offset_dpt", "psnr": [...]}],
        "solver", "convergence", "verdict"}`` (:func:`gazelayer.evaluate.convergence.certify_sweep`).
    """
    display = display or prototype()
    size = size or QualityConfig.quick().size
    w = window_at(scene_name, display, size.n_px, float(true_dpt))
    d_t = w.focus_dpt
    cases, keys = [], []
    for ratio in ratios:
        config = QualityConfig(scenes=(scene_name,), size=size, thresholds=ModeThresholds())
        base = case_base(config, with_front_ratio(display, ratio))
        for h in half_widths_dpt:
            for e in offsets:
                cases.append(
                    dict(
                        base,
                        scene=scene_name,
                        window=[w.row_px, w.col_px],
                        row="ours",
                        n_px=size.n_px,
                        true_dpt=[d_t],
                        inferred_dpt=d_t + e,
                        half_width_dpt=h,
                    )
                )
                keys.append((ratio, h, e))
    sweep = dict(
        cache_dir=cache_dir, scheduler=scheduler, workers=workers, version=CASE_VERSION, progress=progress
    )
    res = run_cases(quality_case, cases, desc="fig 11", **sweep)
    certified = convergence.certify_sweep(
        quality_case, cases, res, Solver(size.solver), desc="fig 11: certificates", **sweep
    )
    got = {k: r["metrics"][0]["psnr"] for k, r in zip(keys, res)}
    curves = [
        {"half_width_dpt": h, "offset_dpt": e, "psnr": [got[(r, h, e)] for r in ratios]}
        for h in half_widths_dpt
        for e in offsets
    ]
    return {
        "scene": scene_name,
        "true_dpt": d_t,
        "window": w.to_dict(),
        "ratios": list(ratios),
        "front_px": [max(1, round(size.n_px * r)) for r in ratios],
        "back_px": size.n_px,
        "curves": curves,
        "solver": size.solver,
        **certified,
    }


def plot_fig11(result: dict, path) -> None:
    """Fig. 11 as a PNG: PSNR versus front resolution, one line per volume size and offset."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.subplots()
    for c in result["curves"]:
        ls = "-" if c["half_width_dpt"] == result["curves"][0]["half_width_dpt"] else "--"
        ax.plot(
            result["ratios"],
            c["psnr"],
            ls,
            marker="o",
            ms=3,
            label=f"volume {2 * c['half_width_dpt']:.1f} dpt, offset {c['offset_dpt']:g} dpt",
        )
    ax.set_xlabel("front resolution / back resolution (prototype: 0.5)")
    ax.set_ylabel("PSNR (dB)")
    ax.set_title(f"scene {result['scene']}, true focus {result['true_dpt']:.2f} dpt", fontsize=9)
    ax.legend(fontsize=7)
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
