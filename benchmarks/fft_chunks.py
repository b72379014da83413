"""The accurate eye's transforms batched in chunks of different sizes on the CPU (issue 28).

``gazelayer.cost.CPU_FFT_CHUNK_ELEMENTS`` (complex values per batch of filtered views) was the
grid sampler's 1 << 22 until the fifth stop; a batched inverse transform larger than one core's L2
cache costs about twice as much per plane. This script times, on built models (one per chunk size,
each with its own workspace), one ``perceive`` and one adjoint (the front layer's) at 256 px for
each chunk size, interleaved (A, B, A, B, min of ``--repeats``), with Eq. 1's grid on the same
inputs beside them, and a model built for the focus with its first perceive (what each step of
the web viewer's scrub pays), at three focus distances: between the layers (the bench's ``perceive``), just
outside the web viewer's volume and 1.5 dpt outside it (relative frame). It also checks that every
chunk size gives the same image (max |diff|).

    OMP_NUM_THREADS=1 python benchmarks/fft_chunks.py [--size 256] [--repeats 7] [--json out.json]
"""

from __future__ import annotations

import argparse

import torch

from gazelayer import cost, heap, layers
from gazelayer.bench.cases import Bench
from gazelayer.bench.inputs import LAYERED_DPT
from gazelayer.cli.options import write_json
from gazelayer.timing import interleaved

CHUNKS = (1 << 22, 1 << 18, 1 << 17, 1 << 16)
DEFAULT = cost.CPU_FFT_CHUNK_ELEMENTS


def _chunked(chunk: int, fn):
    """``fn`` run with ``CPU_FFT_CHUNK_ELEMENTS = chunk``, restored afterwards."""

    def run():
        cost.CPU_FFT_CHUNK_ELEMENTS = chunk
        try:
            return fn()
        finally:
            cost.CPU_FFT_CHUNK_ELEMENTS = DEFAULT

    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=256, help="retina side, px (default 256)")
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds (default 7)")
    ap.add_argument("--json", help="write the rows to this JSON file")
    args = ap.parse_args()
    heap.keep_temporaries_in_heap()
    torch.set_num_threads(1)
    b = Bench(args.size, torch.device("cpu"), args.repeats)
    front, back = b.patterns()
    hw = (args.size,) * 2
    cases = (
        ("between the layers", LAYERED_DPT, sum(LAYERED_DPT) / 2),
        ("web viewer, 0.2 dpt outside", (1.57, 1.40), 1.2),
        ("web viewer, 1.5 dpt outside", (1.57, 1.40), 3.0),
    )
    rows = []
    print(f"{args.size} px, one thread, min of {args.repeats} interleaved (CPU ms in brackets)")
    for name, (near, far), focus in cases:
        geometry = b.geometry(near, far)
        y = torch.rand(1, 1, 3, *hw, generator=torch.Generator().manual_seed(3))
        eq1 = layers.StackModel.create(geometry, b.front_hw, hw, [focus], sampling=layers.PupilSampling.EQ1)
        fns, images = [lambda: eq1.perceive(front, back)], {}
        for chunk in CHUNKS:
            m = layers.StackModel.create(geometry, b.front_hw, hw, [focus])
            images[chunk] = _chunked(chunk, lambda m=m: m.perceive(front, back))()
            fns.append(_chunked(chunk, lambda m=m: m.perceive(front, back)))
            fns.append(_chunked(chunk, lambda m=m: m.adjoint(layers.Layer.FRONT, back, y)))
        fresh = lambda: layers.StackModel.create(geometry, b.front_hw, hw, [focus]).perceive(front, back)
        times = interleaved([*fns, fresh], "cpu", repeats=args.repeats)
        te, rest, tf = times[0], times[1:-1], times[-1]
        frame = "relative" if m.sampler.slices[0].relative is not None else "present"
        print(
            f"\n{name}: layers {near} / {far} dpt, focus {focus} dpt ({frame} frame, {m.sides[0]} "
            f"cells per side); Eq. 1 grid ({eq1.n_views[0]} views) {te.ms:.2f} ({te.cpu:.2f}) ms"
        )
        base_p, base_a = rest[0], rest[1]
        print(
            f"  a model built for this focus and its first perceive (default chunk): {tf.ms:.2f} ({tf.cpu:.2f}) ms"
        )
        for k, chunk in enumerate(CHUNKS):
            tp, ta = rest[2 * k], rest[2 * k + 1]
            diff = float((images[chunk] - images[CHUNKS[0]]).abs().max())
            mark = " (default)" if chunk == DEFAULT else ""
            print(
                f"  chunk 1 << {chunk.bit_length() - 1}{mark}: perceive {tp.ms:.2f} ({tp.cpu:.2f}) ms, "
                f"{base_p.cpu / tp.cpu:.2f}x faster than 1 << 22, {tp.cpu / te.cpu:.2f}x Eq. 1 (CPU); "
                f"adjoint {ta.ms:.2f} ({ta.cpu:.2f}) ms, {base_a.cpu / ta.cpu:.2f}x; max |diff| {diff:.1e}"
            )
            rows.append(
                {
                    "case": name,
                    "focus_dpt": focus,
                    "layers_dpt": [near, far],
                    "chunk": chunk,
                    "perceive_ms": tp.ms,
                    "perceive_cpu_ms": tp.cpu,
                    "adjoint_ms": ta.ms,
                    "adjoint_cpu_ms": ta.cpu,
                    "eq1_ms": te.ms,
                    "eq1_cpu_ms": te.cpu,
                    "max_abs_diff": diff,
                    "built_and_first_cpu_ms": tf.cpu,
                }
            )
    write_json(args.json, {"size": args.size, "repeats": args.repeats, "rows": rows})


if __name__ == "__main__":
    main()
