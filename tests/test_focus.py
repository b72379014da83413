"""gazelayer.focus: the focus interval (Sec. 3.1), view volume and mode (Sec. 3.2)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gazelayer import optics
from gazelayer.focus import (
    DEPTH_QUANTUM_DPT,
    FocusEstimate,
    FocusSource,
    Mode,
    ModeThresholds,
    ViewVolume,
    choose_mode,
    estimate_focus,
    gaze_set,
    joint_depth_dpt,
    scene_range_estimate,
    vergence_set,
)
from gazelayer.tracking import uncertainty_dpt

FAST = settings(max_examples=50, deadline=None)
PITCH = math.radians(46) / 1440  # the prototype's back-panel pitch
N = 48
FOV = PITCH * N  # 48 px window, about 1.5 deg


def two_planes(n=N, near=3.0, far=1.0):
    d = torch.full((n, n), far)
    d[:, n // 2 :] = near
    return d


def mass_in(est: FocusEstimate, lo: float, hi: float) -> float:
    d = est.depths_dpt.double()
    w = est.weights.double()
    return float(w[(d >= lo - 1e-6) & (d <= hi + 1e-6)].sum() / w.sum())


def reference_w(depth, gaze, accuracy_deg, fov, q=DEPTH_QUANTUM_DPT):
    """Brute force over the whole map in numpy: W of Sec. 3.1 as {bin: weight}."""
    d = np.asarray(depth, dtype=np.float64)
    h, w = d.shape
    pitch = fov / w
    xs = (np.arange(w) + 0.5 - w / 2) * pitch
    ys = (np.arange(h) + 0.5 - h / 2) * pitch
    r2 = (ys[:, None] - gaze[1]) ** 2 + (xs[None, :] - gaze[0]) ** 2
    sigma = math.radians(accuracy_deg)
    inside = r2 <= sigma**2 * (1 + 1e-12)
    ci = min(w - 1, max(0, math.floor(gaze[0] / pitch + w / 2)))
    ri = min(h - 1, max(0, math.floor(gaze[1] / pitch + h / 2)))
    inside[ri, ci] = True
    out: dict[int, float] = {}
    r2in = r2[inside]
    for k, wt in zip(np.round(d[inside] / q).astype(int), np.exp(-0.5 * (r2in - r2in.min()) / sigma**2)):
        out[int(k)] = out.get(int(k), 0.0) + float(wt)
    total = sum(out.values())
    return {k: v / total for k, v in out.items()}


class TestVergenceSet:
    def test_gaussian_on_the_range(self):
        d, w = vergence_set(2.0, 0.3)
        assert float(d.min()) == pytest.approx(1.7) and float(d.max()) == pytest.approx(2.3)
        torch.testing.assert_close(torch.diff(d), torch.full((d.numel() - 1,), 0.01, dtype=torch.float64))
        ref = torch.exp(-0.5 * ((d - 2.0) / 0.3) ** 2)
        torch.testing.assert_close(w, ref / ref.sum())
        assert float(w.sum()) == pytest.approx(1.0)

    def test_stops_at_infinity(self):
        d, w = vergence_set(0.1, 0.3)
        assert float(d.min()) == 0.0 and float(d.max()) == pytest.approx(0.4)

    def test_narrower_than_a_bin(self):
        d, w = vergence_set(1.234, 0.001)
        assert d.tolist() == [1.23] and w.tolist() == [1.0]

    @pytest.mark.parametrize(
        "args,name",
        [
            ((-0.1, 0.3), "vergence_dpt"),
            ((float("nan"), 0.3), "vergence_dpt"),
            ((1.0, 0.0), "eps_dpt"),
            ((1.0, -1.0), "eps_dpt"),
        ],
    )
    def test_invalid(self, args, name):
        with pytest.raises(ValueError, match=name):
            vergence_set(*args)


class TestGazeSet:
    def test_flat_wall_is_one_depth(self):
        d, w = gaze_set(torch.full((N, N), 2.0), (0.0, 0.0), 0.5, FOV)
        assert d.tolist() == [2.0] and w.tolist() == [1.0]

    @pytest.mark.parametrize(
        "gaze,acc",
        [((0.0, 0.0), 0.3), ((0.004, -0.006), 0.5), ((-0.0125, 0.0125), 0.4), ((0.001, 0.002), 1e-4)],
    )
    def test_matches_brute_force(self, gaze, acc):
        g = torch.Generator().manual_seed(0)
        depth = torch.randint(0, 40, (N, N), generator=g).float() / 10  # many equal depths
        d, w = gaze_set(depth, gaze, acc, FOV)
        ref = reference_w(depth.numpy(), gaze, acc, FOV)
        assert sorted(ref) == [round(x * 100) for x in d.tolist()]
        torch.testing.assert_close(w, torch.tensor([ref[k] for k in sorted(ref)], dtype=torch.float64))

    def test_cone_excludes_far_pixels(self):
        depth = torch.full((N, N), 1.0)
        depth[0, 0] = 4.0  # a corner, far outside a 0.2 deg cone at the centre
        d, _ = gaze_set(depth, (0.0, 0.0), 0.2, FOV)
        assert d.tolist() == [1.0]

    def test_equal_depths_accumulate(self):
        # 3 px at 1 dpt, 1 px at 3 dpt, all at the same distance from the gaze point -> 3:1
        depth = torch.full((2, 2), 1.0)
        depth[1, 1] = 3.0
        d, w = gaze_set(depth, (0.0, 0.0), math.degrees(2 * FOV), FOV)
        assert d.tolist() == [1.0, 3.0]
        torch.testing.assert_close(w, torch.tensor([0.75, 0.25], dtype=torch.float64))

    def test_real_world_nearer_surface_wins(self):
        virtual = torch.full((N, N), 0.5)
        real = torch.full((N, N), 0.25)
        real[:, : N // 2] = 2.0
        d, _ = gaze_set(virtual, (-FOV / 4, 0.0), 0.1, FOV, real_depth_dpt=real)
        assert d.tolist() == [2.0]
        d, _ = gaze_set(virtual, (FOV / 4, 0.0), 0.1, FOV, real_depth_dpt=real)
        assert d.tolist() == [0.5]


class TestJointDepth:
    def test_nearer_per_pixel(self):
        a = torch.tensor([[1.0, 3.0]])
        b = torch.tensor([[2.0, 0.0]])
        torch.testing.assert_close(joint_depth_dpt(a, b), torch.tensor([[2.0, 3.0]]))
        assert joint_depth_dpt(a) is a

    def test_shape_mismatch(self):
        with pytest.raises(ValueError, match="real_depth_dpt"):
            joint_depth_dpt(torch.ones(4, 4), torch.ones(4, 5))


class TestEstimateFocus:
    def test_flat_wall_with_vergence(self):
        est = estimate_focus(torch.full((N, N), 2.0), (0.0, 0.0), 2.0, 0.5, FOV)
        assert est.source is FocusSource.BOTH
        assert est.far_dpt <= 2.0 <= est.near_dpt and est.near_dpt - est.far_dpt <= 0.02
        assert est.focus_dpt == pytest.approx(2.0)
        assert choose_mode(est.volume.clamp(optics.prototype())) is Mode.VARIFOCAL

    def test_flat_wall_vergence_slightly_off(self):
        # vergence 2.1 dpt with a 1 deg tracker (eps = 0.28 dpt) still overlaps the wall at 2 dpt
        est = estimate_focus(torch.full((N, N), 2.0), (0.0, 0.0), 2.1, 1.0, FOV)
        assert est.source is FocusSource.BOTH and est.depths_dpt.tolist() == [2.0]

    def test_two_surfaces_vergence_unknown_spans_both(self):
        est = estimate_focus(two_planes(), (0.0, 0.0), None, 0.5, FOV)
        assert est.source is FocusSource.GAZE_ONLY
        assert est.far_dpt == pytest.approx(1.0) and est.near_dpt == pytest.approx(3.0)
        assert choose_mode(est.volume) is Mode.LAYERED
        assert est.v_depths_dpt.numel() == 0

    @pytest.mark.parametrize("vergence,surface", [(1.0, 1.0), (3.0, 3.0), (1.2, 1.0), (2.8, 3.0)])
    def test_two_surfaces_pick_by_vergence(self, vergence, surface):
        est = estimate_focus(two_planes(), (0.0, 0.0), vergence, 1.0, FOV)
        assert est.source is FocusSource.BOTH
        assert est.far_dpt == est.near_dpt == est.focus_dpt == pytest.approx(surface)

    def test_two_surfaces_imprecise_vergence_spans_both(self):
        # 4 deg: eps = 1.1 dpt, V = 2 +- 1.1 covers both surfaces, U keeps both
        est = estimate_focus(two_planes(), (0.0, 0.0), 2.0, 4.0, FOV)
        assert est.source is FocusSource.BOTH
        assert (est.far_dpt, est.near_dpt) == pytest.approx((1.0, 3.0))

    def test_u_is_the_normalised_product(self):
        g = torch.Generator().manual_seed(1)
        depth = 1.5 + torch.rand(N, N, generator=g)
        est = estimate_focus(depth, (0.001, 0.0), 2.0, 0.5, FOV)
        assert est.source is FocusSource.BOTH
        v = dict(zip(np.round(est.v_depths_dpt.numpy() * 100).astype(int), est.v_weights.double().numpy()))
        w = dict(zip(np.round(est.w_depths_dpt.numpy() * 100).astype(int), est.w_weights.double().numpy()))
        common = sorted(set(v) & set(w))
        prod = np.array([v[k] * w[k] for k in common])
        assert [round(x * 100) for x in est.depths_dpt.tolist()] == common
        np.testing.assert_allclose(est.weights.numpy(), prod / prod.sum(), rtol=1e-5)

    def test_disjoint_smaller_variance_wins_w(self):
        # W: a wall at 1 dpt (variance 0); V around 3 dpt -> disjoint, W wins
        est = estimate_focus(torch.full((N, N), 1.0), (0.0, 0.0), 3.0, 1.0, FOV)
        assert est.source is FocusSource.GAZE_ONLY
        assert est.depths_dpt.tolist() == [1.0] and est.v_depths_dpt.numel() > 0

    def test_disjoint_smaller_variance_wins_v(self):
        # W: two planes 2 dpt apart (variance 1); V = 2 +- 0.28 dpt -> disjoint, V wins
        est = estimate_focus(two_planes(), (0.0, 0.0), 2.0, 1.0, FOV)
        assert est.source is FocusSource.VERGENCE_ONLY
        eps = uncertainty_dpt(1.0)
        assert 2.0 - eps - 0.01 <= est.far_dpt < 2.0 < est.near_dpt <= 2.0 + eps + 0.01
        torch.testing.assert_close(est.depths_dpt, est.v_depths_dpt)

    def test_interval_holds_95_percent(self):
        depth = torch.linspace(0.5, 3.5, N)[:, None].expand(N, N).contiguous()
        est = estimate_focus(depth, (0.0, 0.0), None, 0.7, FOV)
        assert est.far_dpt < est.focus_dpt < est.near_dpt
        assert mass_in(est, est.far_dpt, est.near_dpt) >= 0.95
        # central: each tail outside holds at most 2.5 %
        assert mass_in(est, 0.0, est.far_dpt - 0.005) <= 0.025 + 1e-6
        assert mass_in(est, est.near_dpt + 0.005, 99.0) <= 0.025 + 1e-6

    def test_inputs_not_mutated_and_dtype_device(self):
        depth = torch.full((N, N), 2.0, dtype=torch.float64)
        before = depth.clone()
        est = estimate_focus(depth, (0.0, 0.0), 2.0, 1.0, FOV)
        assert torch.equal(depth, before)
        assert est.weights.dtype == est.depths_dpt.dtype == torch.float32
        assert est.weights.device == depth.device

    def test_accepts_numpy_and_integer_maps(self):
        est = estimate_focus(np.full((N, N), 2, dtype=np.int32), (0.0, 0.0), 2.0, 1.0, FOV)
        assert est.focus_dpt == 2.0

    def test_gaze_as_tensor(self):
        est = estimate_focus(torch.full((N, N), 2.0), torch.tensor([0.001, 0.0]), None, 1.0, FOV)
        assert est.focus_dpt == 2.0

    def test_non_square_map(self):
        depth = torch.full((20, 40), 1.0)
        depth[:10] = 2.5  # top half nearer
        fov = PITCH * 40
        assert estimate_focus(depth, (0.0, -PITCH * 5), None, 0.05, fov).focus_dpt == 2.5
        assert estimate_focus(depth, (0.0, PITCH * 5), None, 0.05, fov).focus_dpt == 1.0
        with pytest.raises(ValueError, match="gaze_rad"):
            estimate_focus(depth, (0.0, PITCH * 11), None, 0.05, fov)  # inside x's range, outside y's

    def test_to_dict_is_json(self):
        est = estimate_focus(two_planes(), (0.0, 0.0), 1.0, 4.0, FOV)
        out = json.loads(json.dumps(est.to_dict()))
        assert out["source"] == "both" and set(out) >= {"near_dpt", "far_dpt", "focus_dpt", "u", "v", "w"}
        assert sum(out["u"]["weights"]) == pytest.approx(1.0, abs=1e-5)

    @pytest.mark.parametrize(
        "depth,match",
        [
            (torch.full((4, 4), float("nan")), "depth_dpt"),
            (torch.tensor([[1.0, float("inf")], [1.0, 1.0]]), "depth_dpt"),
            (torch.tensor([[1.0, -0.5], [1.0, 1.0]]), "depth_dpt"),
            (torch.ones(4), "depth_dpt"),
            (torch.ones(2, 4, 4), "depth_dpt"),
            (torch.ones(0, 4), "depth_dpt"),
            ("not a map", "depth_dpt"),
            (torch.full((2, 2), 2e6), "depth_dpt"),
        ],
    )
    def test_invalid_depth(self, depth, match):
        with pytest.raises(ValueError, match=match):
            estimate_focus(depth, (0.0, 0.0), 1.0, 1.0, FOV)

    @pytest.mark.parametrize(
        "kw,match",
        [
            ({"accuracy_deg": 0.0}, "accuracy_deg"),
            ({"accuracy_deg": -1.0}, "accuracy_deg"),
            ({"accuracy_deg": float("nan")}, "accuracy_deg"),
            ({"accuracy_deg": 91.0}, "accuracy_deg"),
            ({"ipd_m": 0.0}, "ipd_m"),
            ({"ipd_m": -0.06}, "ipd_m"),
            ({"gaze_rad": (FOV, 0.0)}, "gaze_rad"),
            ({"gaze_rad": (0.0, -FOV)}, "gaze_rad"),
            ({"gaze_rad": (0.0,)}, "gaze_rad"),
            ({"gaze_rad": (0.0, float("nan"))}, "gaze_rad"),
            ({"gaze_rad": "centre"}, "gaze_rad"),
            ({"vergence_dpt": -1.0}, "vergence_dpt"),
            ({"vergence_dpt": float("inf")}, "vergence_dpt"),
            ({"vergence_dpt": 1e7}, "vergence_dpt"),
            ({"vergence_dpt": "near"}, "vergence_dpt"),
            ({"fov_rad": 0.0}, "fov_rad"),
            ({"fov_rad": 4.0}, "fov_rad"),
            ({"real_depth_dpt": torch.ones(3, 3)}, "real_depth_dpt"),
            ({"real_depth_dpt": torch.full((N, N), -1.0)}, "real_depth_dpt"),
            ({"quantum_dpt": 0.0}, "quantum_dpt"),
        ],
    )
    def test_invalid_arguments(self, kw, match):
        args = {
            "depth_dpt": torch.ones(N, N),
            "gaze_rad": (0.0, 0.0),
            "vergence_dpt": 1.0,
            "accuracy_deg": 1.0,
            "fov_rad": FOV,
        } | kw
        with pytest.raises(ValueError, match=match):
            estimate_focus(**args)

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
    def test_cuda_matches_cpu(self):
        depth = 1.0 + 2.0 * torch.rand(N, N, generator=torch.Generator().manual_seed(2))
        a = estimate_focus(depth, (0.001, 0.002), 2.0, 0.8, FOV)
        b = estimate_focus(depth.cuda(), (0.001, 0.002), 2.0, 0.8, FOV)
        assert b.weights.is_cuda and (a.near_dpt, a.far_dpt, a.focus_dpt) == (
            b.near_dpt,
            b.far_dpt,
            b.focus_dpt,
        )
        torch.testing.assert_close(a.weights, b.weights.cpu())


@st.composite
def focus_inputs(draw):
    h = draw(st.integers(1, 12))
    w = draw(st.integers(1, 12))
    levels = draw(st.lists(st.floats(0.0, 6.0), min_size=1, max_size=4))
    idx = draw(st.lists(st.integers(0, len(levels) - 1), min_size=h * w, max_size=h * w))
    depth = torch.tensor([levels[i] for i in idx], dtype=torch.float32).reshape(h, w)
    fov = draw(st.floats(0.001, 0.5))
    gx = draw(st.floats(-0.5, 0.5)) * fov
    gy = draw(st.floats(-0.5, 0.5)) * fov * h / w
    vergence = draw(st.one_of(st.none(), st.floats(0.0, 6.0)))
    accuracy = draw(st.floats(0.01, 5.0))
    ipd = draw(st.floats(0.05, 0.075))
    return depth, (gx, gy), vergence, accuracy, fov, ipd


class TestEstimateFocusProperties:
    @FAST
    @given(focus_inputs())
    def test_valid_inputs_give_a_valid_estimate(self, inputs):
        depth, gaze, vergence, accuracy, fov, ipd = inputs
        est = estimate_focus(depth, gaze, vergence, accuracy, fov, ipd)
        vals = [est.near_dpt, est.far_dpt, est.focus_dpt]
        assert all(math.isfinite(v) for v in vals)
        assert est.far_dpt <= est.focus_dpt <= est.near_dpt
        w = est.weights.double()
        assert torch.isfinite(w).all() and (w >= 0).all() and float(w.sum()) == pytest.approx(1.0, abs=1e-5)
        assert torch.isfinite(est.depths_dpt).all() and (torch.diff(est.depths_dpt) > 0).all()
        assert mass_in(est, est.far_dpt, est.near_dpt) >= 0.95 - 1e-9
        for wt in (est.v_weights, est.w_weights):
            assert (wt >= 0).all() and (
                wt.numel() == 0 or float(wt.double().sum()) == pytest.approx(1.0, abs=1e-5)
            )
        if vergence is None:
            assert est.source is FocusSource.GAZE_ONLY and est.v_weights.numel() == 0
        else:
            assert est.source in (FocusSource.BOTH, FocusSource.VERGENCE_ONLY, FocusSource.GAZE_ONLY)
        # the result lives on depths present in its source
        if est.source is FocusSource.VERGENCE_ONLY:
            torch.testing.assert_close(est.depths_dpt, est.v_depths_dpt)
        else:
            assert set(est.depths_dpt.tolist()) <= set(est.w_depths_dpt.tolist())

    @FAST
    @given(st.lists(st.floats(1e-6, 1.0), min_size=1, max_size=30))
    def test_interval_of_arbitrary_weights(self, raw):
        # a single column of distinct depths inside a cone that covers all of it
        k = len(raw)
        depth = (torch.arange(k, dtype=torch.float32) * 0.05 + 0.5)[:, None]
        est = estimate_focus(depth, (0.0, 0.0), None, 30.0, 0.001)
        assert mass_in(est, est.far_dpt, est.near_dpt) >= 0.95 - 1e-9
        assert est.far_dpt <= est.focus_dpt <= est.near_dpt


class TestSceneRange:
    def test_covers_the_whole_range(self):
        depth = torch.full((N, N), 1.0)
        depth[0, 0] = 4.0  # a single pixel still counts
        depth[1, 1] = 0.2
        est = scene_range_estimate(depth)
        assert est.source is FocusSource.SCENE_RANGE
        assert (est.far_dpt, est.near_dpt, est.focus_dpt) == pytest.approx((0.2, 4.0, 1.0))
        torch.testing.assert_close(est.weights, torch.tensor([1, N * N - 2, 1]) / (N * N))
        assert est.v_weights.numel() == 0 and est.w_weights.numel() == 3

    def test_real_world_joins(self):
        est = scene_range_estimate(torch.full((4, 4), 1.0), torch.full((4, 4), 3.0))
        assert est.depths_dpt.tolist() == [3.0]

    def test_invalid(self):
        with pytest.raises(ValueError, match="depth_dpt"):
            scene_range_estimate(torch.full((4, 4), -1.0))


class TestViewVolume:
    def test_properties(self):
        v = ViewVolume(3.0, 1.0)
        assert (v.half_width_dpt, v.center_dpt) == (1.0, 2.0)

    @FAST
    @given(st.floats(0.0, 10.0), st.floats(0.0, 5.0))
    def test_around_round_trip(self, c, h):
        v = ViewVolume.around(c, h)
        if c >= h:
            assert v.center_dpt == pytest.approx(c) and v.half_width_dpt == pytest.approx(h)
        else:  # clipped at infinity
            assert v.far_dpt == 0.0 and v.near_dpt == pytest.approx(c + h)

    def test_clamp_to_display(self):
        d = optics.prototype()
        assert ViewVolume(7.0, 2.0).clamp(d) == ViewVolume(d.near_limit_dpt, 2.0)
        assert ViewVolume(9.0, 8.0).clamp(d) == ViewVolume(d.near_limit_dpt, d.near_limit_dpt)
        assert ViewVolume(3.0, 1.0).clamp(d) == ViewVolume(3.0, 1.0)
        win = optics.DisplaySpec(d.front, d.back, near_limit_dpt=4.0, far_limit_dpt=0.5)
        assert ViewVolume(4.5, 0.2).clamp(win) == ViewVolume(4.0, 0.5)

    @pytest.mark.parametrize(
        "near,far,match",
        [
            (1.0, 2.0, "near_dpt"),
            (1.0, -0.1, "far_dpt"),
            (float("inf"), 1.0, "near_dpt"),
            (1.0, float("nan"), "far_dpt"),
        ],
    )
    def test_invalid(self, near, far, match):
        with pytest.raises(ValueError, match=match):
            ViewVolume(near, far)

    def test_invalid_around(self):
        with pytest.raises(ValueError, match="half_width_dpt"):
            ViewVolume.around(1.0, -0.1)
        with pytest.raises(ValueError, match="center_dpt"):
            ViewVolume.around(-1.0, 0.1)


class TestModeThresholds:
    def test_defaults_are_sec_5_2(self):
        t = ModeThresholds()
        assert (t.varifocal_below_dpt, t.panel_aligned_below_dpt) == (0.08, 0.125)

    @pytest.mark.parametrize(
        "v,p", [(0.0, 0.1), (0.2, 0.1), (0.1, 0.1), (float("nan"), 0.1), (0.05, float("inf"))]
    )
    def test_invalid(self, v, p):
        with pytest.raises(ValueError, match="varifocal_below_dpt|panel_aligned_below_dpt"):
            ModeThresholds(v, p)


class TestChooseMode:
    @pytest.mark.parametrize(
        "hw,mode",
        [
            (0.0, Mode.VARIFOCAL),
            (0.079, Mode.VARIFOCAL),
            (0.08, Mode.PANEL_ALIGNED),
            (0.12, Mode.PANEL_ALIGNED),
            (0.125, Mode.LAYERED),
            (1.0, Mode.LAYERED),
        ],
    )
    def test_by_half_width(self, hw, mode):
        assert choose_mode(ViewVolume.around(2.0, hw)) is mode

    def test_custom_thresholds(self):
        t = ModeThresholds(0.2, 0.5)
        assert choose_mode(ViewVolume.around(2.0, 0.1), t) is Mode.VARIFOCAL
        assert choose_mode(ViewVolume.around(2.0, 0.3), t) is Mode.PANEL_ALIGNED

    def test_invalid(self):
        with pytest.raises(ValueError, match="volume"):
            choose_mode((2.0, 1.0))  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="thresholds"):
            choose_mode(ViewVolume(2.0, 1.0), (0.08, 0.125))  # type: ignore[arg-type]


class TestConeWiderThanTheAccuracy:
    def test_default_cone_is_the_papers(self):
        depth = torch.rand(N, N, generator=torch.Generator().manual_seed(1)) * 3
        a = gaze_set(depth, (0.0, 0.0), 1.0, FOV)
        b = gaze_set(depth, (0.0, 0.0), 1.0, FOV, cone_deg=1.0)
        assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])

    def test_wider_cone_sees_farther_pixels(self):
        depth = two_planes()
        gaze = (-20 * PITCH, 0.0)  # 20 px left of the edge: the 1 deg cone (31 px) sees both
        narrow = gaze_set(depth, gaze, 0.5, FOV)  # 15.6 px: the far plane only
        wide = gaze_set(depth, gaze, 0.5, FOV, cone_deg=1.0)
        assert narrow[0].tolist() == [1.0]
        assert wide[0].tolist() == [1.0, 3.0] and float(wide[1][1]) < float(wide[1][0])
        with pytest.raises(ValueError, match="cone_deg"):
            gaze_set(depth, gaze, 0.5, FOV, cone_deg=0.0)
