"""The compared display architectures (gazelayer.displays; paper Sec. 3.2-3.5, 5.3)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from gazelayer import displays, metrics, optics, render
from gazelayer import scene as scenes
from gazelayer.focus import Mode, ModeThresholds, ViewVolume, estimate_focus
from gazelayer.planner import LayeredStart

N_PX = 40
DISPLAY = optics.prototype().window(N_PX)


@pytest.fixture(scope="module")
def shelf():
    return scenes.builtin("shelf", N_PX)


@pytest.fixture(scope="module")
def two_planes():
    """Left half at 0.8 dpt, right half at 1.2 dpt, at the prototype's pitch; the texture is random
    at the front panel's resolution (upsampled x2), so the low-resolution front can show it sharp."""
    g = torch.Generator().manual_seed(0)
    low = torch.rand(1, 3, N_PX // 2, N_PX // 2, generator=g)
    color = F.interpolate(low, size=(N_PX, N_PX), mode="bilinear", align_corners=False)[0].clamp(0, 1)
    depth = torch.full((N_PX, N_PX), 0.8)
    depth[:, N_PX // 2 :] = 1.2
    return scenes.Scene(color, depth, DISPLAY.fov_rad, "two-planes")


def _target(focus, half_width):
    return displays.Target(focus, ViewVolume.around(focus, half_width))


def _in_unit_range(shown):
    for p in (shown.front, shown.back):
        assert float(p.min()) >= 0 and float(p.max()) <= 1 and torch.isfinite(p).all()


class TestTarget:
    def test_from_estimate_clamps_to_display(self, two_planes):
        est = estimate_focus(two_planes.depth_dpt, (0.0, 0.0), 1.0, 1.0, two_planes.fov_rad)
        assert est.near_dpt - est.far_dpt > 0.2
        narrow = optics.DisplaySpec(
            DISPLAY.front, DISPLAY.back, near_limit_dpt=est.near_dpt - 0.05, far_limit_dpt=est.far_dpt + 0.05
        )
        t = displays.Target.from_estimate(est, narrow)
        assert t.volume.near_dpt == pytest.approx(est.near_dpt - 0.05)
        assert t.volume.far_dpt == pytest.approx(est.far_dpt + 0.05)
        assert t.volume.far_dpt <= t.focus_dpt <= t.volume.near_dpt
        assert torch.equal(t.weights, est.weights)

    def test_invalid(self):
        with pytest.raises(ValueError, match="focus_dpt"):
            displays.Target(float("nan"), ViewVolume(1.0, 0.5))
        with pytest.raises(ValueError, match="volume"):
            displays.Target(1.0, (1.0, 0.5))
        with pytest.raises(ValueError, match="together"):
            displays.Target(1.0, ViewVolume(1.0, 0.5), depths_dpt=torch.ones(3))
        with pytest.raises(ValueError, match="weights"):
            displays.Target(1.0, ViewVolume(1.0, 0.5), torch.ones(3), -torch.ones(3))
        with pytest.raises(ValueError, match="estimate"):
            displays.Target.from_estimate("nope", DISPLAY)


class TestConventional:
    def test_single_plane_of_the_all_in_focus_image(self, shelf):
        shown = displays.Conventional(DISPLAY).show(shelf, _target(1.0, 0.3))
        assert shown.mode is Mode.VARIFOCAL and shown.front_dpt == shown.back_dpt == 0.5
        assert torch.equal(shown.front, torch.ones(3, 20, 20)) and torch.equal(shown.back, shelf.color)
        assert torch.allclose(shown.perceive(0.5), shelf.color, atol=1e-6)
        # seen from elsewhere, it is the disc-blurred image
        coc = optics.coc_px(0.5, 1.2, shelf.pitch_rad)
        assert torch.allclose(shown.perceive(1.2), render.disc_blur(shelf.color, coc), atol=1e-4)

    def test_pitch_mismatch(self, shelf):
        with pytest.raises(ValueError, match="pitch"):
            displays.Conventional(optics.prototype().window(2 * N_PX)).show(
                scenes.builtin("shelf", N_PX, 0.05)
            )


class TestVarifocal:
    def test_plane_at_inferred_focus_shows_ground_truth(self, shelf):
        shown = displays.Varifocal(DISPLAY).show(shelf, _target(1.1, 0.3))
        assert shown.mode is Mode.VARIFOCAL and shown.back_dpt == pytest.approx(1.1)
        truth = render.dof_image(shelf, 1.1)
        assert torch.allclose(shown.perceive(1.1), truth, atol=1e-6)

    def test_focus_clamped_to_display(self, shelf):
        shown = displays.Varifocal(DISPLAY).show(shelf, _target(7.0, 0.0))
        assert shown.back_dpt == DISPLAY.near_limit_dpt

    def test_invalid_target(self, shelf):
        with pytest.raises(ValueError, match="target"):
            displays.Varifocal(DISPLAY).show(shelf, 1.0)


class TestOurs:
    def test_modes_follow_half_width(self):
        ours = displays.Ours(DISPLAY)
        assert ours.mode_for(_target(1.0, 0.05))[0] is Mode.VARIFOCAL
        assert ours.mode_for(_target(1.0, 0.1))[0] is Mode.PANEL_ALIGNED
        assert ours.mode_for(_target(1.0, 0.3))[0] is Mode.LAYERED
        custom = displays.Ours(DISPLAY, displays.PlannerConfig(thresholds=ModeThresholds(0.2, 0.4)))
        assert custom.mode_for(_target(1.0, 0.3))[0] is Mode.PANEL_ALIGNED

    def test_varifocal_mode(self, shelf):
        shown = displays.Ours(DISPLAY).show(shelf, _target(0.9, 0.03))
        assert shown.mode is Mode.VARIFOCAL and torch.equal(shown.front, torch.ones_like(shown.front))
        assert torch.allclose(shown.perceive(0.9), render.dof_image(shelf, 0.9), atol=1e-6)

    def test_layered_mode(self, two_planes):
        # 20 iterations: judged by the accurate eye, 6 do not yet beat varifocal at the far bound
        settings = displays.NTFSettings(max_iterations=20, tol=0)
        target = _target(1.0, 0.2)
        shown = displays.Ours(DISPLAY, displays.PlannerConfig(ntf=settings)).show(two_planes, target)
        assert shown.mode is Mode.LAYERED and shown.iterations == 20
        assert shown.front_dpt == pytest.approx(1.2) and shown.back_dpt == pytest.approx(0.8)
        assert shown.front.shape == (3, 20, 20) and shown.back.shape == (3, N_PX, N_PX)
        _in_unit_range(shown)
        obj = shown.objective
        assert bool((obj[1:] <= obj[:-1] * (1 + 1e-6)).all())
        # inside the volume it beats a single plane at the volume's centre (varifocal at 1.0 dpt)
        varifocal = displays.Varifocal(DISPLAY).show(two_planes, target)
        for f in (0.8, 1.2):
            truth = render.dof_image(two_planes, f)
            assert metrics.psnr(shown.perceive(f), truth) > metrics.psnr(varifocal.perceive(f), truth)

    def test_panel_aligned_mode(self, shelf):
        ours = displays.Ours(DISPLAY, displays.PlannerConfig(panel_aligned_refine=2))
        shown = ours.show(shelf, _target(1.0, 0.1))
        assert shown.mode is Mode.PANEL_ALIGNED and shown.iterations == 2
        assert shown.front_dpt == pytest.approx(1.1) and shown.back_dpt == pytest.approx(0.9)
        _in_unit_range(shown)
        # over the two slices it fits (the layer planes) it beats a single plane at the volume's
        # centre (varifocal at 1.0 dpt)
        varifocal = displays.Varifocal(DISPLAY).show(shelf, _target(1.0, 0.1))
        err = {
            name: sum(metrics.mse255(s.perceive(f), render.dof_image(shelf, f)) for f in (0.9, 1.1))
            for name, s in (("panel_aligned", shown), ("varifocal", varifocal))
        }
        assert err["panel_aligned"] < err["varifocal"]

    def test_callback_and_timing(self, shelf):
        seen = []
        config = displays.PlannerConfig(
            ntf=displays.NTFSettings(3, 0), layered_start=LayeredStart.TRANSPARENT
        )
        shown = displays.Ours(DISPLAY, config).show(
            shelf, _target(1.0, 0.2), callback=lambda i, f, b: seen.append(i)
        )
        assert seen == [1, 2, 3] and shown.seconds > 0
        assert isinstance(displays.Ours(DISPLAY), displays.Architecture)


class TestStaticLightField:
    def test_fixed_layers(self, shelf):
        arch = displays.StaticLightField(
            DISPLAY,
            front_dpt=2.0,
            back_dpt=0.8,
            spacing_dpt=0.4,
            ntf=displays.NTFSettings(3, 0, max_views_side=7),
        )
        shown = arch.show(shelf)
        assert shown.mode is Mode.LAYERED and (shown.front_dpt, shown.back_dpt) == (2.0, 0.8)
        assert shown.iterations == 3
        _in_unit_range(shown)

    def test_invalid(self):
        with pytest.raises(ValueError, match="back_dpt"):
            displays.StaticLightField(DISPLAY, front_dpt=0.5, back_dpt=0.8)


class TestRegistry:
    def test_every_kind_builds_and_the_forced_ones_force(self, two_planes):
        cfg = displays.PlannerConfig(ntf=displays.NTFSettings(2, 0, max_views_side=5), panel_aligned_refine=1)
        target = _target(1.0, 0.2)
        for kind in displays.DisplayKind:
            arch = displays.architecture(kind, DISPLAY, cfg, static_dpt=(2.0, 0.8))
            assert isinstance(arch, displays.Architecture)
            shown = arch.show(two_planes, target)
            if kind.forced_mode is not None:
                assert shown.mode is kind.forced_mode
            assert kind.uses_target is (
                kind not in (displays.DisplayKind.CONVENTIONAL, displays.DisplayKind.STATIC_LF)
            )
        assert isinstance(displays.architecture(displays.DisplayKind.OURS, DISPLAY), displays.Ours)
        assert [k.value for k in displays.COMPARED] == ["ours", "varifocal", "static_lf", "conventional"]

    def test_invalid(self):
        with pytest.raises(ValueError, match="kind"):
            displays.architecture("static", DISPLAY)
        with pytest.raises(ValueError, match="config"):
            displays.architecture(displays.DisplayKind.OURS, DISPLAY, displays.NTFSettings())


def test_display_for_cuts_the_prototype_to_the_scene(shelf):
    d = displays.display_for(shelf)
    assert (
        d.back.n_px == N_PX
        and d.front.n_px == N_PX // 2
        and d.back.pitch_rad == pytest.approx(shelf.pitch_rad)
    )
    wide = scenes.Scene(shelf.color, shelf.depth_dpt, 0.1, "wide")
    assert displays.display_for(wide).fov_rad == 0.1


def test_front_hw_follows_display_ratio():
    assert DISPLAY.front_hw((40, 40)) == (20, 20)
    assert DISPLAY.front_hw((30, 50)) == (15, 25)
    assert math.isclose(DISPLAY.back.pitch_rad, optics.prototype().back.pitch_rad)
