"""Two levers of the time to a good pattern (issue 28, item 4) measured at the NTF itself: fewer
pupil cells in the first iterations, then the default NTF from there.

On ``time_to_quality``'s scenes and plans (the wall and the two planes in the benchmark's layered
volume, the shelf at 0.8-1.3 dpt; :mod:`gazelayer.bench.targets`), one thread: the plan's focal
stack and the depth split's start are made once (untimed, the same for every run), then

* ``default``: the planner's NTF (:class:`gazelayer.decompose.NTFSettings` as the plan has it);
* ``early S x S for K``: ``K`` iterations of the same NTF with at most ``S`` pupil cells per side
  (``max_views_side``), then the default NTF from their patterns.

Each run's iterates are judged after the timing by the judging eye (the accurate eye at its own
cells, :class:`gazelayer.bench.Reference`); the time to a good pattern is the first iterate within
1 dB of the converged PSNR or at 40 dB, as ``time_to_quality`` counts it, and the first within
1 dB alone (the stack and start excluded here, alike for every run). Runs are interleaved, the minimum time per iterate over the
repeats is taken::

    OMP_NUM_THREADS=1 python benchmarks/bench_early_cells.py --sizes 96 256 --repeats 3

Batching slices, the other lever the issue names, is the transform batch size of the accurate eye:
``benchmarks/fft_chunks.py`` measures it (batches larger than a core's cache are slower here).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import torch

from gazelayer import decompose, layers, optics, planner, render
from gazelayer.bench import ENOUGH_DB, WITHIN_DB, Reference
from gazelayer.bench.quality import psnr_db
from gazelayer.bench.targets import QUALITY_SCENES, _quality_plan, _quality_scene

VARIANTS = ((None, 0), (1, 2), (1, 4), (2, 2), (2, 4), (2, 8))  # (cells per side, iterations)


def _label(side, k) -> str:
    return "default" if side is None else f"early {side}x{side} for {k}"


def _run(problem, side, k):
    """The iterates' patterns and their wall times (s) from the start."""
    stack, focus, weights, geometry, front_hw, ntf, start = problem
    out, t0 = [], time.perf_counter()
    init = start
    if side is not None:
        early = dataclasses.replace(ntf, max_views_side=side, max_iterations=k, tol=0.0)
        for s in decompose.ntf_steps(stack, focus, weights, geometry, front_hw, early, init=init):
            out.append((time.perf_counter() - t0, s.front, s.back))
        init = (out[-1][1], out[-1][2])
    rest = decompose.ntf_steps(stack, focus, weights, geometry, front_hw, ntf, init=init)
    for j, s in enumerate(rest):
        if j or side is None:  # the second run's start is the first's last iterate
            out.append((time.perf_counter() - t0, s.front, s.back))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", type=int, nargs="+", default=[96, 256])
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    print(
        "size | scene | run | iterations | first good: ms (iterate, PSNR dB) | within 1 dB alone: ms (iterate)"
        " | converged dB | last dB"
    )
    for size in args.sizes:
        display = optics.prototype().window(size)
        for name in QUALITY_SCENES:
            scene = _quality_scene(name, size, torch.device("cpu"))
            plan = _quality_plan(name, display)
            eye, hw = plan.display.eye, (scene.height, scene.width)
            front_hw = plan.display.front_hw(hw)
            stack = render.focal_stack(scene, plan.stack_dpt, eye)
            geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, eye)
            start = planner.depth_split_start(plan, scene)
            problem = (stack, plan.stack_dpt, plan.weights, geometry, front_hw, plan.config.ntf, start)
            ref = Reference.of(scene, plan)
            bar = min(ref.converged_db - WITHIN_DB, ENOUGH_DB)
            times = {v: None for v in VARIANTS}
            judged = {}
            for r in range(args.repeats + 1):  # the first round warms up
                for v in VARIANTS:
                    got = _run(problem, *v)
                    if r == 0:
                        judged[v] = [psnr_db(ref.judge, ref.stack, ref.weights, f, b) for _, f, b in got]
                        continue
                    t = [w for w, _, _ in got]
                    times[v] = t if times[v] is None else [min(a, b) for a, b in zip(times[v], t)]
            for v in VARIANTS:
                db = judged[v]
                k = next((i for i, x in enumerate(db) if x >= bar), None)
                near = next((i for i, x in enumerate(db) if x >= ref.converged_db - WITHIN_DB), None)
                first = "never" if k is None else f"{1e3 * times[v][k]:.0f} ({k}, {db[k]:.1f})"
                within = "never" if near is None else f"{1e3 * times[v][near]:.0f} ({near})"
                print(
                    f"{size} | {name} | {_label(*v)} | {len(db) - 1} | {first} | {within} | "
                    f"{ref.converged_db:.1f} | {db[-1]:.1f}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
