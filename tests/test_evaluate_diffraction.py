import dataclasses
import json

import pytest
import torch

from gazelayer import planner
from gazelayer.evaluate import diffraction as d
from gazelayer.focus import Mode, ViewVolume
from gazelayer.optics import image_dpt_from_panel_m, panel_m_from_image_dpt, prototype
from gazelayer.planner import diffraction_cut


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
    def test_far_front_is_the_gap_in_front_of_infinity(self):
        s = d.prototype_summary()
        # far: the back layer at infinity (the focal plane), the front g_max nearer in panel space
        assert image_dpt_from_panel_m(0.07 - s["max_gap_mm"] * 1e-3) == pytest.approx(s["far_front_dpt"])
        assert s["far_volume_dpt"] == pytest.approx(s["far_front_dpt"])

    def test_uses_the_display(self):
        proto = prototype()
        denser = dataclasses.replace(proto, front=dataclasses.replace(proto.front, ppi=600.0))
        assert (
            d.prototype_summary(denser)["front_4dpt_volume_dpt"]
            < d.prototype_summary(proto)["front_4dpt_volume_dpt"]
        )


class TestSensitivity:
    def test_one_constant_at_a_time(self):
        rows = d.sensitivity()
        assert [r["parameter"] for r in rows if r["default"]] == [
            "lobe_factor",
            "fill_factor",
            "wavelength_m",
        ]
        base = next(r for r in rows if r["default"])
        for r in rows:
            assert (r["front_4dpt_volume_dpt"] == base["front_4dpt_volume_dpt"]) == r["default"]

    def test_directions(self):
        """A wider lobe, a smaller aperture or a longer wavelength diffracts more: a smaller gap and
        volume; the gap is inversely proportional to lobe * wavelength / fill."""
        rows = {(r["parameter"], r["value"]): r for r in d.sensitivity()}
        g = {k: r["max_gap_mm"] for k, r in rows.items()}
        assert g[("lobe_factor", 2.0)] == pytest.approx(g[("lobe_factor", 2.44)] * 2.44 / 2.0)
        assert g[("fill_factor", 0.8)] == pytest.approx(g[("fill_factor", 1.0)] * 0.8)
        assert g[("wavelength_m", 650e-9)] == pytest.approx(g[("wavelength_m", 550e-9)] * 550 / 650)
        v = {k: r["far_volume_dpt"] for k, r in rows.items()}
        assert v[("lobe_factor", 1.22)] > v[("lobe_factor", 2.0)] > v[("lobe_factor", 2.44)]
        assert v[("fill_factor", 1.0)] > v[("fill_factor", 0.8)] > v[("fill_factor", 0.6)]
        assert v[("wavelength_m", 450e-9)] > v[("wavelength_m", 550e-9)] > v[("wavelength_m", 650e-9)]


class TestPlannerClamp:
    """The planner's diffraction limit (PlannerConfig.max_gap_m) against this module's model."""

    GAP = d.max_gap_m(329, 706)

    def test_cut_volume_spans_the_gap(self):
        v = diffraction_cut(ViewVolume(3.0, 1.0), 2.0, 0.07, self.GAP)
        assert v.far_dpt >= 1.0 and v.near_dpt <= 3.0
        assert v.near_dpt - v.far_dpt == pytest.approx(d.volume_dpt(329, 706, v.near_dpt), abs=1e-9)
        assert v.center_dpt == pytest.approx(2.0, abs=0.01)  # centred on the focus without U

    def test_small_volume_untouched(self):
        vol = ViewVolume(2.2, 2.0)
        assert diffraction_cut(vol, 2.1, 0.07, self.GAP) is vol

    def test_weights_choose_the_window(self):
        depths = torch.tensor([1.1, 1.2, 2.8, 2.9])
        heavy_near = torch.tensor([0.05, 0.05, 0.45, 0.45])
        v = diffraction_cut(ViewVolume(3.0, 1.0), 2.0, 0.07, self.GAP, depths, heavy_near)
        assert v.far_dpt <= 2.8 and v.near_dpt >= 2.9
        v = diffraction_cut(ViewVolume(3.0, 1.0), 2.0, 0.07, self.GAP, depths, heavy_near.flip(0))
        assert v.far_dpt <= 1.1 and v.near_dpt >= 1.2

    def test_the_plan_is_cut_before_the_mode(self):
        display = prototype().window(16)
        target = planner.Target(2.0, ViewVolume(3.0, 1.0))
        free = planner.Planner(display).plan(target)
        cut = planner.Planner(display, planner.PlannerConfig(max_gap_m=self.GAP)).plan(target)
        assert free.volume == ViewVolume(3.0, 1.0) and free.mode is Mode.LAYERED
        assert (
            cut.volume.near_dpt - cut.volume.far_dpt < 0.7 and cut.stack_dpt.numel() < free.stack_dpt.numel()
        )
        tiny = planner.Planner(display, planner.PlannerConfig(max_gap_m=1e-5)).plan(target)
        assert tiny.mode is Mode.VARIFOCAL  # a 10-micron gap leaves no two-layer volume
        with pytest.raises(ValueError, match="max_gap_m"):
            planner.PlannerConfig(max_gap_m=-1.0)


def test_curves_and_cli(tmp_path):
    from gazelayer.cli import main

    out = tmp_path / "d.json"
    png = tmp_path / "fig7.png"
    assert main(["evaluate", "diffraction", "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert set(data["prototype"]) >= {"front_4dpt_volume_dpt", "far_volume_dpt", "far_front_dpt"}
    assert len(data["curves"]["near"]) == 4 and data["calibrated"] is True
    assert len(data["sensitivity"]) == 9
    assert png.stat().st_size > 10_000
