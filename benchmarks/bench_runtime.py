"""Frame-time budget of the runtime (paper Sec. 4: 16.7 ms per front-panel refresh at 60 Hz).

Times, on the prototype's panels (back 1440^2, front 720^2 by default) or a window of them:

* focus: :func:`gazelayer.focus.estimate_focus` on the scene's depth map (per frame);
* stack: the focal stack of the view volume (per decomposition job);
* iteration: one NTF iteration (Eq. 4) on that stack (per published intermediate);
* alignment: :func:`gazelayer.align.align_patterns` with the identity and with a calibration whose
  magnification depends on position (per frame);
* presentation: the presenter's finite check and clamp (per frame);
* time to target (issue 19, ``gazelayer bench --cases time_to_target``): from a new target (a gaze
  jump to another depth) to (a) its first pattern and (b) a pattern within 1 dB PSNR of the
  converged one, per mode and layered start, in ms and in 60 Hz frames.

Prints median ms over ``--repeat`` runs and each per-frame stage's share of the 60 Hz budget, on
the CPU and, when available, on CUDA (same process, same inputs; ``--devices`` picks)::

    python benchmarks/bench_runtime.py              # 1440^2 / 720^2
    python benchmarks/bench_runtime.py --size 360   # a 360^2 / 180^2 window, same pitch
    python benchmarks/bench_runtime.py --devices cuda --size 1440 --json out/runtime-1440.json
"""

from __future__ import annotations

import argparse

import torch

from gazelayer import layers
from gazelayer.align import Calibration, LayerCalibration, align_patterns
from gazelayer.bench import run_bench
from gazelayer.cli.options import write_json
from gazelayer.decompose import NTFSettings, ntf
from gazelayer.focus import Mode, choose_mode, estimate_focus
from gazelayer.optics import prototype
from gazelayer.planner import Planner, PlannerConfig, Target
from gazelayer.render import focal_stack
from gazelayer.scene import builtin
from gazelayer.timing import time_ms


def timed(fn, repeat: int, device: str) -> float:
    """Median wall time of ``fn()`` in ms (one warm-up call; CUDA synchronised)."""
    return time_ms(fn, device, repeats=repeat)


def budget(
    size: int, device: str, repeat: int, scene_name: str, focus_dpt: float, accuracy_deg: float
) -> dict:
    display = prototype().window(size) if size != 1440 else prototype()
    scene = builtin(scene_name, n_px=size).to(device)
    fov = display.fov_rad
    est = estimate_focus(scene.depth_dpt, (0.0, 0.0), focus_dpt, accuracy_deg, fov)
    plan = Planner(display, PlannerConfig(mode=Mode.LAYERED)).plan(Target.from_estimate(est, display))
    volume, depths, weights = plan.volume, plan.stack_dpt, plan.weights
    stack = focal_stack(scene, depths.cpu(), display.eye)
    f_px = display.front.n_px
    res = ntf(
        stack,
        depths.cpu(),
        weights.cpu(),
        layers.LayerGeometry(volume.near_dpt, volume.far_dpt, fov),
        f_px,
        NTFSettings.paper(1, 0.0),
    )
    front, back = res.front, res.back
    lc = LayerCalibration(scale_poly=((1.0, -0.03), (1.0, -0.03)), shift_poly=((0.0, 0.001), (0.0, 0.0)))
    calib = Calibration(lc, lc)
    t = {
        "focus": timed(
            lambda: estimate_focus(scene.depth_dpt, (0.0, 0.0), focus_dpt, accuracy_deg, fov), repeat, device
        ),
        "stack": timed(lambda: focal_stack(scene, depths.cpu(), display.eye), max(1, repeat // 3), device),
        "iteration": timed(
            lambda: ntf(
                stack,
                depths.cpu(),
                weights.cpu(),
                layers.LayerGeometry(volume.near_dpt, volume.far_dpt, fov),
                f_px,
                NTFSettings.paper(1, 0.0),
                init=(front, back),
            ),
            max(1, repeat // 3),
            device,
        ),
        "alignment (identity)": timed(
            lambda: align_patterns(front, back, 1.0, 0.5, Calibration.identity()), repeat, device
        ),
        "alignment (calibrated)": timed(lambda: align_patterns(front, back, 1.0, 0.5, calib), repeat, device),
    }
    fp, bp = align_patterns(front, back, 1.0, 0.5, calib)

    def present():
        ok = bool(torch.isfinite(fp).all()) and bool(torch.isfinite(bp).all())
        return ok, fp.clamp(0, 1), bp.clamp(0, 1)

    t["presentation"] = timed(present, repeat, device)
    return {
        "times": t,
        "mode": choose_mode(volume).value,
        "volume": (volume.far_dpt, volume.near_dpt),
        "slices": len(depths),
        "front_px": f_px,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=1440, help="back-panel pixels (1440 = the prototype)")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs per stage (median)")
    ap.add_argument("--scene", default="candle")
    ap.add_argument("--focus-dpt", type=float, default=1.0, help="measured vergence in dpt")
    ap.add_argument("--accuracy-deg", type=float, default=1.0, help="tracker accuracy in deg")
    ap.add_argument(
        "--devices",
        nargs="+",
        choices=("cpu", "cuda"),
        default=None,
        help="default: cpu, and cuda if present",
    )
    ap.add_argument("--json", default=None, help="write the figures (both parts, every device) to this file")
    ap.add_argument("--skip-budget", action="store_true", help="only the time to target")
    args = ap.parse_args()
    devices = args.devices or ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    if "cuda" in devices and not torch.cuda.is_available():
        ap.error("--devices cuda: no CUDA device visible to torch")
    frame_ms = 1000 / prototype().front.refresh_hz
    base = None
    out = {"size": args.size, "frame_ms": frame_ms, "budget": {}, "time_to_target": {}}
    for dev in [] if args.skip_budget else devices:
        r = budget(args.size, dev, args.repeat, args.scene, args.focus_dpt, args.accuracy_deg)
        name = torch.cuda.get_device_name() if dev == "cuda" else "cpu"
        print(
            f"\n{name}: back {args.size}^2, front {r['front_px']}^2, {r['mode']} volume "
            f"{r['volume'][0]:.2f}-{r['volume'][1]:.2f} dpt, {r['slices']} slices"
        )
        per_frame = 0.0
        for stage, ms in r["times"].items():
            ratio = f"  x{base[stage] / ms:6.1f} vs cpu" if base else ""
            every = (
                "per job" if stage == "stack" else ("per iteration" if stage == "iteration" else "per frame")
            )
            share = f"{ms / frame_ms * 100:6.1f}% of a 60 Hz frame" if every == "per frame" else ""
            print(f"  {stage:24s} {ms:10.2f} ms  {every:14s}{share}{ratio}")
            if stage in ("focus", "alignment (calibrated)", "presentation"):
                per_frame += ms
        print(
            f"  {'presenter total':24s} {per_frame:10.2f} ms  per frame      {per_frame / frame_ms * 100:6.1f}% of a 60 Hz frame"
        )
        base = base or r["times"]
        out["budget"][dev] = r
    for dev in devices:
        report = run_bench(dev, args.size, args.repeat, ["time_to_target"])
        name = torch.cuda.get_device_name() if dev == "cuda" else "cpu"
        print(f"\n{name}: time from a new target, back {args.size}^2 (the frame: {frame_ms:.1f} ms at 60 Hz)")
        for c in report.cases:
            frames = "never" if c.ms is None else f"{c.ms / frame_ms:6.1f} frames"
            ms = "      -" if c.ms is None else f"{c.ms:10.1f} ms"
            print(f"  {c.name:52s} {ms}  {frames}  {c.note}")
        out["time_to_target"][dev] = report.to_json()
    if args.json:
        write_json(args.json, out)  # strict JSON: non-finite numbers as null
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
