"""The runtime's gaze-to-decision latency on the loopback Pupil Capture stand-ins (issue 27):
the old fixed 80 ms reordering buffer against the default (no delay, adaptive).

Two measurements, each for ``before`` (``reorder_ms = 80``, fixed) and ``after`` (the defaults:
``reorder_ms = 0``, ``max_reorder_ms = 80``):

* **real time**: ``gazelayer run --tracker pupil://...`` against ``tests/pupil_fakes.py``'s
  ``FakePupilCapture`` (binocular datums at 200 Hz over ZeroMQ on 127.0.0.1, 10 ms old when
  sent; the gaze jumps between the window's nearest and farthest points every 0.25 s),
  ``--frames`` frames of a ``--size`` px candle window; the runs alternate (A, B, A, B,
  ...) ``--repeat`` times and the JSON's ``latency_ms`` (arrival -> presented pattern, the
  runtime's part; ``tracker_median``: timestamp -> arrival) is printed per run and as the min /
  median over runs, with each run's wall and CPU time;
* **lockstep** (virtual clock, deterministic): ``tests/pupil_fakes.py``'s model of Pupil's
  matcher (two eye cameras, 12 ms publication delay) for 3 s of binocular data, then 1 s with
  arrivals shuffled by up to ``--shuffle-ms``: the runtime's median latency before the shuffle,
  the late and reordered counts, and where the adaptive delay ends.

Run from the repository root::

    PYTHONPATH=src python benchmarks/bench_pupil_latency.py
    PYTHONPATH=src python benchmarks/bench_pupil_latency.py --repeat 5 --frames 240
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import statistics
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))

from gazelayer.cli import main
from gazelayer.hardware import DriveSpec, SimulatedDrive, VirtualClock
from gazelayer.optics import prototype
from gazelayer.runtime import Patterns, Runtime, RuntimeConfig
from gazelayer.scene import builtin
from gazelayer.tracking.pupil_core import PupilCoreSource
from gazelayer.tracking.sources import TrackerConfig
from pupil_fakes import FakePupilCapture, LockstepPupil, LockstepSource, pupil_stream

CONFIGS = {"before": {"reorder_s": 0.08, "max_reorder_s": 0.08}, "after": {}}
TOML = {"before": "[decode]\nreorder_ms = 80\nmax_reorder_ms = 80\n", "after": ""}


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _targets(size: int):
    """The nearest and the farthest point of the candle window away from its border:
    ``((gaze_rad, vergence_dpt), ...)``."""
    depth = builtin("candle", n_px=size).depth_dpt.numpy()
    pitch = prototype().window(size).fov_rad / size
    m = size // 6
    inner = depth[m:-m, m:-m]
    out = []
    for f in (np.argmax, np.argmin):
        i, j = np.unravel_index(f(inner), inner.shape)
        gaze = ((j + m + 0.5 - size / 2) * pitch, (i + m + 0.5 - size / 2) * pitch)
        out.append((gaze, float(inner[i, j])))
    return out


def _jumping_gaze(targets):
    """The user's gaze for the real-time runs: between the two targets every 0.25 s, so that
    every jump starts a job and gives one latency sample."""
    return lambda: targets[int(time.monotonic() * 4) % 2]


def real_time_run(which: str, frames: int, size: int, folder: str) -> dict:
    fake = FakePupilCapture(_jumping_gaze(_targets(size)))
    cfg, out = os.path.join(folder, f"{which}.toml"), os.path.join(folder, f"{which}.json")
    with open(cfg, "w") as f:
        f.write(TOML[which])
    argv = ["run", "--tracker", f"pupil://127.0.0.1:{fake.remote_port}", "--tracker-config", cfg]
    argv += ["--drives", "simulated", "--scene", "candle", "--size", str(size), "--frames", str(frames)]
    argv += ["--iterations", "1", "--quiet", "--json", out]
    t0, c0 = time.perf_counter(), _cpu_s()
    try:
        with open(os.devnull, "w") as quiet, contextlib.redirect_stdout(quiet):
            rc = main(argv)
    finally:
        fake.close()
    wall, cpu = time.perf_counter() - t0, _cpu_s() - c0
    if rc != 0:
        raise SystemExit(f"gazelayer run exited {rc}")
    with open(out) as f:
        lat = json.load(f)["latency_ms"]
    return {
        "median": lat["median"],
        "p99": lat["p99"],
        "tracker": lat["tracker_median"],
        "wall": wall,
        "cpu": cpu,
    }


def lockstep(which: str, shuffle_ms: float) -> dict:
    n = 32
    display, scene = prototype().window(n), builtin("candle", n_px=n)
    gaze = ((0.0, 0.0), float(scene.depth_dpt[n // 2, n // 2]))
    script = pupil_stream(0.0, 3.0, lambda t: gaze, lambda t: (0.95, 0.95), offset_s=1000.0)
    rng = np.random.default_rng(1)
    for a, topic, d in pupil_stream(3.0, 4.0, lambda t: gaze, lambda t: (0.95, 0.95), offset_s=1000.0):
        script.append((a + float(rng.uniform(0.0, shuffle_ms / 1000)), topic, d))
    clock = VirtualClock()
    fake = LockstepPupil(clock, 1000.0)
    src = PupilCoreSource(
        f"tcp://127.0.0.1:{fake.remote_port}", config=TrackerConfig(**CONFIGS[which]), clock=clock.now
    )
    spec = DriveSpec.from_display(display)

    def decomposer(job):
        f, b = display.front.n_px, display.back.n_px
        yield Patterns(
            job.job_id,
            1,
            torch.ones(3, f, f),
            torch.ones(3, b, b),
            job.front_dpt,
            job.back_dpt,
            job.mode,
            True,
        )

    drives = SimulatedDrive(spec, clock, name="front"), SimulatedDrive(spec, clock, name="back")
    rt = Runtime(
        display,
        scene.depth_dpt,
        LockstepSource(src, fake, script, ()),
        *drives,
        decomposer,
        clock,
        config=RuntimeConfig(),
    )
    try:
        lat = []
        for i in range(int(4.2 * 60)):
            rt.step()
            if i == int(2.9 * 60):
                lat = rt.latencies_ms().tolist()
        st = src.stats
        return {"median_ms": statistics.median(lat), "late": st.late, "reordered": st.reordered,
                "growths": st.reorder_growths, "delay_ms": src.intake.reorder_s * 1000, "accepted": st.accepted}  # fmt: skip
    finally:
        rt.close()
        fake.close()


def main_() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--frames", type=int, default=240)
    p.add_argument("--size", type=int, default=96)
    p.add_argument("--shuffle-ms", type=float, default=60.0)
    args = p.parse_args()
    print(f"load {open('/proc/loadavg').read().split()[:3]}")
    print(f"lockstep (virtual clock), shuffle up to {args.shuffle_ms:g} ms in the last second:")
    for which in CONFIGS:
        r = lockstep(which, args.shuffle_ms)
        print(f"  {which:6s} runtime median {r['median_ms']:.1f} ms (first 2.9 s) | accepted {r['accepted']}, late "
              f"{r['late']}, reordered {r['reordered']}, delay grew {r['growths']}x to {r['delay_ms']:.1f} ms")  # fmt: skip
    print(f"real time, {args.frames} frames at {args.size} px, interleaved x{args.repeat}:")
    runs = {k: [] for k in CONFIGS}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeat):
            for which in CONFIGS:
                r = real_time_run(which, args.frames, args.size, folder)
                runs[which].append(r)
                trk = "n/a" if r["tracker"] is None else f"{r['tracker']:.1f} ms"
                print(f"  {which:6s} runtime median {r['median']:.1f} ms p99 {r['p99']:.1f} ms | tracker median "
                      f"{trk} | wall {r['wall']:.2f} s cpu {r['cpu']:.2f} s")  # fmt: skip
    for which, rs in runs.items():
        med = [r["median"] for r in rs]
        print(
            f"{which:6s}: runtime median latency min {min(med):.1f} / median {statistics.median(med):.1f} ms over {len(rs)} runs"
        )


if __name__ == "__main__":
    main_()
