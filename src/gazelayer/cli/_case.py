"""What ``gazelayer demo`` and ``gazelayer simulate`` share: one case through the frame planner and
the compared architectures, its files and its report (paper Fig. 2, Sec. 3.1-3.4).

Not a command (the leading underscore keeps it out of the command discovery).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pathlib
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "Case",
    "run_case",
    "write_outputs",
    "print_report",
    "default_gaze_rad",
    "depth_at",
    "plan_seconds",
    "case_seconds",
]


@dataclass(frozen=True, eq=False)
class Case:
    """One simulated case (:func:`run_case`).

    Attributes:
        summary: JSON-ready results (volume, mode, metrics per architecture and focus).
        images: ``{name: (C, H, W) tensor}``: ground truths, patterns, perceived images.
        estimate: the :class:`gazelayer.focus.FocusEstimate` (for the sheet's plot of V, W, U).
    """

    summary: dict
    images: dict
    estimate: Any


def depth_at(scene, gaze_rad: tuple[float, float], flag: str) -> float:
    """The scene depth (dpt) where a gaze given on the command line (``flag``) looks."""
    from gazelayer.cli.options import bad_input

    with bad_input(flag):
        return scene.depth_at(gaze_rad)


def default_gaze_rad(scene, accuracy_deg: float) -> tuple[float, float]:
    """The demo's default gaze (rad): the pixel nearest the field centre whose disc of radius
    ``accuracy_deg`` holds the largest depth spread that does not exceed the vergence uncertainty
    interval ``2 eps_dpt`` (Sec. 3.1, at the average IPD :data:`gazelayer.optics.IPD_M`) -- where
    neither gaze nor vergence settles the focus."""
    import torch
    import torch.nn.functional as F

    from gazelayer.tracking import uncertainty_dpt

    r = max(1, round(math.radians(accuracy_deg) / scene.pitch_rad))
    d = scene.depth_dpt[None, None]
    hi = F.max_pool2d(d, 2 * r + 1, 1, r)[0, 0]
    lo = -F.max_pool2d(-d, 2 * r + 1, 1, r)[0, 0]
    spread = hi - lo
    spread = torch.where(spread <= 2 * uncertainty_dpt(accuracy_deg), spread, torch.zeros_like(spread))
    yy, xx = torch.meshgrid(
        torch.arange(scene.height, device=d.device), torch.arange(scene.width, device=d.device), indexing="ij"
    )
    dist = ((yy + 0.5 - scene.height / 2) ** 2 + (xx + 0.5 - scene.width / 2) ** 2).sqrt()
    score = spread - 1e-6 * dist  # largest spread; nearest the centre among equals
    y, x = divmod(int(score.argmax()), scene.width)
    return scene.pixel_rad(y, x)


JUDGING_S = 0.02
"""Seconds of judging one perceived image (PSNR, SSIM, MSE, and the case's bookkeeping per
image): measured 0.1 s for the six of a 64-px ``simulate`` on the development machine."""


def plan_seconds(plan, scene):
    """What :func:`gazelayer.planner.steps` takes for ``plan`` on ``scene``
    (:mod:`gazelayer.time_cost`): the depth-of-field image (varifocal), or the focal stack and the
    NTF's iterations on it (all of ``max_iterations``: an upper bound; panel-aligned: its
    refinement on two slices)."""
    from gazelayer import planner, time_cost
    from gazelayer.focus import Mode

    eye, hw = plan.display.eye, (scene.height, scene.width)
    focus = [plan.focus_dpt] if plan.mode is Mode.VARIFOCAL else plan.stack_dpt.tolist()
    args = (hw, scene.depth_range_dpt, focus, scene.pitch_rad, eye)
    rendering = time_cost.focal_stack_seconds(*args, depth_dpt=scene.depth_dpt)
    if plan.mode is Mode.VARIFOCAL:
        return rendering
    fit = planner.fit_cost(plan, scene)
    if fit is None:  # no NTF (panel-aligned without refinement: 0 iterations)
        return rendering
    cfg = plan.config
    iterations = cfg.ntf.max_iterations if plan.mode is Mode.LAYERED else cfg.panel_aligned_refine
    return rendering + time_cost.ntf_seconds(fit, iterations, scene.color.shape[0])


def case_seconds(scene, plan, archs: dict, perceive_dpt, written: bool = True):
    """What :func:`run_case` takes after its plan (:mod:`gazelayer.time_cost`): the ground truths at
    ``perceive_dpt``, every architecture's patterns (ours: ``plan``; the static light field: its
    fixed plan; one-plane displays: a depth-of-field image), each one perceived at
    ``perceive_dpt``, and with ``written`` :func:`write_outputs`' PNGs and sheet."""
    from gazelayer import displays, planner, time_cost
    from gazelayer.focus import Mode
    from gazelayer.layers import LayerGeometry, StackModel

    hw, eye = (scene.height, scene.width), plan.display.eye
    parts = [
        time_cost.focal_stack_seconds(
            hw, scene.depth_range_dpt, [f], scene.pitch_rad, eye, depth_dpt=scene.depth_dpt
        )
        for f in perceive_dpt
    ]
    for kind, arch in archs.items():
        if kind is displays.DisplayKind.OURS or kind.value.startswith("ours_"):
            parts.append(plan_seconds(plan, scene))
        elif isinstance(arch, displays.StaticLightField):
            fixed = planner.Planner(plan.display, arch.config).fixed(arch.front_dpt, arch.back_dpt)
            parts.append(plan_seconds(fixed, scene))
        else:
            parts.append(plan_seconds(dataclasses.replace(plan, mode=Mode.VARIFOCAL), scene))
        geometry = LayerGeometry.of(plan.display, plan.front_dpt, plan.back_dpt)
        model = StackModel.plan(geometry, plan.display.front_hw(hw), hw, list(perceive_dpt)).cost()
        parts.append(time_cost.forward_seconds(model, scene.color.shape[0]))
    judged = len(archs) * len(perceive_dpt)  # PSNR, SSIM and MSE of each perceived image
    parts.append(time_cost.Seconds("the judging", JUDGING_S * judged, {"judged_images": judged}))
    if written:  # write_outputs: every image as PNG and the labelled sheet
        images = len(perceive_dpt) * (1 + len(archs)) + 2 * len(archs)
        parts.append(time_cost.images_seconds(images, hw))
        parts.append(time_cost.sheet_seconds(3 * (len(archs) + 2), hw))
    return time_cost.Seconds.total(
        "the case",
        parts,
        "A smaller --size, fewer --max-iterations or fewer architectures are faster.",
    )


def derived_thresholds():
    """``--thresholds derived``: the prototype's mode thresholds from its certified contrast study
    at convergence (:func:`gazelayer.evaluate.contrast.derived_thresholds`, quick size; cases
    cached in ``$XDG_CACHE_HOME/gazelayer/contrast``, default ``~/.cache``); a display whose
    curves give no band is bad input naming why."""
    from gazelayer.cli import options
    from gazelayer.evaluate import contrast
    from gazelayer.optics import prototype

    home = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    cache = pathlib.Path(home) / "gazelayer" / "contrast"
    options.note(f"deriving the mode thresholds from the contrast study (cached in {cache})")
    with options.bad_input("--thresholds derived"):
        return contrast.derived_thresholds(prototype(), cache_dir=cache)


def run_case(
    scene,
    *,
    measured_gaze_rad,
    measured_vergence_dpt,
    accuracy_deg: float,
    true_focus_dpt: float,
    true_gaze_rad=None,
    architectures: Sequence = (),
    max_iterations: int = 30,
    progress: bool = True,
    written: bool = True,
    thresholds=None,
) -> Case:
    """Estimate, decompose and perceive one case.

    Args:
        scene: the :class:`gazelayer.scene.Scene` (its grid is the back panel's).
        measured_gaze_rad: the tracker's gaze ``(x, y)`` in rad.
        measured_vergence_dpt: the tracker's vergence in dpt, or ``None`` (unknown).
        accuracy_deg: the tracker's accuracy in degrees.
        true_focus_dpt: where the eye really focuses, in dpt: the ground truth's focus.
        true_gaze_rad: where the eye really looks (rad), reported only.
        architectures: :class:`gazelayer.displays.DisplayKind` values to compare; ours is always
            computed, first.
        max_iterations: NTF iteration cap.
        progress: tqdm bar (stderr) over the published steps.
        written: whether :func:`write_outputs` will write the case (its time is checked with the
            rest, before the work).
        thresholds: the planner's :class:`gazelayer.focus.ModeThresholds` (default the paper's).

    Returns:
        :class:`Case`: the JSON-ready summary, the images ``{name: (C, H, W)}`` (linear
        intensities; patterns as transmittances) and the focus estimate.
    """
    from tqdm.auto import tqdm

    from gazelayer import cost, displays, focus, metrics, render, time_cost
    from gazelayer.planner import NTFSettings, Planner, PlannerConfig, Reading

    if not (math.isfinite(true_focus_dpt) and true_focus_dpt >= 0):
        raise ValueError(f"true focus must be finite and >= 0 dpt, got {true_focus_dpt!r}")
    ours_kind = displays.DisplayKind.OURS
    kinds = [ours_kind] + [
        displays.DisplayKind(k) for k in architectures if displays.DisplayKind(k) is not ours_kind
    ]
    display = displays.display_for(scene)
    config = PlannerConfig(ntf=NTFSettings(max_iterations=max_iterations))
    if thresholds is not None:
        config = dataclasses.replace(config, thresholds=thresholds)
    planner = Planner(display, config)
    start = time.perf_counter()
    reading = Reading(tuple(measured_gaze_rad), measured_vergence_dpt, accuracy_deg)
    fused = planner.estimate(scene.depth_dpt, reading)
    est, target = fused.estimate, planner.target(fused)
    plan = planner.plan(target)
    volume = plan.volume
    bounds = {"true_focus": true_focus_dpt, "near_bound": volume.near_dpt, "far_bound": volume.far_dpt}
    archs = {kind: displays.architecture(kind, display, config) for kind in kinds}
    # what every part will take, checked before any is computed (gazelayer.cost)
    hw = (scene.height, scene.width)
    truths = [
        cost.focal_stack_cost(hw, scene.depth_range_dpt, [f], scene.pitch_rad, display.eye)
        for f in bounds.values()
    ]
    shows = [arch.cost(scene, target, list(bounds.values())) for arch in archs.values()]
    cost.check(cost.Cost.peak(*truths, *shows))
    time_cost.check_seconds(case_seconds(scene, plan, archs, list(bounds.values()), written))
    truth = {k: render.dof_image(scene, f, display.eye) for k, f in bounds.items()}
    images = {f"ground_truth_{k}": v for k, v in truth.items()}
    arch_summary = {}
    for kind, arch in archs.items():
        name = kind.value
        bar = tqdm(desc=f"{name}", unit="step", file=sys.stderr, leave=False, disable=not progress)
        shown = arch.show(scene, target, callback=lambda i, f, b, bar=bar: bar.update(1))
        bar.close()
        entry = {
            "planes": 1 if shown.mode is focus.Mode.VARIFOCAL else 2,
            "front_dpt": shown.front_dpt,
            "back_dpt": shown.back_dpt,
            "iterations": shown.iterations,
            "seconds": round(shown.seconds, 4),
            "perceived": {},
        }
        if kind is ours_kind:
            entry["mode"] = shown.mode.value
        images[f"{name}_front_pattern"] = shown.front
        images[f"{name}_back_pattern"] = shown.back
        for k, f in bounds.items():
            seen = shown.perceive(f)
            images[f"{name}_perceived_{k}"] = seen
            entry["perceived"][k] = {
                "focus_dpt": f,
                "psnr_db": round(metrics.psnr(seen, truth[k]), 4),
                "ssim": round(metrics.ssim(seen, truth[k]), 5),
                "mse255": round(metrics.mse255(seen, truth[k]), 4),
            }
        arch_summary[name] = entry
    summary = {
        "scene": scene.name,
        "size_px": [scene.height, scene.width],
        "fov_deg": math.degrees(scene.fov_rad),
        "accuracy_deg": accuracy_deg,
        "true_gaze_deg": None if true_gaze_rad is None else [math.degrees(v) for v in true_gaze_rad],
        "true_focus_dpt": true_focus_dpt,
        "measured": {
            "gaze_deg": [math.degrees(v) for v in reading.gaze_rad],
            "vergence_dpt": measured_vergence_dpt,
        },
        "estimate": {
            "focus_dpt": est.focus_dpt,
            "near_dpt": est.near_dpt,
            "far_dpt": est.far_dpt,
            "source": est.source.value,
        },
        "volume": {
            "near_dpt": volume.near_dpt,
            "far_dpt": volume.far_dpt,
            "half_width_dpt": volume.half_width_dpt,
        },
        "mode": plan.mode.value,
        "architectures": arch_summary,
        "seconds_total": round(time.perf_counter() - start, 3),
    }
    return Case(summary, images, est)


def _png(path: pathlib.Path, image, *, srgb: bool) -> None:
    import matplotlib.image

    from gazelayer import atomic
    from gazelayer.scene import linear_to_srgb

    x = image.detach().clamp(0, 1)
    if srgb:
        x = linear_to_srgb(x)
    with atomic.replacing(path) as tmp:
        matplotlib.image.imsave(tmp, x.permute(1, 2, 0).cpu().numpy())


def write_outputs(out_dir, case: Case) -> dict:
    """Write every image as PNG (perceived and ground-truth images sRGB-encoded, patterns as the
    panels' raw transmittances), the labelled sheet ``summary.png`` and ``summary.json`` to
    ``out_dir``; returns the JSON-ready summary (with the file list)."""
    from matplotlib.figure import Figure

    from gazelayer.cli.options import write_text

    summary, images, est = case.summary, case.images, case.estimate
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for name, img in images.items():
        path = out / f"{name}.png"
        _png(path, img, srgb="pattern" not in name)
        files.append(path.name)

    names = list(summary["architectures"])
    keys = ["true_focus", "near_bound", "far_bound"]
    fig = Figure(figsize=(9, 3 * (len(names) + 2)))
    axes = fig.subplots(len(names) + 2, 3, squeeze=False)
    from gazelayer.scene import linear_to_srgb

    def show(ax, img, title, srgb=True):
        x = img.detach().clamp(0, 1)
        ax.imshow((linear_to_srgb(x) if srgb else x).permute(1, 2, 0).cpu().numpy(), interpolation="nearest")
        ax.set_title(title, fontsize=8)
        ax.axis("off")

    for j, k in enumerate(keys):
        f = summary["architectures"]["ours"]["perceived"][k]["focus_dpt"]
        show(
            axes[0, j],
            images[f"ground_truth_{k}"],
            f"ground truth, focus {f:.2f} dpt ({k.replace('_', ' ')})",
        )
        for i, name in enumerate(names, start=1):
            m = summary["architectures"][name]["perceived"][k]
            show(
                axes[i, j],
                images[f"{name}_perceived_{k}"],
                f"{name}: {m['psnr_db']:.1f} dB, SSIM {m['ssim']:.3f}",
            )
    row = axes[-1]
    ours = summary["architectures"]["ours"]
    show(
        row[0], images["ours_front_pattern"], f"ours front pattern @ {ours['front_dpt']:.2f} dpt", srgb=False
    )
    show(row[1], images["ours_back_pattern"], f"ours back pattern @ {ours['back_dpt']:.2f} dpt", srgb=False)
    ax = row[2]
    if est.w_depths_dpt.numel():
        ax.bar(
            est.w_depths_dpt.tolist(),
            est.w_weights.tolist(),
            width=0.01,
            color="tab:orange",
            label="W (gaze)",
        )
    if est.v_depths_dpt.numel():
        ax.plot(est.v_depths_dpt.tolist(), est.v_weights.tolist(), color="tab:blue", label="V (vergence)")
    ax.bar(est.depths_dpt.tolist(), est.weights.tolist(), width=0.01, color="k", alpha=0.6, label="U")
    vol = summary["volume"]
    ax.axvspan(vol["far_dpt"], vol["near_dpt"], color="tab:green", alpha=0.2, label="view volume")
    ax.axvline(summary["true_focus_dpt"], color="tab:red", ls="--", label="true focus")
    ax.set_xlabel("depth (dpt)", fontsize=8)
    ax.set_title(f"focus set, mode {summary['mode']}", fontsize=8)
    ax.legend(fontsize=6)
    ax.tick_params(labelsize=7)
    fig.suptitle(
        f"gazelayer demo: {summary['scene']}, tracker {summary['accuracy_deg']:g} deg, "
        f"true focus {summary['true_focus_dpt']:.2f} dpt",
        fontsize=10,
    )
    fig.tight_layout()
    from gazelayer import atomic

    with atomic.replacing(out / "summary.png") as tmp:
        fig.savefig(tmp, dpi=110)
    files.append("summary.png")

    result = dict(summary)
    result["files"] = sorted(files + ["summary.json"])
    write_text(out / "summary.json", json.dumps(result, indent=2) + "\n")
    return result


def print_report(result: dict, out_dir=None, *, file=None) -> None:
    """A short human-readable report on ``file`` (default standard output)."""
    file = sys.stdout if file is None else file
    vol = result["volume"]
    print(
        f"scene {result['scene']} {result['size_px'][1]}x{result['size_px'][0]} px, tracker "
        f"{result['accuracy_deg']:g} deg, true focus {result['true_focus_dpt']:.3f} dpt",
        file=file,
    )
    print(
        f"estimate {result['estimate']['focus_dpt']:.3f} dpt ({result['estimate']['source']}), volume "
        f"[{vol['far_dpt']:.3f}, {vol['near_dpt']:.3f}] dpt, mode {result['mode']}",
        file=file,
    )
    for name, a in result["architectures"].items():
        t = a["perceived"]["true_focus"]
        layout = a.get("mode", "one plane" if a["planes"] == 1 else "two layers")
        print(
            f"  {name:<12} PSNR {t['psnr_db']:6.2f} dB  SSIM {t['ssim']:.4f}  MSE {t['mse255']:8.2f}  "
            f"({layout}, {a['iterations']} it, {a['seconds']:.2f} s)",
            file=file,
        )
    if out_dir is not None:
        print(f"wrote {len(result['files'])} files to {out_dir}", file=file)
