"""Over-relaxed NTF updates against Eq. 4's, in one run (issue 19): the time to a new layered
target (``gazelayer.bench.time_to_target``) for the default start and the paper's, with
``NTFSettings.relaxation`` 1 and 2, on the benchmark wall and the two-plane scene::

    OMP_NUM_THREADS=1 python benchmarks/bench_relaxation.py --size 256
"""

from __future__ import annotations

import argparse
import math

import torch

from gazelayer import bench, displays, planner
from gazelayer.focus import ViewVolume
from gazelayer.optics import prototype


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=256, help="back-panel pixels across")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    display = prototype().window(args.size)
    target = displays.Target(1.15, ViewVolume(1.3, 1.0))
    scenes = (("wall", bench.bench_scene(args.size)), ("planes", bench.bench_planes_scene(args.size)))
    for name, scene in scenes:
        refs = None
        for start in (planner.LayeredStart.TRANSPARENT, planner.LayeredStart.VARIFOCAL_THEN_CLOSED_FORM):
            for omega in (1.0, 2.0):
                ntf = planner.NTFSettings(relaxation=omega, momentum=False, line_search=False)
                cfg = planner.PlannerConfig(layered_start=start, ntf=ntf)
                plan = planner.Planner(display, cfg).plan(target)
                refs = refs or bench.Reference.of(scene, plan)
                r = bench.time_to_target(scene, plan, repeats=args.repeats, reference=refs)
                shown = [k for k, t in enumerate(r.step_ms) if t <= 1000]
                at_1s = r.psnr_db[shown[-1]] if shown else math.nan
                k = r.within()
                print(
                    f"{args.size} {name:6s} {start.value:28s} omega {omega}: within 1 dB "
                    f"{'never' if k is None else f'{r.step_ms[k]:.0f} ms'}, {at_1s:.1f} dB at 1 s, "
                    f"{r.psnr_db[-1]:.1f} dB after {r.ntf_iterations[-1]} iterations ({r.step_ms[-1]:.0f} ms), "
                    f"converged {r.converged_db:.1f} dB",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
