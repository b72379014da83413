"""The accurate eye's cell views row by row against its 2-D filters, in one process.

The cells' filters are separable, and the cells of a row of the pupil grid share their factor
along y (:func:`gazelayer.layers.fourier.cell_rows`), so the eye takes one column pass per row and
one row pass per cell instead of a 2-D inverse transform per cell (in the frame that moves with
one layer, the same both ways). This script builds each model twice, the second with its rows
removed (every slice then takes the 2-D filters' path, the code before the change), and times
``perceive`` and one layer's kept views (``layer_views``, what the NTF holds) of both, and Eq. 1's
``perceive``, interleaved (:func:`gazelayer.timing.interleaved`, the minimum CPU time of
``--repeats``), one thread, on the bench's seeded patterns::

    OMP_NUM_THREADS=1 python benchmarks/bench_cell_rows.py            # 256 px
    OMP_NUM_THREADS=1 python benchmarks/bench_cell_rows.py --size 96

Cases: the bench's ``perceive`` (1.3 / 1.0 dpt, focus 1.15), more cells between the layers, the
static light field's layers (5.0 / 0.8 dpt), and the web viewer's (1.57 / 1.40 dpt) far from both
(the relative frame). It prints the largest difference between the two paths' images.
"""

from __future__ import annotations

import argparse

import torch

from gazelayer import layers
from gazelayer.bench import Bench, two_dimensional_filters
from gazelayer.cli.options import write_json
from gazelayer.heap import keep_temporaries_in_heap
from gazelayer.timing import interleaved

CASES = (
    ((1.3, 1.0), 1.15),
    ((1.4, 1.0), 1.2),
    ((1.6, 0.7), 1.15),
    ((5.0, 0.8), 2.0),
    ((5.0, 0.8), 3.0),
    ((1.57, 1.40), 2.0),
    ((1.57, 1.40), 4.8),
    ((1.3, 1.0), 3.3),
)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=256, help="back layer and retina, px across")
    p.add_argument("--repeats", type=int, default=9, help="interleaved rounds (the minimum is taken)")
    p.add_argument("--json", default=None, help="write the rows here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    keep_temporaries_in_heap()
    bench = Bench(args.size, torch.device("cpu"), args.repeats)
    front, back = bench.patterns()
    hw = (args.size,) * 2
    print(f"{args.size} px, one thread, CPU ms (min of {args.repeats}); 2-D filters -> rows")
    print(
        "layers (dpt) | focus | frame, cells | rows | perceive | x | kept views | x | perceive / Eq. 1 | max |diff|"
    )
    out = []
    for (f_dpt, b_dpt), focus in CASES:
        geometry = bench.geometry(f_dpt, b_dpt)
        rows = layers.StackModel.create(geometry, bench.front_hw, hw, [focus])
        plain = two_dimensional_filters(rows)
        eq1 = layers.StackModel.create(
            geometry, bench.front_hw, hw, [focus], sampling=layers.PupilSampling.EQ1
        )
        diff = float((rows.perceive(front, back) - plain.perceive(front, back)).abs().max())
        t_plain, t_rows, t_eq1, v_plain, v_rows = (
            t.cpu
            for t in interleaved(
                [
                    lambda: plain.perceive(front, back),
                    lambda: rows.perceive(front, back),
                    lambda: eq1.perceive(front, back),
                    lambda: plain.layer_views(layers.Layer.BACK, back),
                    lambda: rows.layer_views(layers.Layer.BACK, back),
                ],
                "cpu",
                repeats=args.repeats,
            )
        )
        s = rows.sampler.slices[0]
        frame = "relative" if s.relative is not None else "present"
        groups = len(s.relative.rows if s.relative is not None else s.rows)
        side = rows.sides[0]
        r = {
            "layers_dpt": [f_dpt, b_dpt],
            "focus_dpt": focus,
            "frame": frame,
            "cells_side": side,
            "cells": 0 if s.area is None else len(s.area),
            "rows": groups,
            "perceive_plain_cpu_ms": t_plain,
            "perceive_rows_cpu_ms": t_rows,
            "views_plain_cpu_ms": v_plain,
            "views_rows_cpu_ms": v_rows,
            "eq1_cpu_ms": t_eq1,
            "max_abs_diff": diff,
        }
        out.append(r)
        # the relative frame keeps no views (its slices are computed from the spectra)
        views = "- | -" if frame == "relative" else f"{v_plain:.1f} -> {v_rows:.1f} | {v_plain / v_rows:.2f}"
        print(
            f"{f_dpt} / {b_dpt} | {focus} | {frame}, {side}x{side} ({r['cells']}) | {groups} | "
            f"{t_plain:.1f} -> {t_rows:.1f} | {t_plain / t_rows:.2f} | {views} | "
            f"{t_plain / t_eq1:.2f} -> {t_rows / t_eq1:.2f} | {diff:.1e}",
            flush=True,
        )
    if args.json:
        write_json(args.json, {"size": args.size, "rows": out})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
