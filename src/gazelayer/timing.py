"""Wall-clock timing of tensor work, the one harness every benchmark and timed study uses.

:func:`time_ms` is the median of one function's runs. :func:`interleaved` times several functions
in turn (A, B, A, B, ...), so that a change of the machine's load during the measurement falls on
all of them alike, and records for every run its wall time, the process's CPU time and its page
faults (:class:`Timing`); a ratio of two of them is taken from their minima, the run least
disturbed by the load.
"""

from __future__ import annotations

import math
import resource
import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

__all__ = ["sync", "time_ms", "Timing", "interleaved", "measure_once"]


def sync(device) -> None:
    """Wait for the work queued on ``device`` (a no-op on the CPU)."""
    device = torch.device(device)
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _check_counts(repeats, warmup) -> None:
    if not (isinstance(repeats, int) and repeats >= 1) or not (isinstance(warmup, int) and warmup >= 0):
        raise ValueError(f"repeats must be an int >= 1 and warmup an int >= 0, got {repeats!r}, {warmup!r}")


def time_ms(fn: Callable[[], object], device, *, repeats: int = 5, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``repeats`` runs after ``warmup`` runs;
    on CUDA the device is synchronised before and after every run."""
    _check_counts(repeats, warmup)
    device = torch.device(device)
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        sync(device)
        t0 = time.perf_counter()
        fn()
        sync(device)
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


@dataclass(frozen=True)
class Timing:
    """The runs of one function (:func:`interleaved`).

    Attributes:
        wall_ms: per run, the wall time (ms).
        cpu_ms: per run, the CPU time of the whole process, user and system (ms; every thread's:
            on one thread it is that thread's, on CUDA the host's).
        system_ms: per run, the part of ``cpu_ms`` spent in the kernel (ms; page faults land here).
        minor_faults: per run, the minor page faults of the process (memory mapped afresh).
        major_faults: per run, the major page faults (read from disk).
    """

    wall_ms: tuple[float, ...]
    cpu_ms: tuple[float, ...]
    system_ms: tuple[float, ...]
    minor_faults: tuple[int, ...]
    major_faults: tuple[int, ...]

    def __post_init__(self) -> None:
        n = len(self.wall_ms)
        if n < 1 or any(
            len(v) != n for v in (self.cpu_ms, self.system_ms, self.minor_faults, self.major_faults)
        ):
            raise ValueError("a Timing needs one or more runs, every field with one value per run")

    @property
    def ms(self) -> float:
        """The minimum wall time (ms): the figure ratios are taken from."""
        return min(self.wall_ms)

    @property
    def median_ms(self) -> float:
        """The median wall time (ms)."""
        return statistics.median(self.wall_ms)

    @property
    def cpu(self) -> float:
        """The minimum CPU time (ms)."""
        return min(self.cpu_ms)

    @property
    def spread(self) -> float:
        """``(max - min) / min`` of the wall times: how much the load moved the runs."""
        lo = min(self.wall_ms)
        return math.inf if lo <= 0 else (max(self.wall_ms) - lo) / lo

    @property
    def faults_per_call(self) -> float:
        """The median of the runs' minor page faults."""
        return float(statistics.median(self.minor_faults))

    def to_json(self) -> dict:
        """``{"ms", "median_ms", "cpu_ms", "spread", "minor_faults_per_call", "runs": {"wall_ms",
        "cpu_ms", "system_ms", "minor_faults", "major_faults"}}``."""
        return {
            "ms": self.ms,
            "median_ms": self.median_ms,
            "cpu_ms": self.cpu,
            "spread": self.spread,
            "minor_faults_per_call": self.faults_per_call,
            "runs": {
                "wall_ms": list(self.wall_ms),
                "cpu_ms": list(self.cpu_ms),
                "system_ms": list(self.system_ms),
                "minor_faults": list(self.minor_faults),
                "major_faults": list(self.major_faults),
            },
        }


def measure_once(fn: Callable[[], object], device) -> tuple[object, tuple[float, float, float, int, int]]:
    """``fn()`` once, synchronised on ``device``: its result and ``(wall_ms, cpu_ms, system_ms,
    minor_faults, major_faults)`` of the call."""
    device = torch.device(device)
    sync(device)
    r0 = resource.getrusage(resource.RUSAGE_SELF)
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn()
    sync(device)
    t1, c1 = time.perf_counter(), time.process_time()
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    return out, (
        1e3 * (t1 - t0),
        1e3 * (c1 - c0),
        1e3 * (r1.ru_stime - r0.ru_stime),
        r1.ru_minflt - r0.ru_minflt,
        r1.ru_majflt - r0.ru_majflt,
    )


def interleaved(
    fns: Sequence[Callable[[], object]], device, *, repeats: int = 5, warmup: int = 1
) -> tuple[Timing, ...]:
    """Time ``fns`` in turn: ``warmup`` untimed runs of each, then ``repeats`` rounds of one run
    of each in order (A, B, A, B, ...), synchronised on ``device`` around every run. Returns one
    :class:`Timing` per function, in order."""
    _check_counts(repeats, warmup)
    if not fns or not all(callable(f) for f in fns):
        raise ValueError("fns must be a non-empty sequence of callables")
    device = torch.device(device)
    for fn in fns:
        for _ in range(warmup):
            fn()
    runs: list[list[tuple]] = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            runs[k].append(measure_once(fn, device)[1])
    return tuple(Timing(*(tuple(v) for v in zip(*r))) for r in runs)
