"""``gazelayer render``: depth-of-field images / a focal stack of a scene (paper Sec. 3.3)."""

from __future__ import annotations

import argparse
import math

from gazelayer.cli import options

__all__ = ["register", "MAX_SLICES"]

MAX_SLICES = 1000
"""The most focus distances one ``render`` takes (a PNG each)."""


def _focus_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated diopters (e.g. 0.5,1,2), got {text!r}"
        ) from None
    if not values or any(not math.isfinite(v) or v < 0 for v in values):
        raise argparse.ArgumentTypeError(f"focus distances must be finite and >= 0 dpt, got {text!r}")
    return values


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "render",
        help="render depth-of-field images (a focal stack) of a scene to PNG files",
        description=(
            "Render what a thin-lens eye (pupil 4 mm by default) sees when focused at each given "
            "distance (paper Sec. 3.3): occlusion-aware layered disc blur of an RGB-D scene. "
            "Writes one sRGB PNG per focus distance and a labelled contact sheet."
        ),
        epilog=(
            f"Scenes: {', '.join(options.BUILTIN_SCENES)} (the paper's scenes (a), (b), (c), procedural) "
            "and middlebury (Middlebury 2014 Motorcycle, bundled with scikit-image). Example: "
            "gazelayer render --scene candle --focus-dpt 0.5,1,3 --out out/candle"
        ),
    )
    options.add_scene_source(p, required=True)
    p.add_argument(
        "--scale", dest="middlebury_scale", type=float, action=options._Renamed, new="--middlebury-scale",
        help=argparse.SUPPRESS,
    )  # fmt: skip
    options.add_size(p)
    p.add_argument(
        "--focus-dpt",
        type=_focus_list,
        required=True,
        metavar="D1,D2,...",
        help="focus distances in diopters, comma-separated",
    )
    p.add_argument("--pupil-mm", type=float, default=4.0, help="pupil diameter in mm (default 4)")
    options.add_out(p, required=True, what="the PNGs and the contact sheet")
    options.add_json(p, "a summary (files, depth range)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import cv2
    import numpy as np
    from matplotlib.figure import Figure

    from gazelayer import atomic, render, scene
    from gazelayer.cost import PUPIL_M
    from gazelayer.optics import EyeModel

    options.size_px(args)
    lo, hi = (v * 1e3 for v in PUPIL_M)
    options.require(
        math.isfinite(args.pupil_mm) and lo <= args.pupil_mm <= hi,
        f"--pupil-mm must lie in [{lo:g}, {hi:g}] mm (an eye's pupil), got {args.pupil_mm:g}",
    )
    options.int_in(len(args.focus_dpt), "--focus-dpt: the number of focus distances", 1, MAX_SLICES)
    for f in args.focus_dpt:
        options.focus_dpt(f, "--focus-dpt")
    out = options.out_dir(args.out)
    sc = options.load_scene(args, args.size)
    eye = EyeModel(pupil_m=args.pupil_mm * 1e-3)

    slices = render.focal_stack(sc, args.focus_dpt, eye, progress=True)
    files = []
    for f, img in zip(args.focus_dpt, slices):
        path = out / f"{sc.name}_focus_{f:.2f}dpt.png"
        srgb = (scene.linear_to_srgb(img).permute(1, 2, 0).cpu().numpy() * 255 + 0.5).astype(np.uint8)
        with atomic.replacing(path) as tmp:  # a killed render leaves no half-written PNG
            options.require(cv2.imwrite(str(tmp), srgb[..., ::-1]), f"--out: could not write {path}")
        files.append(str(path))

    n = len(slices) + 1
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(3.2 * cols, 3.4 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    depth = axes.flat[0].imshow(sc.depth_dpt.cpu().numpy(), cmap="turbo")
    fig.colorbar(depth, ax=axes.flat[0], fraction=0.046, label="depth (dpt)")
    axes.flat[0].set_title(f"{sc.name}: depth")
    for ax, f, img in zip(axes.flat[1:], args.focus_dpt, slices):
        ax.imshow(scene.linear_to_srgb(img).permute(1, 2, 0).cpu().numpy())
        ax.set_title(f"focus {f:g} dpt")
    fig.suptitle(
        f"{sc.name}: {sc.width}x{sc.height} px, {math.degrees(sc.fov_rad):.2f} deg, "
        f"pupil {args.pupil_mm:g} mm"
    )
    fig.tight_layout()
    sheet = out / f"{sc.name}_contact_sheet.png"
    with atomic.replacing(sheet) as tmp:
        fig.savefig(tmp, dpi=100)

    far, near = sc.depth_range_dpt
    summary = {
        "scene": sc.name,
        "width_px": sc.width,
        "height_px": sc.height,
        "fov_rad": sc.fov_rad,
        "depth_range_dpt": [far, near],
        "focus_dpt": args.focus_dpt,
        "pupil_m": eye.pupil_m,
        "slices": files,
        "contact_sheet": str(sheet),
    }
    options.write_json(options.json_target(args), summary)
    print(f"wrote {len(files)} slices and {sheet}", file=options.report_stream(args))
    return 0
