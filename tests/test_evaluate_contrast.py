import math

import pytest
import torch

from gazelayer.evaluate import contrast as c
from gazelayer.evaluate.setup import StudySize, spec_to_dict
from gazelayer.focus import ModeThresholds
from gazelayer.optics import prototype

PITCH = prototype().back.pitch_rad
SIZE = StudySize(n_px=32, ntf_iterations=8, max_views_side=5)


class TestGrating:
    def test_michelson_of_the_grating(self):
        s = c.grating_scene(2.0, 1.0, 64, PITCH)
        assert s.color.shape == (3, 8, 64) and float(s.depth_dpt.unique()) == 1.0
        assert c.michelson(s.color) == pytest.approx(0.8, abs=0.01)

    def test_michelson_of_flat_is_zero(self):
        assert c.michelson(torch.full((3, 4, 16), 0.3)) == 0.0

    def test_invalid(self):
        nyquist = 0.5 / math.degrees(PITCH)
        with pytest.raises(ValueError, match="cpd"):
            c.grating_scene(nyquist + 0.1, 1.0, 64, PITCH)
        with pytest.raises(ValueError, match="amplitude"):
            c.grating_scene(2.0, 1.0, 64, PITCH, mean=0.5, amplitude=0.6)
        with pytest.raises(ValueError, match="image"):
            c.michelson(torch.ones(4, 4))


class TestDeriveThresholds:
    S = [0.02, 0.05, 0.08, 0.11, 0.15, 0.25]

    def test_paper_like_curves(self):
        v = [1.0, 0.9, 0.8, 0.6, 0.5, 0.4]
        p = [0.95, 0.86, 0.82, 0.72, 0.6, 0.45]
        l = [0.9, 0.82, 0.78, 0.70, 0.64, 0.55]
        th = c.derive_thresholds(self.S, v, p, l)
        # v - max(p, l): 0.04 at 0.05, -0.02 at 0.08 -> 0.05 + 0.03 * 0.04 / 0.06
        assert th.varifocal_below_dpt == pytest.approx(0.07)
        # p - l: 0.02 at 0.11, -0.04 at 0.15 -> 0.11 + 0.04 / 3
        assert th.panel_aligned_below_dpt == pytest.approx(0.11 + 0.04 / 3)
        assert 0 < th.varifocal_below_dpt < th.panel_aligned_below_dpt

    def test_last_varifocal_crossing_wins_over_a_noisy_tie(self):
        v = [1.0, 0.9, 0.85, 0.6, 0.5, 0.4]
        p = [1.0, 0.92, 0.80, 0.72, 0.6, 0.45]
        l = [1.0, 0.91, 0.78, 0.70, 0.64, 0.55]
        th = c.derive_thresholds(self.S, v, p, l)
        assert self.S[2] < th.varifocal_below_dpt < self.S[3]

    def test_errors(self):
        ones = [1.0] * 6
        with pytest.raises(ValueError, match="still the best"):
            c.derive_thresholds(self.S, ones, [0.5] * 6, [0.5] * 6)
        with pytest.raises(ValueError, match="not the best even"):
            c.derive_thresholds(self.S, [0.5] * 6, ones, ones)
        with pytest.raises(ValueError, match="no panel-aligned range"):
            c.derive_thresholds(
                self.S,
                [1, 0.9, 0.5, 0.4, 0.3, 0.2],
                [1, 0.8, 0.6, 0.5, 0.4, 0.3],
                [1, 0.8, 0.7, 0.6, 0.5, 0.4],
            )
        with pytest.raises(ValueError, match="same length"):
            c.derive_thresholds(self.S[:3], ones, ones, ones)


class TestContrastCase:
    def _case(self, kind, sigma, offset, cpd=(8.0,)):
        return {
            "kind": kind,
            "sigma_dpt": sigma,
            "offset_dpt": offset,
            "true_dpt": 1.5,
            "cpd": list(cpd),
            "width_px": 32,
            "size": SIZE.to_dict(),
            "spec": spec_to_dict(prototype()),
        }

    def test_varifocal_at_the_true_focus_is_exact(self):
        r = c.contrast_case(self._case("varifocal", 0.1, 0.0))
        assert r["relative_contrast"] == pytest.approx(1.0, abs=1e-5) and r["mode"] == "varifocal"

    def test_defocus_loses_contrast_and_more_at_high_frequency(self):
        r = c.contrast_case(self._case("varifocal", 0.1, 0.15, cpd=(2.0, 8.0)))
        assert 0 <= r["per_cpd"][1] < r["per_cpd"][0] < 1

    def test_conventional_is_low(self):
        assert c.contrast_case(self._case("conventional", 0.1, 0.0))["relative_contrast"] < 0.5


def test_study_must_hold():
    """Varifocal has the highest contrast at sigma -> 0, and a layered display's contrast falls as
    its volume grows."""
    config = c.ContrastConfig(sigmas_dpt=(0.01, 0.1, 0.3), cpd=(8.0,), n_offsets=3, width_px=32, size=SIZE)
    res = c.contrast_study(None, config, workers=1, progress=False)
    curves = {k["display"]: k["relative_contrast"] for k in res["curves"]}
    assert set(curves) >= {
        "varifocal",
        "static_lf",
        "conventional",
        "ours_varifocal",
        "ours_panel_aligned",
        "ours_layered",
    }
    best_at_zero = max(v[0] for v in curves.values())
    # within the decompositions' fitting error: judged by the accurate eye, varifocal is no longer
    # exactly 1 at sigma = 0.01 dpt (its eye offsets of 0.0075 dpt blur 0.05 px), and the
    # panel-aligned fit came out 3e-5 higher (issue 13)
    assert curves["varifocal"][0] == pytest.approx(best_at_zero, abs=1e-4)
    assert curves["varifocal"][0] > 0.998
    layered = curves["ours_layered"]
    assert layered[0] > layered[1] > layered[2]
    assert curves["static_lf"][0] < curves["ours_layered"][-1]
    assert set(res) >= {"thresholds_dpt", "curves"}


def test_derived_thresholds_is_cached(monkeypatch):
    calls = []

    def fake_study(display, config, **kw):
        calls.append(1)
        return {"thresholds_dpt": {"varifocal": 0.07, "panel_aligned": 0.12}, "curves": []}

    monkeypatch.setattr(c, "contrast_study", fake_study)
    c._derived.cache_clear()
    cfg = c.ContrastConfig.tiny()
    a = c.derived_thresholds(prototype(), cfg)
    b = c.derived_thresholds(prototype(), cfg)
    assert a == b == ModeThresholds(0.07, 0.12) and len(calls) == 1
    c._derived.cache_clear()
    with pytest.raises(ValueError, match="DisplaySpec"):
        c.derived_thresholds("prototype")
