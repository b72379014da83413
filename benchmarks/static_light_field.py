"""The static light field (layers at 5 and 0.8 dpt, Sec. 5.5) with the web viewer's refinement
settings, and with the slices and pupil cells bounded by what the judging eye tells apart
(issue 28, item 5).

Runs :class:`gazelayer.displays.StaticLightField` as the web viewer's pipeline does
(``displays.architecture(DisplayKind.STATIC_LF, display_for(scene), effort.config)``: its NTF
settings and stack spacing; the web's defaults are 8 iterations, 0.1 dpt, at most 5 cells per side,
no momentum or line search) for each variant, one thread, and judges every result with the
accurate eye at ``--judge`` focus distances against the scene's focal stack (PSNR, SSIM).

    PYTHONPATH=src python benchmarks/static_light_field.py --size 256 --scene hall \
        --variants 0.1:5 0.3:3 0.3:3:4 --json slf.json

A variant is ``spacing_dpt:max_views_side[:coarse_iterations]`` (``none``: no cap on the cells). Each runs once (a run takes
minutes): the figures are wall and CPU time of ``show`` and the judged quality.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import torch

from gazelayer import displays, layers, metrics, render
from gazelayer.bench import bench_scene
from gazelayer.decompose import NTFSettings
from gazelayer.planner import LayeredStart, PlannerConfig
from gazelayer.scene import builtin

JUDGE_DPT = (0.8, 1.0, 1.2, 1.4, 1.6, 2.0, 3.0, 4.0, 5.0)


def web_settings(
    spacing_dpt: float, max_views_side, coarse: int = 0, iterations: int = 8, planner_ntf: bool = False
) -> PlannerConfig:
    """The web viewer's refinement (``web.app.AppConfig.effort``) with ``spacing_dpt`` and
    ``max_views_side`` (``None``: no cap) replaced; ``planner_ntf``: the planner's NTF (momentum
    and line search, what the studies' Table 1 runs) in place of the web's over-relaxed updates."""
    ntf = NTFSettings(
        max_iterations=iterations,
        max_views_side=max_views_side,
        momentum=planner_ntf,
        line_search=planner_ntf,
        coarse_iterations=coarse,
    )
    return PlannerConfig(spacing_dpt=spacing_dpt, ntf=ntf)


def run(scene, spacing_dpt: float, max_views_side, coarse: int, iterations: int, planner_ntf: bool) -> dict:
    display = displays.display_for(scene)
    cfg = web_settings(spacing_dpt, max_views_side, coarse, iterations, planner_ntf)
    arch = displays.architecture(displays.DisplayKind.STATIC_LF, display, cfg)
    assert (
        isinstance(arch, displays.StaticLightField) and arch.config.layered_start is LayeredStart.TRANSPARENT
    )
    c0, t0 = time.process_time(), time.perf_counter()
    shown = arch.show(scene)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    focus = torch.tensor(JUDGE_DPT, dtype=torch.float64)
    seen = layers.perceive_stack(shown.front, shown.back, shown.geometry, focus).clamp(0, 1)
    truth = render.focal_stack(scene, list(JUDGE_DPT), display.eye)
    psnr = [metrics.psnr(a, b) for a, b in zip(seen, truth)]
    ssim = [metrics.ssim(a, b) for a, b in zip(seen, truth)]
    slices = len(render.stack_depths(arch.front_dpt, arch.back_dpt, spacing_dpt))
    return {
        "spacing_dpt": spacing_dpt,
        "max_views_side": max_views_side,
        "coarse_iterations": coarse,
        "iterations": iterations,
        "planner_ntf": planner_ntf,
        "slices": slices,
        "wall_s": wall,
        "cpu_s": cpu,
        "psnr_db": psnr,
        "ssim": ssim,
        "mean_psnr_db": sum(psnr) / len(psnr),
        "mean_ssim": sum(ssim) / len(ssim),
        "loadavg": os.getloadavg(),
        "patterns": (shown.front, shown.back),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--variants", nargs="+", default=["0.1:5", "0.3:5", "0.3:3"])
    ap.add_argument("--scene", default="bench", help="'bench' (the bench wall) or a built-in scene's name")
    ap.add_argument("--json", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--planner-ntf", action="store_true", help="momentum and line search (Table 1's NTF)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    scene = bench_scene(args.size) if args.scene == "bench" else builtin(args.scene, args.size)
    rows, first = [], None
    for v in args.variants:
        parts = v.split(":")
        spacing, views = float(parts[0]), None if parts[1] == "none" else int(parts[1])
        coarse = int(parts[2]) if len(parts) > 2 else 0
        r = run(scene, spacing, views, coarse, args.iterations, args.planner_ntf)
        front, back = r.pop("patterns")
        if first is None:
            first = (front, back)
        else:
            r["pattern_psnr_vs_first_db"] = metrics.psnr(back, first[1])
        rows.append(r)
        print(
            f"{v}: {r['slices']} slices, wall {r['wall_s']:.1f} s, cpu {r['cpu_s']:.1f} s, "
            f"PSNR {r['mean_psnr_db']:.2f} dB, SSIM {r['mean_ssim']:.4f}, load {r['loadavg'][0]:.1f}",
            flush=True,
        )
        if args.json:
            with open(args.json, "w") as f:
                json.dump(
                    {"size": args.size, "scene": args.scene, "judge_dpt": JUDGE_DPT, "rows": rows},
                    f,
                    indent=1,
                )


if __name__ == "__main__":
    main()
