import json

import pytest
import torch

from gazelayer.evaluate import diffraction as d
from gazelayer.optics import image_dpt_from_panel_m, panel_m_from_image_dpt, prototype


class TestMaxGap:
    def test_closed_form(self):
        p1, p2 = 0.0254 / 329, 0.0254 / 706
        assert d.max_gap_m(329, 706) == pytest.approx(p1 * p2 / (2.44 * 550e-9), rel=1e-12)

    def test_monotone_in_both_pitches(self):
        ppi = torch.tensor([200.0, 300.0, 500.0, 800.0])
        assert (torch.diff(d.max_gap_m(ppi, 706.0)) < 0).all()
        assert (torch.diff(d.max_gap_m(329.0, ppi)) < 0).all()

    def test_invalid(self):
        with pytest.raises(ValueError, match="front_ppi"):
            d.max_gap_m(0.0, 706)
        with pytest.raises(ValueError, match="back_ppi"):
            d.max_gap_m(329, float("nan"))
        with pytest.raises(ValueError, match="wavelength_m"):
            d.DiffractionModel(wavelength_m=-1.0)


class TestVolume:
    def test_round_trip_through_the_magnifier(self):
        v = d.volume_dpt(329, 706, 4.0)
        s1 = panel_m_from_image_dpt(4.0)
        s2 = panel_m_from_image_dpt(4.0 - v)
        assert s2 - s1 == pytest.approx(d.max_gap_m(329, 706), rel=1e-9)

    def test_small_gap_approximation(self):
        # dD ~= g / s1^2 for small gaps
        v = d.volume_dpt(2000, 2000, 2.0)
        s1 = panel_m_from_image_dpt(2.0)
        assert v == pytest.approx(d.max_gap_m(2000, 2000) / s1**2, rel=1e-2)

    def test_monotone_in_both_pixel_pitches(self):
        ppi = torch.linspace(150, 900, 12, dtype=torch.float64)
        assert (torch.diff(d.volume_dpt(ppi, 706.0, 4.0)) < 0).all()
        assert (torch.diff(d.volume_dpt(329.0, ppi, 4.0)) < 0).all()
        far_f, _ = d.far_volume_dpt(ppi, 706.0)
        far_b, _ = d.far_volume_dpt(329.0, ppi)
        assert (torch.diff(far_f) < 0).all() and (torch.diff(far_b) < 0).all()

    def test_smaller_for_layers_farther_from_the_user(self):
        front = torch.linspace(0.5, 5.0, 10, dtype=torch.float64)
        v = d.volume_dpt(329.0, 706.0, front)
        assert (torch.diff(v) > 0).all()
        far, _ = d.far_volume_dpt(329.0, 706.0)
        assert far < float(v[0])

    def test_capped_at_infinity(self):
        assert d.volume_dpt(50, 50, 0.3) == pytest.approx(0.3)

    def test_invalid(self):
        with pytest.raises(ValueError, match="front_dpt"):
            d.volume_dpt(329, 706, -1.0)
        with pytest.raises(ValueError, match="back_dpt"):
            d.far_volume_dpt(329, 706, back_dpt=-0.5)


class TestPrototype:
    def test_matches_paper(self):
        s = d.prototype_summary()
        assert s["front_4dpt_volume_dpt"] == pytest.approx(0.66, abs=0.02)
        assert s["far_volume_dpt"] == pytest.approx(0.44, abs=0.02)
        # far: the back layer at infinity, the front g_max nearer in panel space
        assert image_dpt_from_panel_m(0.07 - s["max_gap_mm"] * 1e-3) == pytest.approx(s["far_front_dpt"])

    def test_uses_the_display(self):
        proto = prototype()
        import dataclasses

        denser = dataclasses.replace(proto, front=dataclasses.replace(proto.front, ppi=600.0))
        assert (
            d.prototype_summary(denser)["front_4dpt_volume_dpt"]
            < d.prototype_summary(proto)["front_4dpt_volume_dpt"]
        )


def test_curves_and_cli(tmp_path):
    from gazelayer.cli import main

    out = tmp_path / "d.json"
    png = tmp_path / "fig7.png"
    assert main(["evaluate", "diffraction", "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert set(data["prototype"]) >= {"front_4dpt_volume_dpt", "far_volume_dpt", "far_front_dpt"}
    assert len(data["curves"]["near"]) == 4
    assert png.stat().st_size > 10_000
