"""The benchmark's cases of single operations and whole frames (see :mod:`gazelayer.bench`): each
times the project's implementation and its baseline interleaved (A, B, A, B, ...,
:func:`gazelayer.timing.interleaved`) on the same inputs, and reports the minima, the CPU times,
the spread of the repeats and the page faults per call."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch

from gazelayer import align, decompose, displays, layers, optics, panel_aligned, planner, render
from gazelayer.bench.baselines import (
    SPARSE_MAX_PX,
    SparseTwoLayer,
    loop_focal_stack,
    sparse_ntf_iteration,
    sparse_ntf_update,
)
from gazelayer.bench.inputs import (
    LAYERED_DPT,
    PANEL_ALIGNED_DPT,
    STACK_SPACING_DPT,
    VARIFOCAL_DPT,
    bench_calibration,
    bench_scene,
)
from gazelayer.bench.measure import (
    copy_bandwidth,
    fit_model,
    floor_ms,
    max_diff,
    nbytes,
    ntf_bytes,
    pass_bytes,
    render_bytes,
)
from gazelayer.bench.report import CaseResult
from gazelayer.bench.transforms import record_transforms
from gazelayer.focus import Mode, ViewVolume
from gazelayer.opcache import OperatorCache
from gazelayer.timing import Timing, interleaved

__all__ = ["Bench"]

_EQ1 = layers.PupilSampling.EQ1


class Bench:
    """The inputs shared by the cases of one run and the cases themselves (one method each)."""

    def __init__(self, size: int, device: torch.device, repeats: int):
        self.size, self.device, self.repeats = size, device, repeats
        self.display = optics.prototype().window(size)
        self.scene = bench_scene(size, device)
        self.fov = self.scene.fov_rad
        self.eye = self.display.eye
        self.front_hw = self.display.front_hw((size, size))
        self.stack_dpt = render.stack_depths(*LAYERED_DPT, STACK_SPACING_DPT)
        self._stack = None
        self.bandwidth = copy_bandwidth(device, repeats=repeats)

    def geometry(self, front_dpt: float, back_dpt: float) -> layers.LayerGeometry:
        return layers.LayerGeometry(front_dpt, back_dpt, self.fov, self.eye)

    def time(self, *fns) -> tuple[Timing, ...]:
        """``fns`` timed interleaved, ``repeats`` rounds after one warm-up run each."""
        return interleaved(fns, self.device, repeats=self.repeats)

    def floor(self, n_bytes: int) -> float:
        return floor_ms(int(n_bytes), self.bandwidth)

    @property
    def stack(self) -> torch.Tensor:
        if self._stack is None:
            self._stack = render.focal_stack(self.scene, self.stack_dpt, self.display.eye)
        return self._stack

    def patterns(self) -> tuple[torch.Tensor, torch.Tensor]:
        g = torch.Generator().manual_seed(7)
        front = 0.2 + 0.8 * torch.rand(3, *self.front_hw, generator=g)
        back = 0.2 + 0.8 * torch.rand(3, self.size, self.size, generator=g)
        return front.to(self.device), back.to(self.device)

    def fit_model(self, front_dpt: float, back_dpt: float, focus_dpt) -> layers.StackModel:
        return fit_model(self.geometry(front_dpt, back_dpt), self.front_hw, (self.size,) * 2, focus_dpt)

    def _sparse_note(self) -> str:
        return f"sparse baseline skipped above {SPARSE_MAX_PX}^2 (its matrices outgrow memory)"

    # -- cases ---------------------------------------------------------------------------------

    def focal_stack(self) -> CaseResult:
        depths = self.stack_dpt.tolist()
        eye = self.display.eye
        ours = render.focal_stack(self.scene, depths, eye)
        base = loop_focal_stack(self.scene, depths, eye)
        t, tb = self.time(
            lambda: render.focal_stack(self.scene, depths, eye),
            lambda: loop_focal_stack(self.scene, depths, eye),
        )
        return CaseResult.timed(
            "focal_stack",
            self.size,
            t,
            tb,
            self.floor(render_bytes(self.scene, len(depths))),
            baseline="per-layer loop",
            note=f"{len(depths)} slices {depths[0]:.1f}-{depths[-1]:.1f} dpt (both the true disc)",
            max_abs_diff=max_diff(ours, base),
        )

    def _perceive_inputs(self):
        front, back = self.patterns()
        near, far = LAYERED_DPT
        focus = (near + far) / 2  # between the layers: both are shifted in every view
        return front, back, self.geometry(near, far), focus

    def perceive(self) -> CaseResult:
        """The accurate eye's ``perceive`` (the default) against Eq. 1's grid, interleaved in the
        same run: what the accurate eye costs (the rows compare two eyes)."""
        front, back, geometry, focus = self._perceive_inputs()
        judge = layers.StackModel.create(geometry, self.front_hw, (self.size,) * 2, [focus])
        eq1 = layers.StackModel.create(geometry, self.front_hw, (self.size,) * 2, [focus], sampling=_EQ1)
        judge.perceive(front, back)  # the sampler built first: only a perceive's own transforms are recorded
        transforms = record_transforms(lambda: judge.perceive(front, back))
        t, te, tm, tme, tt = self.time(
            lambda: layers.perceive(front, back, geometry, focus),
            lambda: layers.perceive(front, back, geometry, focus, sampling=_EQ1),
            lambda: judge.perceive(front, back),  # a built model: its workspace reused
            lambda: eq1.perceive(front, back),
            transforms.replay(),  # the built perceive's transforms alone: the Fourier eye's floor
        )
        views, eq1_views = judge.n_views[0], eq1.n_views[0]
        built = {
            "built_ms": tm.ms,
            "built_cpu_ms": tm.cpu,
            "built_eq1_ms": tme.ms,
            "built_eq1_cpu_ms": tme.cpu,
            "built_cpu_ratio": tm.cpu / max(tme.cpu, 1e-9),
            "built_faults_per_call": tm.faults_per_call,
            "built_timing": tm.to_json(),
            "transform_planes": transforms.planes,
            "transform_lines": transforms.lines,
            "transforms_cpu_ms": tt.cpu,
            "transforms_cpu_ratio": tt.cpu / max(tme.cpu, 1e-9),
            "transforms_timing": tt.to_json(),
        }
        return CaseResult.timed(
            "perceive",
            self.size,
            t,
            te,
            self.floor(pass_bytes(judge, front.shape[0], forward=1)),
            baseline="Eq. 1 grid (ours)",
            eyes="accurate vs Eq. 1",
            note=(
                f"focus {focus:.2f} dpt between the layers; the accurate eye ({views} views: cells + "
                f"residuals) against Eq. 1's grid ({eq1_views} views, fast and biased) in the same run: "
                f"the accurate eye costs {t.ms / te.ms:.2f}x (CPU {t.cpu / max(te.cpu, 1e-9):.2f}x), "
                f"{t.faults_per_call:.0f} vs {te.faults_per_call:.0f} minor page faults per call; "
                f"on built models (detail: built_*) {tm.cpu / max(tme.cpu, 1e-9):.2f}x CPU, "
                f"{tm.faults_per_call:.0f} faults per call; its transforms alone ({transforms.planes} "
                f"2-D planes, {transforms.lines} 1-D lines; replayed, detail: transforms_*) {tt.cpu:.2f} ms CPU, "
                f"{tt.cpu / max(tme.cpu, 1e-9):.2f}x Eq. 1's whole perceive"
            ),
            detail={"views": views, "baseline_views": eq1_views, **built},
        )

    def perceive_far(self) -> CaseResult:
        """The accurate eye's ``perceive`` focused 2 dpt nearer than the front layer, where its
        slices work in the frame that moves with one layer (:mod:`gazelayer.layers.relative`),
        against the same eye kept in the present frame (its own cells per side), built models,
        interleaved; Eq. 1's grid beside them (detail)."""
        front, back = self.patterns()
        near, far = LAYERED_DPT
        focus = near + 2.0
        geometry = self.geometry(near, far)
        hw = (self.size,) * 2
        ours = layers.StackModel.create(geometry, self.front_hw, hw, [focus])
        side = layers.accurate.present_frame_side(geometry, self.front_hw, hw, focus)
        present = layers.accurate.AccurateSampler.for_model(
            layers.StackModel.create(geometry, self.front_hw, hw, [focus], n_side=side), relative_frame=False
        )
        eq1 = layers.StackModel.create(geometry, self.front_hw, hw, [focus], sampling=_EQ1)
        t, tp, te = self.time(
            lambda: ours.perceive(front, back),
            lambda: present.perceive(front, back),
            lambda: eq1.perceive(front, back),
        )
        frame = "relative" if ours.sampler.slices[0].relative is not None else "present"
        return CaseResult.timed(
            "perceive_far",
            self.size,
            t,
            tp,
            self.floor(pass_bytes(ours, front.shape[0], forward=1)),
            baseline="present frame",
            eyes="accurate, two frames",
            note=(
                f"focus {focus:.2f} dpt, 2 dpt nearer than the front: the {frame} frame with "
                f"{ours.sides[0]} cells per side against the present frame's {side}; Eq. 1's grid "
                f"({eq1.n_views[0]} views) {te.ms:.2f} ms, the accurate eye {t.ms / te.ms:.2f}x it"
            ),
            max_abs_diff=max_diff(ours.perceive(front, back), present.perceive(front, back)),
            detail={
                "eq1_ms": te.ms,
                "eq1_cpu_ms": te.cpu,
                "eq1_views": eq1.n_views[0],
                "cells_side": ours.sides[0],
                "present_side": side,
            },
        )

    def perceive_eq1(self) -> CaseResult:
        """``perceive`` with Eq. 1's grid on the inputs of :meth:`perceive`, against the sparse
        matrices of the same grid (the same eye)."""
        front, back, geometry, focus = self._perceive_inputs()
        ours = layers.perceive(front, back, geometry, focus, sampling=_EQ1)
        eq1 = layers.StackModel.create(geometry, self.front_hw, (self.size,) * 2, [focus], sampling=_EQ1)
        floor = self.floor(pass_bytes(eq1, front.shape[0], forward=1))
        note = f"focus {focus:.2f} dpt, Eq. 1's grid, {eq1.n_views[0]} views"
        if self.size > SPARSE_MAX_PX:
            (t,) = self.time(lambda: layers.perceive(front, back, geometry, focus, sampling=_EQ1))
            return CaseResult.timed(
                "perceive_eq1", self.size, t, None, floor, note=f"{note}; {self._sparse_note()}"
            )
        model = SparseTwoLayer.create(self.front_hw, (self.size,) * 2, geometry, [focus])
        f_np, b_np = front.cpu().numpy(), back.cpu().numpy()
        base = model.perceive(f_np, b_np)[0]
        t, tb = self.time(
            lambda: layers.perceive(front, back, geometry, focus, sampling=_EQ1),
            lambda: model.perceive(f_np, b_np),
        )
        return CaseResult.timed(
            "perceive_eq1",
            self.size,
            t,
            tb,
            floor,
            baseline="scipy.sparse Eq. 2",
            note=f"{note} (sparse: {len(model.front_mats[0])} views, {model.nnz / 1e6:.1f} M weights)",
            max_abs_diff=max_diff(ours, base),
        )

    def _ntf(self, sampling, iterations: int):
        stack = self.stack
        n = stack.shape[0]
        weights = torch.full((n,), 1.0 / n, dtype=torch.float64)
        return decompose.ntf_steps(
            stack,
            self.stack_dpt,
            weights,
            self.geometry(*LAYERED_DPT),
            self.front_hw,
            decompose.NTFSettings(
                iterations, 0.0, relaxation=1.0, momentum=False, line_search=False, sampling=sampling
            ),
        )

    def ntf_iteration(self) -> CaseResult:
        """An NTF iteration after the first (Eq. 4, ``relaxation=1``), on a built model: the time
        between two steps of :func:`gazelayer.decompose.ntf_steps` with the accurate eye NTF fits
        with, interleaved with the same of Eq. 1's grid (``detail``) and the sparse model's
        iteration from a known perceived stack (:func:`sparse_ntf_update`, its matrices built
        beforehand, as our model is): Eq. 1's grid, so the row compares two eyes, and ``detail``
        gives the same-eye ratio."""
        stack, n = self.stack, self.stack.shape[0]
        weights = torch.full((n,), 1.0 / n, dtype=torch.float64)
        near, far = LAYERED_DPT
        count = self.repeats + 3  # the warm-up and the repeats, after the start
        ours, ours_eq1 = self._ntf(layers.PupilSampling.ACCURATE, count), self._ntf(_EQ1, count)
        next(ours), next(ours_eq1)  # the starts; the warm-up is the first iteration
        c = stack.shape[1]
        fit = self.fit_model(near, far, self.stack_dpt)
        floor = self.floor(ntf_bytes(fit, c, 1, starts=0))
        eq1 = layers.StackModel.create(
            self.geometry(near, far), self.front_hw, (self.size,) * 2, self.stack_dpt, sampling=_EQ1
        )
        note = (
            f"an iteration after the first, the accurate eye at {decompose.FIT_CELL_PX} px cells "
            f"({sum(fit.n_views)} views over {n} slices) against Eq. 1's grid ({sum(eq1.n_views)} views)"
        )
        if self.size > SPARSE_MAX_PX:
            t, te = self.time(lambda: next(ours), lambda: next(ours_eq1))
            detail = {"eq1_ms": te.ms, "eq1_cpu_ms": te.cpu, "eq1_timing": te.to_json()}
            return CaseResult.timed(
                "ntf_iteration",
                self.size,
                t,
                None,
                floor,
                note=f"{note}; {self._sparse_note()}",
                detail=detail,
            )
        model = SparseTwoLayer.create(
            self.front_hw, (self.size,) * 2, self.geometry(near, far), self.stack_dpt.tolist()
        )
        target, w_np = stack.cpu().numpy(), weights.numpy()
        ones_f = np.ones((c, *self.front_hw), np.float32)
        ones_b = np.ones((c, self.size, self.size), np.float32)
        bf, bb, _ = sparse_ntf_iteration(model, target, w_np, ones_f, ones_b)
        perceived = model.perceive(bf, bb)
        t, te, tb = self.time(
            lambda: next(ours),
            lambda: next(ours_eq1),
            lambda: sparse_ntf_update(model, target, w_np, bf, bb, perceived),
        )
        one = decompose.ntf(
            stack,
            self.stack_dpt,
            weights,
            self.geometry(near, far),
            self.front_hw,
            decompose.NTFSettings(1, 0.0, relaxation=1.0, momentum=False, line_search=False, sampling=_EQ1),
        )
        return CaseResult.timed(
            "ntf_iteration",
            self.size,
            t,
            tb,
            floor,
            baseline="scipy.sparse Eq. 2",
            eyes="accurate vs Eq. 1",
            note=(
                f"{note}; the sparse iteration is Eq. 1's grid: {tb.ms / te.ms:.2f}x our Eq. 1 iteration "
                f"(same eye, detail), {tb.ms / t.ms:.2f}x our accurate one (|diff| of one iteration against Eq. 1)"
            ),
            max_abs_diff=max(max_diff(one.front, bf), max_diff(one.back, bb)),
            detail={
                "eq1_ms": te.ms,
                "eq1_cpu_ms": te.cpu,
                "same_eye_ratio": tb.ms / te.ms,
                "eq1_timing": te.to_json(),
            },
        )

    def panel_aligned(self) -> CaseResult:
        near, far = PANEL_ALIGNED_DPT
        stack = render.focal_stack(self.scene, [far, near], self.display.eye)
        # one system per geometry, its spectra kept on it (what a caller reusing a geometry does)
        system = panel_aligned.panel_aligned_system(
            tuple(stack[0].shape), self.geometry(near, far), self.front_hw
        )
        args = (system, stack[1], stack[0])
        ours = panel_aligned.system_closed_form(*args, order=10)
        base = panel_aligned.system_iterate(*args, steps=10)
        t, tb = self.time(
            lambda: panel_aligned.system_closed_form(*args, order=10),
            lambda: panel_aligned.system_iterate(*args, steps=10),
        )
        return CaseResult.timed(
            "panel_aligned",
            self.size,
            t,
            tb,
            self.floor(nbytes(stack, *ours)),
            baseline="m=10 steps of Eq. 5",
            note="closed form (Eq. 6, order 10) on a system built once vs 10 Jacobi steps, symmetric edges",
            max_abs_diff=max(max_diff(ours[0], base[0]), max_diff(ours[1], base[1])),
        )

    def panel_aligned_planned(self) -> list[CaseResult]:
        """The closed form as the planner pays it: ``planner.run`` of a panel-aligned plan (its
        two slices rendered, the closed form, no refinement), warm (the system and spectra taken
        from an :class:`~gazelayer.opcache.OperatorCache` that saw the geometry) and cold (built
        in the call, as without a cache), against the same plan with ten Jacobi steps of Eq. 5 in
        place of the closed form (the system built in the call); ``detail`` has the closed form
        alone, prebuilt, through the cache and built in the call."""
        near, far = PANEL_ALIGNED_DPT
        config = planner.PlannerConfig(panel_aligned_refine=0)
        plan = planner.Planner(self.display, config).plan(
            displays.Target((near + far) / 2, ViewVolume(near, far))
        )
        if plan.mode is not Mode.PANEL_ALIGNED:
            raise RuntimeError(f"the panel-aligned case planned {plan.mode}")
        geometry, eye, scene = self.geometry(near, far), self.display.eye, self.scene
        cache = OperatorCache()
        warm = planner.run(plan, scene, operators=cache)
        cold = planner.run(plan, scene)
        if not (torch.equal(warm.front, cold.front) and torch.equal(warm.back, cold.back)):
            raise RuntimeError("cached operators changed the panel-aligned patterns")

        def jacobi():
            stack = render.focal_stack(scene, plan.stack_dpt, eye)
            return panel_aligned.panel_aligned_iterate(stack[1], stack[0], geometry, self.front_hw, steps=10)

        stack = render.focal_stack(scene, plan.stack_dpt, eye)
        system = panel_aligned.panel_aligned_system(tuple(stack[0].shape), geometry, self.front_hw)
        cf = (stack[1], stack[0], geometry, self.front_hw)
        tw, tc, tb, t_pre, t_cached, t_fresh = self.time(
            lambda: planner.run(plan, scene, operators=cache),
            lambda: planner.run(plan, scene),
            jacobi,
            lambda: panel_aligned.system_closed_form(system, stack[1], stack[0]),
            lambda: panel_aligned.panel_aligned_closed_form(*cf, operators=cache),
            lambda: panel_aligned.panel_aligned_closed_form(*cf),
        )
        base = jacobi()
        diff = max(max_diff(warm.front, base[0]), max_diff(warm.back, base[1]))
        floor = self.floor(render_bytes(scene, 2) + nbytes(stack, warm.front, warm.back))
        detail = {
            "closed_form_prebuilt_ms": t_pre.ms,
            "closed_form_cached_ms": t_cached.ms,
            "closed_form_built_ms": t_fresh.ms,
            "closed_form_prebuilt_cpu_ms": t_pre.cpu,
            "closed_form_cached_cpu_ms": t_cached.cpu,
            "closed_form_built_cpu_ms": t_fresh.cpu,
            "cached_over_prebuilt": t_cached.ms / t_pre.ms,
            "built_over_prebuilt": t_fresh.ms / t_pre.ms,
            "cached_over_prebuilt_cpu": t_cached.cpu / max(t_pre.cpu, 1e-9),
            "cache": dataclasses.asdict(cache.stats),
            "closed_form_timing": {
                "prebuilt": t_pre.to_json(),
                "cached": t_cached.to_json(),
                "built": t_fresh.to_json(),
            },
        }
        out = []
        for label, t in (("warm", tw), ("cold", tc)):
            out.append(
                CaseResult.timed(
                    f"panel_aligned_planned:{label}",
                    self.size,
                    t,
                    tb,
                    floor,
                    baseline="the plan with 10 Jacobi steps",
                    note=(
                        f"planner.run, 2 slices + closed form, {label} "
                        + (
                            "(system and spectra from an OperatorCache)"
                            if label == "warm"
                            else "(built in the call)"
                        )
                        + f"; the closed form alone (wall / CPU ms): prebuilt {t_pre.ms:.2f} / "
                        f"{t_pre.cpu:.2f}, through the cache {t_cached.ms:.2f} / {t_cached.cpu:.2f} "
                        f"({t_cached.ms / t_pre.ms:.2f}x), built {t_fresh.ms:.2f} / {t_fresh.cpu:.2f} "
                        f"({t_fresh.ms / t_pre.ms:.2f}x)"
                    ),
                    max_abs_diff=diff,
                    detail={**detail, "warm": label == "warm"},
                )
            )
        return out

    def align(self) -> CaseResult:
        front, back = self.patterns()
        calib = bench_calibration()
        near, far = LAYERED_DPT
        out = align.align_patterns(front, back, near, far, calib)
        (t,) = self.time(lambda: align.align_patterns(front, back, near, far, calib))
        return CaseResult.timed(
            "align",
            self.size,
            t,
            None,
            self.floor(nbytes(front, back, *out)),
            note="non-identity calibration with per-channel distortion",
        )

    def _frame(self, name: str, target: displays.Target) -> CaseResult:
        ours = displays.Ours(self.display)
        calib = bench_calibration()

        def fn():
            shown = ours.show(self.scene, target)
            return shown, align.align_patterns(
                shown.front, shown.back, shown.front_dpt, shown.back_dpt, calib
            )

        shown, panels = fn()
        (t,) = self.time(fn)
        n_bytes = nbytes(shown.front, shown.back, *panels)  # the alignment
        plan = planner.Planner(self.display).plan(target)
        if plan.mode is Mode.VARIFOCAL:
            n_bytes += render_bytes(self.scene, 1)
        else:
            fit = self.fit_model(plan.front_dpt, plan.back_dpt, plan.stack_dpt)
            n_bytes += render_bytes(self.scene, len(plan.stack_dpt))
            n_bytes += ntf_bytes(fit, shown.back.shape[0], shown.iterations)
        return CaseResult.timed(
            name,
            self.size,
            t,
            None,
            self.floor(n_bytes),
            note=f"Ours.show ({shown.mode.name.lower()}, {shown.iterations} NTF iterations) + align",
        )

    def frame_varifocal(self) -> CaseResult:
        f = VARIFOCAL_DPT
        return self._frame("frame_varifocal", displays.Target(f, ViewVolume(f + 0.05, f - 0.05)))

    def frame_panel_aligned(self) -> CaseResult:
        near, far = PANEL_ALIGNED_DPT
        return self._frame("frame_panel_aligned", displays.Target((near + far) / 2, ViewVolume(near, far)))

    def frame_layered(self) -> CaseResult:
        near, far = LAYERED_DPT
        return self._frame("frame_layered", displays.Target((near + far) / 2, ViewVolume(near, far)))
