"""How good the time estimates are (issue 30): ``gazelayer.time_cost``'s estimate beside the measured
time, for the numerics' entry points and for whole commands, on this machine.

For a command the estimate is the first one it checks (its own, before the work: every later
check is an entry point's inside the work); the command runs in this process with no limit. Each
configuration runs ``--repeats`` times; the table gives the minimum CPU and wall times (a busy
machine inflates the wall time: compare the estimate with the CPU time of a single-threaded run)
and the ratio measured CPU / estimate.

    PYTHONPATH=src python benchmarks/bench_time_estimates.py [--repeats 3] [--quick]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
import torch

from gazelayer import decompose, layers, optics, render, scene, time_cost
from gazelayer.cli import main as cli_main


def _focal_stack(name: str, n: int, slices: int):
    sc = scene.named(name, n)
    focus = [0.1 + 3.0 * i / slices for i in range(slices)]
    est = time_cost.focal_stack_seconds(
        (n, n), sc.depth_range_dpt, focus, sc.pitch_rad, optics.EyeModel(), depth_dpt=sc.depth_dpt
    )
    return est.seconds, lambda: render.focal_stack(sc, focus)


def _perceive(n: int, focus: list[float]):
    g = layers.LayerGeometry(2.0, 0.5, optics.prototype().window(n).fov_rad)
    front, back = torch.rand(3, n // 2, n // 2), torch.rand(3, n, n)
    model = layers.StackModel.create(g, (n // 2, n // 2), (n, n), focus)
    est = time_cost.forward_seconds(model.cost())
    return est.seconds, lambda: model.perceive(front, back)


def _ntf(n: int, slices: int, iterations: int):
    g = layers.LayerGeometry(2.0, 0.5, optics.prototype().window(n).fov_rad)
    stack = torch.rand(slices, 3, n, n)
    focus = torch.linspace(0.5, 2.0, slices, dtype=torch.float64)
    weights = torch.full((slices,), 1.0 / slices, dtype=torch.float64)
    fit = decompose.fit_cost(g, (n // 2, n // 2), (n, n), focus.tolist(), channels=3)
    est = time_cost.ntf_seconds(fit, iterations)
    return est.seconds, lambda: decompose.ntf(
        stack, focus, weights, g, n // 2, max_iterations=iterations, tol=0
    )


def _command(argv: list[str]):
    """The command's own estimate (the first checked) and a runner."""
    seen: list[time_cost.Seconds] = []
    original = time_cost.check_seconds

    def record(est, *a, **k):
        seen.append(est)
        return est

    def run():
        with tempfile.TemporaryDirectory() as tmp:
            cwd = os.getcwd()
            os.chdir(tmp)
            time_cost.check_seconds = record
            try:
                rc = cli_main([*argv, "--max-seconds", "none"])
            finally:
                time_cost.check_seconds = original
                os.chdir(cwd)
            assert rc == 0, (argv, rc)

    run()  # the first run records the estimate (and caches what it measures)
    return seen[0].seconds, run


def _focus_map(tmp: pathlib.Path, n: int) -> str:
    path = tmp / f"d{n}.npy"
    if not path.exists():
        np.save(path, np.random.default_rng(0).uniform(0.5, 3.0, (n, n)).astype(np.float32))
    return str(path)


def configurations(tmp: pathlib.Path, quick: bool):
    out = [
        ("focal stack hall 64 px, 10 slices", lambda: _focal_stack("hall", 64, 10)),
        ("focal stack hall 256 px, 40 slices", lambda: _focal_stack("hall", 256, 40)),
        ("focal stack candle 128 px, 40 slices", lambda: _focal_stack("candle", 128, 40)),
        ("perceive 128 px, 1 slice", lambda: _perceive(128, [1.0])),
        ("perceive 256 px, 3 slices", lambda: _perceive(256, [0.8, 1.2, 1.6])),
        ("NTF 64 px, 10 slices, 10 it", lambda: _ntf(64, 10, 10)),
        ("NTF 128 px, 3 slices, 10 it", lambda: _ntf(128, 3, 10)),
        (
            "render hall 128 px, 20 slices",
            lambda: _command(
                [
                    "render",
                    "--scene",
                    "hall",
                    "--size",
                    "128",
                    "--out",
                    "o",
                    "--focus-dpt",
                    ",".join(f"{0.2 + 0.1 * i:.1f}" for i in range(20)),
                ]
            ),
        ),
        ("demo shelf 64 px", lambda: _command(["demo", "--size", "64", "--out", "o"])),
        ("simulate 64 px, 10 it", lambda: _command(["simulate", "--size", "64", "--max-iterations", "10"])),
        (
            "calibrate 4 positions",
            lambda: _command(["calibrate", "--simulate", "--positions", "4", "--calibration", "c.json"]),
        ),
        (
            "focus 2000^2 px at 45 deg",
            lambda: _command(["focus", "--depth", _focus_map(tmp, 2000), "--accuracy-deg", "45"]),
        ),
        (
            "bench 32 px, 3 repeats, 2 cases",
            lambda: _command(
                ["bench", "--size", "32", "--repeats", "3", "--cases", "focal_stack,frame_layered"]
            ),
        ),
    ]
    return out[:9] if quick else out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--quick", action="store_true", help="the first nine configurations")
    a = p.parse_args()
    torch.set_num_threads(1)
    t = time_cost.throughput()
    print(
        f"load {open('/proc/loadavg').read().split()[:3]}, threads {torch.get_num_threads()}, fft_s {t.fft_s:.3g}"
    )
    print("| configuration | estimate (s) | CPU (s) | wall (s) | CPU / estimate |")
    print("|---|---|---|---|---|")
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, make in configurations(pathlib.Path(tmp), a.quick):
            est, run = make()
            cpu, wall = [], []
            for _ in range(a.repeats):
                c0, w0 = time.process_time(), time.perf_counter()
                run()
                cpu.append(time.process_time() - c0)
                wall.append(time.perf_counter() - w0)
            r = min(cpu) / est
            ratios.append(r)
            print(f"| {name} | {est:.3g} | {min(cpu):.3g} | {min(wall):.3g} | {r:.2f} |", flush=True)
    print(
        f"CPU / estimate over {len(ratios)} configurations: {min(ratios):.2f}-{max(ratios):.2f}, "
        f"geometric mean {float(np.exp(np.mean(np.log(ratios)))):.2f}; load {open('/proc/loadavg').read().split()[:3]}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
