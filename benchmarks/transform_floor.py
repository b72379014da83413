"""What the accurate eye's Fourier transforms alone cost, per eye focus, beside its whole
``perceive`` and Eq. 1's: the floor of an eye with these filters in the Fourier domain.

For each eye focus the script builds the accurate eye's model and Eq. 1's (the library's
defaults), records the transforms one built ``perceive`` makes
(:func:`gazelayer.bench.record_transforms`), and times the built perceive, its transforms
replayed alone and Eq. 1's perceive interleaved (:func:`gazelayer.timing.interleaved`: A, B, C,
A, B, C, the minimum CPU time of ``--repeats``), one thread, on the bench's seeded patterns::

    OMP_NUM_THREADS=1 python benchmarks/transform_floor.py                       # the bench's case
    OMP_NUM_THREADS=1 python benchmarks/transform_floor.py --layers 1.57 1.40 --focus 1.2 2 3 4.8
    OMP_NUM_THREADS=1 python benchmarks/transform_floor.py --layers 5.0 0.8 --focus 1.4 2 3 4.5

(the second: the web viewer's two-layer displays; the third: its static light field).
``--scipy`` also replays the same transforms through :mod:`scipy.fft` (pocketfft, one worker)
instead of PyTorch's (MKL on this build): whether another FFT library lowers the floor.
``--json PATH`` writes the rows.
"""

from __future__ import annotations

import argparse

import scipy.fft
import torch

from gazelayer import layers
from gazelayer.bench import Bench, record_transforms
from gazelayer.cli.options import write_json
from gazelayer.heap import keep_temporaries_in_heap
from gazelayer.timing import interleaved


def scipy_replay(log) -> callable:
    """``log``'s transforms through :mod:`scipy.fft` on zero arrays, one worker, outputs allocated
    by scipy (it has no ``out``); ``dim`` becomes scipy's ``axis`` / ``axes``."""
    steps = []
    for c in log.calls:
        kw = dict(c.kwargs)
        if "dim" in kw:
            kw["axes" if c.two_dimensional else "axis"] = kw.pop("dim")
        fn = getattr(scipy.fft, c.name)
        steps.append((fn, torch.zeros(c.shape, dtype=c.dtype).numpy(), kw))

    def run() -> None:
        for fn, x, kw in steps:
            fn(x, workers=1, **kw)

    return run


def row(
    bench: Bench, front_dpt: float, back_dpt: float, focus: float, repeats: int, with_scipy: bool
) -> dict:
    front, back = bench.patterns()
    geometry = bench.geometry(front_dpt, back_dpt)
    hw = (bench.size,) * 2
    ours = layers.StackModel.create(geometry, bench.front_hw, hw, [focus])
    eq1 = layers.StackModel.create(geometry, bench.front_hw, hw, [focus], sampling=layers.PupilSampling.EQ1)
    ours.perceive(front, back)  # the sampler built first: only a perceive's own transforms are recorded
    log = record_transforms(lambda: ours.perceive(front, back))
    fns = [lambda: ours.perceive(front, back), log.replay(), lambda: eq1.perceive(front, back)]
    t, tt, te, *ts = interleaved(fns + ([scipy_replay(log)] if with_scipy else []), "cpu", repeats=repeats)
    s = ours.sampler.slices[0]
    frame = "relative" if s.relative is not None else "present"
    return {
        "focus_dpt": focus,
        "frame": frame,
        "cells_side": ours.sides[0],
        "fft_hw": list(ours.sampler.grid.fft_hw),
        "planes": log.planes,
        "lines": log.lines,
        "perceive_cpu_ms": t.cpu,
        "transforms_cpu_ms": tt.cpu,
        "eq1_cpu_ms": te.cpu,
        "perceive_over_eq1": t.cpu / te.cpu,
        "transforms_over_eq1": tt.cpu / te.cpu,
        "transforms_share": tt.cpu / t.cpu,
        "scipy_transforms_cpu_ms": ts[0].cpu if ts else None,
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=256, help="back layer and retina, px across")
    p.add_argument("--layers", type=float, nargs=2, default=(1.3, 1.0), metavar=("FRONT", "BACK"), help="dpt")
    p.add_argument("--focus", type=float, nargs="+", default=[1.15], help="eye focus, dpt")
    p.add_argument("--repeats", type=int, default=9, help="interleaved rounds (the minimum is taken)")
    p.add_argument("--scipy", action="store_true", help="also replay the transforms through scipy.fft")
    p.add_argument("--json", default=None, help="write the rows here")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    keep_temporaries_in_heap()
    bench = Bench(args.size, torch.device("cpu"), args.repeats)
    print(
        f"{args.size} px, layers {args.layers[0]} / {args.layers[1]} dpt, one thread, CPU ms (min of {args.repeats})"
    )
    print(
        "focus | frame | cells | FFT grid | 2-D planes | 1-D lines | perceive | its transforms | Eq. 1 | perceive / Eq. 1 | "
        "transforms / Eq. 1" + (" | transforms by scipy.fft" if args.scipy else "")
    )
    rows = []
    for focus in args.focus:
        r = row(bench, *args.layers, focus, args.repeats, args.scipy)
        rows.append(r)
        print(
            f"{focus:.2f} | {r['frame']} | {r['cells_side']}x{r['cells_side']} | {r['fft_hw'][0]} | {r['planes']} | {r['lines']} | "
            f"{r['perceive_cpu_ms']:.1f} | {r['transforms_cpu_ms']:.1f} | {r['eq1_cpu_ms']:.1f} | "
            f"{r['perceive_over_eq1']:.2f} | {r['transforms_over_eq1']:.2f}"
            + (f" | {r['scipy_transforms_cpu_ms']:.1f}" if args.scipy else ""),
            flush=True,
        )
    if args.json:
        write_json(args.json, {"size": args.size, "layers_dpt": list(args.layers), "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
