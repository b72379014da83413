"""The benchmark's results: one :class:`CaseResult` per row, the :class:`BenchReport` of a run, its
JSON and its table."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from gazelayer.timing import Timing

__all__ = ["SAME_EYE", "CaseResult", "BenchReport"]

#: :attr:`CaseResult.eyes` of a row whose two sides see through the same eye (or none)
SAME_EYE = "same"


@dataclass(frozen=True)
class CaseResult:
    """One benchmark case (one row).

    Attributes:
        name, size: the case and the back grid's pixels across.
        ms: the project's time (ms): the minimum wall time of the interleaved repeats
            (:func:`gazelayer.timing.interleaved`), or a time the case defines (``note``).
        baseline_ms: the baseline's, from the same interleaved repeats; ``None`` where there is
            no baseline (or it was skipped, see ``note``).
        floor_ms: the memory floor (ms).
        baseline: what the baseline is.
        note: how to read the row.
        max_abs_diff: compares the outputs of the two.
        detail: a case's own figures (e.g. the PSNRs of ``time_to_target``).
        timing, baseline_timing: every repeat of the two (wall, CPU, system time and page faults).
        eyes: :data:`SAME_EYE` where the two sides judge or run the same eye model, else which
            eye each runs (e.g. the accurate eye against Eq. 1's grid).
        cpu_ms, baseline_cpu_ms: the CPU time of the two (ms) where no ``timing`` gives it.
    """

    name: str
    size: int
    ms: float | None
    baseline_ms: float | None
    floor_ms: float | None
    baseline: str = ""
    note: str = ""
    max_abs_diff: float | None = None
    detail: dict = dataclasses.field(default_factory=dict)
    timing: Timing | None = None
    baseline_timing: Timing | None = None
    eyes: str = SAME_EYE
    cpu_ms: float | None = None
    baseline_cpu_ms: float | None = None

    @staticmethod
    def timed(
        name: str, size: int, timing: Timing, baseline_timing: Timing | None, floor_ms: float | None, **kw
    ) -> CaseResult:
        """A row from :func:`gazelayer.timing.interleaved` timings: ``ms`` and ``baseline_ms``
        their minima, the CPU times theirs."""
        return CaseResult(
            name,
            size,
            timing.ms,
            None if baseline_timing is None else baseline_timing.ms,
            floor_ms,
            timing=timing,
            baseline_timing=baseline_timing,
            cpu_ms=timing.cpu,
            baseline_cpu_ms=None if baseline_timing is None else baseline_timing.cpu,
            **kw,
        )

    @property
    def ratio(self) -> float | None:
        """How many times faster than the baseline (of the minima)."""
        return None if self.baseline_ms is None or self.ms is None else self.baseline_ms / self.ms

    @property
    def cpu_ratio(self) -> float | None:
        """The same of the CPU times."""
        if self.baseline_cpu_ms is None or not self.cpu_ms:
            return None
        return self.baseline_cpu_ms / self.cpu_ms

    @property
    def x_floor(self) -> float | None:
        """``ms`` in units of the floor."""
        return None if self.ms is None or self.floor_ms is None else self.ms / self.floor_ms

    @property
    def faults_per_call(self) -> float | None:
        """The minor page faults per call of the project's side (median of the repeats)."""
        return None if self.timing is None else self.timing.faults_per_call

    def to_json(self) -> dict:
        """``{"name", "size", "ms", "cpu_ms", "baseline_ms", "baseline_cpu_ms", "ratio",
        "cpu_ratio", "eyes", "floor_ms", "x_floor", "minor_faults_per_call", "timing":
        {"ms", "baseline_ms"}, "detail"}``; ``timing`` holds every repeat
        (:meth:`gazelayer.timing.Timing.to_json`, ``None`` where not timed so)."""
        return {
            "name": self.name,
            "size": self.size,
            "ms": self.ms,
            "cpu_ms": self.cpu_ms,
            "baseline_ms": self.baseline_ms,
            "baseline_cpu_ms": self.baseline_cpu_ms,
            "ratio": self.ratio,
            "cpu_ratio": self.cpu_ratio,
            "eyes": self.eyes,
            "floor_ms": self.floor_ms,
            "x_floor": self.x_floor,
            "minor_faults_per_call": self.faults_per_call,
            "timing": {
                "ms": None if self.timing is None else self.timing.to_json(),
                "baseline_ms": None if self.baseline_timing is None else self.baseline_timing.to_json(),
            },
            "detail": self.detail,
        }


#: the keys of :meth:`CaseResult.to_json`
CASE_KEYS = frozenset(CaseResult("", 0, None, None, None).to_json())


def _num(v, fmt) -> str:
    return "-" if v is None else format(v, fmt)


@dataclass(frozen=True)
class BenchReport:
    """All cases of one run and where they ran; ``bandwidth`` is the copy bandwidth (bytes per
    ms) the floors were computed with, ``repeats`` the interleaved repeats per figure and
    ``loadavg`` the machine's 1-, 5- and 15-minute load averages when the run ended."""

    device: str
    threads: int
    dtype: str
    size: int
    front_px: int
    cases: tuple[CaseResult, ...]
    bandwidth: float = math.nan
    repeats: int = 0
    loadavg: tuple[float, float, float] | None = None

    def to_json(self) -> dict:
        """The machine-readable form: ``{"device", "threads", "repeats", "loadavg",
        "copy_gb_per_s", "cases": [CaseResult.to_json(), ...]}``."""
        return {
            "device": self.device,
            "threads": self.threads,
            "repeats": self.repeats,
            "loadavg": None if self.loadavg is None else list(self.loadavg),
            "copy_gb_per_s": self.bandwidth / 1e6,
            "cases": [c.to_json() for c in self.cases],
        }

    def table(self) -> str:
        """A plain-text table of the cases."""
        load = "-" if self.loadavg is None else " ".join(f"{v:.2f}" for v in self.loadavg)
        head = (
            f"device {self.device}, threads {self.threads}, dtype {self.dtype}, back {self.size}x{self.size} px, "
            f"front {self.front_px}x{self.front_px} px, torch {torch.__version__}, "
            f"copy bandwidth {self.bandwidth / 1e6:.1f} GB/s, {self.repeats} interleaved repeats "
            f"(min), load average {load}"
        )
        rows = [
            (
                "case",
                "size",
                "ms",
                "cpu ms",
                "spread",
                "faults",
                "baseline",
                "baseline ms",
                "ratio",
                "cpu ratio",
                "eyes",
                "floor ms",
                "x floor",
                "max |diff|",
            )
        ]
        for c in self.cases:
            rows.append(
                (
                    c.name,
                    f"{c.size}^2",
                    _num(c.ms, ".2f"),
                    _num(c.cpu_ms, ".2f"),
                    "-" if c.timing is None else f"{100 * c.timing.spread:.0f}%",
                    _num(c.faults_per_call, ".0f"),
                    c.baseline or "-",
                    _num(c.baseline_ms, ".2f"),
                    "-" if c.ratio is None else f"{c.ratio:.2f}x",
                    "-" if c.cpu_ratio is None else f"{c.cpu_ratio:.2f}x",
                    c.eyes,
                    _num(c.floor_ms, ".3f"),
                    _num(c.x_floor, ".0f"),
                    _num(c.max_abs_diff, ".1e"),
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        left = (0, 6, 10)
        lines = [head] + [
            "  ".join(v.ljust(wd) if i in left else v.rjust(wd) for i, (v, wd) in enumerate(zip(r, widths)))
            for r in rows
        ]
        notes = [f"  {c.name}: {c.note}" for c in self.cases if c.note]
        return "\n".join(lines + (["notes:"] + notes if notes else []))
