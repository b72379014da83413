"""The pattern warp of Sec. 3.6 (gazelayer.align.PatternWarp), for test_operators.py."""

from __future__ import annotations

from gazelayer import align, bench

_CALIB = bench.bench_calibration()  # magnification, rotation, shift and per-colour distortion


CASES = {
    "front_rgb": lambda: align.PatternWarp.of(_CALIB.front, 1.3, (12, 14)),
    "back_mono_inverse": lambda: align.PatternWarp.of(_CALIB.back, 1.0, (10, 9), 1, inverse=True),
}
