"""The accurate eye's ``perceive`` against Eq. 1's grid at the bench's ``perceive`` inputs, through
``layers.perceive`` (a model built per call) and through built models (their workspaces reused):
the minimum CPU and wall time of ``--repeats`` calls after a warm-up, with the minor page faults
of that call (issue 28). Run it twice, once with glibc's thresholds raised, to see what the faults
cost::

    OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/perceive_faults.py --size 256
    MALLOC_MMAP_THRESHOLD_=67108864 MALLOC_TRIM_THRESHOLD_=268435456 \\
        OMP_NUM_THREADS=1 PYTHONPATH=src python benchmarks/perceive_faults.py --size 256
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import torch

from gazelayer import layers
from gazelayer.bench.cases import Bench


def measure(fn, repeats: int) -> tuple[float, float, int]:
    """(wall ms, CPU ms, minor faults) of the fastest call by CPU time, after one warm-up call."""
    fn()
    best = (float("inf"), float("inf"), 0)
    for _ in range(repeats):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        t1, c1 = time.perf_counter(), time.process_time()
        f1 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        if (c1 - c0) * 1e3 < best[1]:
            best = ((t1 - t0) * 1e3, (c1 - c0) * 1e3, f1 - f0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    b = Bench(args.size, torch.device("cpu"), args.repeats)
    front, back, g, focus = b._perceive_inputs()
    eq1 = layers.PupilSampling.EQ1
    built = layers.StackModel.create(g, b.front_hw, (b.size,) * 2, [focus])
    built_eq1 = layers.StackModel.create(g, b.front_hw, (b.size,) * 2, [focus], sampling=eq1)
    cases = {
        "layers.perceive, accurate": lambda: layers.perceive(front, back, g, focus),
        "layers.perceive, Eq. 1": lambda: layers.perceive(front, back, g, focus, sampling=eq1),
        "built model, accurate": lambda: built.perceive(front, back),
        "built model, Eq. 1": lambda: built_eq1.perceive(front, back),
    }
    print(f"{args.size} px, one thread, load {os.getloadavg()[0]:.2f}, MALLOC_MMAP_THRESHOLD_="
          f"{os.environ.get('MALLOC_MMAP_THRESHOLD_', 'unset')}")  # fmt: skip
    for name, fn in cases.items():  # A, B, C, D in turn, twice
        wall, cpu, faults = measure(fn, args.repeats)
        print(f"{name}: wall {wall:.1f} ms, cpu {cpu:.1f} ms, {faults} faults")


if __name__ == "__main__":
    main()
