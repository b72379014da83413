"""``gazelayer calibrate``: the automatic calibration of Sec. 3.7 on the simulated rig."""

from __future__ import annotations

import argparse

from gazelayer.cli import options

__all__ = ["register"]


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "calibrate",
        max_seconds=options.INTERACTIVE_MAX_SECONDS,
        help="calibrate the pattern alignment (Sec. 3.7) on a simulated headset and camera",
        description=(
            "Run the automatic calibration of paper Sec. 3.7 - pose and distortion of the front "
            "layer in the reference configuration, every layer stepped through its range, the "
            "polynomial model of T_i(delta), and A_2 - on a simulated headset with a camera at "
            "the eye, then print the recovered parameters beside the simulation's truth and the "
            "errors at 10 hold-out positions per layer. A real camera needs a small adapter and "
            "the Python API (gazelayer.calibrate.calibrate); see docs/manual/alignment.md."
        ),
    )
    p.add_argument(
        "--simulate",
        action="store_true",
        help="use the simulated rig (required: the command line has no real-camera adapter)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the rig's random imperfections and noise (default 0)"
    )
    p.add_argument(
        "--calibration",
        metavar="FILE",
        default="calib.json",
        help="where to write the calibration (JSON, loadable with Calibration.from_json and by "
        "gazelayer run --calibration; default calib.json)",
    )
    p.add_argument(
        "--out", dest="calibration", action=options._Renamed, new="--calibration FILE", help=argparse.SUPPRESS
    )
    options.add_json(p, "the errors, the truth and the recovered parameters")
    p.add_argument(
        "--positions", type=int, default=6, help="captured positions per layer (ends included; default 6)"
    )
    p.add_argument(
        "--degree",
        type=int,
        default=2,
        help="polynomial degree of T_i(delta)'s scale and translation (default 2)",
    )
    p.set_defaults(func=_run)


def _table(truth: dict, recovered: dict) -> list[str]:
    rows = []

    def fmt(v):
        if isinstance(v, list):
            return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    def walk(prefix, t, r):
        for key, tv in t.items():
            name = f"{prefix}{key}"
            if isinstance(tv, dict):
                walk(name + ".", tv, r.get(key, {}) if isinstance(r, dict) else {})
            else:
                rv = r.get(key, "-") if isinstance(r, dict) else "-"
                rows.append(f"  {name:<38} {fmt(tv):>28} {fmt(rv):>28}")

    walk("", truth, recovered)
    return rows


def _run(args: argparse.Namespace) -> int:
    options.require(
        args.simulate,
        "only --simulate is available from the command line; calibrate a real headset "
        "with gazelayer.calibrate.calibrate and a camera adapter (see docs/manual/alignment.md)",
    )
    options.int_in(args.positions, "--positions", 2, 100)
    options.int_in(args.degree, "--degree", 0, min(8, args.positions - 1))
    options.seed(args.seed)
    calib_path = options.output_path(args.calibration, "--calibration")

    from gazelayer import time_cost
    from gazelayer.calibrate import Board, calibrate, detect_corners
    from gazelayer.calibrate.check import holdout_corner_errors, layer_alignment_errors, recovered_summary
    from gazelayer.calibrate.sim import Rig
    from gazelayer.optics import Layer

    rig = Rig.realistic(args.seed)
    board = Board()

    def one_capture() -> None:  # what calibrate does per position and layer: render, find the corners
        detect_corners(rig(Layer.FRONT, rig.front.range_dpt[0], board.image(rig.front.n_px)), board, "pilot")

    capture = time_cost.op_seconds("calibrate: simulated capture and detection", one_capture)
    captures = 2 * args.positions  # one per position and layer (the hold-out check renders none)
    time_cost.check_seconds(
        time_cost.Seconds(
            "calibrate",
            captures * capture,
            {"captures": captures, "seconds_per_capture": capture},
            "Fewer --positions are faster.",
        )
    )
    result = calibrate(
        rig,
        rig.camera.K,
        rig.front.n_px,
        rig.back.n_px,
        rig.front.range_dpt,
        rig.back.range_dpt,
        n_positions=args.positions,
        degree=args.degree,
        progress=True,
    )
    result.calibration.to_json(calib_path)
    report = {
        "holdout_corner_error_px": holdout_corner_errors(result, rig),
        "layer_alignment_error_px": layer_alignment_errors(result, rig),
        "truth": rig.summary(),
        "recovered": recovered_summary(result, rig),
    }
    lines = [
        f"calibration of the simulated rig (seed {args.seed}) written to {calib_path}",
        f"  {'parameter':<38} {'truth':>28} {'recovered':>28}",
    ]
    lines += _table(report["truth"], report["recovered"])
    h, a = report["holdout_corner_error_px"], report["layer_alignment_error_px"]
    lines.append(
        "hold-out corner error (camera px, 10 unseen positions per layer): "
        f"front max {h['front']['max']:.3f} rms {h['front']['rms']:.3f}, "
        f"back max {h['back']['max']:.3f} rms {h['back']['rms']:.3f}"
    )
    lines.append(f"back-on-front alignment error (camera px): max {a['max']:.3f} rms {a['rms']:.3f}")
    options.write_json(options.json_target(args), report)
    print("\n".join(lines), file=options.report_stream(args))
    return 0
