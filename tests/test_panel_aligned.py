"""Panel-aligned decomposition (paper Sec. 3.5, Eq. 5-8)."""

from __future__ import annotations

import math
from fractions import Fraction

import pytest
import torch

from gazelayer.layers import LayerGeometry
from gazelayer.optics import EyeModel
from gazelayer.panel_aligned import (
    LOG_FLOOR,
    Boundary,
    log_closed_form,
    log_iterate,
    panel_aligned_closed_form,
    panel_aligned_iterate,
    panel_aligned_system,
    panel_aligned_weights,
)

PITCH = 46.0 * math.pi / 180 / 1440  # the prototype's back pitch (rad per pixel)
D1, D2 = 1.0, 0.2  # 0.8 dpt apart: a disc of 5.7 back pixels


def _fov(n_px: int) -> float:
    return n_px * PITCH


def _jacobi_coefficients(m: int) -> list[Fraction]:
    """Brute force: ``m`` Jacobi steps ``z <- (z - K z)/2 + b/2`` from zero, with ``z`` kept as exact
    polynomial coefficients of ``K`` applied to ``b``."""
    z: list[Fraction] = []
    for _ in range(m):
        new = [Fraction(0)] * (len(z) + 1)
        for l, c in enumerate(z):
            new[l] += c / 2
            new[l + 1] -= c / 2
        new[0] += Fraction(1, 2)
        z = new
    return z


class TestWeights:
    @pytest.mark.parametrize("m", range(1, 65))
    def test_eq8_sums_to_half(self, m):
        eta, zeta = panel_aligned_weights(m)
        assert eta.dtype == torch.float64 and eta.shape == zeta.shape == (math.ceil(m / 2),)
        assert abs(float((eta - zeta).sum()) - 0.5) <= 1e-12

    @pytest.mark.parametrize("m", range(1, 13))
    def test_match_brute_force_jacobi_expansion(self, m):
        coef = _jacobi_coefficients(m)
        eta, zeta = panel_aligned_weights(m)
        for k in range(1, math.ceil(m / 2) + 1):
            even = coef[2 * k - 2]
            odd = coef[2 * k - 1] if 2 * k - 1 < len(coef) else Fraction(0)
            assert float(eta[k - 1]) == pytest.approx(float(even), abs=1e-15)
            assert float(zeta[k - 1]) == pytest.approx(float(-odd), abs=1e-15)

    def test_first_orders_by_hand(self):
        # m = 1: the first step maps each slice to its panel with half intensity (Sec. 3.5)
        assert panel_aligned_weights(1)[0].tolist() == [0.5]
        assert panel_aligned_weights(1)[1].tolist() == [0.0]
        assert panel_aligned_weights(2)[0].tolist() == [0.75]
        assert panel_aligned_weights(2)[1].tolist() == [0.25]

    def test_large_order_no_overflow(self):
        eta, zeta = panel_aligned_weights(3000)
        assert torch.isfinite(eta).all() and torch.isfinite(zeta).all()
        assert abs(float((eta - zeta).sum()) - 0.5) <= 1e-12
        assert bool((eta[:-1] >= eta[1:]).all()) and 0.0 <= float(eta.min()) <= float(eta.max()) <= 1.0

    @pytest.mark.parametrize("bad", [0, -3, 2.0, True, "10"])
    def test_invalid(self, bad):
        with pytest.raises(ValueError, match="m"):
            panel_aligned_weights(bad)


def _random_logs(back: int, front: int, c: int = 2, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(c, back, back, generator=g), torch.randn(c, back, back, generator=g)


class TestClosedFormEqualsIterate:
    @pytest.mark.parametrize("boundary", list(Boundary))
    @pytest.mark.parametrize("front", [32, 16])  # matching resolutions, then the real 1:2 ratio
    def test_log_domain_m_1_to_12(self, boundary, front):
        system = panel_aligned_system((2, 32, 32), LayerGeometry(D1, D2, _fov(32)), front, boundary=boundary)
        lf, lb = _random_logs(32, front)
        for m in range(1, 13):
            a_f, a_b = log_iterate(system, lf, lb, m)
            b_f, b_b = log_closed_form(system, lf, lb, m)
            assert a_f.shape == b_f.shape == (2, front, front) and a_b.shape == b_b.shape == (2, 32, 32)
            assert float((a_f - b_f).abs().max()) <= 1e-5, m
            assert float((a_b - b_b).abs().max()) <= 1e-5, m

    def test_intensities_m_1_to_12(self):
        g = torch.Generator().manual_seed(3)
        rf, rb = torch.rand(3, 32, 32, generator=g), torch.rand(3, 32, 32, generator=g)
        for m in range(1, 13):
            for boundary in Boundary:
                it = panel_aligned_iterate(
                    rf, rb, LayerGeometry(D1, D2, _fov(32)), 32, steps=m, boundary=boundary
                )
                cf = panel_aligned_closed_form(
                    rf, rb, LayerGeometry(D1, D2, _fov(32)), 32, order=m, boundary=boundary
                )
                for a, b in zip(it, cf):
                    assert float((a - b).abs().max()) <= 1e-5

    def test_non_integer_ratio_is_approximate(self):
        # 31 back / 16 front px: AB is not shift-invariant on the front grid; the closed form uses
        # its response at the origin. Stated tolerance: 0.05 in log units on N(0, 1) inputs, m <= 12.
        system = panel_aligned_system(
            (2, 31, 31), LayerGeometry(D1, D2, _fov(31)), 16, boundary=Boundary.SYMMETRIC
        )
        lf, lb = _random_logs(31, 16)
        worst = 0.0
        for m in (1, 4, 8, 12):
            for a, b in zip(log_iterate(system, lf, lb, m), log_closed_form(system, lf, lb, m)):
                worst = max(worst, float((a - b).abs().max()))
        assert worst <= 0.05

    def test_order_one_is_square_root(self):
        g = torch.Generator().manual_seed(4)
        rf, rb = (
            torch.rand(1, 16, 16, generator=g) * 0.9 + 0.1,
            torch.rand(1, 16, 16, generator=g) * 0.9 + 0.1,
        )
        f, b = panel_aligned_closed_form(rf, rb, LayerGeometry(D1, D2, _fov(16)), 16, order=1)
        torch.testing.assert_close(f, rf.sqrt(), atol=1e-6, rtol=0)
        torch.testing.assert_close(b, rb.sqrt(), atol=1e-6, rtol=0)


class TestConsistentSystem:
    def test_large_order_recovers_known_log_patterns(self):
        g = torch.Generator().manual_seed(5)
        system = panel_aligned_system((3, 64, 64), LayerGeometry(D1, D2, _fov(64)), 32)
        xf = torch.rand(3, 32, 32, generator=g).clamp_min(0.05).log()
        xb = torch.rand(3, 64, 64, generator=g).clamp_min(0.05).log()
        tf, tb = system.render_log(xf, xb)
        rf, rb = system.render_log(*log_closed_form(system, tf, tb, 4096))
        assert float((rf - tf).abs().max()) <= 1e-3 and float((rb - tb).abs().max()) <= 1e-3
        af, ab = log_closed_form(system, tf, tb, 4096)
        # recovered up to the system's null space: (x_f + a, x_b - a) for a constant a per channel
        df, db = af - xf, ab - xb
        mf, mb = df.mean((1, 2), keepdim=True), db.mean((1, 2), keepdim=True)
        assert float((df - mf).abs().max()) <= 1e-3 and float((db - mb).abs().max()) <= 1e-3
        assert float((mf + mb).abs().max()) <= 1e-3

    def test_psnr_at_both_layers_improves_with_order(self):
        from gazelayer.metrics import psnr

        g = torch.Generator().manual_seed(6)
        system = panel_aligned_system((3, 48, 48), LayerGeometry(D1, D2, _fov(48)), 24)
        xf = torch.rand(3, 24, 24, generator=g).clamp_min(0.05).log()
        xb = torch.rand(3, 48, 48, generator=g).clamp_min(0.05).log()
        tf, tb = system.render_log(xf, xb)
        targets = (tf.exp().clamp(0, 1), tb.exp().clamp(0, 1))
        last = (-math.inf, -math.inf)
        for m in (1, 2, 4, 8, 16, 64, 256, 1024):
            seen = system.render_log(*log_closed_form(system, tf, tb, m))
            now = tuple(psnr(s.exp().clamp(0, 1), t) for s, t in zip(seen, targets))
            assert now[0] > last[0] and now[1] > last[1], (m, now, last)
            last = now
        assert min(last) > 90.0

    def test_forward_model_psnr_improves_over_first_step(self):
        from gazelayer.layers import perceive
        from gazelayer.metrics import psnr

        g = torch.Generator().manual_seed(7)
        pf = torch.rand(3, 24, 24, generator=g) * 0.8 + 0.2
        pb = torch.rand(3, 48, 48, generator=g) * 0.8 + 0.2
        fov = _fov(48)
        rf, rb = (
            perceive(pf, pb, LayerGeometry(D1, D2, fov), D1),
            perceive(pf, pb, LayerGeometry(D1, D2, fov), D2),
        )

        def quality(m):
            f, b = panel_aligned_closed_form(rf, rb, LayerGeometry(D1, D2, fov), 24, order=m)
            return psnr(perceive(f, b, LayerGeometry(D1, D2, fov), D1), rf), psnr(
                perceive(f, b, LayerGeometry(D1, D2, fov), D2), rb
            )

        q1, q4 = quality(1), quality(4)
        assert q4[0] > q1[0] + 1.0 and q4[1] > q1[1] + 1.0


class TestPublicFunctions:
    @pytest.mark.parametrize("fn", [panel_aligned_closed_form, panel_aligned_iterate])
    def test_smoke_shapes_range(self, fn):
        g = torch.Generator().manual_seed(8)
        rf, rb = torch.rand(3, 24, 32, generator=g), torch.rand(3, 24, 32, generator=g)
        f, b = fn(rf, rb, LayerGeometry(D1, D2, _fov(32)), 16)
        assert f.shape == (3, 12, 16) and b.shape == (3, 24, 32)
        assert f.dtype == b.dtype == torch.float32
        for x in (f, b):
            assert torch.isfinite(x).all() and float(x.min()) >= 0 and float(x.max()) <= 1

    @pytest.mark.parametrize("fn", [panel_aligned_closed_form, panel_aligned_iterate])
    def test_zeros_give_no_nan(self, fn):
        rf = torch.zeros(3, 16, 16)
        rb = torch.zeros(3, 16, 16)
        rb[:, 4:8] = 1.0
        f, b = fn(rf, rb, LayerGeometry(D1, D2, _fov(16)), 8)
        for x in (f, b):
            assert torch.isfinite(x).all() and float(x.min()) >= 0 and float(x.max()) <= 1
        # black everywhere: each log-pattern tends to log(floor) / 2, the floor split between layers
        f, b = fn(torch.zeros(1, 16, 16), torch.zeros(1, 16, 16), LayerGeometry(D1, D2, _fov(16)), 16)
        assert torch.isfinite(f).all() and float(f.max()) <= math.sqrt(LOG_FLOOR) * 1.01

    def test_channels_are_independent(self):
        g = torch.Generator().manual_seed(9)
        rf, rb = torch.rand(3, 16, 16, generator=g), torch.rand(3, 16, 16, generator=g)
        f, b = panel_aligned_closed_form(rf, rb, LayerGeometry(D1, D2, _fov(16)), 8)
        f1, b1 = panel_aligned_closed_form(rf[1:2], rb[1:2], LayerGeometry(D1, D2, _fov(16)), 8)
        torch.testing.assert_close(f[1:2], f1, atol=1e-6, rtol=0)
        torch.testing.assert_close(b[1:2], b1, atol=1e-6, rtol=0)

    def test_equal_distances_split_evenly(self):
        # no blur: every order gives p_f = p_b = sqrt(r) when both targets agree
        r = torch.rand(1, 16, 16, generator=torch.Generator().manual_seed(10)) * 0.9 + 0.1
        f, b = panel_aligned_closed_form(r, r, LayerGeometry(0.5, 0.5, _fov(16)), 16, order=7)
        torch.testing.assert_close(f, r.sqrt(), atol=1e-5, rtol=0)
        torch.testing.assert_close(b, r.sqrt(), atol=1e-5, rtol=0)

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            (dict(r_front=torch.rand(3, 8, 8)), "same shape|share shape"),
            (dict(r_front=torch.full((3, 16, 16), float("nan"))), "NaN"),
            (dict(r_back=torch.rand(3, 16, 16) + 1.5), r"\[0, 1\]"),
            (dict(r_back=torch.rand(16, 16)), r"\(C, H, W\)"),
            (dict(front_dpt=0.1, back_dpt=0.2), "front_dpt"),
            (dict(back_dpt=-0.1), "back_dpt"),
            (dict(fov_rad=0.0), "fov_rad"),
            (dict(front_px=32), "front_px"),
            (dict(front_px=2.5), "front_px"),
            (dict(pupil_m=-1.0), "pupil_m"),
            (dict(boundary="circular"), "boundary"),
            (dict(floor=0.0), "floor"),
        ],
    )
    def test_invalid_input(self, kwargs, match):
        args = dict(
            r_front=torch.rand(3, 16, 16),
            r_back=torch.rand(3, 16, 16),
            front_dpt=D1,
            back_dpt=D2,
            fov_rad=_fov(16),
            front_px=8,
        )
        args.update(kwargs)

        def geometry(a):
            eye = EyeModel(a.pop("pupil_m")) if "pupil_m" in a else EyeModel()
            return LayerGeometry(a.pop("front_dpt"), a.pop("back_dpt"), a.pop("fov_rad"), eye)

        for fn in (panel_aligned_closed_form, panel_aligned_iterate):
            with pytest.raises(ValueError, match=match):
                a = dict(args)
                fn(geometry=geometry(a), **a)

    def test_invalid_order_and_steps(self):
        r = torch.rand(1, 8, 8)
        with pytest.raises(ValueError, match="order"):
            panel_aligned_closed_form(r, r, LayerGeometry(D1, D2, _fov(8)), 4, order=0)
        with pytest.raises(ValueError, match="steps"):
            panel_aligned_iterate(r, r, LayerGeometry(D1, D2, _fov(8)), 4, steps=-1)

    def test_clamped_steps_stay_in_range(self):
        g = torch.Generator().manual_seed(11)
        rf, rb = torch.rand(1, 16, 16, generator=g), torch.rand(1, 16, 16, generator=g)
        f, b = panel_aligned_iterate(rf, rb, LayerGeometry(D1, D2, _fov(16)), 8, steps=6, clamp_steps=True)
        assert float(f.min()) >= LOG_FLOOR * 0.999 and float(b.min()) >= LOG_FLOOR * 0.999

    def test_does_not_modify_inputs(self):
        rf, rb = torch.rand(1, 16, 16), torch.rand(1, 16, 16)
        cf, cb = rf.clone(), rb.clone()
        panel_aligned_closed_form(rf, rb, LayerGeometry(D1, D2, _fov(16)), 8)
        assert torch.equal(rf, cf) and torch.equal(rb, cb)


class TestOperatorCache:
    """Systems built once (issue 28): a cached system gives bit-identical patterns."""

    def _targets(self, n=32, seed=11):
        g = torch.Generator().manual_seed(seed)
        return 0.05 + 0.9 * torch.rand(3, n, n, generator=g), 0.05 + 0.9 * torch.rand(3, n, n, generator=g)

    def test_cached_system_is_reused_and_bit_identical(self):
        from gazelayer.opcache import OperatorCache

        r_front, r_back = self._targets()
        geo = LayerGeometry(D1, D2, _fov(32))
        fresh = panel_aligned_closed_form(r_front, r_back, geo, 16)
        cache = OperatorCache()
        first = panel_aligned_closed_form(r_front, r_back, geo, 16, operators=cache)
        second = panel_aligned_closed_form(r_front, r_back, geo, 16, operators=cache)
        for a, b, c in zip(fresh, first, second):
            assert torch.equal(a, b) and torch.equal(a, c)
        assert cache.stats.misses == 1 and cache.stats.hits == 1 and len(cache) == 1
        system = panel_aligned_system((3, 32, 32), geo, 16, operators=cache)
        assert system is panel_aligned_system(
            (3, 32, 32), LayerGeometry(D1, D2, _fov(32)), 16, operators=cache
        )
        assert "spectra_dct" in {k[0] for k in system._memo if isinstance(k, tuple)}  # spectra kept on it
        # another geometry (another disc) or grid is another system
        other = panel_aligned_system((3, 32, 32), LayerGeometry(D1, 0.5, _fov(32)), 16, operators=cache)
        assert other is not system and len(cache) == 2
        assert panel_aligned_system((1, 32, 32), geo, 16, operators=cache) is not system

    def test_bad_cache(self):
        r_front, r_back = self._targets()
        with pytest.raises(ValueError, match="operators"):
            panel_aligned_closed_form(r_front, r_back, LayerGeometry(D1, D2, _fov(32)), 16, operators={})

    def test_planner_with_cache_is_bit_identical(self):
        """``planner.run`` of a panel-aligned plan, and of a layered one from the closed form,
        gives the same patterns bit for bit with a cache (cold and warm) as without."""
        from gazelayer import optics, planner
        from gazelayer.focus import Mode, ViewVolume
        from gazelayer.opcache import OperatorCache
        from gazelayer.scene import named

        display = optics.prototype().window(24)
        scene = named("shelf", 24)
        cache = OperatorCache()
        for mode, start, volume in (
            (Mode.PANEL_ALIGNED, planner.LayeredStart.VARIFOCAL_THEN_BEST, ViewVolume(1.2, 1.0)),
            (Mode.LAYERED, planner.LayeredStart.CLOSED_FORM, ViewVolume(1.4, 1.0)),
        ):
            config = planner.PlannerConfig(layered_start=start, ntf=planner.NTFSettings(max_iterations=3))
            plan = planner.Planner(display, config).plan(planner.Target(1.1, volume))
            assert plan.mode is mode
            ref = list(planner.steps(plan, scene))
            for _ in range(2):  # cold, then warm
                got = list(planner.steps(plan, scene, operators=cache))
                assert len(got) == len(ref)
                for a, b in zip(ref, got):
                    assert torch.equal(a.front, b.front) and torch.equal(a.back, b.back)
            last = planner.run(plan, scene, operators=cache)
            assert torch.equal(last.front, ref[-1].front) and torch.equal(last.back, ref[-1].back)
        assert cache.stats.hits >= 4 and len(cache) == 2
        with pytest.raises(ValueError, match="operators"):
            planner.steps(plan, scene, operators="cache")


@pytest.mark.parametrize(
    "front, back, diameter",
    [
        ((8, 8), (16, 16), 3.3),
        ((6, 10), (18, 20), 5.7),
        ((9, 7), (18, 21), 1.0),
        ((5, 5), (5, 5), 2.0),
        ((7, 9), (14, 18), 0.0),
    ],
)
def test_ab_transfer_in_closed_form_equals_impulse_response(front, back, diameter):
    """For an integer ratio the transfer function of ``AB = D C^2 U`` is summed over the aliases
    of each front frequency (no operator applied); it equals ``AB``'s response to the pixel at
    the origin, and the disc's half matches ``optics.disc_transfer``."""
    from gazelayer.panel_aligned.operators import PanelAlignedSystem

    system = PanelAlignedSystem((1, *front), (1, *back), diameter, Boundary.CIRCULAR)
    c_hat, t_hat = system.transfer64()
    c_ref, t_ref = system._transfer64_impulse()
    assert torch.equal(c_hat, c_ref) and t_hat.shape == t_ref.shape == (front[0], front[1] // 2 + 1)
    torch.testing.assert_close(t_hat, t_ref, atol=1e-13, rtol=0)
