"""The panel-aligned closed form as a caller pays it (issue 28): on a system built once, through an
:class:`gazelayer.opcache.OperatorCache` that saw the geometry, and with the system built in the
call; and that build with ``AB``'s transfer function summed over the aliases (the default for an
integer resolution ratio) against its impulse response applied in space (the previous way).

    OMP_NUM_THREADS=1 python benchmarks/bench_operator_cache.py --sizes 256 720 --repeats 7

Prints, per size, the minimum wall and CPU ms of interleaved repeats
(:func:`gazelayer.timing.interleaved`) and their ratios, and the max abs difference of the two
builds' patterns. Layers at 1.2 / 1.0 dpt (the benchmark's panel-aligned volume) on the benchmark
scene at the prototype's pitch, one thread.
"""

from __future__ import annotations

import argparse
import os

import torch

from gazelayer import layers, optics, panel_aligned, render
from gazelayer.bench import bench_scene
from gazelayer.opcache import OperatorCache
from gazelayer.panel_aligned.operators import PanelAlignedSystem
from gazelayer.timing import interleaved


def _measure(size: int, repeats: int) -> None:
    display, scene = optics.prototype().window(size), bench_scene(size)
    stack = render.focal_stack(scene, [1.0, 1.2], display.eye)
    geometry = layers.LayerGeometry(1.2, 1.0, scene.fov_rad, display.eye)
    front_hw = display.front_hw((size, size))
    args = (stack[1], stack[0], geometry, front_hw)
    system = panel_aligned.panel_aligned_system(tuple(stack[0].shape), geometry, front_hw)
    cache = OperatorCache()
    alias_sum = PanelAlignedSystem._transfer64

    def impulse_built():
        PanelAlignedSystem._transfer64 = PanelAlignedSystem._transfer64_impulse
        try:
            return panel_aligned.panel_aligned_closed_form(*args)
        finally:
            PanelAlignedSystem._transfer64 = alias_sum

    fns = {
        "prebuilt": lambda: panel_aligned.system_closed_form(system, stack[1], stack[0]),
        "cached": lambda: panel_aligned.panel_aligned_closed_form(*args, operators=cache),
        "built": lambda: panel_aligned.panel_aligned_closed_form(*args),
        "built (impulse)": impulse_built,
    }
    a, b = fns["built"](), impulse_built()
    diff = max(float((x - y).abs().max()) for x, y in zip(a, b))
    timings = dict(zip(fns, interleaved(list(fns.values()), "cpu", repeats=repeats)))
    pre = timings["prebuilt"]
    for name, t in timings.items():
        print(
            f"{size}^2 {name:16s} {t.ms:8.2f} ms (CPU {t.cpu:7.2f} ms, spread {100 * t.spread:.0f} %): "
            f"{t.ms / pre.ms:.2f}x prebuilt (CPU {t.cpu / pre.cpu:.2f}x)"
        )
    imp, new = timings["built (impulse)"], timings["built"]
    print(
        f"{size}^2 the alias sum's build against the impulse response's: {imp.ms / new.ms:.2f}x faster "
        f"(CPU {imp.cpu / new.cpu:.2f}x), max |diff| of the patterns {diff:.1e}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 720])
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}, one thread")
    for size in args.sizes:
        _measure(size, args.repeats)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
