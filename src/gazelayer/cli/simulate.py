"""``gazelayer simulate``: one eye-tracker reading on any scene, through the compared display
architectures (paper Sec. 3.1-3.4, 5.3): what the eye sees at its true focus and at the view
volume's bounds, against the depth-of-field ground truth."""

from __future__ import annotations

import argparse
import json
import math

__all__ = ["register"]

# gazelayer.displays.DisplayKind's values, repeated so that --help does not import torch (a test
# checks that they agree)
_ARCHITECTURES = (
    "ours",
    "varifocal",
    "static_lf",
    "conventional",
    "ours_varifocal",
    "ours_panel_aligned",
    "ours_layered",
)


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate the display architectures for one tracker reading on any RGB-D scene",
        description=(
            "Estimate the focus interval from a measured gaze and vergence (Sec. 3.1), set the view "
            "volume and mode, compute each architecture's layer patterns and report PSNR/SSIM/MSE of "
            "the perceived images at the true focus and at both volume bounds against the ground "
            "truth. The scene is a built-in one (--scene) or your own colour + depth files."
        ),
        epilog=(
            "examples: gazelayer simulate --scene candle --size 96 --gaze-deg 0.5 0 --vergence-dpt 2.9 "
            "--true-focus-dpt 3.1 --json;  gazelayer simulate --color rgb.png --depth depth.npy "
            "--gaze-deg 0 0 --compare ours conventional varifocal --out sim-out"
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scene", default=None, help="built-in scene: hall, shelf or candle (default shelf)")
    src.add_argument(
        "--color",
        default=None,
        metavar="PATH",
        help="your colour image (PNG/JPEG/TIFF sRGB, or EXR/PFM linear); needs --depth",
    )
    p.add_argument(
        "--depth",
        default=None,
        metavar="PATH",
        help="your depth map: .npy or float EXR/TIFF/PFM in dpt, or 16-bit PNG in mm",
    )
    p.add_argument(
        "--fov-deg",
        type=float,
        default=None,
        help="field across the scene's width in degrees (default: the prototype's pitch)",
    )
    p.add_argument(
        "--size", type=int, default=128, metavar="PX", help="built-in scene size in px (default 128)"
    )
    p.add_argument(
        "--gaze-deg",
        type=float,
        nargs=2,
        metavar=("X", "Y"),
        default=(0.0, 0.0),
        help="measured gaze in degrees from the field centre, x right, y down (default 0 0)",
    )
    p.add_argument(
        "--vergence-dpt",
        type=float,
        default=None,
        help="measured vergence distance in dpt (default: unknown, the gaze set W alone)",
    )
    p.add_argument("--accuracy-deg", type=float, default=1.0, help="tracker accuracy in degrees (default 1)")
    p.add_argument(
        "--true-focus-dpt",
        type=float,
        default=None,
        help="true focus of the eye in dpt (default: the scene depth at the measured gaze)",
    )
    p.add_argument(
        "--compare",
        nargs="+",
        choices=_ARCHITECTURES,
        default=["ours", "conventional"],
        metavar="NAME",
        help="architectures to simulate, from " + ", ".join(_ARCHITECTURES) + " (default: ours "
        "conventional); static_lf is the light-field stereoscope with layers at 5 and 0.8 dpt (slow: "
        "large blurs)",
    )
    p.add_argument("--max-iterations", type=int, default=20, help="NTF iteration cap (default 20)")
    p.add_argument("--out", default=None, help="also write PNGs, summary.png and summary.json here")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=_handler)


def _handler(args: argparse.Namespace) -> int:
    from gazelayer import scene as scenes
    from gazelayer.cli import _case, demo

    if args.max_iterations < 0:
        raise ValueError(f"--max-iterations must be >= 0, got {args.max_iterations}")
    if not (math.isfinite(args.accuracy_deg) and args.accuracy_deg > 0):
        raise ValueError(f"--accuracy-deg must be > 0, got {args.accuracy_deg}")
    fov = None if args.fov_deg is None else math.radians(args.fov_deg)
    if args.color is not None:
        if args.depth is None:
            raise ValueError("--color needs --depth")
        scene = scenes.load_rgbd(args.color, args.depth, fov_rad=fov)
    else:
        if args.depth is not None:
            raise ValueError("--depth needs --color (or use --scene)")
        if args.size < 16:
            raise ValueError(f"--size must be at least 16 px, got {args.size}")
        scene = scenes.builtin(args.scene or demo.DEFAULT_SCENE, args.size, fov)
    gaze = (math.radians(args.gaze_deg[0]), math.radians(args.gaze_deg[1]))
    true_focus = scene.depth_at(gaze) if args.true_focus_dpt is None else args.true_focus_dpt
    case = _case.run_case(
        scene,
        measured_gaze_rad=gaze,
        measured_vergence_dpt=args.vergence_dpt,
        accuracy_deg=args.accuracy_deg,
        true_focus_dpt=true_focus,
        architectures=tuple(args.compare),
        max_iterations=args.max_iterations,
    )
    result = case.summary if args.out is None else _case.write_outputs(args.out, case)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _case.print_report(result, args.out)
    return 0
