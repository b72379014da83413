"""gazelayer.fusion: strategies combining the vergence set V and the gaze set W (Sec. 3.1, 5.3)."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gazelayer.focus import FocusSource, ViewVolume, estimate_focus, scene_range_estimate
from gazelayer.fusion import (
    DEFAULT_FUSION,
    FixationFilter,
    Fused,
    Fuser,
    Fusion,
    PosteriorSettings,
    Reading,
    TemporalSettings,
    fuse,
    limit_extent,
)
from gazelayer.optics import prototype
from gazelayer.tracking import GazeSample, uncertainty_dpt

PITCH = math.radians(46) / 1440
N = 96
FOV = PITCH * N
DISPLAY = prototype()


def two_planes(n=N, far=1.0, near=3.0):
    """The left half at ``far`` dpt, the right half at ``near`` dpt."""
    d = torch.full((n, n), far)
    d[:, n // 2 :] = near
    return d


def inside(fused: Fused, focus_dpt: float) -> bool:
    return fused.volume.far_dpt - 1e-9 <= focus_dpt <= fused.volume.near_dpt + 1e-9


def check_valid(f: Fused, display=DISPLAY, max_extent=None) -> None:
    v = f.volume
    assert math.isfinite(v.near_dpt) and math.isfinite(v.far_dpt)
    assert v.near_dpt >= v.far_dpt
    assert display.far_limit_dpt <= v.far_dpt and v.near_dpt <= display.near_limit_dpt
    assert v.far_dpt <= f.focus_dpt <= v.near_dpt
    if max_extent is not None:
        assert v.near_dpt - v.far_dpt <= max_extent + 1e-9


# gaze 8 px left of the edge between the planes: the 1 deg cone (31 px) sees both
GAZE_ON_FAR_PLANE = ((-8 + 0.5) * PITCH, 0.0)


class TestTheWorstCase:
    """Sec. 5.3's worst case on two planes at 1 and 3 dpt: the eye fixates the 1 dpt plane beside
    the edge, the vergence reads biased toward the 3 dpt plane."""

    def test_paper_misses_cover_both_does_not(self):
        depth = two_planes()
        true_focus = 1.0
        reading = Reading(GAZE_ON_FAR_PLANE, 1.6, 1.0)  # +0.6 dpt: 2.2 eps_dpt at 1 deg
        paper = fuse(Fusion.PAPER, depth, reading, FOV, DISPLAY)
        both = fuse(Fusion.COVER_BOTH, depth, reading, FOV, DISPLAY)
        # V = 1.6 +- 0.28 shares no depth with W = {1, 3}; V has the smaller variance and wins
        assert paper.disagree and both.disagree
        assert paper.estimate.source is FocusSource.VERGENCE_ONLY
        assert not inside(paper, true_focus)
        assert paper.volume.far_dpt == pytest.approx(1.6 - uncertainty_dpt(1.0), abs=0.02)
        # cover both spans V and W: 1 .. 3 dpt
        assert both.estimate.source is FocusSource.UNION
        assert inside(both, true_focus)
        assert both.volume.far_dpt == pytest.approx(1.0) and both.volume.near_dpt == pytest.approx(3.0)
        # discarding V covers W, which holds the truth too
        gaze_only = fuse(Fusion.COVER_GAZE, depth, reading, FOV, DISPLAY)
        assert gaze_only.estimate.source is FocusSource.GAZE_ONLY and inside(gaze_only, true_focus)
        # ours: the untruncated vergence likelihood prefers the nearer surface, 1 dpt
        ours = fuse(Fusion.POSTERIOR, depth, reading, FOV, DISPLAY)
        assert inside(ours, true_focus)

    def test_a_vergence_on_the_wrong_plane_fools_every_set_rule(self):
        """V overlapping the wrong surface is not a disagreement: every strategy but the posterior
        follows the paper there (what the fixation study counts as the remaining misses)."""
        depth = two_planes()
        reading = Reading(GAZE_ON_FAR_PLANE, 2.8, 1.0)
        for s in (Fusion.PAPER, Fusion.COVER_GAZE, Fusion.COVER_BOTH):
            f = fuse(s, depth, reading, FOV, DISPLAY)
            assert not f.disagree and f.estimate.source is FocusSource.BOTH
            assert f.volume == ViewVolume(3.0, 3.0)


class TestPaperIsTheFocusStage:
    @settings(max_examples=40, deadline=None)
    @given(
        seed=st.integers(0, 2**31 - 1),
        gx=st.floats(-0.45, 0.45),
        gy=st.floats(-0.45, 0.45),
        vergence=st.one_of(st.none(), st.floats(0.0, 6.0)),
        accuracy=st.floats(0.2, 4.0),
    )
    def test_identical_to_estimate_focus(self, seed, gx, gy, vergence, accuracy):
        g = torch.Generator().manual_seed(seed)
        depth = torch.randint(0, 6, (N, N), generator=g).float() * 0.7
        gaze = (gx * FOV, gy * FOV)
        est = estimate_focus(depth, gaze, vergence, accuracy, FOV)
        f = fuse(Fusion.PAPER, depth, Reading(gaze, vergence, accuracy), FOV, DISPLAY)
        assert f.estimate.source is est.source
        assert (f.estimate.near_dpt, f.estimate.far_dpt, f.estimate.focus_dpt) == (
            est.near_dpt,
            est.far_dpt,
            est.focus_dpt,
        )
        assert torch.equal(f.estimate.depths_dpt, est.depths_dpt) and torch.equal(
            f.estimate.weights, est.weights
        )
        assert f.volume == est.volume.clamp(DISPLAY)

    def test_default_is_paper(self):
        assert DEFAULT_FUSION is Fusion.PAPER

    def test_agreeing_sets_are_fused_alike(self):
        """Where V and W overlap, the set strategies all take U = V * W."""
        depth = two_planes()
        reading = Reading(GAZE_ON_FAR_PLANE, 1.1, 1.0)
        ref = fuse(Fusion.PAPER, depth, reading, FOV, DISPLAY)
        for s in (Fusion.COVER_GAZE, Fusion.COVER_BOTH, Fusion.TEMPORAL):
            f = fuse(s, depth, reading, FOV, DISPLAY)
            assert f.volume == ref.volume and f.estimate.source is FocusSource.BOTH


class TestCoverRules:
    def test_cover_gaze_is_w_when_v_would_win(self):
        depth = two_planes()
        reading = Reading(GAZE_ON_FAR_PLANE, 1.6, 1.0)
        f = fuse(Fusion.COVER_GAZE, depth, reading, FOV, DISPLAY)
        w_only = estimate_focus(depth, GAZE_ON_FAR_PLANE, None, 1.0, FOV)
        assert (f.estimate.near_dpt, f.estimate.far_dpt) == (w_only.near_dpt, w_only.far_dpt)

    def test_union_spans_both_intervals_and_mixes_the_sets(self):
        depth = two_planes()
        f = fuse(Fusion.COVER_BOTH, depth, Reading(GAZE_ON_FAR_PLANE, 1.6, 1.0), FOV, DISPLAY)
        e = f.estimate
        assert float(e.weights.sum()) == pytest.approx(1.0, abs=1e-6)
        # half the weight is V's (inside 1.6 +- eps), half W's (on the planes)
        d = e.depths_dpt.double()
        v_part = float(e.weights.double()[(d > 1.2) & (d < 2.0)].sum())
        assert v_part == pytest.approx(0.5, abs=1e-5)
        assert e.far_dpt <= e.focus_dpt <= e.near_dpt

    def test_clamped_to_the_reach_and_the_maximum_size(self):
        depth = two_planes(far=0.5, near=7.0)  # the near plane lies beyond the 5 dpt reach
        reading = Reading(GAZE_ON_FAR_PLANE, 2.0, 1.0)
        f = fuse(Fusion.COVER_BOTH, depth, reading, FOV, DISPLAY)
        assert f.estimate.near_dpt == pytest.approx(7.0) and f.volume.near_dpt == DISPLAY.near_limit_dpt
        capped = fuse(Fusion.COVER_BOTH, depth, reading, FOV, DISPLAY, max_extent_dpt=1.0)
        assert capped.volume.near_dpt - capped.volume.far_dpt == pytest.approx(1.0)


class TestLimitExtent:
    def _estimate(self, depths, weights):
        from gazelayer.focus import set_estimate

        d, w = torch.tensor(depths, dtype=torch.float64), torch.tensor(weights, dtype=torch.float64)
        return set_estimate(d, w, FocusSource.UNION, (d[:0], d[:0]), (d, w))

    def test_keeps_the_heaviest_window(self):
        est = self._estimate([1.0, 3.0], [0.3, 0.7])
        assert limit_extent(ViewVolume(3.0, 1.0), est, 0.5) == ViewVolume(3.0, 2.5)
        est = self._estimate([1.0, 3.0], [0.7, 0.3])
        assert limit_extent(ViewVolume(3.0, 1.0), est, 0.5) == ViewVolume(1.5, 1.0)

    def test_a_window_covering_a_cluster(self):
        est = self._estimate([1.0, 2.0, 2.3, 2.6, 4.0], [0.3, 0.15, 0.15, 0.15, 0.25])
        assert limit_extent(ViewVolume(4.0, 1.0), est, 0.6) == ViewVolume(2.6, 2.0)

    def test_small_volumes_unchanged_and_bad_cap_named(self):
        est = self._estimate([1.0, 3.0], [0.5, 0.5])
        assert limit_extent(ViewVolume(1.2, 1.0), est, 0.5) == ViewVolume(1.2, 1.0)
        with pytest.raises(ValueError, match="max_extent_dpt"):
            limit_extent(ViewVolume(3.0, 1.0), est, -1.0)


@st.composite
def fusion_inputs(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    n = draw(st.sampled_from([16, 40, 64]))
    g = torch.Generator().manual_seed(seed)
    levels = draw(st.integers(1, 5))
    depth = torch.randint(0, levels, (n, n), generator=g).double() * draw(st.floats(0.05, 2.5))
    depth = depth + draw(st.floats(0.0, 4.0))
    fov = PITCH * n * draw(st.sampled_from([1, 4]))
    gaze = draw(st.one_of(st.none(), st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5))))
    if gaze is not None:
        gaze = (gaze[0] * fov, gaze[1] * fov)
    vergence = draw(st.one_of(st.none(), st.floats(0.0, 12.0)))
    accuracy = draw(st.floats(0.1, 5.0))
    near = draw(st.floats(0.5, 8.0))
    far = draw(st.floats(0.0, near * 0.9))
    display = dataclasses.replace(DISPLAY, near_limit_dpt=near, far_limit_dpt=far)
    cap = draw(st.one_of(st.none(), st.floats(0.0, 3.0)))
    return depth.float(), Reading(gaze, vergence, accuracy), fov, display, cap


class TestEveryStrategyIsValid:
    @settings(max_examples=60, deadline=None)
    @given(inputs=fusion_inputs(), strategy=st.sampled_from(list(Fusion)))
    def test_random_inputs(self, inputs, strategy):
        depth, reading, fov, display, cap = inputs
        f = fuse(strategy, depth, reading, fov, display, max_extent_dpt=cap)
        check_valid(f, display, cap)
        assert f.strategy is strategy

    @pytest.mark.parametrize("strategy", list(Fusion))
    def test_missing_gaze_or_vergence(self, strategy):
        depth = two_planes()
        eps = uncertainty_dpt(1.0)
        no_vergence = fuse(strategy, depth, Reading(GAZE_ON_FAR_PLANE, None, 1.0), FOV, DISPLAY)
        check_valid(no_vergence)
        assert no_vergence.estimate.source is FocusSource.GAZE_ONLY and not no_vergence.disagree
        no_gaze = fuse(strategy, depth, Reading(None, 2.0, 1.0), FOV, DISPLAY)
        check_valid(no_gaze)
        assert no_gaze.estimate.source is FocusSource.VERGENCE_ONLY
        assert no_gaze.volume.far_dpt < 2.0 < no_gaze.volume.near_dpt <= 2.0 + 2 * eps + 0.01
        nothing = fuse(strategy, depth, Reading(None, None, 1.0), FOV, DISPLAY)
        check_valid(nothing)
        assert nothing.estimate.source is FocusSource.SCENE_RANGE
        assert (nothing.volume.far_dpt, nothing.volume.near_dpt) == (1.0, 3.0)
        assert nothing.estimate.near_dpt == scene_range_estimate(depth).near_dpt

    def test_bad_input_is_named(self):
        depth = two_planes()
        with pytest.raises(ValueError, match="strategy"):
            fuse("paper", depth, Reading(None, None, 1.0), FOV, DISPLAY)
        with pytest.raises(ValueError, match="reading"):
            fuse(Fusion.PAPER, depth, (0.0, 0.0), FOV, DISPLAY)
        with pytest.raises(ValueError, match="vergence_dpt"):
            Reading((0.0, 0.0), -1.0, 1.0)
        with pytest.raises(ValueError, match="gaze_rad"):
            Reading((0.0, math.nan), 1.0, 1.0)
        with pytest.raises(ValueError, match="depth_dpt"):
            fuse(Fusion.COVER_BOTH, depth * math.nan, Reading(None, 1.0, 1.0), FOV, DISPLAY)
        with pytest.raises(ValueError, match="fusion must be one of"):
            Fusion.parse("papr")
        assert Fusion.parse("cover_both") is Fusion.COVER_BOTH


class TestPosterior:
    def test_cone_holds_95_percent_of_a_gaussian(self):
        assert PosteriorSettings().cone_sigmas == pytest.approx(2.4477, abs=1e-4)
        with pytest.raises(ValueError, match="cone_coverage"):
            PosteriorSettings(cone_coverage=1.0)

    def test_a_vergence_between_the_planes_keeps_both(self):
        depth = two_planes()
        f = fuse(Fusion.POSTERIOR, depth, Reading(GAZE_ON_FAR_PLANE, 2.0, 1.0), FOV, DISPLAY)
        assert f.volume.far_dpt == pytest.approx(1.0) and f.volume.near_dpt == pytest.approx(3.0)

    def test_a_vergence_on_a_plane_picks_it(self):
        depth = two_planes()
        f = fuse(Fusion.POSTERIOR, depth, Reading(GAZE_ON_FAR_PLANE, 3.0, 1.0), FOV, DISPLAY)
        assert f.volume == ViewVolume(3.0, 3.0)

    def test_wider_cone_sees_a_surface_the_paper_cone_misses(self):
        # gaze 1.5 deg (47 px) left of the edge: the paper's 1 deg cone sees the 1 dpt plane only
        gaze = (-47 * PITCH, 0.0)
        depth = two_planes(n=192)
        fov = PITCH * 192
        paper = fuse(Fusion.PAPER, depth, Reading(gaze, None, 1.0), fov, DISPLAY)
        ours = fuse(Fusion.POSTERIOR, depth, Reading(gaze, None, 1.0), fov, DISPLAY)
        assert paper.volume == ViewVolume(1.0, 1.0)
        assert ours.volume == ViewVolume(3.0, 1.0)


def samples_at(gazes, t0=0.0, rate=200.0, vergence=1.0):
    return [GazeSample(t0 + k / rate, vergence, g, 1.0) for k, g in enumerate(gazes)]


class TestFixationFilter:
    def test_saccade_starts_a_new_fixation(self):
        f = FixationFilter(TemporalSettings(window_s=1.0, saccade_deg=3.0, confirm_samples=10))
        a, b = (0.0, 0.0), (math.radians(8), 0.0)
        for s in samples_at([a] * 40 + [b] * 12):
            f.push(s)
        assert f.saccades == 1
        assert all(s.gaze_rad == b for s in f.samples) and len(f.samples) == 12
        assert f.median()[0] == b

    def test_noise_below_the_threshold_keeps_the_window(self):
        g = torch.Generator().manual_seed(3)
        noise = torch.randn(200, 2, generator=g) * math.radians(0.5)
        f = FixationFilter(TemporalSettings(window_s=0.3))
        for s in samples_at([tuple(map(float, row)) for row in noise]):
            f.push(s)
        assert f.saccades == 0
        assert len(f.samples) == 61  # 0.3 s at 200 Hz, both ends included
        gaze, _ = f.median()
        assert math.hypot(*gaze) < math.radians(0.2)  # the median of 61 samples

    def test_newest_monocular_means_vergence_unknown(self):
        f = FixationFilter()
        f.push(GazeSample(0.0, 2.0, (0.0, 0.0), 1.0))
        f.push(GazeSample(0.005, None, (0.0, 0.0), 1.0))
        assert f.median()[1] is None
        f.push(GazeSample(0.01, 1.0, (0.0, 0.0), 1.0))
        assert f.median()[1] == 1.5

    def test_order_and_type_checked(self):
        f = FixationFilter()
        f.push(GazeSample(1.0, 1.0, (0.0, 0.0), 1.0))
        with pytest.raises(ValueError, match="timestamp_s"):
            f.push(GazeSample(0.5, 1.0, (0.0, 0.0), 1.0))
        with pytest.raises(ValueError, match="sample"):
            f.push((0.0, 0.0))
        assert FixationFilter().median() is None


def received(samples):
    from gazelayer.tracking.decode import GazeKind
    from gazelayer.tracking.intake import Received

    return [
        Received(s, s.timestamp_s, GazeKind.BINOCULAR_3D if s.vergence_dpt is not None else GazeKind.EYE_RAY)
        for s in samples
    ]


class TestFuser:
    def test_non_temporal_is_the_runtime_window(self):
        from gazelayer.tracking.window import GazeWindow

        samples = [GazeSample(k / 200, float(k), (k * 1e-3, 0.0), 1.0) for k in range(10)]
        fu, ref = Fuser(Fusion.PAPER, GazeWindow(smoothing_s=0.02)), GazeWindow(smoothing_s=0.02)
        for r in received(samples):
            fu.push(r)
            ref.push(r)
        assert fu.reading(0.05) == ref.reading(0.05)
        assert fu.reading(0.05).gaze_rad == (7e-3, 0.0) and fu.reading(0.05).vergence_dpt == 7.0
        assert fu.fixation_filter is None and fu.reading(1.0) is None  # stale

    def test_temporal_takes_the_fixation_median(self):
        fu = Fuser(Fusion.TEMPORAL)
        # 0.2 s at 1 dpt, then the vergence drifts to 3 dpt over the last 0.1 s of the same fixation
        samples = samples_at([(0.0, 0.0)] * 40, vergence=1.0) + samples_at(
            [(0.0, 0.0)] * 20, 0.2, vergence=3.0
        )
        fu.extend(received(samples))
        r = fu.reading(0.3)
        assert r.vergence_dpt == 1.0 and r.samples == 60  # the window's 0.1 s median would say 3.0
        assert Fuser(Fusion.PAPER).extend(received(samples)) is None

    def test_monocular_newest_leaves_the_vergence_unknown(self):
        fu = Fuser(Fusion.TEMPORAL)
        fu.extend(received(samples_at([(0.0, 0.0)] * 30) + [GazeSample(0.2, None, (0.0, 0.0), 1.0)]))
        assert fu.reading(0.2).vergence_dpt == 1.0  # binocular samples are still fresh
        assert Fuser(Fusion.TEMPORAL).reading(0.0) is None
        with pytest.raises(ValueError, match="received"):
            fu.push(GazeSample(0.3, 1.0, (0.0, 0.0), 1.0))


class TestPlannerSetting:
    """The strategy is a frame-planner setting (``PlannerConfig.fusion``)."""

    def _planner(self, **kwargs):
        from gazelayer.fusion import FusionSettings
        from gazelayer.planner import Planner, PlannerConfig

        return Planner(DISPLAY.window(N), PlannerConfig(fusion=FusionSettings(**kwargs)))

    def test_default_planner_is_the_paper(self):
        from gazelayer.planner import Reading as PlannerReading

        depth = two_planes()
        est = self._planner().estimate(depth, PlannerReading(GAZE_ON_FAR_PLANE, 1.6, 1.0)).estimate
        ref = estimate_focus(depth, GAZE_ON_FAR_PLANE, 1.6, 1.0, FOV)
        assert est.source is ref.source and (est.near_dpt, est.far_dpt) == (ref.near_dpt, ref.far_dpt)
        assert torch.equal(est.weights, ref.weights)

    def test_cover_both_through_the_planner(self):
        from gazelayer.planner import Reading as PlannerReading

        depth = two_planes()
        p = self._planner(strategy=Fusion.COVER_BOTH)
        plan = p.plan(p.target(p.estimate(depth, PlannerReading(GAZE_ON_FAR_PLANE, 1.6, 1.0))))
        assert plan.volume == ViewVolume(3.0, 1.0) and plan.mode.value == "layered"
        capped = self._planner(strategy=Fusion.COVER_BOTH, max_extent_dpt=0.8)
        target = capped.target(capped.estimate(depth, PlannerReading(GAZE_ON_FAR_PLANE, 1.6, 1.0)))
        assert target.volume.near_dpt - target.volume.far_dpt == pytest.approx(0.8)
        assert target.volume.far_dpt <= target.focus_dpt <= target.volume.near_dpt

    def test_gaze_outside_the_field_still_covers_the_scene(self):
        from gazelayer.planner import Reading as PlannerReading

        fused = self._planner(strategy=Fusion.POSTERIOR).estimate(
            two_planes(), PlannerReading((1.0, 0.0), 2.0, 1.0)
        )
        assert fused.estimate.source is FocusSource.SCENE_RANGE and fused.outside_field

    def test_settings_checked(self):
        from gazelayer.fusion import FusionSettings
        from gazelayer.planner import PlannerConfig

        with pytest.raises(ValueError, match="strategy"):
            FusionSettings(strategy="paper")
        with pytest.raises(ValueError, match="max_extent_dpt"):
            FusionSettings(max_extent_dpt=-1.0)
        with pytest.raises(ValueError, match="fusion"):
            PlannerConfig(fusion=Fusion.PAPER)
        assert FusionSettings(strategy=Fusion.TEMPORAL).fuser().fixation_filter is not None


class TestRuntimeSetting:
    def test_run_switches_the_strategy(self, capsys):
        from gazelayer.cli import main

        assert main(["run", "--frames", "20", "--size", "24", "--fusion", "temporal", "--quiet"]) == 0
        assert main(["run", "--frames", "2", "--size", "24", "--fusion", "nope", "--quiet"]) == 2
        assert "fusion must be one of" in capsys.readouterr().err

    def test_the_runtime_window_carries_the_temporal_state(self):
        from gazelayer.fusion import FusionSettings
        from gazelayer.hardware import DriveSpec, SimulatedDrive, VirtualClock
        from gazelayer.planner import PlannerConfig
        from gazelayer.runtime import Runtime, RuntimeConfig, make_decomposer
        from gazelayer.scene import builtin
        from gazelayer.tracking.sources import SyntheticSource, scene_path

        sc = builtin("candle", 24)
        display = DISPLAY.window(24)
        clock = VirtualClock()
        spec = DriveSpec.from_display(display)
        cfg = RuntimeConfig(planner=PlannerConfig(fusion=FusionSettings(Fusion.TEMPORAL)))
        src = SyntheticSource(scene_path(sc.depth_dpt, sc.fov_rad, 2, fixation_s=1.0), 1.0)
        drives = SimulatedDrive(spec, clock, name="front"), SimulatedDrive(spec, clock, name="back")
        rt = Runtime(display, sc.depth_dpt, src, *drives, make_decomposer(sc, display), clock, [], config=cfg)
        for _ in range(20):  # a third of a second at 60 Hz, inside the first fixation
            rt.step()
        held = rt._gaze.fixation_filter.samples
        assert len(held) > 40  # the fixation's samples, not the window's 0.1 s (20 samples)


class TestDecideOnce:
    """One reading type, one field check, one clamp onto the display (issue 29)."""

    def test_one_reading_type(self):
        from gazelayer import planner
        from gazelayer.tracking import sources, window

        assert planner.Reading is Reading is window.Reading
        assert window.GazeReading is Reading and sources.GazeReading is Reading  # the former name
        w = window.GazeWindow(smoothing_s=0.02, accuracy_deg=2.0, ipd_m=0.06)
        for r in received([GazeSample(k / 200, 1.5, (1e-3, 0.0), 1.0) for k in range(5)]):
            w.push(r)
        r = w.reading(0.02)
        assert isinstance(r, Reading) and (r.accuracy_deg, r.ipd_m) == (2.0, 0.06)
        assert r.received_s == pytest.approx(0.02) and r.samples == 5 and r.binocular == 5
        with pytest.raises(ValueError, match="accuracy_deg"):
            window.GazeWindow(accuracy_deg=0.0)
        with pytest.raises(ValueError, match="samples"):
            Reading((0.0, 0.0), None, 1.0, samples=-1)

    def test_the_gaze_is_checked_against_the_field_once_here(self):
        from gazelayer.fusion import FIELD_SLACK_ACCURACIES

        depth = two_planes()
        half = FOV / 2
        just = fuse(Fusion.PAPER, depth, Reading((half + math.radians(0.5), 0.0), None, 0.5), FOV, DISPLAY)
        assert just.gaze_rad == (half, 0.0) and not just.outside_field
        assert just.estimate.source is FocusSource.GAZE_ONLY and just.focus_dpt == 3.0
        beyond = half + 1.01 * FIELD_SLACK_ACCURACIES * math.radians(0.5)
        far = fuse(Fusion.PAPER, depth, Reading((beyond, 0.0), 2.0, 0.5), FOV, DISPLAY)
        assert far.outside_field and far.gaze_rad is None
        assert far.estimate.source is FocusSource.SCENE_RANGE  # the vergence is unused too
        assert fuse(Fusion.PAPER, depth, None, FOV, DISPLAY).estimate.source is FocusSource.SCENE_RANGE

    def test_one_clamp_onto_the_display(self):
        from gazelayer.fusion import on_display
        from gazelayer.planner import Target

        display = dataclasses.replace(DISPLAY, near_limit_dpt=2.0, far_limit_dpt=0.5)
        f = fuse(Fusion.PAPER, two_planes(), Reading(GAZE_ON_FAR_PLANE, None, 3.0), FOV, display)
        assert f.estimate.near_dpt == 3.0 and f.volume == ViewVolume(2.0, 1.0)
        assert (f.volume, f.focus_dpt) == on_display(f.estimate, display)
        t = Target.from_estimate(f.estimate, display)
        assert (t.volume, t.focus_dpt) == (f.volume, f.focus_dpt)
        assert ViewVolume(2.0, 1.0).clip(3.0) == 2.0 and ViewVolume(2.0, 1.0).clip(0.2) == 1.0
        assert ViewVolume(2.0, 1.0).clip(1.5) == 1.5
        with pytest.raises(ValueError, match="focus_dpt"):
            ViewVolume(2.0, 1.0).clip(math.nan)
        assert ViewVolume(7.0, 0.0).clamp(display) == ViewVolume.reachable(display) == ViewVolume(2.0, 0.5)

    def test_a_held_scene_range_is_used_not_recomputed(self):
        depth = two_planes()
        held = scene_range_estimate(depth)
        far = Reading((FOV + math.radians(5), 0.0), 1.0, 1.0)
        f = fuse(Fusion.PAPER, depth, far, FOV, DISPLAY, scene_range=held)
        assert f.outside_field and f.estimate is held
        assert fuse(Fusion.PAPER, depth, None, FOV, DISPLAY, scene_range=held).estimate is held
        inside = fuse(
            Fusion.PAPER, depth, Reading(GAZE_ON_FAR_PLANE, None, 1.0), FOV, DISPLAY, scene_range=held
        )
        assert inside.estimate.source is FocusSource.GAZE_ONLY  # only used for the scene's range
        with pytest.raises(ValueError, match="scene_range"):
            fuse(Fusion.PAPER, depth, None, FOV, DISPLAY, scene_range=inside.estimate)
