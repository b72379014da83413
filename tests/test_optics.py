"""gazelayer.optics: the eye, the panels, the magnifier (paper Sec. 3.3, 3.4 Eq. 1, 4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gazelayer import optics
from gazelayer.optics import DisplaySpec, EyeModel, PanelSpec

FAST = settings(max_examples=50, deadline=None)


class TestEyeModel:
    def test_defaults_are_the_papers(self):
        eye = EyeModel()
        assert eye.pupil_m == 4e-3 and eye.lens_retina_m == 17e-3

    @pytest.mark.parametrize(
        "kw",
        [
            {"pupil_m": 0.0},
            {"pupil_m": -1e-3},
            {"lens_retina_m": float("nan")},
            {"pupil_m": True},
            {"pupil_m": "4mm"},
        ],
    )
    def test_invalid(self, kw):
        name = next(iter(kw))
        with pytest.raises(ValueError, match=name):
            EyeModel(**kw)


class TestPanelSpec:
    def test_pitch_and_physical_size(self):
        p = PanelSpec(1440, math.radians(46), 120.0, 706.0)
        assert p.pitch_rad == pytest.approx(math.radians(46) / 1440)
        assert p.pixel_pitch_m == pytest.approx(0.0254 / 706)
        assert p.width_m == pytest.approx(1440 * 0.0254 / 706)

    def test_window_keeps_pitch(self):
        p = PanelSpec(1440, math.radians(46), 120.0, 706.0)
        w = p.window(64)
        assert w.n_px == 64 and w.pitch_rad == pytest.approx(p.pitch_rad, rel=1e-12)

    def test_numpy_integers_accepted(self):
        assert PanelSpec(np.int64(8), 0.1, 60.0, 300.0).n_px == 8

    @pytest.mark.parametrize(
        "kw,name",
        [
            ({"n_px": 0}, "n_px"),
            ({"n_px": 2.5}, "n_px"),
            ({"n_px": True}, "n_px"),
            ({"fov_rad": -0.1}, "fov_rad"),
            ({"refresh_hz": float("inf")}, "refresh_hz"),
            ({"ppi": 0}, "ppi"),
        ],
    )
    def test_invalid(self, kw, name):
        args = {"n_px": 8, "fov_rad": 0.1, "refresh_hz": 60.0, "ppi": 300.0} | kw
        with pytest.raises(ValueError, match=name):
            PanelSpec(**args)


class TestDisplaySpec:
    def test_prototype_is_sec4(self):
        d = optics.prototype()
        assert (d.back.n_px, d.front.n_px) == (1440, 720)
        assert (d.back.refresh_hz, d.front.refresh_hz) == (120.0, 60.0)
        assert (d.back.ppi, d.front.ppi) == (706.0, 329.0)
        assert d.fov_rad == pytest.approx(math.radians(46))
        assert d.front.fov_rad == d.back.fov_rad
        assert d.magnifier_f_m == 0.07 and d.travel_time_s == 1.0
        assert d.far_limit_dpt == 0.0 and d.near_limit_dpt >= 3.0
        assert d.eye == EyeModel()

    def test_window_keeps_pitches_and_ratio(self):
        d = optics.prototype()
        w = d.window(64)
        assert w.back.n_px == 64 and w.front.n_px == 32
        assert w.back.pitch_rad == pytest.approx(d.back.pitch_rad)
        assert w.front.pitch_rad == pytest.approx(d.front.pitch_rad)
        assert (w.near_limit_dpt, w.far_limit_dpt) == (d.near_limit_dpt, d.far_limit_dpt)

    @pytest.mark.parametrize(
        "kw,match",
        [
            ({"near_limit_dpt": 1.0, "far_limit_dpt": 2.0}, "far_limit_dpt"),
            ({"far_limit_dpt": -0.5}, "far_limit_dpt"),
            ({"near_limit_dpt": float("inf")}, "near_limit_dpt"),
            ({"magnifier_f_m": 0.0}, "magnifier_f_m"),
            ({"travel_time_s": -1.0}, "travel_time_s"),
        ],
    )
    def test_invalid(self, kw, match):
        p = optics.prototype()
        with pytest.raises(ValueError, match=match):
            DisplaySpec(p.front, p.back, **kw)


class TestPixelCentres:
    def test_centred_grid(self):
        x = optics.pixel_centres_rad(4, 0.4, dtype=torch.float64)
        torch.testing.assert_close(x, torch.tensor([-0.15, -0.05, 0.05, 0.15], dtype=torch.float64))

    def test_invalid(self):
        with pytest.raises(ValueError, match="n_px"):
            optics.pixel_centres_rad(0, 0.1)
        with pytest.raises(ValueError, match="fov_rad"):
            optics.pixel_centres_rad(4, 0.0)


class TestCoC:
    def test_zero_at_focus(self):
        assert optics.coc_rad(2.0, 2.0) == 0.0
        assert optics.coc_px(1.3, 1.3, 1e-3) == 0.0

    def test_closed_form(self):
        assert optics.coc_rad(3.0, 1.0, pupil_m=4e-3) == pytest.approx(8e-3)
        assert optics.coc_px(3.0, 1.0, pitch_rad=1e-3) == pytest.approx(8.0)

    @FAST
    @given(st.floats(0, 10), st.floats(0, 10), st.floats(0.1, 5))
    def test_linear_in_defocus(self, focus, delta, scale):
        a = optics.coc_rad(focus + delta, focus)
        b = optics.coc_rad(focus + scale * delta, focus)
        assert b == pytest.approx(scale * a, rel=1e-9, abs=1e-15)
        assert optics.coc_rad(focus - delta, focus) == pytest.approx(a, rel=1e-9, abs=1e-15)

    def test_batch(self):
        d = torch.tensor([0.0, 1.0, 2.0, 4.0])
        torch.testing.assert_close(optics.coc_rad(d, 2.0), 4e-3 * torch.tensor([2.0, 1.0, 0.0, 2.0]))

    def test_invalid_pitch(self):
        with pytest.raises(ValueError, match="pitch_rad"):
            optics.coc_px(1.0, 2.0, 0.0)


class TestPupilViews:
    def test_eq1(self):
        assert optics.n_pupil_views(0.0) == 1
        assert optics.n_pupil_views(1.0) == 4
        assert optics.n_pupil_views(2.5) == 25
        assert optics.n_pupil_views(0.3) == 1

    def test_side_is_odd_and_covers_twice_the_coc(self):
        for c in (0.0, 0.4, 1.0, 2.2, 7.5):
            n = optics.pupil_side(c)
            assert n % 2 == 1 and n >= 2 * c

    def test_offsets_inside_disc_and_symmetric(self):
        u = optics.pupil_offsets_m(9, 4e-3, dtype=torch.float64)
        assert (u.norm(dim=1) <= 2e-3 + 1e-12).all()
        key = lambda t: sorted(map(tuple, t.round(decimals=12).tolist()))  # noqa: E731
        assert key(u) == key(-u) == key(u.flip(1))

    def test_invalid(self):
        for f in (optics.n_pupil_views, optics.pupil_side):
            with pytest.raises(ValueError, match="max_coc_px"):
                f(-1.0)
        with pytest.raises(ValueError, match="n_side"):
            optics.pupil_offsets_m(0)


class TestDiscKernel:
    def test_identity_at_zero(self):
        torch.testing.assert_close(optics.disc_kernel(0.0), torch.ones(1, 1))

    @pytest.mark.parametrize("d", [1.0, 3.0, 6.4])
    def test_normalised_and_symmetric(self, d):
        k = optics.disc_kernel(d, dtype=torch.float64)
        assert k.shape[0] % 2 == 1 and k.sum().item() == pytest.approx(1.0)
        torch.testing.assert_close(k, k.flip(0))
        torch.testing.assert_close(k, k.T)

    def test_invalid(self):
        with pytest.raises(ValueError, match="diameter_px"):
            optics.disc_kernel(float("nan"))


class TestTrueDisc:
    def test_disc_mtf_is_the_closed_form(self):
        from scipy.special import j1

        for rho, c in ((0.3, 2.0), (0.19, 0.4), (0.05, 20.0), (0.31, 1.2)):
            x = math.pi * rho * c
            assert optics.disc_mtf(rho, c) == pytest.approx(2 * j1(x) / x, abs=2e-6)
        assert optics.disc_mtf(0.3, 0.0) == 1.0
        assert optics.disc_mtf(0.0, 5.0) == 1.0
        t = optics.disc_mtf(torch.tensor([0.1, 0.2]), 3.0)
        assert isinstance(t, torch.Tensor) and t.shape == (2,)

    @pytest.mark.parametrize("n", [7, 16, 33, 288])
    def test_frequencies_exact_in_band_smooth_beyond(self, n):
        f = torch.fft.fftfreq(n, dtype=torch.float64)
        even, odd = optics.transfer_frequencies(n)
        band = f.abs() <= optics.EXACT_BAND_CPP
        torch.testing.assert_close(even[band], f[band].abs())
        torch.testing.assert_close(odd[band], f[band])
        assert float(even.max()) <= 0.4 + 1e-12 and float((even - f.abs()).max()) <= 1e-12
        torch.testing.assert_close(even, optics.transfer_frequencies(n)[0].flip(0).roll(1))  # even
        torch.testing.assert_close(odd, -odd.flip(0).roll(1))  # odd
        half_even, half_odd = optics.transfer_frequencies(n, half=True)
        torch.testing.assert_close(half_even, even[: n // 2 + 1].abs())
        if n % 2 == 0:  # the Nyquist bin: real phase, the plateau of the even warp
            assert float(odd[n // 2]) == 0.0 and float(even[n // 2]) == pytest.approx(0.4, abs=1e-12)

    def test_warp_is_smooth_at_nyquist(self):
        # the even warp's slope and the odd warp vanish towards Nyquist (C-infinity plateau)
        f = torch.linspace(0.0, 0.5, 2001, dtype=torch.float64)
        even, odd = optics.transfer_frequencies(4000, half=True)
        slope = torch.diff(even) * 4000
        assert float(slope[:600].min()) == pytest.approx(1.0) and float(slope[-20:].abs().max()) < 1e-6
        assert float(odd[-20:].abs().max()) < 1e-6
        assert f.shape == (2001,)

    def test_disc_transfer(self):
        tf = optics.disc_transfer((40, 48), 2.5, dtype=torch.float64)
        assert tf.shape == (40, 25)
        fy = torch.fft.fftfreq(40, dtype=torch.float64)[:, None]
        fx = torch.fft.rfftfreq(48, dtype=torch.float64)[None, :]
        band = (fy.abs() <= 0.3) & (fx.abs() <= 0.3)
        ref = optics.disc_mtf(torch.sqrt(fy**2 + fx**2), 2.5).expand(40, 25)
        torch.testing.assert_close(tf[band], ref[band], atol=2e-6, rtol=0)
        assert torch.equal(optics.disc_transfer((8, 8), 0.0), torch.ones(8, 5))
        ell = optics.disc_transfer((40, 48), (2.0, 4.0), half=False, dtype=torch.float64)
        assert ell.shape == (40, 48) and float(ell[0, 5]) < float(ell[5, 0])  # wider along x
        with pytest.raises(ValueError, match="diameter_px"):
            optics.disc_transfer((8, 8), -1.0)

    def test_computed_once_and_handed_out_as_copies(self):
        """The cells and the warped frequencies are computed once per size; a caller that writes
        into what it got changes nothing for the next one."""
        cells = optics.pupil_cells(4)
        want = cells.area.clone()
        cells.area[0] = 5.0
        assert torch.equal(optics.pupil_cells(4).area, want)
        even, odd = optics.transfer_frequencies(12, half=True)
        ref = even.clone()
        even.zero_()
        assert torch.equal(optics.transfer_frequencies(12, half=True)[0], ref)
        assert optics.transfer_frequencies(12)[0].shape == (12,)  # full and half kept apart

    @pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
    def test_pupil_cells_partition_the_disc(self, n):
        cells = optics.pupil_cells(n)
        assert len(cells) <= n * n and float(cells.area.sum()) == pytest.approx(1.0, abs=1e-12)
        assert float((cells.centre_x**2 + cells.centre_y**2).max()) < 0.25
        # the disc's moments: mean 0, E[x^2] = E[y^2] = r^2 / 4 = 1/16
        for c, w in ((cells.centre_x, cells.width_x), (cells.centre_y, cells.width_y)):
            assert float((cells.area * c).sum()) == pytest.approx(0.0, abs=1e-12)
            assert float((cells.area * (c**2 + w**2 / 12)).sum()) == pytest.approx(1 / 16, abs=1e-12)
        key = lambda a, b: sorted(zip(a.round(decimals=9).tolist(), b.round(decimals=9).tolist()))  # noqa: E731
        assert key(cells.centre_x, cells.centre_y) == key(-cells.centre_x, -cells.centre_y)
        if len(cells) == n * n:  # nothing merged: also symmetric under swapping x and y
            assert key(cells.centre_x, cells.centre_y) == key(cells.centre_y, cells.centre_x)
        whole = 1 / n**2 / (math.pi / 4)
        assert float(cells.area.min()) >= 0.35 * whole  # slivers merged
        assert len(optics.pupil_cells(4)) == 12 and len(optics.pupil_cells(3)) == 9
        with pytest.raises(ValueError, match="n_side"):
            optics.pupil_cells(0)

    def test_fft_helpers(self):
        assert optics.fft_length(1) == 1 and optics.fft_length(128) == 128 and optics.fft_length(720) == 720
        # no 3^3, no 5^2: 100 = 2^2 5^2 and 108 = 2^2 3^3 are skipped, 125 -> 128, 729 and 750 -> 768
        assert optics.fft_length(97) == 120 and optics.fft_length(125) == 128
        assert optics.fft_length(729) == 768 and optics.fft_length(1441) == 1536
        for n in range(1, 400):
            m = optics.fft_length(n)
            assert m >= n and all(optics.fft_length(k) == m for k in range(n, m + 1))
        assert optics.blur_margin_px(0.0) == optics.FFT_MARGIN_PX
        assert optics.blur_margin_px(3.1) == 2 + optics.FFT_MARGIN_PX


class TestMagnifier:
    @FAST
    @given(st.floats(0.0, 20.0), st.floats(0.02, 0.2))
    def test_round_trip_from_dpt(self, dpt, f):
        s = optics.panel_m_from_image_dpt(dpt, f)
        assert 0 < s <= f * (1 + 1e-12)
        assert optics.image_dpt_from_panel_m(s, f) == pytest.approx(dpt, rel=1e-9, abs=1e-9)

    @FAST
    @given(st.floats(0.05, 1.0))
    def test_round_trip_from_distance(self, frac):
        f = 0.07
        s = frac * f
        assert optics.panel_m_from_image_dpt(optics.image_dpt_from_panel_m(s, f), f) == pytest.approx(
            s, rel=1e-9
        )

    def test_closed_form(self):
        assert optics.image_dpt_from_panel_m(0.07, 0.07) == pytest.approx(0.0, abs=1e-12)
        assert optics.image_dpt_from_panel_m(0.05, 0.07) == pytest.approx(20 - 1 / 0.07)

    def test_batch(self):
        d = torch.tensor([0.0, 1.0, 4.0], dtype=torch.float64)
        s = optics.panel_m_from_image_dpt(d)
        torch.testing.assert_close(optics.image_dpt_from_panel_m(s), d)

    @pytest.mark.parametrize("s", [0.0, -0.01, 0.08, float("nan")])
    def test_invalid_distance(self, s):
        with pytest.raises(ValueError, match="panel_m"):
            optics.image_dpt_from_panel_m(s, 0.07)

    @pytest.mark.parametrize("d", [-0.1, float("inf")])
    def test_invalid_dpt(self, d):
        with pytest.raises(ValueError, match="image_dpt"):
            optics.panel_m_from_image_dpt(d)


class TestVirtualImageFov:
    def test_closed_form_from_the_lens(self):
        w, f = 0.05, 0.07
        for dpt in (0.0, 1.0, 4.0):
            s = 1 / (dpt + 1 / f)
            assert optics.virtual_image_fov_rad(w, dpt, f) == pytest.approx(2 * math.atan(w / 2 / s))

    def test_infinity_independent_of_eye_relief(self):
        a = optics.virtual_image_fov_rad(0.05, 0.0, 0.07, eye_relief_m=0.0)
        b = optics.virtual_image_fov_rad(0.05, 0.0, 0.07, eye_relief_m=0.02)
        assert a == pytest.approx(b) == pytest.approx(2 * math.atan(0.05 / 2 / 0.07))

    def test_changes_as_panel_moves(self):
        sizes = [optics.virtual_image_fov_rad(0.05, d, 0.07) for d in (0.0, 1.0, 2.0, 5.0)]
        assert all(a < b for a, b in zip(sizes, sizes[1:]))  # nearer image: larger angle

    def test_invalid(self):
        with pytest.raises(ValueError, match="panel_width_m"):
            optics.virtual_image_fov_rad(0.0, 1.0)
        with pytest.raises(ValueError, match="eye_relief_m"):
            optics.virtual_image_fov_rad(0.05, 1.0, eye_relief_m=-0.01)
        with pytest.raises(ValueError, match="image_dpt"):
            optics.virtual_image_fov_rad(0.05, -1.0)
