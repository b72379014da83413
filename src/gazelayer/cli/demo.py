"""``gazelayer demo``: the confidence-driven two-layer display end to end on a built-in scene
(paper Fig. 2, Sec. 3.1-3.4).

A synthetic eye tracker of the given accuracy reads an eye that looks at a true focus point; the
focus interval is estimated (Sec. 3.1), the view volume and mode set (Sec. 3.2), the focal stack
rendered (Sec. 3.3) and decomposed (Sec. 3.4), and what the eye sees is compared with the
ground truth and with a conventional display (one plane at 0.5 dpt, all-in-focus image).

The machinery it shares with ``gazelayer simulate`` is :mod:`gazelayer.cli._case`.
"""

from __future__ import annotations

import argparse
import json
import math

__all__ = ["register"]

DEFAULT_SCENE = "shelf"
DEFAULT_SIZE_PX = 128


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


def _handler(args: argparse.Namespace) -> int:
    from gazelayer import scene as scenes
    from gazelayer.cli._case import default_gaze_rad, print_report, run_case, write_outputs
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
    true_focus = scene.depth_at(gaze) if args.focus_dpt is None else args.focus_dpt
    sample = synthetic_sample(gaze, true_focus, args.accuracy_deg, seed=args.seed)
    case = run_case(
        scene,
        measured_gaze_rad=sample.gaze_rad,
        measured_vergence_dpt=sample.vergence_dpt,
        accuracy_deg=args.accuracy_deg,
        true_focus_dpt=true_focus,
        true_gaze_rad=gaze,
        architectures=("conventional",),
        max_iterations=args.max_iterations,
    )
    result = write_outputs(args.out, case)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_report(result, args.out)
    return 0
