"""The layered starts and NTF options at equal time on more scenes than ``gazelayer bench``'s two
(issue 19): the PSNR shown at 0.1 / 0.25 / 0.5 / 1 / 2 s after a new layered target and the time
to within 1 dB of the converged patterns (``gazelayer.bench.time_to_target``, one reference per
scene, ``gazelayer.bench.Reference.of``), for the previous default (varifocal image,
then NTF from the closed form, over-relaxed updates alone), the same with momentum and the line
search, and the depth split's start (``VARIFOCAL_THEN_BEST``) with either NTF::

    OMP_NUM_THREADS=1 python benchmarks/bench_starts.py --size 256 --json starts-256.json

Scenes: ``three`` (thirds at 1.3, 1.15 and 1.0 dpt) and ``ramp`` (a wall from 1.3 to 1.0 dpt),
noise-textured at the front's resolution, under the volume 1.0-1.3 dpt; the built-in ``shelf``,
``candle`` and ``hall`` under a 0.3 dpt volume around the median depth of their central quarter.
"""

from __future__ import annotations

import argparse
import json

import torch

from gazelayer import bench, displays, planner
from gazelayer.focus import ViewVolume
from gazelayer.optics import prototype
from gazelayer.scene import Scene, builtin

SCENES = ("three", "ramp", "shelf", "candle", "hall")
TIMES_MS = (100, 250, 500, 1000, 2000)


def _noise(size: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    low = torch.rand(1, 3, size // 2, size // 2, generator=g)
    up = torch.nn.functional.interpolate(low, size=(size, size), mode="bilinear", align_corners=False)
    return up[0].clamp(0, 1)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def scene_and_volume(name: str, size: int) -> tuple[Scene, ViewVolume]:
    """The scene ``name`` at the prototype's pitch and its layered view volume (dpt)."""
    fov = prototype().window(size).back.fov_rad
    if name == "three":
        depth = torch.full((size, size), 1.0)
        depth[:, : size // 3] = 1.3
        depth[:, size // 3 : 2 * size // 3] = 1.15
        return Scene(_noise(size, 7), depth, fov, name), ViewVolume(1.3, 1.0)
    if name == "ramp":
        depth = torch.linspace(1.3, 1.0, size)[None, :].expand(size, size).contiguous()
        return Scene(_noise(size, 8), depth, fov, name), ViewVolume(1.3, 1.0)
    scene = builtin(name, size, fov)
    q = size // 8
    centre = float(scene.depth_dpt[size // 2 - q : size // 2 + q, size // 2 - q : size // 2 + q].median())
    return scene, ViewVolume(centre + 0.15, centre - 0.15)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=256, help="back-panel pixels across")
    ap.add_argument("--repeats", type=int, default=1, help="timed runs per variant (the minimum is kept)")
    ap.add_argument("--scenes", default=",".join(SCENES), help=f"comma-separated, of {','.join(SCENES)}")
    ap.add_argument("--json", help="write every variant's figures to this file")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    display = prototype().window(args.size)
    start = planner.LayeredStart
    plain = planner.NTFSettings(momentum=False, line_search=False)
    variants = {
        "closed form, plain": planner.PlannerConfig(
            layered_start=start.VARIFOCAL_THEN_CLOSED_FORM, ntf=plain
        ),
        "closed form, momentum + line search": planner.PlannerConfig(
            layered_start=start.VARIFOCAL_THEN_CLOSED_FORM
        ),
        "best, plain": planner.PlannerConfig(layered_start=start.VARIFOCAL_THEN_BEST, ntf=plain),
        "best, momentum + line search (default)": planner.PlannerConfig(),
    }
    out = {}
    print(
        f"torch threads 1, {args.size}^2; PSNR (dB) shown at "
        + " / ".join(f"{t / 1000:g}" for t in TIMES_MS)
        + " s"
    )
    for name in args.scenes.split(","):
        scene, volume = scene_and_volume(name, args.size)
        target = displays.Target((volume.near_dpt + volume.far_dpt) / 2, volume)
        ref = bench.Reference.of(scene, planner.Planner(display).plan(target))
        for label, config in variants.items():
            plan = planner.Planner(display, config).plan(target)
            run = bench.time_to_target(scene, plan, repeats=args.repeats, reference=ref)
            shown = [
                next((p for t, p in zip(run.step_ms[::-1], run.psnr_db[::-1]) if t <= limit), None)
                for limit in TIMES_MS
            ]
            k = run.within()
            row = {
                "mode": plan.mode.value,
                "first_ms": run.step_ms[0],
                "within_1db_ms": None if k is None else run.step_ms[k],
                "psnr_shown_db": shown,
                "final_db": run.psnr_db[-1],
                "ntf_iterations": run.ntf_iterations[-1],
                "last_ms": run.step_ms[-1],
                "converged_db": run.converged_db,
            }
            out[f"{name}/{label}"] = row
            print(
                f"{name:7s} {label:40s} first {row['first_ms']:6.1f} ms, within 1 dB "
                f"{_fmt(row['within_1db_ms']):>7s} ms, shown {' / '.join(_fmt(x) for x in shown)}, "
                f"final {row['final_db']:.1f} ({row['ntf_iterations']} it, {row['last_ms']:.0f} ms), "
                f"converged {row['converged_db']:.1f}",
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"size": args.size, "times_ms": TIMES_MS, "variants": out}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
