"""``gazelayer demo``: the confidence-driven two-layer display end to end on a built-in scene
(paper Fig. 2, Sec. 3.1-3.4).

A synthetic eye tracker of the given accuracy reads an eye that looks at a true focus point; the
focus interval is estimated (Sec. 3.1), the view volume and mode set (Sec. 3.2), the focal stack
rendered (Sec. 3.3) and decomposed (Sec. 3.4), and what the eye sees is compared with the
ground truth and with a conventional display (one plane at 0.5 dpt, all-in-focus image).

The shared machinery (:func:`run_case`, :func:`write_outputs`) also serves ``gazelayer simulate``.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from dataclasses import dataclass
from typing import Any

__all__ = [
    "register",
    "Case",
    "run_case",
    "write_outputs",
    "print_report",
    "default_gaze_rad",
    "display_for",
    "pixel_at",
    "ARCHITECTURES",
]

DEFAULT_SCENE = "shelf"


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


DEFAULT_SIZE_PX = 128
#: architecture names accepted by ``--compare`` (``gazelayer simulate``)
ARCHITECTURES = ("ours", "conventional", "varifocal", "static")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the confidence-driven layered display end to end on a built-in scene",
        description=(
            "Simulate the gaze-contingent two-layer display on a built-in scene: a synthetic eye "
            "tracker of the given accuracy reads an eye looking at a true focus point; the focus "
            "interval, view volume and mode are estimated, the focal stack is decomposed into two "
            "layer patterns (NTF), and the perceived images at the true focus and at both volume "
            "bounds are compared with the ground truth and with a conventional display (one plane "
            "at 0.5 dpt). Writes PNGs, a labelled summary sheet and summary.json to --out."
        ),
        epilog="example: gazelayer demo --scene candle --accuracy-deg 2 --out demo-out",
    )
    p.add_argument(
        "--scene",
        default=DEFAULT_SCENE,
        help=f"built-in scene: hall, shelf or candle (default {DEFAULT_SCENE})",
    )
    p.add_argument(
        "--size",
        type=int,
        default=DEFAULT_SIZE_PX,
        metavar="PX",
        help=f"back-panel pixels across, a window of the prototype's field at its pitch "
        f"(default {DEFAULT_SIZE_PX}; 1440 is the full 46 deg field)",
    )
    p.add_argument(
        "--accuracy-deg", type=float, default=1.0, help="eye-tracker accuracy in degrees (default 1)"
    )
    p.add_argument(
        "--gaze-deg",
        type=float,
        nargs=2,
        metavar=("X", "Y"),
        default=None,
        help="true gaze direction in degrees from the field centre, x right, y down "
        "(default: the point nearest the centre where the depth within the tracker's "
        "cone varies most, up to the vergence uncertainty: where focus is ambiguous)",
    )
    p.add_argument(
        "--focus-dpt",
        type=float,
        default=None,
        help="true focus distance in dpt (default: the scene depth at the gaze point)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the tracker noise (default 0)")
    p.add_argument("--max-iterations", type=int, default=20, help="NTF iteration cap (default 20)")
    p.add_argument("--out", default="demo-out", help="output folder (default ./demo-out)")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.set_defaults(func=_handler)


# ----------------------------------------------------------------------------------------------
# shared with `gazelayer simulate`


def display_for(scene):
    """The prototype headset (Sec. 4) with its panels cropped to the scene's grid: back
    ``W`` px over the scene's field, front at the prototype's front/back ratio."""
    import dataclasses

    from gazelayer.optics import PanelSpec, prototype

    base = prototype()
    w = scene.width
    back = PanelSpec(w, scene.fov_rad, base.back.refresh_hz, base.back.ppi)
    front = PanelSpec(
        max(1, round(w * base.front.n_px / base.back.n_px)),
        scene.fov_rad,
        base.front.refresh_hz,
        base.front.ppi,
    )
    return dataclasses.replace(base, front=front, back=back)


def _pixel_rad(scene, y: int, x: int) -> tuple[float, float]:
    pitch = scene.pitch_rad
    return ((x + 0.5) - scene.width / 2) * pitch, ((y + 0.5) - scene.height / 2) * pitch


def pixel_at(scene, gaze_rad) -> tuple[int, int]:
    pitch = scene.pitch_rad
    x = math.floor(gaze_rad[0] / pitch + scene.width / 2)
    y = math.floor(gaze_rad[1] / pitch + scene.height / 2)
    if not (0 <= x < scene.width and 0 <= y < scene.height):
        raise ValueError(
            f"gaze ({math.degrees(gaze_rad[0]):.3g}, {math.degrees(gaze_rad[1]):.3g}) deg lies outside "
            f"the scene's field of {math.degrees(scene.fov_rad):.3g} deg"
        )
    return y, x


def default_gaze_rad(scene, accuracy_deg: float, ipd_m: float = 0.063) -> tuple[float, float]:
    """The demo's default gaze (rad): the pixel nearest the field centre whose disc of radius
    ``accuracy_deg`` holds the largest depth spread that does not exceed the vergence uncertainty
    interval ``2 eps_dpt`` (Sec. 3.1) -- where neither gaze nor vergence settles the focus."""
    import torch
    import torch.nn.functional as F

    from gazelayer.tracking import uncertainty_dpt

    r = max(1, round(math.radians(accuracy_deg) / scene.pitch_rad))
    d = scene.depth_dpt[None, None]
    hi = F.max_pool2d(d, 2 * r + 1, 1, r)[0, 0]
    lo = -F.max_pool2d(-d, 2 * r + 1, 1, r)[0, 0]
    spread = hi - lo
    spread = torch.where(spread <= 2 * uncertainty_dpt(accuracy_deg, ipd_m), spread, torch.zeros_like(spread))
    yy, xx = torch.meshgrid(
        torch.arange(scene.height, device=d.device), torch.arange(scene.width, device=d.device), indexing="ij"
    )
    dist = ((yy + 0.5 - scene.height / 2) ** 2 + (xx + 0.5 - scene.width / 2) ** 2).sqrt()
    score = spread - 1e-6 * dist  # largest spread; nearest the centre among equals
    y, x = divmod(int(score.argmax()), scene.width)
    return _pixel_rad(scene, y, x)


def _clamp_to_field(scene, gaze_rad) -> tuple[float, float]:
    half_x = scene.fov_rad / 2 * (1 - 1e-6)
    half_y = scene.fov_rad * scene.height / scene.width / 2 * (1 - 1e-6)
    return (min(max(gaze_rad[0], -half_x), half_x), min(max(gaze_rad[1], -half_y), half_y))


def _architecture(name: str, display, max_iterations: int):
    from gazelayer import displays

    settings = displays.NTFSettings(max_iterations=max_iterations)
    if name == "ours":
        return displays.Ours(display, ntf=settings)
    if name == "conventional":
        return displays.Conventional(display)
    if name == "varifocal":
        return displays.Varifocal(display)
    if name == "static":
        return displays.StaticLightField(display, ntf=settings)
    raise ValueError(f"architecture must be one of {', '.join(ARCHITECTURES)}, got {name!r}")


def run_case(
    scene,
    *,
    measured_gaze_rad,
    measured_vergence_dpt,
    accuracy_deg: float,
    true_focus_dpt: float,
    true_gaze_rad=None,
    architectures=("ours", "conventional"),
    max_iterations: int = 30,
    progress: bool = True,
):
    """Estimate, decompose and perceive one case.

    Args:
        scene: the :class:`gazelayer.scene.Scene` (its grid is the back panel's).
        measured_gaze_rad: the tracker's gaze ``(x, y)`` in rad (clamped into the field).
        measured_vergence_dpt: the tracker's vergence in dpt, or ``None`` (unknown).
        accuracy_deg: the tracker's accuracy in degrees.
        true_focus_dpt: where the eye really focuses, in dpt: the ground truth's focus.
        true_gaze_rad: where the eye really looks (rad), reported only.
        architectures: names from :data:`ARCHITECTURES`; ``"ours"`` is always computed first.
        max_iterations: NTF iteration cap.
        progress: tqdm bar (stderr) over the NTF iterations.

    Returns:
        :class:`Case`: the JSON-ready summary, the images ``{name: (C, H, W)}`` (linear
        intensities; patterns as transmittances) and the focus estimate.
    """
    import time

    from tqdm.auto import tqdm

    from gazelayer import displays, focus, metrics, render

    if not (math.isfinite(true_focus_dpt) and true_focus_dpt >= 0):
        raise ValueError(f"true focus must be finite and >= 0 dpt, got {true_focus_dpt!r}")
    names = ["ours"] + [a for a in architectures if a != "ours"]
    display = display_for(scene)
    start = time.perf_counter()
    gaze = _clamp_to_field(scene, measured_gaze_rad)
    est = focus.estimate_focus(scene.depth_dpt, gaze, measured_vergence_dpt, accuracy_deg, scene.fov_rad)
    target = displays.Target.from_estimate(est, display)
    ours = _architecture("ours", display, max_iterations)
    mode, volume = ours.mode_for(target)
    bounds = {"true_focus": true_focus_dpt, "near_bound": volume.near_dpt, "far_bound": volume.far_dpt}
    truth = {k: render.dof_image(scene, f, display.eye) for k, f in bounds.items()}
    images = {f"ground_truth_{k}": v for k, v in truth.items()}
    arch_summary = {}
    for name in names:
        arch = _architecture(name, display, max_iterations)
        bar = tqdm(
            total=max_iterations,
            desc=f"NTF {name}",
            unit="it",
            file=sys.stderr,
            leave=False,
            disable=not progress,
        )
        shown = arch.show(scene, target, callback=lambda i, f, b: bar.update(1))
        bar.close()
        entry = {
            "planes": 1 if shown.mode is focus.Mode.VARIFOCAL else 2,
            "front_dpt": shown.front_dpt,
            "back_dpt": shown.back_dpt,
            "iterations": shown.iterations,
            "seconds": round(shown.seconds, 4),
            "perceived": {},
        }
        if name == "ours":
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
        "measured": {"gaze_deg": [math.degrees(v) for v in gaze], "vergence_dpt": measured_vergence_dpt},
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
        "mode": mode.value,
        "architectures": arch_summary,
        "seconds_total": round(time.perf_counter() - start, 3),
    }
    return Case(summary, images, est)


def _png(path: pathlib.Path, image, *, srgb: bool) -> None:
    import matplotlib.image

    from gazelayer.scene import linear_to_srgb

    x = image.detach().clamp(0, 1)
    if srgb:
        x = linear_to_srgb(x)
    matplotlib.image.imsave(path, x.permute(1, 2, 0).cpu().numpy())


def write_outputs(out_dir, case: Case) -> dict:
    """Write every image as PNG (perceived and ground-truth images sRGB-encoded, patterns as the
    panels' raw transmittances), the labelled sheet ``summary.png`` and ``summary.json`` to
    ``out_dir``; returns the JSON-ready summary (with the file list)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig, axes = plt.subplots(len(names) + 2, 3, figsize=(9, 3 * (len(names) + 2)), squeeze=False)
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
    fig.savefig(out / "summary.png", dpi=110)
    plt.close(fig)
    files.append("summary.png")

    result = dict(summary)
    result["files"] = sorted(files + ["summary.json"])
    (out / "summary.json").write_text(json.dumps(result, indent=2))
    return result


def print_report(result: dict, out_dir=None) -> None:
    """A short human-readable report on stdout."""
    vol = result["volume"]
    print(
        f"scene {result['scene']} {result['size_px'][1]}x{result['size_px'][0]} px, tracker "
        f"{result['accuracy_deg']:g} deg, true focus {result['true_focus_dpt']:.3f} dpt"
    )
    print(
        f"estimate {result['estimate']['focus_dpt']:.3f} dpt ({result['estimate']['source']}), volume "
        f"[{vol['far_dpt']:.3f}, {vol['near_dpt']:.3f}] dpt, mode {result['mode']}"
    )
    for name, a in result["architectures"].items():
        t = a["perceived"]["true_focus"]
        layout = a.get("mode", "one plane" if a["planes"] == 1 else "two layers")
        print(
            f"  {name:<12} PSNR {t['psnr_db']:6.2f} dB  SSIM {t['ssim']:.4f}  MSE {t['mse255']:8.2f}  "
            f"({layout}, {a['iterations']} it, {a['seconds']:.2f} s)"
        )
    if out_dir is not None:
        print(f"wrote {len(result['files'])} files to {out_dir}")


# ----------------------------------------------------------------------------------------------


def _handler(args: argparse.Namespace) -> int:
    from gazelayer import scene as scenes
    from gazelayer.tracking.sources import synthetic_sample

    if args.size < 16:
        raise ValueError(f"--size must be at least 16 px, got {args.size}")
    if not (math.isfinite(args.accuracy_deg) and args.accuracy_deg > 0):
        raise ValueError(f"--accuracy-deg must be > 0, got {args.accuracy_deg}")
    if args.max_iterations < 0:
        raise ValueError(f"--max-iterations must be >= 0, got {args.max_iterations}")
    scene = scenes.builtin(args.scene, args.size)
    if args.gaze_deg is None:
        gaze = default_gaze_rad(scene, args.accuracy_deg)
    else:
        gaze = (math.radians(args.gaze_deg[0]), math.radians(args.gaze_deg[1]))
    y, x = pixel_at(scene, gaze)
    true_focus = float(scene.depth_dpt[y, x]) if args.focus_dpt is None else args.focus_dpt
    sample = synthetic_sample(gaze, true_focus, args.accuracy_deg, seed=args.seed)
    case = run_case(
        scene,
        measured_gaze_rad=sample.gaze_rad,
        measured_vergence_dpt=sample.vergence_dpt,
        accuracy_deg=args.accuracy_deg,
        true_focus_dpt=true_focus,
        true_gaze_rad=gaze,
        max_iterations=args.max_iterations,
    )
    result = write_outputs(args.out, case)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_report(result, args.out)
    return 0
