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

from gazelayer.cli import options

__all__ = ["register"]

DEFAULT_SCENE = "shelf"


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "demo",
        max_seconds=options.INTERACTIVE_MAX_SECONDS,
        help="the confidence-driven layered display end to end on a built-in scene",
        description=(
            "Simulate the gaze-contingent two-layer display on a scene: a synthetic eye tracker of "
            "the given accuracy reads an eye looking at a true focus point; the focus interval, view "
            "volume and mode are estimated, the focal stack is decomposed into two layer patterns, "
            "and the perceived images at the true focus and at both volume bounds are compared with "
            "the ground truth and with a conventional display (one plane at 0.5 dpt). Writes PNGs, a "
            "labelled summary sheet and summary.json to --out."
        ),
        epilog="example: gazelayer demo --scene candle --accuracy-deg 2 --out demo-out",
    )
    options.add_scene_source(p, default=DEFAULT_SCENE)
    options.add_size(p)
    options.add_accuracy(p)
    options.add_gaze(
        p,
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
    options.add_mode_thresholds(p, explicit=False)
    options.add_out(p, default="demo-out", what="the PNGs, summary.png and summary.json")
    options.add_json(p, "the summary (summary.json's contents)")
    p.set_defaults(func=_handler)


def _handler(args: argparse.Namespace) -> int:
    from gazelayer.cli import _case
    from gazelayer.tracking.sources import synthetic_sample

    options.size_px(args, 16)
    accuracy = options.accuracy_deg(args)
    options.int_in(args.max_iterations, "--max-iterations", 0, options.MAX_ITERATIONS)
    options.focus_dpt(args.focus_dpt, "--focus-dpt")
    options.seed(args.seed)
    out = options.out_dir(args.out)
    scene = options.load_scene(args, args.size, min_px=16)
    gaze = options.gaze_rad(args)
    if gaze is None:
        gaze = _case.default_gaze_rad(scene, accuracy)
    true_focus = _case.depth_at(scene, gaze, "--gaze-deg") if args.focus_dpt is None else args.focus_dpt
    sample = synthetic_sample(gaze, true_focus, accuracy, seed=args.seed)
    thresholds = options.mode_thresholds(args, derive=_case.derived_thresholds)
    case = _case.run_case(
        scene,
        measured_gaze_rad=sample.gaze_rad,
        measured_vergence_dpt=sample.vergence_dpt,
        accuracy_deg=accuracy,
        true_focus_dpt=true_focus,
        true_gaze_rad=gaze,
        architectures=("conventional",),
        max_iterations=args.max_iterations,
        thresholds=thresholds,
    )
    result = _case.write_outputs(out, case)
    options.write_json(options.json_target(args), result)
    _case.print_report(result, out, file=options.report_stream(args))
    return 0
