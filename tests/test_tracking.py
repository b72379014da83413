"""gazelayer.tracking: the tracker's focus uncertainty (Sec. 3.1, Dunn's eq. 8) and GazeSample."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazelayer.tracking import GazeSample, uncertainty_dpt

FAST = settings(max_examples=50, deadline=None)


class TestUncertainty:
    @pytest.mark.parametrize("deg,paper", [(1.0, 0.3), (2.0, 0.6), (3.0, 0.9)])
    def test_papers_values(self, deg, paper):
        assert uncertainty_dpt(deg, 0.063) == pytest.approx(paper, rel=0.10)

    def test_closed_form(self):
        assert uncertainty_dpt(1.0, 0.063) == pytest.approx(math.radians(1.0) / 0.063, rel=1e-12)

    @FAST
    @given(st.floats(0.01, 10.0), st.floats(0.01, 10.0), st.floats(0.04, 0.08))
    def test_monotone_in_accuracy(self, a, b, ipd):
        lo, hi = sorted((a, b))
        assert uncertainty_dpt(lo, ipd) <= uncertainty_dpt(hi, ipd)

    @FAST
    @given(st.floats(0.01, 10.0), st.floats(0.04, 0.08), st.floats(0.5, 2.0))
    def test_inverse_in_ipd(self, a, ipd, k):
        assert uncertainty_dpt(a, k * ipd) == pytest.approx(uncertainty_dpt(a, ipd) / k, rel=1e-12)

    def test_numpy_scalars(self):
        assert uncertainty_dpt(np.float32(2.0), np.float64(0.063)) == pytest.approx(uncertainty_dpt(2.0))

    @pytest.mark.parametrize("acc", [0.0, -1.0, float("nan"), float("inf"), None, "1", True])
    def test_invalid_accuracy(self, acc):
        with pytest.raises(ValueError, match="accuracy_deg"):
            uncertainty_dpt(acc)

    @pytest.mark.parametrize("ipd", [0.0, -0.063, float("nan"), None])
    def test_invalid_ipd(self, ipd):
        with pytest.raises(ValueError, match="ipd_m"):
            uncertainty_dpt(1.0, ipd)


def _sample(**kw):
    args = {"timestamp_s": 1.5, "vergence_dpt": 2.0, "gaze_rad": (0.01, -0.02), "confidence": 0.9} | kw
    return GazeSample(**args)


class TestGazeSample:
    def test_smoke(self):
        s = _sample()
        assert (s.timestamp_s, s.vergence_dpt, s.gaze_rad, s.confidence) == (1.5, 2.0, (0.01, -0.02), 0.9)

    def test_vergence_unknown(self):
        assert _sample(vergence_dpt=None).vergence_dpt is None

    def test_normalised_and_frozen(self):
        gaze = [0.1, 0.2]
        s = _sample(gaze_rad=gaze, confidence=1, vergence_dpt=np.float32(0.5))
        assert s.gaze_rad == (0.1, 0.2) and isinstance(s.gaze_rad, tuple)
        assert type(s.confidence) is float and type(s.vergence_dpt) is float
        gaze[0] = 9.0
        assert s.gaze_rad == (0.1, 0.2)
        with pytest.raises(AttributeError):
            s.confidence = 0.1  # type: ignore[misc]

    @pytest.mark.parametrize("c", [0.0, 1.0, 0.5])
    def test_confidence_bounds_inclusive(self, c):
        assert _sample(confidence=c).confidence == c

    @pytest.mark.parametrize(
        "kw,name",
        [
            ({"confidence": -0.01}, "confidence"),
            ({"confidence": 1.01}, "confidence"),
            ({"confidence": float("nan")}, "confidence"),
            ({"confidence": "high"}, "confidence"),
            ({"timestamp_s": float("inf")}, "timestamp_s"),
            ({"timestamp_s": None}, "timestamp_s"),
            ({"vergence_dpt": -1.0}, "vergence_dpt"),
            ({"vergence_dpt": float("nan")}, "vergence_dpt"),
            ({"gaze_rad": (0.1,)}, "gaze_rad"),
            ({"gaze_rad": (0.1, 0.2, 0.3)}, "gaze_rad"),
            ({"gaze_rad": (0.1, float("nan"))}, "gaze_rad"),
            ({"gaze_rad": 0.1}, "gaze_rad"),
            ({"gaze_rad": ("a", "b")}, "gaze_rad"),
        ],
    )
    def test_invalid(self, kw, name):
        with pytest.raises(ValueError, match=name):
            _sample(**kw)
