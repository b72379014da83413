"""The frame planner (gazelayer.planner): decisions, slice weights, steps (paper Sec. 3.1-3.5)."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from gazelayer import decompose, layers, render
from gazelayer.focus import FocusSource, Mode, ModeThresholds, ViewVolume, scene_range_estimate
from gazelayer.fusion import FusionSettings
from gazelayer.optics import DisplaySpec, prototype
from gazelayer.planner import (
    FIELD_SLACK_ACCURACIES,
    LayeredStart,
    NTFSettings,
    Planner,
    PlannerConfig,
    Reading,
    Target,
    gaze_in_field,
    run,
    slice_weights,
    steps,
)
from gazelayer.scene import Scene

N_PX = 16
DISPLAY = prototype().window(N_PX)


@pytest.fixture(scope="module")
def ramp():
    g = torch.Generator().manual_seed(1)
    depth = torch.linspace(0.8, 1.6, N_PX)[None, :].expand(N_PX, N_PX).contiguous()
    return Scene(torch.rand(3, N_PX, N_PX, generator=g), depth, DISPLAY.fov_rad, "ramp")


def _planes() -> Scene:
    """Two planes on the layers of ``Target(1.15, ViewVolume(1.3, 1.0))``: the left half at 1.3 dpt,
    the right at 1.0, textured at the front's resolution (where the depth split is exact)."""
    g = torch.Generator().manual_seed(2)
    low = torch.rand(3, N_PX // 2, N_PX // 2, generator=g)
    color = torch.nn.functional.interpolate(low[None], size=(N_PX, N_PX), mode="bilinear")[0]
    depth = torch.full((N_PX, N_PX), 1.0)
    depth[:, : N_PX // 2] = 1.3
    return Scene(color, depth, DISPLAY.fov_rad, "planes")


def _options(ntf: NTFSettings, max_iterations: int, tol: float, **changes) -> NTFSettings:
    """The NTF options of ``ntf`` (over-relaxation, momentum, line search; otherwise the settings
    :func:`gazelayer.decompose.ntf` ran by default before they were one object) with
    ``max_iterations`` and ``tol``."""
    return dataclasses.replace(
        NTFSettings.paper(max_iterations, tol),
        relaxation=ntf.relaxation,
        momentum=ntf.momentum,
        line_search=ntf.line_search,
        **changes,
    )


def _target(focus, half_width):
    return Target(focus, ViewVolume.around(focus, half_width))


class TestSliceWeights:
    def test_mass_and_mean_preserved(self):
        est = scene_range_estimate(torch.tensor([[0.5, 0.73], [1.01, 1.5]]))
        stack = render.stack_depths(1.5, 0.5, 0.1)
        w = slice_weights(stack, est.depths_dpt, est.weights)
        assert len(w) == 11 and w.dtype == torch.float64
        assert float(w.sum()) == pytest.approx(1.0, abs=1e-12)
        mean_u = float((est.depths_dpt.double() * est.weights.double()).sum())
        assert float((stack.double() * w).sum()) == pytest.approx(mean_u, abs=1e-6)

    def test_a_depth_between_slices_splits_between_its_neighbours(self):
        w = slice_weights(torch.tensor([1.0, 1.1, 1.2, 1.3]), torch.tensor([1.125]), torch.tensor([1.0]))
        assert torch.allclose(w, torch.tensor([0.0, 0.75, 0.25, 0.0], dtype=torch.float64))

    def test_two_surfaces_weigh_only_their_slices(self):
        """U on two surfaces: the slices between them get nothing (a sampled density would
        spread the weight over the whole stack)."""
        stack = render.stack_depths(3.0, 1.0, 0.5)
        w = slice_weights(stack, torch.tensor([1.0, 3.0]), torch.tensor([0.3, 0.7]))
        assert torch.allclose(w, torch.tensor([0.3, 0, 0, 0, 0.7], dtype=torch.float64), atol=1e-7)

    def test_depths_outside_are_clamped_onto_the_ends(self):
        w = slice_weights(
            torch.tensor([1.0, 2.0]), torch.tensor([0.5, 2.5, 1.5]), torch.tensor([1.0, 1.0, 2.0])
        )
        assert torch.allclose(w, torch.tensor([0.5, 0.5], dtype=torch.float64))

    def test_uniform_and_single_slice(self):
        assert torch.allclose(slice_weights(torch.tensor([0.5, 1.0, 2.0])), torch.full((3,), 1 / 3).double())
        assert slice_weights(torch.tensor([1.0]), torch.tensor([0.7]), torch.tensor([1.0])).tolist() == [1.0]

    def test_invalid(self):
        with pytest.raises(ValueError, match="ascending"):
            slice_weights(torch.tensor([1.0, 1.0]))
        with pytest.raises(ValueError, match="together"):
            slice_weights(torch.tensor([1.0, 2.0]), torch.tensor([1.0]), None)
        with pytest.raises(ValueError, match="vanish"):
            slice_weights(torch.tensor([1.0, 2.0]), torch.tensor([1.5]), torch.tensor([0.0]))


class TestPlan:
    def test_modes_follow_half_width(self):
        p = Planner(DISPLAY)
        assert p.plan(_target(1.0, 0.05)).mode is Mode.VARIFOCAL
        assert p.plan(_target(1.0, 0.1)).mode is Mode.PANEL_ALIGNED
        assert p.plan(_target(1.0, 0.3)).mode is Mode.LAYERED
        custom = Planner(DISPLAY, PlannerConfig(thresholds=ModeThresholds(0.2, 0.4)))
        assert custom.plan(_target(1.0, 0.3)).mode is Mode.PANEL_ALIGNED

    @pytest.mark.parametrize("mode", list(Mode))
    def test_forced_mode(self, mode):
        p = Planner(DISPLAY, PlannerConfig(mode=mode))
        for hw in (1e-6, 0.05, 0.1, 0.5, 2.0):
            assert p.plan(_target(2.5, hw)).mode is mode
        # narrower than float32 resolves at 1.5 dpt: a valid plan (one slice when layered)
        tiny = p.plan(_target(1.5, 5e-10))
        assert tiny.mode is mode
        if tiny.weights is not None:
            assert float(tiny.weights.sum()) == pytest.approx(1.0)
        # a volume of zero width is one plane, whatever is forced
        assert p.plan(_target(2.5, 0.0)).mode is Mode.VARIFOCAL

    def test_varifocal_plane_at_the_focus_clamped_into_the_volume(self):
        plan = Planner(DISPLAY).plan(Target(1.3, ViewVolume(1.05, 1.0)))
        assert plan.mode is Mode.VARIFOCAL and plan.focus_dpt == plan.front_dpt == plan.back_dpt == 1.05
        assert plan.stack_dpt is None and plan.weights is None

    def test_volume_clamped_to_the_display(self):
        narrow = dataclasses.replace(DISPLAY, near_limit_dpt=2.0, far_limit_dpt=0.5)
        plan = Planner(narrow).plan(Target(1.0, ViewVolume(3.0, 0.2)))
        assert (plan.volume.near_dpt, plan.volume.far_dpt) == (2.0, 0.5)
        assert (plan.front_dpt, plan.back_dpt) == (2.0, 0.5)

    def test_panel_aligned_two_slices_at_the_layers(self):
        plan = Planner(DISPLAY).plan(_target(1.0, 0.1))
        assert plan.stack_dpt.tolist() == [0.9, 1.1] and (plan.front_dpt, plan.back_dpt) == (1.1, 0.9)
        assert plan.weights.tolist() == [0.5, 0.5]

    def test_layered_stack_every_spacing_weighted_by_u(self):
        d, w = torch.tensor([0.8, 1.0, 1.2]), torch.tensor([0.2, 0.6, 0.2])
        plan = Planner(DISPLAY, PlannerConfig(spacing_dpt=0.05)).plan(Target(1.0, ViewVolume(1.2, 0.8), d, w))
        assert plan.mode is Mode.LAYERED and len(plan.stack_dpt) == 9
        assert torch.equal(plan.weights, slice_weights(plan.stack_dpt, d, w))

    def test_fixed_layers_are_not_clamped(self):
        plan = Planner(DISPLAY, PlannerConfig(spacing_dpt=1.0)).fixed(7.0, 0.8)
        assert plan.mode is Mode.LAYERED and (plan.front_dpt, plan.back_dpt) == (7.0, 0.8)
        with pytest.raises(ValueError, match="back_dpt"):
            Planner(DISPLAY).fixed(0.5, 0.8)


class TestEstimate:
    def test_gaze_slightly_outside_is_moved_in_far_outside_covers_the_scene(self):
        depth = torch.full((N_PX, N_PX), 1.0)
        depth[:, N_PX // 2 :] = 2.0
        half = DISPLAY.fov_rad / 2
        p = Planner(DISPLAY)
        fused = p.estimate(depth, Reading((half + math.radians(0.5), 0.0), None, 0.5))
        inside = fused.estimate
        assert inside.source is FocusSource.GAZE_ONLY and inside.focus_dpt == pytest.approx(2.0)
        assert fused.gaze_rad == (half, 0.0) and not fused.outside_field  # moved onto the edge
        edge = half + FIELD_SLACK_ACCURACIES * math.radians(0.5)
        assert gaze_in_field((edge * 1.01, 0.0), DISPLAY.fov_rad, (N_PX, N_PX), 0.5) is None
        fused = p.estimate(depth, Reading((edge * 1.01, 0.0), 1.0, 0.5))
        far = fused.estimate
        assert far.source is FocusSource.SCENE_RANGE and (far.far_dpt, far.near_dpt) == (1.0, 2.0)
        assert fused.outside_field and fused.gaze_rad is None  # the vergence (1 dpt) unused
        nothing = p.estimate(depth, None)
        assert nothing.estimate.source is FocusSource.SCENE_RANGE and not nothing.outside_field

    def test_target_and_plan_take_what_estimate_decided(self):
        """Nothing is recomputed between the steps: the target holds the estimate's volume and
        focus objects, and the plan keeps them (they already lie on the display)."""
        depth = torch.linspace(3.0, 6.0, N_PX)[None, :].expand(N_PX, N_PX).contiguous()
        cfg = PlannerConfig(fusion=FusionSettings(max_extent_dpt=0.5))
        p = Planner(dataclasses.replace(DISPLAY, near_limit_dpt=4.0), cfg)
        fused = p.estimate(depth, Reading((0.0, 0.0), None, 1.0))  # W: the whole ramp
        target = p.target(fused)
        assert target.volume is fused.volume and target.focus_dpt == fused.focus_dpt
        assert target.depths_dpt is fused.estimate.depths_dpt and target.weights is fused.estimate.weights
        assert fused.volume.near_dpt <= 4.0 and fused.volume.near_dpt - fused.volume.far_dpt <= 0.5 + 1e-12
        assert fused.estimate.near_dpt > 4.0  # the interval before the display reached beyond it
        plan = p.plan(target)
        assert plan.volume == fused.volume and plan.focus_dpt == fused.focus_dpt
        with pytest.raises(ValueError, match="fused"):
            p.target(fused.estimate)

    def test_reading_invalid(self):
        with pytest.raises(ValueError, match="gaze_rad"):
            Reading((0.0,), None, 1.0)
        with pytest.raises(ValueError, match="vergence_dpt"):
            Reading((0.0, 0.0), -1.0, 1.0)
        with pytest.raises(ValueError, match="accuracy_deg"):
            Reading((0.0, 0.0), None, 0.0)
        with pytest.raises(ValueError, match="reading"):
            Planner(DISPLAY).estimate(torch.ones(N_PX, N_PX), (0.0, 0.0))

    def test_depth_map_must_span_the_field(self):
        # a map half as wide as the display's field (a window of it): the gaze would be looked up
        # at the wrong pixels, so it is refused, naming the parameter and the fix
        reading = Reading((0.0, 0.0), 1.0, 1.0)
        with pytest.raises(ValueError, match=rf"depth_dpt is {N_PX // 2} px wide.*window\({N_PX // 2}\)"):
            Planner(DISPLAY).estimate(torch.ones(N_PX, N_PX // 2), reading)
        with pytest.raises(ValueError, match="depth_dpt is"):
            Planner(DISPLAY).estimate(torch.ones(N_PX, N_PX // 2), None)  # with no reading as well
        with pytest.raises(ValueError, match="depth_dpt must be an"):
            Planner(DISPLAY).estimate(torch.ones(2, N_PX, N_PX), reading)
        # the same map with the display cut to it is fine
        est = Planner(prototype().window(N_PX // 2)).estimate(torch.ones(N_PX, N_PX // 2), reading)
        assert est.focus_dpt == pytest.approx(1.0)


class TestSteps:
    def test_varifocal_one_step(self, ramp):
        plan = Planner(DISPLAY).plan(_target(1.2, 0.01))
        (s,) = steps(plan, ramp)
        assert s.final and s.count == 1 and torch.equal(s.front, torch.ones(3, 8, 8))
        assert torch.equal(s.back, render.dof_image(ramp, 1.2, DISPLAY.eye))

    def test_panel_aligned_closed_form_then_refinement(self, ramp):
        from gazelayer.panel_aligned import panel_aligned_closed_form

        plan = Planner(DISPLAY, PlannerConfig(panel_aligned_refine=3, ntf=NTFSettings(tol=0.0))).plan(
            _target(1.2, 0.1)
        )
        out = list(steps(plan, ramp))
        assert [s.count for s in out] == [1, 2, 3, 4] and [s.final for s in out] == [False] * 3 + [True]
        assert [s.ntf_iterations for s in out] == [0, 1, 2, 3] and len(out[-1].objectives) == 4
        stack = render.focal_stack(ramp, plan.stack_dpt, DISPLAY.eye)
        front, back = panel_aligned_closed_form(
            stack[1], stack[0], layers.LayerGeometry(1.3, 1.1, ramp.fov_rad), (8, 8), order=10
        )
        assert torch.equal(out[0].front, front) and torch.equal(out[0].back, back)
        res = decompose.ntf(stack, plan.stack_dpt, plan.weights, layers.LayerGeometry(1.3, 1.1, ramp.fov_rad), (8, 8), _options(plan.config.refine_settings, 3, 0.0), init=(front, back))  # fmt: skip
        assert torch.equal(out[-1].front, res.front) and torch.equal(out[-1].back, res.back)
        assert out[-1].objectives == tuple(res.objective.tolist())

    @pytest.mark.parametrize("start", list(LayeredStart))
    def test_layered_without_iterations_shows_the_start(self, ramp, start):
        plan = Planner(DISPLAY, PlannerConfig(ntf=NTFSettings(0), layered_start=start)).plan(
            _target(1.2, 0.3)
        )
        (s,) = steps(plan, ramp)
        assert s.final and s.ntf_iterations == 0
        if start is LayeredStart.DEPTH_SPLIT:
            split = decompose.depth_split(
                ramp.color,
                ramp.depth_dpt,
                plan.front_dpt,
                plan.back_dpt,
                (8, 8),
                floor=plan.config.warm_floor,
            )
            assert torch.equal(s.front, split[0]) and torch.equal(s.back, split[1])
        elif start is not LayeredStart.CLOSED_FORM:
            assert torch.equal(s.front, torch.ones(3, 8, 8))

    def test_warm_start_clamped_to_the_floor(self, ramp):
        cfg = PlannerConfig(
            ntf=NTFSettings(1, tol=0.0),
            layered_start=LayeredStart.TRANSPARENT,
            warm_start=True,
            warm_floor=0.25,
        )
        plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
        init = (torch.zeros(3, 8, 8), torch.ones(3, 16, 16))
        (s,) = steps(plan, ramp, init)
        stack = render.focal_stack(ramp, plan.stack_dpt, DISPLAY.eye)
        res = decompose.ntf(stack, plan.stack_dpt, plan.weights, layers.LayerGeometry(plan.front_dpt, plan.back_dpt, ramp.fov_rad), (8, 8), _options(cfg.ntf, 1, 0.0), init=(torch.full((3, 8, 8), 0.25), torch.ones(3, 16, 16)))  # fmt: skip
        assert torch.equal(s.front, res.front) and torch.equal(s.back, res.back)

    def test_run_calls_back_every_step(self, ramp):
        plan = Planner(DISPLAY, PlannerConfig(panel_aligned_refine=2, ntf=NTFSettings(tol=0.0))).plan(
            _target(1.2, 0.1)
        )
        seen = []
        last = run(plan, ramp, callback=lambda i, f, b: seen.append(i))
        assert seen == [1, 2, 3] and last.final

    def test_max_steps_is_what_steps_publishes(self, ramp):
        """:func:`max_steps` for every mode and layered start, against the steps made without a
        tolerance (so that none stops early)."""
        from gazelayer.planner import max_steps

        ntf = NTFSettings(3, tol=0.0)
        configs = [(PlannerConfig(ntf=ntf, layered_start=start), 0.3) for start in LayeredStart]
        configs += [(PlannerConfig(ntf=ntf, panel_aligned_refine=2), 0.1), (PlannerConfig(ntf=ntf), 0.01)]
        modes = set()
        for cfg, half_width in configs:
            plan = Planner(DISPLAY, cfg).plan(_target(1.2, half_width))
            modes.add(plan.mode)
            assert len(list(steps(plan, ramp))) == max_steps(plan), (plan.mode, cfg.layered_start)
        assert modes == set(Mode)
        with pytest.raises(ValueError, match="plan"):
            max_steps("plan")

    def test_invalid(self, ramp):
        plan = Planner(DISPLAY).plan(_target(1.2, 0.3))
        with pytest.raises(ValueError, match="pitch"):
            steps(plan, Scene(ramp.color, ramp.depth_dpt, 2 * ramp.fov_rad))
        with pytest.raises(ValueError, match="init"):
            steps(plan, ramp, (torch.ones(3, 4, 4), torch.ones(3, 16, 16)))
        with pytest.raises(ValueError, match="plan"):
            steps("plan", ramp)


class TestLayeredStart:
    """What a new layered target shows first and where its NTF starts (issue 19)."""

    @staticmethod
    def _fit(ramp, plan, init, iterations=3, coarse_iterations=0):
        stack = render.focal_stack(ramp, plan.stack_dpt, DISPLAY.eye)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, ramp.fov_rad, DISPLAY.eye)
        return decompose.ntf(
            stack,
            plan.stack_dpt,
            plan.weights,
            geometry,
            (8, 8),
            _options(plan.config.ntf, iterations, 0.0, coarse_iterations=coarse_iterations),
            init=init,
        )

    def test_varifocal_start_shows_the_slice_nearest_the_focus_then_fits_from_it(self, ramp):
        cfg = PlannerConfig(ntf=NTFSettings(3, tol=0.0), layered_start=LayeredStart.VARIFOCAL)
        plan = Planner(DISPLAY, cfg).plan(_target(1.23, 0.3))
        out = list(steps(plan, ramp))
        assert [s.count for s in out] == [1, 2, 3, 4] and [s.ntf_iterations for s in out] == [0, 1, 2, 3]
        assert [s.final for s in out] == [False, False, False, True]
        nearest = plan.stack_dpt[int(torch.argmin((plan.stack_dpt - 1.23).abs()))]
        assert abs(float(nearest) - 1.23) <= cfg.spacing_dpt / 2
        assert torch.equal(out[0].front, torch.ones(3, 8, 8))
        torch.testing.assert_close(out[0].back, render.dof_image(ramp, float(nearest), DISPLAY.eye))
        res = self._fit(ramp, plan, (torch.ones(3, 8, 8), out[0].back.clamp(cfg.warm_floor, 1)))
        # the stack is rendered in two parts (the first slice, then the others): same values
        torch.testing.assert_close(out[-1].back, res.back, atol=1e-4, rtol=0)
        torch.testing.assert_close(out[-1].front, res.front, atol=1e-4, rtol=0)
        obj = out[-1].objectives
        assert len(obj) == 4 and all(b <= a * (1 + 1e-6) for a, b in zip(obj, obj[1:]))

    def test_closed_form_start_shows_the_closed_form_of_the_end_slices(self, ramp):
        from gazelayer.panel_aligned import panel_aligned_closed_form

        cfg = PlannerConfig(ntf=NTFSettings(2, tol=0.0), layered_start=LayeredStart.CLOSED_FORM)
        plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
        out = list(steps(plan, ramp))
        assert [s.ntf_iterations for s in out] == [0, 1, 2]
        ends = render.focal_stack(ramp, plan.stack_dpt[[0, -1]], DISPLAY.eye)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, ramp.fov_rad, DISPLAY.eye)
        front, back = panel_aligned_closed_form(ends[1], ends[0], geometry, (8, 8), order=10)
        assert torch.equal(out[0].front, front) and torch.equal(out[0].back, back)
        res = self._fit(ramp, plan, (front, back), 2)
        torch.testing.assert_close(out[-1].back, res.back, atol=1e-4, rtol=0)

    def test_default_shows_the_varifocal_image_then_only_better_closed_form_fits(self, ramp):
        from gazelayer.panel_aligned import panel_aligned_closed_form

        target = _target(1.23, 0.3)
        for iterations in (1, 12):
            cfg = PlannerConfig(
                ntf=NTFSettings(iterations, tol=0.0), layered_start=LayeredStart.VARIFOCAL_THEN_CLOSED_FORM
            )
            plan = Planner(DISPLAY, cfg).plan(target)
            out = list(steps(plan, ramp))
            first = list(
                steps(
                    Planner(DISPLAY, dataclasses.replace(cfg, layered_start=LayeredStart.VARIFOCAL)).plan(
                        target
                    ),
                    ramp,
                )
            )[0]
            assert torch.equal(out[0].front, first.front) and torch.equal(out[0].back, first.back)
            stack = render.focal_stack(ramp, plan.stack_dpt, DISPLAY.eye)
            geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, ramp.fov_rad, DISPLAY.eye)
            closed = panel_aligned_closed_form(stack[-1], stack[0], geometry, (8, 8), order=10)
            res = self._fit(ramp, plan, closed, iterations)
            fit = layers.StackModel.create(
                geometry, (8, 8), (16, 16), plan.stack_dpt, cell_px=decompose.FIT_CELL_PX
            )
            shown = float(
                decompose.weighted_objective(stack, fit.perceive(first.front, first.back), plan.weights)
            )
            better = [k for k, o in enumerate(res.objective.tolist()) if o < shown]
            # the varifocal image, then one step per NTF iterate (its start included), shown as the
            # varifocal image again until one fits the stack better
            assert out[-1].final and [s.count for s in out] == list(range(1, iterations + 3))
            assert [s.ntf_iterations for s in out[1:]] == list(range(iterations + 1))
            k = better[0] if better else iterations + 1
            for s in out[1 : k + 1]:
                assert torch.equal(s.back, first.back) and torch.equal(s.front, first.front)
            if better:
                torch.testing.assert_close(out[-1].back, res.back, atol=1e-4, rtol=0)
                assert all(o < shown for o in out[-1].objectives[k:])
        assert len(better) > 0  # 12 iterations beat it

    @staticmethod
    def _split(scene, plan):
        return decompose.depth_split(
            scene.color, scene.depth_dpt, plan.front_dpt, plan.back_dpt, (8, 8), floor=plan.config.warm_floor
        )

    def test_depth_split_start_shows_the_split_then_fits_from_it(self, ramp):
        cfg = PlannerConfig(ntf=NTFSettings(3, tol=0.0), layered_start=LayeredStart.DEPTH_SPLIT)
        plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
        out = list(steps(plan, ramp))
        assert [s.ntf_iterations for s in out] == [0, 1, 2, 3] and out[-1].final
        split = self._split(ramp, plan)
        assert torch.equal(out[0].front, split[0]) and torch.equal(out[0].back, split[1])
        res = self._fit(ramp, plan, split)
        assert torch.equal(out[-1].front, res.front) and torch.equal(out[-1].back, res.back)

    def test_varifocal_then_best_fits_from_the_better_of_closed_form_and_split(self, ramp):
        """The varifocal image first; the NTF from whichever of the closed form and the depth
        split has the lower objective: the split on two planes on the layers, the closed form on
        the ramp (whose depths reach beyond the volume)."""
        from gazelayer.panel_aligned import panel_aligned_closed_form

        planes = _planes()
        cfg = PlannerConfig(ntf=NTFSettings(2, tol=0.0), layered_start=LayeredStart.VARIFOCAL_THEN_BEST)
        taken = {}
        for scene in (planes, ramp):
            plan = Planner(DISPLAY, cfg).plan(Target(1.15, ViewVolume(1.3, 1.0)))
            out = list(steps(plan, scene))
            shown = steps(Planner(DISPLAY, dataclasses.replace(cfg, layered_start=LayeredStart.VARIFOCAL)).plan(plan.target), scene)  # fmt: skip
            first = next(shown)
            assert torch.equal(out[0].front, first.front) and torch.equal(out[0].back, first.back)
            stack = render.focal_stack(scene, plan.stack_dpt, DISPLAY.eye)
            geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, DISPLAY.eye)
            closed = panel_aligned_closed_form(stack[-1], stack[0], geometry, (8, 8), order=10)
            split = self._split(scene, plan)
            fit = layers.StackModel.create(
                geometry, (8, 8), (16, 16), plan.stack_dpt, cell_px=decompose.FIT_CELL_PX
            )
            objective = {
                name: float(decompose.weighted_objective(stack, fit.perceive(*pair), plan.weights))
                for name, pair in (("closed", closed), ("split", split))
            }
            taken[scene.name] = min(objective, key=objective.get)
            best = closed if taken[scene.name] == "closed" else split
            assert out[-1].objectives[0] == pytest.approx(objective[taken[scene.name]], rel=1e-4)
            # the NTF from it (the stack rendered in two parts: the same values to rounding); what
            # is shown stays the varifocal image until an iterate fits better
            res = self._fit(scene, plan, best, 2)
            assert out[-1].objectives == pytest.approx(res.objective.tolist(), rel=1e-3)
        assert taken == {"planes": "split", "ramp": "closed"}

    def test_default_does_not_depend_on_the_thread_count(self, ramp):
        """Beyond float rounding (issue 19): the default start and NTF (the depth split taken on the
        planes, the closed form on the ramp) on 1 and 2 torch threads. Measured: the planes agree
        exactly; on the ramp the patterns' rounding difference grows about 2x per iteration
        (3e-6 after 3, 3e-5 after 6) while the objectives agree to 2e-7."""
        target = Target(1.15, ViewVolume(1.3, 1.0))
        plan = Planner(DISPLAY, PlannerConfig(ntf=NTFSettings(6, tol=0.0))).plan(target)
        before = torch.get_num_threads()
        out = []
        try:
            for threads in (1, 2):
                torch.set_num_threads(threads)
                out.append([list(steps(plan, scene))[-1] for scene in (_planes(), ramp)])
        finally:
            torch.set_num_threads(before)
        for one, two in zip(*out):
            torch.testing.assert_close(one.front, two.front, atol=2e-4, rtol=0)
            torch.testing.assert_close(one.back, two.back, atol=2e-4, rtol=0)
            assert one.objectives == pytest.approx(two.objectives, rel=2e-6)

    def test_warm_start_taken_only_when_its_objective_is_lower(self, ramp):
        cfg = PlannerConfig(
            ntf=NTFSettings(2, tol=0.0), layered_start=LayeredStart.VARIFOCAL, warm_start=True
        )
        plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
        good = run(
            Planner(DISPLAY, dataclasses.replace(cfg, ntf=NTFSettings(20, tol=0.0))).plan(plan.target), ramp
        )
        out = list(steps(plan, ramp, (good.front, good.back)))  # the converged patterns: better
        assert [s.ntf_iterations for s in out] == [0, 0, 1, 2]  # the warm start is shown as step 2
        assert torch.equal(out[1].back, good.back.clamp(cfg.warm_floor, 1))
        bad = (torch.zeros(3, 8, 8), torch.zeros(3, 16, 16))  # clamped to 0.05: far too dark
        out = list(steps(plan, ramp, bad))
        assert [s.ntf_iterations for s in out] == [0, 1, 2]
        cold = list(steps(plan, ramp))
        assert torch.equal(out[-1].back, cold[-1].back) and out[-1].objectives == cold[-1].objectives

    def test_every_start_converges_to_the_objective_of_the_plain_decomposition(self, ramp):
        """Each start (and a warm start from a target 0.12 dpt away), with Eq. 4's updates, the
        over-relaxed ones, and (cold) coarse-to-fine, momentum and momentum with the line search, ends at most 2 % above the objective of the paper's
        decomposition (0.09 dB; measured: within 0.5 %), run to a relative change of 1e-4."""
        paper = NTFSettings(60, tol=1e-4, relaxation=1.0)
        plain = PlannerConfig(ntf=paper, layered_start=LayeredStart.TRANSPARENT)
        target = _target(1.2, 0.3)
        ref = run(Planner(DISPLAY, plain).plan(target), ramp).objectives[-1]
        moved = run(Planner(DISPLAY, plain).plan(_target(1.08, 0.3)), ramp)
        relaxed = dataclasses.replace(paper, relaxation=2.0)
        coarse, momentum, line_search = (
            dataclasses.replace(relaxed, **kw)
            for kw in ({"coarse_iterations": 5}, {"momentum": True}, {"momentum": True, "line_search": True})
        )
        warm = (None, (moved.front, moved.back))
        cold = [(ntf, warm[:1]) for ntf in (coarse, momentum, line_search)]
        for ntf, inits in [(paper, warm), (relaxed, warm), *cold]:
            for start in LayeredStart:
                for init in inits:
                    cfg = dataclasses.replace(
                        plain, ntf=ntf, layered_start=start, warm_start=init is not None
                    )
                    last = list(steps(Planner(DISPLAY, cfg).plan(target), ramp, init))[-1]
                    assert last.final and last.objectives[-1] <= ref * 1.02, (ntf.relaxation, start, init)


class TestCoarseToFine:
    """:attr:`NTFSettings.coarse_iterations` (issue 19): the layered NTF of
    :func:`gazelayer.decompose.ntf_steps` with its half-resolution start, published as usual."""

    def test_layered_steps_are_the_coarse_to_fine_ntf(self, ramp):
        for start in (LayeredStart.TRANSPARENT, LayeredStart.CLOSED_FORM):
            cfg = PlannerConfig(ntf=NTFSettings(3, tol=0.0, coarse_iterations=4), layered_start=start)
            plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
            out = list(steps(plan, ramp))
            init = None if start is LayeredStart.TRANSPARENT else (out[0].front, out[0].back)
            res = TestLayeredStart._fit(ramp, plan, init, 3, coarse_iterations=4)
            # exact from the transparent start; the closed form's stack is rendered in two parts
            atol = 0.0 if start is LayeredStart.TRANSPARENT else 1e-4
            torch.testing.assert_close(out[-1].front, res.front, atol=atol, rtol=0)
            torch.testing.assert_close(out[-1].back, res.back, atol=atol, rtol=0)
            assert out[-1].objectives == pytest.approx(res.objective.tolist(), rel=1e-3)
            assert all(s.coarse_iterations == 4 for s in out if s.objectives)
            assert all(s.front.shape == (3, 8, 8) and s.back.shape == (3, 16, 16) for s in out)

    def test_only_the_layered_mode_and_its_memory_counts_what_the_options_hold(self, ramp):
        from gazelayer.planner import plan_cost

        cfg = PlannerConfig(ntf=NTFSettings(coarse_iterations=4))
        assert cfg.refine_settings.coarse_iterations == 0  # the panel-aligned refinement
        fast = PlannerConfig(ntf=NTFSettings(momentum=True, line_search=False))
        searched = PlannerConfig(ntf=NTFSettings(momentum=True, line_search=True))
        bare = PlannerConfig(ntf=NTFSettings(momentum=False, line_search=False))
        plain, coarse, momentum, line_search = (
            Planner(DISPLAY, c).plan(_target(1.2, 0.3)) for c in (bare, cfg, fast, searched)
        )
        assert plan_cost(coarse, ramp).bytes > plan_cost(plain, ramp).bytes
        assert plan_cost(momentum, ramp).bytes > plan_cost(plain, ramp).bytes
        assert plan_cost(line_search, ramp).bytes > plan_cost(momentum, ramp).bytes

    def test_invalid(self):
        for bad in (-1, 2.0, True):
            with pytest.raises(ValueError, match="coarse_iterations"):
                NTFSettings(coarse_iterations=bad)
        with pytest.raises(ValueError, match="momentum"):
            NTFSettings(momentum=1)
        with pytest.raises(ValueError, match="line_search"):
            NTFSettings(line_search=1, momentum=True)
        with pytest.raises(ValueError, match="line_search=True needs momentum=True"):
            NTFSettings(momentum=False)

    def test_momentum_is_passed_to_the_ntf(self, ramp):
        cfg = PlannerConfig(
            ntf=NTFSettings(6, tol=0.0, momentum=True, line_search=False),
            layered_start=LayeredStart.TRANSPARENT,
        )
        plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
        last = list(steps(plan, ramp))[-1]
        stack = render.focal_stack(ramp, plan.stack_dpt, DISPLAY.eye)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, ramp.fov_rad, DISPLAY.eye)
        res = decompose.ntf(stack, plan.stack_dpt, plan.weights, geometry, (8, 8), NTFSettings(6, 0.0, relaxation=2.0, momentum=True, line_search=False))  # fmt: skip
        assert torch.equal(last.front, res.front) and torch.equal(last.back, res.back)
        plain = decompose.ntf(stack, plan.stack_dpt, plan.weights, geometry, (8, 8), NTFSettings(6, 0.0, relaxation=2.0, momentum=False, line_search=False))  # fmt: skip
        assert not torch.equal(last.back, plain.back)  # the extrapolation was used

    def test_the_line_search_is_passed_to_the_ntf(self, ramp):
        cfg = PlannerConfig(
            ntf=NTFSettings(6, tol=0.0, momentum=True, line_search=True),
            layered_start=LayeredStart.TRANSPARENT,
        )
        plan = Planner(DISPLAY, cfg).plan(_target(1.2, 0.3))
        last = list(steps(plan, ramp))[-1]
        stack = render.focal_stack(ramp, plan.stack_dpt, DISPLAY.eye)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, ramp.fov_rad, DISPLAY.eye)
        kw = dict(relaxation=2.0, momentum=True)
        res = decompose.ntf(
            stack, plan.stack_dpt, plan.weights, geometry, (8, 8), NTFSettings(6, 0.0, line_search=True, **kw)
        )
        assert torch.equal(last.front, res.front) and torch.equal(last.back, res.back)
        plain = decompose.ntf(
            stack,
            plan.stack_dpt,
            plan.weights,
            geometry,
            (8, 8),
            NTFSettings(6, 0.0, line_search=False, **kw),
        )
        assert not torch.equal(last.back, plain.back)  # the line search was used


class TestConfig:
    def test_paper_settings_turn_every_issue_19_option_off(self):
        from gazelayer.evaluate.setup import StudySize

        default = NTFSettings()
        assert default.relaxation == 2.0 and default.momentum and default.line_search
        paper = NTFSettings.paper(12, 1e-4, max_views_side=5)
        assert (paper.max_iterations, paper.tol, paper.max_views_side) == (12, 1e-4, 5)
        assert paper.relaxation == 1.0 and not paper.momentum and not paper.line_search
        assert paper.coarse_iterations == 0 and paper.update is default.update
        # the studies' named solvers from the paper's transparent start: "paper" is its NTF,
        # the default "ntf" the accelerated one to the certified tolerance (issue 26)
        size = StudySize(n_px=16, ntf_iterations=9, max_views_side=3, solver="paper")
        cfg = size.planner_config()
        assert cfg.ntf == NTFSettings.paper(9, max_views_side=3)
        assert cfg.layered_start is LayeredStart.TRANSPARENT
        fast = StudySize(n_px=16, ntf_iterations=9, max_views_side=3).planner_config()
        assert fast.ntf == NTFSettings(9, 1e-7, max_views_side=3)
        assert fast.layered_start is LayeredStart.TRANSPARENT

    def test_invalid(self):
        with pytest.raises(ValueError, match="max_iterations"):
            NTFSettings(max_iterations=-1)
        with pytest.raises(ValueError, match="tol"):
            NTFSettings(tol=float("nan"))
        with pytest.raises(ValueError, match="spacing_dpt"):
            PlannerConfig(spacing_dpt=0.0)
        with pytest.raises(ValueError, match="panel_aligned_order"):
            PlannerConfig(panel_aligned_order=0)
        with pytest.raises(ValueError, match="warm_floor"):
            PlannerConfig(warm_floor=1.0)
        with pytest.raises(ValueError, match="layered_start"):
            PlannerConfig(layered_start="varifocal")
        with pytest.raises(ValueError, match="mode"):
            PlannerConfig(mode="layered")
        with pytest.raises(ValueError, match="display"):
            Planner("prototype")
        assert isinstance(Planner(DISPLAY).display, DisplaySpec)
