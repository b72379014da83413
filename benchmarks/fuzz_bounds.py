"""A fresh fuzz of issue 30's classes (tests/test_fuzz_cli.py's bounds table, every case): each in a
forked, memory-limited child under ``$GAZELAYER_MAX_SECONDS=60`` and a per-case budget of 120 s.
Prints each case's outcome and the counts: crashes, runaways, silent (an unexpected success), data
lost (a half-written file left), other refusal (exit 2, but not the expected error), clean.

    PYTHONPATH=src python benchmarks/fuzz_bounds.py [--fast]
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))

import test_fuzz_cli as fuzz


def _kind(r: dict) -> str:
    t = r["trouble"]
    if t is None:
        return "clean"
    if "signal 14" in t or "budget" in t or t.endswith(" s") or "peak memory" in t:
        return "runaway"
    if "expected a refusal" in t:
        return "silent" if r["rc"] == 0 else "other refusal"
    if "half-written" in t:
        return "data lost"
    return "crash"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--fast", action="store_true", help="only the default run's cases")
    a = p.parse_args()
    names = [n for n in fuzz.BOUNDS if not (a.fast and n in fuzz.BOUNDS_SLOW)]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        outcomes = fuzz.run_bounds(names, pathlib.Path(tmp))
    counts: dict[str, int] = {}
    for r in outcomes:
        k = _kind(r)
        counts[k] = counts.get(k, 0) + 1
        last = (r["stderr"].strip().splitlines() or [""])[-1][:160]
        print(
            f"{k:9} rc={r['rc']} {r['wall_s']:6.1f} s {r['maxrss_kb'] / 1024:6.0f} MB  {r['case']}\n          {last}"
        )
    order = ("crash", "runaway", "silent", "data lost", "other refusal", "clean")
    print(
        f"{len(outcomes)} cases in {time.perf_counter() - t0:.0f} s: "
        + ", ".join(f"{counts.get(k, 0)} {k}" for k in order)
    )
    return 0 if counts.get("clean", 0) == len(outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
