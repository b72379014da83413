"""``gazelayer render``: depth-of-field images / a focal stack of a scene (paper Sec. 3.3)."""

from __future__ import annotations

import argparse
import json
import math
import pathlib

__all__ = ["register"]

MIDDLEBURY = "middlebury"
BUILTIN_NAMES = ("hall", "shelf", "candle")  # gazelayer.scene.builtin_names(), kept light for --help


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
    p = subparsers.add_parser(
        "render",
        help="render depth-of-field images (a focal stack) of a scene to PNG files",
        description=(
            "Render what a thin-lens eye (pupil 4 mm by default) sees when focused at each given "
            "distance (paper Sec. 3.3): occlusion-aware layered disc blur of an RGB-D scene. "
            "Writes one sRGB PNG per focus distance and a labelled contact sheet."
        ),
        epilog=(
            f"Scenes: {', '.join(BUILTIN_NAMES)} (the paper's scenes (a), (b), (c), procedural) and "
            f"{MIDDLEBURY} (Middlebury 2014 Motorcycle, bundled with scikit-image). Example: "
            "gazelayer render --scene candle --focus-dpt 0.5,1,3 --out out/candle"
        ),
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--scene", choices=BUILTIN_NAMES + (MIDDLEBURY,), help="a built-in scene")
    src.add_argument("--color", metavar="FILE", help="colour image (PNG/JPEG/EXR); needs --depth")
    p.add_argument(
        "--depth",
        metavar="FILE",
        help="depth map for --color: .npy (dpt unless --depth-unit), 16-bit PNG (mm) or EXR",
    )
    p.add_argument(
        "--depth-unit",
        choices=("dpt", "m", "mm"),
        default=None,
        help="unit of the depth file's values (default: mm for 16-bit PNG, dpt otherwise)",
    )
    p.add_argument(
        "--focus-dpt",
        type=_focus_list,
        required=True,
        metavar="D1,D2,...",
        help="focus distances in diopters, comma-separated",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument(
        "--n-px",
        type=int,
        default=256,
        help="pixels across for built-in scenes (default 256; 1440 is the prototype's full field)",
    )
    p.add_argument(
        "--fov-deg",
        type=float,
        default=None,
        help="field across in degrees (default: the prototype's pitch, 46 deg per 1440 px; "
        "for middlebury the camera's own)",
    )
    p.add_argument(
        "--scale",
        type=float,
        default=0.25,
        help="middlebury: geometric scale, every dpt x 1/scale (default 0.25: 0.8-1.9 dpt)",
    )
    p.add_argument("--pupil-mm", type=float, default=4.0, help="pupil diameter in mm (default 4)")
    p.add_argument("--json", action="store_true", help="print a JSON summary to stdout")
    p.set_defaults(func=_run)


def _run(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import cv2
    import matplotlib.pyplot as plt
    import numpy as np

    from gazelayer import render, scene
    from gazelayer.optics import EyeModel

    if args.n_px <= 0:
        raise ValueError(f"--n-px must be positive, got {args.n_px}")
    if args.fov_deg is not None and not (0 < args.fov_deg < 180):
        raise ValueError(f"--fov-deg must lie in (0, 180), got {args.fov_deg}")
    if not (math.isfinite(args.pupil_mm) and args.pupil_mm > 0):
        raise ValueError(f"--pupil-mm must be positive, got {args.pupil_mm}")
    fov = None if args.fov_deg is None else math.radians(args.fov_deg)
    if args.color is not None:
        if args.depth is None:
            raise ValueError("--color needs --depth")
        unit = None if args.depth_unit is None else scene.DepthUnit(args.depth_unit)
        sc = scene.load_rgbd(args.color, args.depth, depth_unit=unit, fov_rad=fov)
    elif args.depth is not None:
        raise ValueError("--depth goes with --color, not with --scene")
    elif args.scene == MIDDLEBURY:
        sc = scene.middlebury(args.scale, n_px=args.n_px, fov_rad=fov)
    else:
        sc = scene.builtin(args.scene, args.n_px, fov)
    eye = EyeModel(pupil_m=args.pupil_mm * 1e-3)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    slices = render.focal_stack(sc, args.focus_dpt, eye, progress=True)
    files = []
    for f, img in zip(args.focus_dpt, slices):
        path = out / f"{sc.name}_focus_{f:.2f}dpt.png"
        srgb = (scene.linear_to_srgb(img).permute(1, 2, 0).cpu().numpy() * 255 + 0.5).astype(np.uint8)
        if not cv2.imwrite(str(path), srgb[..., ::-1]):
            raise ValueError(f"--out: could not write {path}")
        files.append(str(path))

    n = len(slices) + 1
    cols = min(n, 4)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.4 * rows), squeeze=False)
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
    fig.savefig(sheet, dpi=100)
    plt.close(fig)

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
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(f"wrote {len(files)} slices and {sheet}")
    return 0
