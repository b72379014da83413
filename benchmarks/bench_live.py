"""The live run of issue 19: the runtime on the real clock against a loopback Pupil Core
publisher, gaze jumping between scene points at different depths.

A stand-in for Pupil Capture (``tests/pupil_fakes.FakePupilCapture``: Pupil Remote and the IPC
publisher on 127.0.0.1, binocular ``gaze.3d`` datums at 200 Hz) looks at one point for
``--fixation-s`` seconds, then at the next (nearest and farthest points of the scene's central
60 %, alternately). The runtime is the one ``gazelayer run --tracker pupil://...`` builds (the
same :class:`gazelayer.runtime.Runtime`, :class:`gazelayer.tracking.pupil_core.PupilCoreSource`,
simulated drives, the CLI's planner settings), run for each layered start in one process. For
every fixation it reports the time from the gaze jump to the first presented frame of a job made
during the fixation (a pattern for the new target; blank or the previous target's do not count)
and whether the decomposition finished within the fixation::

    OMP_NUM_THREADS=1 python benchmarks/bench_live.py                 # 96 px, 8 fixations of 1.5 s
    python benchmarks/bench_live.py --size 64 --fixations 4 --json out/live.json
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import torch

from gazelayer.cli.options import write_json
from gazelayer.hardware import DriveSpec, RealClock, SimulatedDrive
from gazelayer.optics import pixel_centres_rad, prototype
from gazelayer.planner import LayeredStart, NTFSettings, PlannerConfig
from gazelayer.runtime import Runtime, RuntimeConfig, make_decomposer
from gazelayer.scene import named
from gazelayer.tracking.pupil_core import PupilCoreSource

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from pupil_fakes import FakePupilCapture  # the tests' loopback publisher


class _Log:
    """A sink keeping ``(time_s, job_id, iteration, mode)`` of every presented frame, no pixels."""

    def __init__(self) -> None:
        self.rows: list[tuple[float, int, int, str]] = []

    def write(self, frame) -> None:
        self.rows.append((frame.time_s, frame.job_id, frame.iteration, frame.mode.value))

    def close(self) -> None:
        pass


def _targets(scene) -> list[tuple[tuple[float, float], float]]:
    """Gaze directions (rad) and vergences (dpt) at the nearest and farthest points of the
    scene's central 60 % (rows and columns)."""
    d = scene.depth_dpt
    h, w = d.shape
    band = d[h // 5 : 4 * h // 5, w // 5 : 4 * w // 5]
    xs = pixel_centres_rad(w, scene.fov_rad)
    ys = pixel_centres_rad(h, scene.fov_rad * h / w)
    out = []
    for idx in (int(band.argmax()), int(band.argmin())):
        r, c = divmod(idx, band.shape[1])
        r, c = r + h // 5, c + w // 5
        out.append(((float(xs[c]), float(ys[r])), float(d[r, c])))
    return out


def live(
    scene_name: str,
    size: int,
    fixations: int,
    fixation_s: float,
    start: LayeredStart,
    accuracy_deg: float = 1.0,
) -> dict:
    display = prototype().window(size)
    scene = named(scene_name, size, display.fov_rad)
    targets = _targets(scene)
    state = {"gaze": targets[0]}
    fake = FakePupilCapture(lambda: state["gaze"])
    clock = RealClock()
    spec = DriveSpec.from_display(display)
    # the paper's start runs the paper's NTF (Eq. 4), every other start the default NTF
    ntf = NTFSettings.paper(30) if start is LayeredStart.TRANSPARENT else NTFSettings(max_iterations=30)
    planner = PlannerConfig(ntf=ntf, layered_start=start, warm_start=True)
    log = _Log()
    rt = Runtime(
        display,
        scene.depth_dpt,
        PupilCoreSource(f"tcp://127.0.0.1:{fake.remote_port}", clock=clock.now),
        SimulatedDrive(spec, clock, name="front"),
        SimulatedDrive(spec, clock, name="back"),
        make_decomposer(scene, display),
        clock,
        [log],
        config=RuntimeConfig(accuracy_deg=accuracy_deg, planner=planner),
    )
    jumps = []
    try:
        t0 = clock.now()
        for k in range(fixations):
            state["gaze"] = targets[k % len(targets)]
            jumps.append(clock.now())
            while clock.now() < t0 + (k + 1) * fixation_s:
                rt.step()
        report = rt.report()
        finished, superseded = rt.worker.finished, rt.worker.superseded
    finally:
        rt.close()
        fake.close()
    rows = log.rows
    out = []
    for k, t_jump in enumerate(jumps):
        t_end = jumps[k + 1] if k + 1 < len(jumps) else rows[-1][0] + 1e-9
        before = max((j for t, j, _, _ in rows if t < t_jump), default=-1)
        during = [row for row in rows if t_jump <= row[0] < t_end]
        new = [row for row in during if row[1] > before]
        out.append(
            {
                "fixation": k,
                "gaze_rad": list(targets[k % len(targets)][0]),
                "vergence_dpt": targets[k % len(targets)][1],
                "first_new_pattern_ms": None if not new else (new[0][0] - t_jump) * 1e3,
                "new_frames": len(new),
                "last_iteration_shown": None if not new else new[-1][2],
                "modes": sorted({m for t, j, i, m in during if j > before}),
            }
        )
    return {
        "start": start.value,
        "fixations": out,
        "decompositions_finished": finished,
        "superseded": superseded,
        "frames": report["frames"],
        "latency_ms": report["latency_ms"],
        "missed_vsyncs": rt.counts.get("missed_vsyncs", 0),
        "samples": report["samples"],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", default="candle", help="a built-in scene (the run command's default)")
    ap.add_argument("--size", type=int, default=96, help="back-panel pixels (the run command's default)")
    ap.add_argument("--fixations", type=int, default=8)
    ap.add_argument("--fixation-s", type=float, default=1.5, help="seconds per fixation (> 1 s)")
    ap.add_argument(
        "--starts",
        nargs="+",
        default=["transparent", "varifocal_then_closed_form", PlannerConfig().layered_start.value],
        help="LayeredStart values (the paper's start runs the paper's NTF, the others the default NTF)",
    )
    ap.add_argument(
        "--accuracy-deg", type=float, default=1.0, help="the tracker accuracy the runtime assumes"
    )
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    results = []
    for name in args.starts:
        r = live(
            args.scene, args.size, args.fixations, args.fixation_s, LayeredStart(name), args.accuracy_deg
        )
        results.append(r)
        firsts = [f["first_new_pattern_ms"] for f in r["fixations"]]
        shown = sum(v is not None for v in firsts)
        print(
            f"{name}: {shown}/{len(firsts)} fixations of {args.fixation_s} s showed a pattern for their target; "
            f"gaze jump -> first new pattern (ms): {', '.join('never' if v is None else f'{v:.0f}' for v in firsts)}; "
            f"decompositions finished {r['decompositions_finished']}, superseded {r['superseded']}, "
            f"missed vsyncs {r['missed_vsyncs']}, runtime latency median {r['latency_ms']['median']}"
        )
        time.sleep(0.5)
    if args.json:
        write_json(args.json, {"scene": args.scene, "size": args.size, "runs": results})
    return 0


if __name__ == "__main__":
    sys.exit(main())
