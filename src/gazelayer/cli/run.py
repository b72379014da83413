"""``gazelayer run``: drive a (real or simulated) headset from an eye tracker (paper Sec. 4)."""

from __future__ import annotations

import contextlib
import math
import signal
import sys
import threading

from gazelayer import atomic
from gazelayer.cli import options

__all__ = ["register"]

_EPILOG = """\
examples:
  gazelayer run --tracker synthetic --drives simulated --scene candle --frames 300 --size 64 --clock virtual
  gazelayer run --tracker replay:gaze_positions.csv --scene hall --frames 600 --record out/ --json run.json
  gazelayer run --tracker pupil://127.0.0.1:50020 --drives tic:/dev/ttyACM0 --scene shelf --frames 3600

tracker: synthetic (scripted fixations and saccades between scene points plus tracker error),
replay:FILE (Pupil Player gaze_positions.csv), pupil://HOST:PORT (Pupil Capture's Pupil Remote).

--tracker-config FILE (TOML): the set-up (Pupil Core, or Pupil's HMD calibration), the eye the
display serves, the world camera's intrinsics (or Pupil Capture's own world.intrinsics), its
rotation and translation relative to the display's eye, thresholds and the reordering delay;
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
        help="tracker config TOML: set-up, display eye, world camera, its pose, thresholds, reordering "
        "(default: Pupil's world camera)",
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
        "--fusion",
        metavar="NAME",
        default=None,
        help="how vergence and gaze become the view volume: paper, cover_gaze, cover_both, temporal, "
        "posterior (default: the planner's, gazelayer.fusion.DEFAULT_FUSION; README, fusion strategies)",
    )
    options.add_mode_thresholds(p)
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


MAX_FRAMES = 100_000_000
"""The most frames one run presents (19 days at 60 Hz): a bound on the run's report, not a wish."""
TRACKER_SILENT_S = 2.0
"""A tracker that delivered nothing for this long (s, runtime clock) is reported on standard
error and in the JSON's ``warnings``."""


def _check(args) -> None:
    options.require(
        0 <= args.frames <= MAX_FRAMES, f"--frames must lie in 0..{MAX_FRAMES}, got {args.frames}"
    )
    options.size_px(args, 2)
    options.accuracy_deg(args)
    for flag, v in (("--iterations", args.iterations), ("--iterations-per-frame", args.iterations_per_frame)):
        options.int_in(v, flag, 1, options.MAX_ITERATIONS)
    for flag, v in (("--drop-rate", args.drop_rate), ("--garbage-rate", args.garbage_rate)):
        options.require(math.isfinite(v) and 0 <= v <= 1, f"{flag} must lie in [0, 1], got {v:g}")
    options.seed(args.seed)
    options.mode_thresholds(args, derive=_derive)
    t = args.tracker
    options.require(
        t == "synthetic" or t.startswith("replay:") or t.startswith("pupil://"),
        f"--tracker must be synthetic, replay:FILE or pupil://HOST:PORT, got {t!r}",
    )
    if t.startswith("pupil://"):
        _pupil_address(t)
    options.require(
        args.drives == "simulated" or args.drives.startswith("tic:"),
        f"--drives must be simulated or tic:PORT, got {args.drives!r}",
    )
    if args.drives.startswith("tic:"):
        _tic_devices(args)
        options.require(
            math.isfinite(args.tic_microsteps_per_mm) and args.tic_microsteps_per_mm > 0,
            f"--tic-microsteps-per-mm must be > 0, got {args.tic_microsteps_per_mm:g}",
        )
        options.require(
            0 < args.tic_baud <= 10_000_000, f"--tic-baud must lie in 1..10000000, got {args.tic_baud}"
        )
    if args.video is not None:
        options.check_output_file(args.video, "--video")
        options.require(not atomic.is_special(args.video), f"--video: {args.video!r} is not a regular file")
    if args.record is not None:
        options.check_output_folder(args.record, "--record")


def _pupil_address(tracker: str) -> str:
    """``pupil://HOST:PORT`` -> ``tcp://HOST:PORT``, checked."""
    import urllib.parse

    parsed = urllib.parse.urlsplit(tracker)
    try:
        port = parsed.port
    except ValueError:
        port = None
    options.require(
        bool(parsed.hostname) and port is not None and 0 < port < 65536 and parsed.path in ("", "/"),
        f"--tracker must be pupil://HOST:PORT (Pupil Remote's address, port 1..65535), got {tracker!r}",
    )
    return f"tcp://{parsed.netloc}"


def _tic_devices(args) -> tuple[int, int]:
    try:
        front, back = (int(v) for v in args.tic_devices.split(","))
    except ValueError:
        raise options.InputError(
            f"--tic-devices must be two ints FRONT,BACK, got {args.tic_devices!r}"
        ) from None
    options.require(
        0 <= front <= 127 and 0 <= back <= 127,
        f"--tic-devices must be Tic device numbers 0..127, got {args.tic_devices!r}",
    )
    return front, back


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

    with options.bad_input("--tracker"):
        return PupilCoreSource(_pupil_address(args.tracker), config=cfg, clock=clock.now)


def _make_drives(args, display, clock):
    from gazelayer.hardware import DriveSpec, SimulatedDrive, TicDrive, open_tic_port

    spec = DriveSpec.from_display(display)
    if args.drives == "simulated":
        return SimulatedDrive(spec, clock, name="front"), SimulatedDrive(spec, clock, name="back")
    from ticlib import TicSerial

    dev_front, dev_back = _tic_devices(args)
    with options.bad_input(f"--drives {args.drives}"):
        port = open_tic_port(args.drives[len("tic:") :], baud=args.tic_baud)
    steps = args.tic_microsteps_per_mm * 1000.0
    return (
        TicDrive(TicSerial(port, device_number=dev_front), spec, steps, name="front"),
        TicDrive(TicSerial(port, device_number=dev_back), spec, steps, name="back"),
    )


def _check_cost(scene, display, config) -> None:
    """The memory of the widest plan the runtime can make -- the scene's whole depth range, what it
    covers when no gaze is trusted -- checked before the run (:func:`gazelayer.planner.plan_cost`)."""
    from gazelayer import cost
    from gazelayer.planner import Planner, plan_cost

    planner = Planner(display, config)
    widest = planner.plan(planner.target(planner.estimate(scene.depth_dpt, None)))
    cost.check(plan_cost(widest, scene), config.max_bytes)


class _SilenceWatch:
    """Says (once per silent stretch) when the tracker has delivered nothing for
    :data:`TRACKER_SILENT_S` seconds of the runtime's clock."""

    def __init__(self, tracker: str, clock, stream) -> None:
        self.tracker, self.clock, self.stream = tracker, clock, stream
        self.last_count = 0
        self.start = self.since = clock.now()
        self.warned = False
        self.warnings: list[str] = []

    def update(self, received: int) -> None:
        now = self.clock.now()
        if received != self.last_count:
            self.last_count, self.since, self.warned = received, now, False
            return
        if not self.warned and now - self.since >= TRACKER_SILENT_S:
            self.warned = True
            what = "nothing arrived yet" if received == 0 else f"nothing arrived after {received} datums"
            hint = (
                " (is Pupil Capture running, with Pupil Remote on that port?)"
                if self.tracker.startswith("pupil://")
                else ""
            )
            text = (
                f"tracker {self.tracker} silent for {now - self.since:.1f} s, {now - self.start:.1f} s into "
                f"the run: {what}{hint}"
            )
            self.warnings.append(text)
            print(f"gazelayer run: warning: {text}", file=self.stream)


def _run(args) -> int:
    _check(args)
    import torch  # noqa: F401  (heavy imports only here)
    from tqdm import tqdm

    from gazelayer.align import Calibration
    from gazelayer.fusion import Fusion, FusionSettings
    from gazelayer.hardware import RealClock, VirtualClock
    from gazelayer.optics import prototype
    from gazelayer.planner import NTFSettings, PlannerConfig
    from gazelayer.runtime import (
        PngSink,
        Runtime,
        RuntimeConfig,
        VideoSink,
        make_decomposer,
        video_frame_size,
    )

    scene = options.load_scene(args, args.size, min_px=2)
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
    # the sinks open first (a video that cannot be written fails here, before the run)
    sinks = []
    if args.record:
        with options.bad_input("--record"):
            sinks.append(PngSink(options.out_dir(args.record, "--record")))
    if args.video:
        size = video_frame_size((display.back.n_px, display.back.n_px))
        with options.bad_input("--video"):
            sinks.append(
                VideoSink(
                    options.output_path(args.video, "--video"), fps=display.front.refresh_hz, frame_size=size
                )
            )
    thresholds = options.mode_thresholds(args, derive=_derive)
    _check_cost(
        scene,
        display,
        PlannerConfig(
            ntf=NTFSettings(max_iterations=args.iterations), warm_start=True, thresholds=thresholds
        ),
    )
    try:
        source = _make_source(args, scene, clock)
        front, back = _make_drives(args, display, clock)
        with options.bad_input("--fusion"):
            fusion = FusionSettings(Fusion.parse(args.fusion)) if args.fusion else FusionSettings()
        planner = PlannerConfig(
            ntf=NTFSettings(max_iterations=args.iterations),
            warm_start=True,
            fusion=fusion,
            thresholds=thresholds,
        )
        config = RuntimeConfig(
            accuracy_deg=args.accuracy_deg, iterations_per_frame=args.iterations_per_frame, planner=planner
        )
        decomposer = make_decomposer(scene, display)
        rt = Runtime(
            display,
            scene.depth_dpt,
            source,
            front,
            back,
            decomposer,
            clock,
            sinks,
            config=config,
            calib=calib,
        )
    except BaseException:
        for sink in sinks:  # no half-made video left behind
            sink.close()
        raise
    watch = _SilenceWatch(args.tracker, clock, sys.stderr)
    bar = tqdm(total=args.frames, file=sys.stderr, unit="frame", disable=args.quiet, dynamic_ncols=True)
    replay = source if hasattr(source, "bytes_read") else None  # a streamed replay: its own bar
    file_bar = tqdm(
        total=replay.size_bytes if replay else 0,
        file=sys.stderr,
        unit="B",
        unit_scale=True,
        desc="replay",
        position=1,
        disable=args.quiet or replay is None,
        dynamic_ncols=True,
    )
    with _stop_requests() as stop:
        for i in range(args.frames):
            if stop.signum is not None:
                break
            rt.step()  # a signal waits for the frame to end: sinks and counts agree
            watch.update(rt.source.stats.received)
            bar.update(1)
            if i % 10 == 0 and not args.quiet:
                bar.set_postfix_str(rt.status_line(), refresh=False)
                if replay is not None:
                    file_bar.n = replay.bytes_read
                    file_bar.refresh()
        # finalise: the video, the summary and the JSON are completed even when interrupted
        file_bar.close()
        bar.close()
        rt.close()
        report = rt.report()
        report["interrupted"] = stop.signum is not None
        source_warnings = list(getattr(source, "warnings", ()))
        for text in source_warnings:
            print(f"gazelayer run: warning: {text}", file=sys.stderr)
        report["warnings"] = watch.warnings + source_warnings
        stream = options.report_stream(args)
        if stop.signum is not None:
            print(
                f"gazelayer run: {signal.Signals(stop.signum).name} after {rt.frames} frames; the outputs "
                "are complete up to there",
                file=sys.stderr,
            )
        print(
            f"gazelayer run: {scene.name} at {scene.width}px, tracker {args.tracker}, drives {args.drives}, "
            f"{'virtual' if virtual else 'real'} clock",
            file=stream,
        )
        for line in rt.summary_lines():
            print("  " + line, file=stream)
        options.write_json(options.json_target(args), report)
    return 0 if stop.signum is None else 128 + stop.signum


class _StopRequest:
    """The signal (``SIGINT``, ``SIGTERM``) that asked the run to stop, or ``None``."""

    signum: int | None = None

    def __call__(self, signum, frame) -> None:
        self.signum = signum


@contextlib.contextmanager
def _stop_requests():
    """While the run lasts, SIGINT and SIGTERM only ask it to stop (:class:`_StopRequest`): the
    loop ends after the current frame and the outputs are finalised; a second signal changes
    nothing (a second Ctrl-C would otherwise leave a video without its index)."""
    stop = _StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _derive():
    """``--thresholds derived`` (:func:`gazelayer.cli._case.derived_thresholds`)."""
    from gazelayer.cli import _case

    return _case.derived_thresholds()
