"""Fig. 9's picture sheet and Fig. 10's quality versus focus offset (paper Sec. 5.3), on the
windows, cases and ground truth of :mod:`gazelayer.evaluate.quality` (Table 1).

* :func:`picture_sheet` -- Fig. 9: the static light field and ours at the best and worst of
  several offsets, with their certificates;
* :func:`offset_curves` and :func:`plot_fig10` -- Fig. 10: PSNR, SSIM and FLIP versus the focus
  offset for several volumes, each value beside its physical ceiling (the single-slice fit).
"""

from __future__ import annotations

import math

from gazelayer import atomic, displays, metrics
from gazelayer import scene as scene_mod
from gazelayer.certify import Solver
from gazelayer.displays import Target
from gazelayer.evaluate import convergence
from gazelayer.evaluate.quality import (
    CASE_VERSION,
    QualityConfig,
    Row,
    case_base,
    quality_case,
    scene_windows,
    window_at,
    window_ground_truth,
    window_scene,
)
from gazelayer.evaluate.setup import DisplayKind, StudySize, make_architecture
from gazelayer.evaluate.sweep import run_cases
from gazelayer.focus import Mode, ModeThresholds, ViewVolume
from gazelayer.optics import DisplaySpec, prototype

__all__ = ["picture_sheet", "offset_curves", "plot_fig10"]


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
        ``{"scene", "true_dpt", "window", "offsets_dpt", "ssim": {display: [per offset]}, "solver",
        "convergence", "verdict"}`` (every fit certified, :func:`gazelayer.evaluate.convergence.checked`
        of them against the reference).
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
    sc = window_scene(scene_name, display, (w.row_px, w.col_px), size.n_px)
    d_t = w.focus_dpt
    gt = window_ground_truth(scene_name, display, (w.row_px, w.col_px), size.n_px, d_t)
    columns = [
        ("conventional", DisplayKind.CONVENTIONAL, None),
        ("varifocal", DisplayKind.VARIFOCAL, None),
        ("static_lf", DisplayKind.STATIC_LF, None),
        ("ours best", DisplayKind.OURS, 1.0),
        ("ours worst", DisplayKind.OURS, 0.5),
    ]
    images, maps, scores = {}, {}, {c[0]: [] for c in columns}
    static_cache, fits = {}, []
    for e in offsets:
        d_i = d_t + e
        for label, kind, frac in columns:
            half = abs(e) * frac if frac is not None else 0.0
            if kind in (DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL) and kind in static_cache:
                shown = static_cache[kind]
            else:
                arch = make_architecture(kind, win, size, thresholds)
                target = Target(d_i, ViewVolume.around(d_i, half))
                shown = arch.show(sc, target)
                static_cache[kind] = shown
                plan = arch.plan(target) if isinstance(arch, displays.Ours) else convergence.fixed_plan(arch)
                if plan is not None and plan.mode is not Mode.VARIFOCAL:
                    fits.append((plan, shown))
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
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
    picked = convergence.checked(len(fits))
    block = convergence.summary(
        [
            convergence.fit_certificate(plan, sc, shown.front, shown.back, check=i in picked)
            for i, (plan, shown) in enumerate(fits)
        ],
        Solver(size.solver),
    )
    return {
        "scene": scene_name,
        "true_dpt": d_t,
        "window": w.to_dict(),
        "offsets_dpt": list(offsets),
        "ssim": scores,
        "solver": size.solver,
        "convergence": block,
        "verdict": convergence.verdict(block),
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
        "psnr": [...], "ssim": [...], "flip": [...], "mse": [...], "modes": [...], "ceiling":
        {"psnr", "ssim", "flip", "mse"}}], "solver", "convergence", "verdict"}``. ``ceiling``
        holds, per offset, the same metrics of :func:`single_slice_ceiling` on the plan's layers
        (``None`` where the plan is varifocal): the most these two layers can show the eye,
        whatever the solver; the gap between a value and its ceiling is the volume's other slices.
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
            row=Row.OURS.value,
            n_px=size.n_px,
            true_dpt=[d_t],
            inferred_dpt=d_t + e,
            half_width_dpt=h,
            ceiling=True,
        )
        for h in half_widths_dpt
        for e in offsets
    ]
    sweep = dict(
        cache_dir=cache_dir, scheduler=scheduler, workers=workers, version=CASE_VERSION, progress=progress
    )
    res = run_cases(quality_case, cases, desc="fig 10", **sweep)
    certified = convergence.certify_sweep(
        quality_case, cases, res, Solver(size.solver), desc="fig 10: certificates", **sweep
    )
    curves = []
    for i, h in enumerate(half_widths_dpt):
        chunk = res[i * len(offsets) : (i + 1) * len(offsets)]
        ms = [r["metrics"][0] for r in chunk]
        curves.append(
            {
                "half_width_dpt": h,
                "offset_dpt": list(offsets),
                **{k: [m[k] for m in ms] for k in ("psnr", "ssim", "flip", "mse")},
                "modes": [r["mode"] for r in chunk],
                "ceiling": {
                    k: [None if r["ceiling"] is None else r["ceiling"][k] for r in chunk]
                    for k in ("psnr", "ssim", "flip", "mse")
                },
            }
        )
    return {
        "scene": scene_name,
        "true_dpt": d_t,
        "window": w.to_dict(),
        "curves": curves,
        "solver": size.solver,
        **certified,
    }


def plot_fig10(result: dict, path) -> None:
    """Fig. 10 as a PNG: PSNR, SSIM and FLIP versus offset, one line per volume size, and dashed in
    its colour the single-slice ceiling (:func:`single_slice_ceiling`)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 3.3), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, key, label in zip(axes, ("psnr", "ssim", "flip"), ("PSNR (dB) ↑", "SSIM ↑", "FLIP ↓")):
        for c in result["curves"]:
            line = ax.plot(
                c["offset_dpt"], c[key], "o-", ms=3, label=f"volume {2 * c['half_width_dpt']:.1f} dpt"
            )
            top = c.get("ceiling", {}).get(key)
            if top is not None:  # the single-slice fit: where the display, not the solver, sets the limit
                ys = [math.nan if v is None else v for v in top]
                ax.plot(c["offset_dpt"], ys, "--", lw=0.8, color=line[0].get_color())
            ax.axvspan(-c["half_width_dpt"], c["half_width_dpt"], alpha=0.05, color="k")
        ax.set_xlabel("focus offset (dpt)")
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"scene {result['scene']}, true focus {result['true_dpt']:.2f} dpt", fontsize=9)
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
