"""Focal-stack rendering speed (paper Sec. 3.3): median ms per slice at 256^2 and 1440^2.

For each size the built-in scene is rendered as a focal stack of ``--slices`` focus distances
(0.1 dpt apart, around the middle of the scene's depth range) ``--repeats`` times; the script
prints the median milliseconds per slice, and as a baseline measured in the same process the
median time of one plain (occlusion-unaware) ``disc_blur`` of the whole image with the stack's
mean disc, and the ratio between them. Also the time to ray-cast the scene.

    python benchmarks/bench_render.py                 # 256 and 1440, scene hall
    python benchmarks/bench_render.py --sizes 256 --scene candle --json
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from gazelayer.optics import EyeModel
from gazelayer.render import disc_blur, focal_stack, stack_depths
from gazelayer.scene import builtin, builtin_names
from gazelayer.timing import time_ms


def _median_s(fn, repeats: int) -> float:
    """Median seconds of ``fn()`` (no warm-up; :func:`gazelayer.timing.time_ms`)."""
    return time_ms(fn, "cuda" if torch.cuda.is_available() else "cpu", repeats=repeats, warmup=0) / 1e3


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="256,1440", help="comma-separated pixels across (default 256,1440)")
    p.add_argument("--scene", default="hall", choices=builtin_names())
    p.add_argument("--slices", type=int, default=5, help="focus distances per stack (default 5)")
    p.add_argument("--repeats", type=int, default=3, help="runs per measurement (default 3; median)")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    args = p.parse_args()

    eye = EyeModel()
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        t = time.perf_counter()
        sc = builtin(args.scene, n, device=args.device)
        raycast_s = time.perf_counter() - t
        far, near = sc.depth_range_dpt
        mid = 0.5 * (far + near)
        focus = stack_depths(mid + 0.05 * (args.slices - 1), mid - 0.05 * (args.slices - 1) + 1e-9, 0.1)
        focus = focus[: args.slices]
        stack_s = _median_s(lambda: focal_stack(sc, focus, eye), args.repeats)
        mean_d = float(eye.pupil_m * (sc.depth_dpt.mean() - focus.mean()).abs() / sc.pitch_rad)
        blur_s = _median_s(lambda: disc_blur(sc.color, mean_d), args.repeats)
        per_slice_ms = 1e3 * stack_s / len(focus)
        rows.append(
            {
                "n_px": n,
                "scene": args.scene,
                "device": args.device,
                "slices": len(focus),
                "threads": torch.get_num_threads(),
                "raycast_ms": 1e3 * raycast_s,
                "focal_stack_ms_per_slice": per_slice_ms,
                "baseline_disc_blur_ms": 1e3 * blur_s,
                "baseline_diameter_px": mean_d,
                "ratio_to_baseline": per_slice_ms / (1e3 * blur_s),
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"{'size':>6} {'raycast ms':>11} {'stack ms/slice':>15} {'disc_blur ms':>13} {'ratio':>6}")
    for r in rows:
        print(
            f"{r['n_px']:>5}² {r['raycast_ms']:>11.0f} {r['focal_stack_ms_per_slice']:>15.1f} "
            f"{r['baseline_disc_blur_ms']:>13.1f} {r['ratio_to_baseline']:>6.1f}"
        )
    print(
        f"scene {args.scene}, {rows[0]['slices']} slices 0.1 dpt apart, device {args.device}, "
        f"{rows[0]['threads']} threads, median of {args.repeats}"
    )


if __name__ == "__main__":
    main()
