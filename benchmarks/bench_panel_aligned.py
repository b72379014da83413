"""Panel-aligned decomposition (paper Sec. 3.5): closed form in the Fourier domain (Eq. 6) against
the same order of Jacobi iterations (Eq. 5, one FFT blur per step), which give the same output.

    python benchmarks/bench_panel_aligned.py                 # 256^2 (front 256^2) and 1440^2 / 720^2
    python benchmarks/bench_panel_aligned.py --device cuda --order 16

Prints median ms of each, their ratio and the max abs difference of the patterns. The layers sit
at 0.3 and 0.1 dpt (the Fig. 13 volume) on windows of the prototype's field (its angular pitch);
the targets are depth-of-field-like random images in [0, 1].
"""

from __future__ import annotations

import argparse

import torch
import torch.nn.functional as F

from gazelayer.layers import LayerGeometry
from gazelayer.optics import prototype
from gazelayer.panel_aligned import Boundary, panel_aligned_system, system_closed_form, system_iterate
from gazelayer.timing import time_ms


def _median_ms(fn, repeats: int, device: torch.device):
    """``fn()``'s result (the untimed warm-up, which fills the closed form's cache of transfer
    functions) and its median ms (:func:`gazelayer.timing.time_ms`)."""
    out = fn()
    return out, time_ms(fn, device, repeats=repeats, warmup=0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", nargs="+", default=["256/256", "1440/720"], help="BACK/FRONT pixels across")
    p.add_argument("--order", type=int, default=10, help="decomposition order m (default 10, the paper's)")
    p.add_argument("--repeats", type=int, default=3, help="timed repeats (median reported)")
    p.add_argument("--boundary", choices=[b.value for b in Boundary], default=Boundary.SYMMETRIC.value)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = p.parse_args()
    dev = torch.device(args.device)
    boundary = Boundary(args.boundary)
    front_dpt, back_dpt = 0.3, 0.1
    print(
        f"device {dev} ({torch.get_num_threads()} CPU threads), order m = {args.order}, boundary {boundary.value}"
    )
    print("| back / front px | iterate ms | closed form ms | ratio | max abs diff |\n|---|---|---|---|---|")
    for spec in args.sizes:
        back_px, front_px = (int(v) for v in spec.split("/"))
        geometry = LayerGeometry.of(prototype().window(back_px), front_dpt, back_dpt)
        g = torch.Generator().manual_seed(0)
        smooth = lambda: F.avg_pool2d(torch.rand(1, 3, back_px + 4, back_px + 4, generator=g), 5, 1)[0]
        r_front, r_back = smooth().to(dev), smooth().to(dev)
        # one system for the geometry: the closed form's spectra are computed once and kept on it
        system = panel_aligned_system(tuple(r_back.shape), geometry, front_px, boundary)
        common = (system, r_front, r_back)
        it, ms_it = _median_ms(lambda: system_iterate(*common, steps=args.order), args.repeats, dev)
        cf, ms_cf = _median_ms(lambda: system_closed_form(*common, order=args.order), args.repeats, dev)
        diff = max(float((a - b).abs().max()) for a, b in zip(it, cf))
        print(f"| {back_px} / {front_px} | {ms_it:.1f} | {ms_cf:.1f} | {ms_it / ms_cf:.2f}x | {diff:.2e} |")


if __name__ == "__main__":
    main()
