"""``gazelayer run``: drive a (real or simulated) headset from an eye tracker (paper Sec. 4)."""

from __future__ import annotations

import sys

from gazelayer.cli import options

__all__ = ["register"]

_EPILOG = """\
examples:
  gazelayer run --tracker synthetic --drives simulated --scene candle --frames 300 --size 64 --clock virtual
  gazelayer run --tracker replay:gaze_positions.csv --scene hall --frames 600 --record out/ --json run.json
  gazelayer run --tracker pupil://127.0.0.1:50020 --drives tic:/dev/ttyACM0 --scene shelf --frames 3600

tracker: synthetic (scripted fixations and saccades between scene points plus tracker error),
replay:FILE (Pupil Player gaze_positions.csv), pupil://HOST:PORT (Pupil Capture's Pupil Remote).

--tracker-config FILE (TOML): the world camera's intrinsics (or Pupil Capture's own
world.intrinsics), its rotation relative to the display, thresholds and the reordering delay;
default: Pupil's 1280x720 world camera looking along the display's axis (see the README).

drives: simulated (prototype timing, ~1 s across the range), tic:PORT (two Pololu Tics on one
serial port, device numbers --tic-devices, default 14 front and 15 back).
"""


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "run",
        help="run the gaze-contingent display loop (tracker -> focus -> drives -> patterns)",
        description=(
            "Run the headset loop: read gaze, estimate the focus interval, size the view volume "
            "and pick the mode, move the layers, decompose the scene on a worker and present the "
            "newest patterns, aligned for the layers' current positions, at the front panel's "
            "refresh. Prints a live status line (stderr) and a final summary."
        ),
        epilog=_EPILOG,
    )
    p.add_argument(
        "--tracker",
        default="synthetic",
        help="synthetic | replay:FILE | pupil://HOST:PORT (default synthetic)",
    )
    p.add_argument(
        "--tracker-config",
        metavar="FILE",
        default=None,
        help="tracker config TOML: world camera, its pose, thresholds, reordering (default: Pupil's world camera)",
    )
    p.add_argument("--drives", default="simulated", help="simulated | tic:PORT (default simulated)")
    options.add_scene_source(p, default="candle", fov=False)
    p.add_argument("--frames", type=int, default=600, help="frames to present (default 600, 10 s at 60 Hz)")
    options.add_size(p, 96)
    p.add_argument(
        "--clock",
        choices=("real", "virtual"),
        default=None,
        help="real time, or a virtual clock as fast as the computer allows (default: virtual "
        "for synthetic/replay with simulated drives, else real)",
    )
    options.add_accuracy(p)
    p.add_argument("--iterations", type=int, default=30, help="NTF iterations per decomposition (default 30)")
    p.add_argument(
        "--iterations-per-frame",
        type=int,
        default=1,
        help="decomposition iterations per frame with the virtual clock (default 1)",
    )
    p.add_argument("--drop-rate", type=float, default=0.0, help="synthetic tracker: fraction of lost samples")
    p.add_argument(
        "--garbage-rate", type=float, default=0.0, help="synthetic tracker: fraction of garbage packets"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic tracker")
    p.add_argument("--calibration", default=None, help="alignment calibration JSON (default: identity)")
    p.add_argument("--tic-devices", default="14,15", help="Tic device numbers FRONT,BACK (default 14,15)")
    p.add_argument(
        "--tic-microsteps-per-mm",
        type=float,
        default=200.0,
        help="Tic position units per mm of panel travel (default 200)",
    )
    p.add_argument("--tic-baud", type=int, default=115200, help="Tic serial baud rate (default 115200)")
    p.add_argument(
        "--record", metavar="DIR", default=None, help="write every presented frame as PNGs into DIR"
    )
    p.add_argument(
        "--video", metavar="FILE", default=None, help="write the panels side by side to a video file"
    )
    options.add_json(p, "the machine-readable summary")
    p.add_argument("--quiet", action="store_true", help="no live status line")
    p.set_defaults(func=_run)


def _check(args) -> None:
    options.require(args.frames >= 0, f"--frames must be >= 0, got {args.frames}")
    options.require(args.size >= 2, f"--size must be >= 2, got {args.size}")
    options.accuracy_deg(args)
    options.require(
        args.iterations >= 1 and args.iterations_per_frame >= 1,
        "--iterations and --iterations-per-frame must be >= 1",
    )
    t = args.tracker
    options.require(
        t == "synthetic" or t.startswith("replay:") or t.startswith("pupil://"),
        f"--tracker must be synthetic, replay:FILE or pupil://HOST:PORT, got {t!r}",
    )
    options.require(
        args.drives == "simulated" or args.drives.startswith("tic:"),
        f"--drives must be simulated or tic:PORT, got {args.drives!r}",
    )


def _make_source(args, scene, clock):
    """The gaze source of ``--tracker`` with ``--tracker-config`` (the display window's size plays
    no part: directions are in the headset's frame)."""
    from gazelayer.tracking.sources import (
        ReplaySource,
        SyntheticSource,
        TrackerConfig,
        load_tracker_config,
        scene_path,
    )

    cfg = TrackerConfig()
    if args.tracker_config:
        with options.bad_input("--tracker-config"):
            cfg = load_tracker_config(args.tracker_config)
    if args.tracker == "synthetic":
        path = scene_path(scene.depth_dpt, scene.fov_rad, seed=args.seed)
        return SyntheticSource(
            path,
            args.accuracy_deg,
            drop_rate=args.drop_rate,
            garbage_rate=args.garbage_rate,
            seed=args.seed,
            config=cfg,
        )
    if args.tracker.startswith("replay:"):
        with options.bad_input("--tracker replay:FILE"):
            return ReplaySource(args.tracker[len("replay:") :], cfg)
    from gazelayer.tracking.pupil_core import PupilCoreSource

    return PupilCoreSource("tcp://" + args.tracker[len("pupil://") :], config=cfg, clock=clock.now)


def _make_drives(args, display, clock):
    from gazelayer.hardware import DriveSpec, SimulatedDrive, TicDrive, open_tic_port

    spec = DriveSpec.from_display(display)
    if args.drives == "simulated":
        return SimulatedDrive(spec, clock, name="front"), SimulatedDrive(spec, clock, name="back")
    from ticlib import TicSerial

    try:
        dev_front, dev_back = (int(v) for v in args.tic_devices.split(","))
    except ValueError:
        raise options.InputError(
            f"--tic-devices must be two ints FRONT,BACK, got {args.tic_devices!r}"
        ) from None
    port = open_tic_port(args.drives[len("tic:") :], baud=args.tic_baud)
    steps = args.tic_microsteps_per_mm * 1000.0
    return (
        TicDrive(TicSerial(port, device_number=dev_front), spec, steps, name="front"),
        TicDrive(TicSerial(port, device_number=dev_back), spec, steps, name="back"),
    )


def _run(args) -> int:
    _check(args)
    import torch  # noqa: F401  (heavy imports only here)
    from tqdm import tqdm

    from gazelayer.align import Calibration
    from gazelayer.hardware import RealClock, VirtualClock
    from gazelayer.optics import prototype
    from gazelayer.planner import NTFSettings, PlannerConfig
    from gazelayer.runtime import PngSink, Runtime, RuntimeConfig, VideoSink, make_decomposer

    scene = options.load_scene(args, args.size)
    options.require(
        scene.width == scene.height,
        f"--color/--depth: the runtime needs a square scene (the panels), got {scene.width}x{scene.height} px",
    )
    display = prototype().window(scene.width)
    virtual = args.clock == "virtual" or (
        args.clock is None and not args.tracker.startswith("pupil://") and args.drives == "simulated"
    )
    options.require(
        not (virtual and (args.tracker.startswith("pupil://") or args.drives != "simulated")),
        "--clock virtual needs a synthetic or replay tracker and simulated drives",
    )
    clock = VirtualClock() if virtual else RealClock()
    calib = Calibration.identity()
    if args.calibration:
        with options.bad_input("--calibration"):
            calib = Calibration.from_json(args.calibration)
    source = _make_source(args, scene, clock)
    front, back = _make_drives(args, display, clock)
    sinks = []
    if args.record:
        sinks.append(PngSink(options.out_dir(args.record, "--record")))
    if args.video:
        sinks.append(VideoSink(options.output_path(args.video, "--video"), fps=display.front.refresh_hz))
    planner = PlannerConfig(ntf=NTFSettings(max_iterations=args.iterations), warm_start=True)
    config = RuntimeConfig(
        accuracy_deg=args.accuracy_deg, iterations_per_frame=args.iterations_per_frame, planner=planner
    )
    decomposer = make_decomposer(scene, display)
    rt = Runtime(
        display, scene.depth_dpt, source, front, back, decomposer, clock, sinks, config=config, calib=calib
    )
    bar = tqdm(total=args.frames, file=sys.stderr, unit="frame", disable=args.quiet, dynamic_ncols=True)
    try:
        for i in range(args.frames):
            rt.step()
            bar.update(1)
            if i % 10 == 0 and not args.quiet:
                bar.set_postfix_str(rt.status_line(), refresh=False)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    finally:
        bar.close()
        rt.close()
    report = rt.report()
    stream = options.report_stream(args)
    print(
        f"gazelayer run: {scene.name} at {scene.width}px, tracker {args.tracker}, drives {args.drives}, "
        f"{'virtual' if virtual else 'real'} clock",
        file=stream,
    )
    for line in rt.summary_lines():
        print("  " + line, file=stream)
    options.write_json(options.json_target(args), report)
    return 0
