"""``gazelayer simulate``: one eye-tracker reading on any scene, through the compared display
architectures (paper Sec. 3.1-3.4, 5.3): what the eye sees at its true focus and at the view
volume's bounds, against the depth-of-field ground truth."""

from __future__ import annotations

import argparse

from gazelayer.cli import options

__all__ = ["register"]


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "simulate",
        max_seconds=options.INTERACTIVE_MAX_SECONDS,
        help="simulate the display architectures for one tracker reading on any RGB-D scene",
        description=(
            "Estimate the focus interval from a measured gaze and vergence (Sec. 3.1), set the view "
            "volume and mode, compute each architecture's layer patterns and report PSNR/SSIM/MSE of "
            "the perceived images at the true focus and at both volume bounds against the ground "
            "truth. The scene is one by name (--scene) or your own colour + depth files."
        ),
        epilog=(
            "examples:\n"
            "  gazelayer simulate --scene candle --size 96 --gaze-deg 0.5 0 --vergence-dpt 2.9 "
            "--true-focus-dpt 3.1 --json -\n"
            "  gazelayer simulate --color rgb.png --depth depth.npy --gaze-deg 0 0 "
            "--compare ours conventional varifocal --out sim-out"
        ),
    )
    options.add_scene_source(p, default="shelf")
    options.add_size(p)
    options.add_accuracy(p)
    options.add_gaze(
        p,
        default=(0.0, 0.0),
        help="measured gaze in degrees from the field centre, x right, y down (default 0 0)",
    )
    options.add_vergence(p)
    p.add_argument(
        "--true-focus-dpt",
        type=float,
        default=None,
        help="true focus of the eye in dpt (default: the scene depth at the measured gaze)",
    )
    options.add_architectures(
        p,
        default=["ours", "conventional"],
        help="architectures to simulate; static_lf is the light-field stereoscope with layers at 5 "
        "and 0.8 dpt (slow: large blurs)",
    )
    p.add_argument("--max-iterations", type=int, default=20, help="NTF iteration cap (default 20)")
    options.add_mode_thresholds(p, explicit=False)
    options.add_out(p, what="the PNGs, summary.png and summary.json")
    options.add_json(p, "the summary")
    p.set_defaults(func=_handler)


def _handler(args: argparse.Namespace) -> int:
    from gazelayer.cli import _case

    options.int_in(args.max_iterations, "--max-iterations", 0, options.MAX_ITERATIONS)
    accuracy = options.accuracy_deg(args)
    v = options.vergence_dpt(args.vergence_dpt)
    options.focus_dpt(args.true_focus_dpt, "--true-focus-dpt")
    if args.color is None:
        options.size_px(args, 16)
    out = options.out_dir(args.out)
    scene = options.load_scene(args, args.size, min_px=16)
    gaze = options.gaze_rad(args)
    truth = _case.depth_at(scene, gaze, "--gaze-deg")
    true_focus = truth if args.true_focus_dpt is None else args.true_focus_dpt
    thresholds = options.mode_thresholds(args, derive=_case.derived_thresholds)
    case = _case.run_case(
        scene,
        measured_gaze_rad=gaze,
        measured_vergence_dpt=v,
        accuracy_deg=accuracy,
        true_focus_dpt=true_focus,
        architectures=tuple(args.compare),
        max_iterations=args.max_iterations,
        written=out is not None,
        thresholds=thresholds,
    )
    result = case.summary if out is None else _case.write_outputs(out, case)
    options.write_json(options.json_target(args), result)
    _case.print_report(result, out, file=options.report_stream(args))
    return 0
