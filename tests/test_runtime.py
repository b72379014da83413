"""The runtime: worker, sinks, presenter alignment, the real pipeline, and a 10 000-frame soak."""

from __future__ import annotations

import dataclasses
import math
import time
import tracemalloc

import numpy as np
import pytest
import torch

from gazelayer import layers
from gazelayer.align import Calibration, LayerCalibration, align_patterns
from gazelayer.focus import FocusSource, Mode, ModeThresholds, scene_range_estimate
from gazelayer.hardware import DriveSpec, SimFault, SimFaultKind, SimulatedDrive, VirtualClock
from gazelayer.optics import prototype
from gazelayer.planner import LayeredStart, NTFSettings, Planner, PlannerConfig, Target
from gazelayer.runtime import (
    DecompositionWorker,
    Job,
    MemorySink,
    Patterns,
    PngSink,
    PresentedFrame,
    Runtime,
    RuntimeConfig,
    VideoSink,
    make_decomposer,
)
from gazelayer.tracking.sources import Fixation, ScriptedPath, SyntheticSource

DISPLAY = prototype().window(16)


def two_depth_map(n=16, near=2.5, far=0.5):
    d = torch.full((n, n), far)
    d[:, n // 2 :] = near
    return d


def ramp_scene(n=16):
    """A textured slanted wall from 0.8 dpt (left) to 1.6 dpt (right) on DISPLAY's grid."""
    from gazelayer.scene import Scene

    g = torch.Generator().manual_seed(0)
    depth = torch.linspace(0.8, 1.6, n)[None, :].expand(n, n).contiguous()
    return Scene(torch.rand(3, n, n, generator=g), depth, prototype().window(n).fov_rad, "ramp")


def alternating_path(fov, near=2.5, far=0.5, fixation_s=0.5):
    x = fov / 4
    return ScriptedPath((Fixation((-x, 0.0), far, fixation_s), Fixation((x, 0.0), near, fixation_s)))


def constant_decomposer(n_iter=3, bad_every=0):
    """Patterns of constant value per iteration; optionally a NaN pattern every ``bad_every`` jobs."""
    f, b = DISPLAY.front.n_px, DISPLAY.back.n_px

    def dec(job):
        for i in range(n_iter):
            v = 0.2 + 0.6 * (i + 1) / n_iter
            if bad_every and job.job_id % bad_every == 0 and i == 1:
                yield Patterns(
                    job.job_id,
                    i + 1,
                    torch.full((3, f, f), float("nan")),
                    torch.ones(3, b, b),
                    job.front_dpt,
                    job.back_dpt,
                    job.mode,
                )
                continue
            if bad_every and job.job_id % (bad_every + 1) == 0 and i == 2:
                raise RuntimeError("decomposer blew up")
            yield Patterns(
                job.job_id,
                i + 1,
                torch.full((3, f, f), v),
                torch.full((3, b, b), v),
                job.front_dpt,
                job.back_dpt,
                job.mode,
                i == n_iter - 1,
            )

    return dec


def make_job(job_id, mode=Mode.LAYERED, display=DISPLAY, depth_dpt=None, config=PlannerConfig()):
    """A job covering the scene's depth range, the mode forced to ``mode``."""
    est = scene_range_estimate(two_depth_map() if depth_dpt is None else depth_dpt)
    planner = Planner(display, dataclasses.replace(config, mode=mode))
    return Job(job_id, planner.plan(Target.from_estimate(est, display)), est, 0.0)


class TestWorker:
    def test_stepped_publishes_each_iteration(self):
        w = DecompositionWorker(constant_decomposer(3), threaded=False)
        w.submit(make_job(1))
        seen = []
        for _ in range(5):
            w.step(1)
            seen.append(w.latest().count)
        assert seen == [1, 2, 3, 3, 3] and w.finished == 1

    def test_newer_job_supersedes(self):
        w = DecompositionWorker(constant_decomposer(10), threaded=False)
        w.submit(make_job(1))
        w.step(2)
        w.submit(make_job(2))
        w.submit(make_job(3))  # replaces 2 while it waits: one pending job at most
        w.step(1)
        assert w.latest().job_id == 3 and w.superseded == 1 and w._jobs.qsize() == 0

    def test_rejects_non_finite_and_survives_errors(self):
        w = DecompositionWorker(constant_decomposer(3, bad_every=1), threaded=False)
        w.submit(make_job(2))  # job 2: NaN at iteration 2, raises at iteration 3 (2 % (1 + 1) == 0)
        w.step(5)
        assert w.latest().count == 1 and w.rejected == 1 and w.failed == 1 and w.errors

    def test_threaded(self):
        w = DecompositionWorker(constant_decomposer(3), threaded=True)
        try:
            w.submit(make_job(1))
            t0 = time.monotonic()
            while w.finished < 1 and time.monotonic() - t0 < 5:
                time.sleep(0.01)
            assert w.finished == 1 and w.latest().count == 3
        finally:
            w.close()
        assert not w._thread.is_alive()

    def test_invalid(self):
        with pytest.raises(ValueError):
            DecompositionWorker("ntf")
        with pytest.raises(RuntimeError):
            w = DecompositionWorker(constant_decomposer(), threaded=True)
            try:
                w.step()
            finally:
                w.close()


class TestSinks:
    def _frame(self, i=0):
        return PresentedFrame(
            i, 0.0, torch.rand(3, 8, 8), torch.rand(3, 16, 16), 1.0, 0.5, Mode.LAYERED, 1, 1
        )

    def test_memory_bounded(self):
        s = MemorySink(3)
        for i in range(10):
            s.write(self._frame(i))
        assert len(s.frames) == 3 and s.count == 10 and s.frames[0].index == 7

    def test_png(self, tmp_path):
        import cv2

        s = PngSink(tmp_path)
        f = self._frame(5)
        s.write(f)
        img = cv2.imread(str(tmp_path / "back_000005.png"))
        expect = (f.back.clamp(0, 1) * 255 + 0.5).to(torch.uint8).permute(1, 2, 0).numpy()[..., ::-1]
        assert np.array_equal(img, expect)
        assert (tmp_path / "front_000005.png").exists()

    def test_video(self, tmp_path):
        import cv2

        p = tmp_path / "run.avi"
        s = VideoSink(p, fps=60)
        for i in range(5):
            s.write(self._frame(i))
        s.close()
        cap = cv2.VideoCapture(str(p))
        n = 0
        while cap.read()[0]:
            n += 1
        cap.release()
        assert n == 5


def homed_drives(clock, spec, faults_back=()):
    front = SimulatedDrive(spec, clock, name="front", start_dpt=0.0)
    back = SimulatedDrive(spec, clock, name="back", start_dpt=0.0, faults=faults_back)
    return front, back


class TestPresenter:
    def test_warp_uses_current_positions(self):
        """A slow decomposition while the drives travel: every frame is warped for the drives'
        positions at that vsync, not for the targets the patterns were computed for."""
        clock = VirtualClock()
        spec = DriveSpec.from_display(DISPLAY)
        front, back = homed_drives(clock, spec)
        # a calibration whose magnification depends on position, so the warp reveals the position
        lc = LayerCalibration(scale_poly=((1.0, -0.04), (1.0, -0.04)))
        calib = Calibration(lc, lc)
        used = []

        def spy(f, b, fd, bd, cal):
            used.append((fd, bd, front.state().position_dpt, back.state().position_dpt))
            return align_patterns(f, b, fd, bd, cal)

        depth = two_depth_map()
        src = SyntheticSource(alternating_path(DISPLAY.fov_rad, fixation_s=2.0), 0.05, seed=1)
        pattern = torch.rand(3, 8, 8), torch.rand(3, 16, 16)

        def slow(job):
            for i in range(200):
                yield Patterns(
                    job.job_id, i + 1, pattern[0], pattern[1], job.front_dpt, job.back_dpt, job.mode
                )

        sink = MemorySink(400)
        rt = Runtime(
            DISPLAY,
            depth,
            src,
            front,
            back,
            slow,
            clock,
            [sink],
            calib=calib,
            align_fn=spy,
            config=RuntimeConfig(accuracy_deg=0.05),
        )
        rt.run(180)
        rt.close()
        assert len(used) >= 170
        for fd, bd, f_now, b_now in used:
            assert (fd, bd) == (f_now, b_now)
        moving = [
            f for f in sink.frames if f.job_id > 0 and abs(f.front_dpt - rt.worker.latest().front_dpt) > 0.05
        ]
        assert moving, "the drives never lagged their targets"
        for f in moving[:5]:
            p = rt.worker.latest()
            expect = align_patterns(p.front, p.back, f.front_dpt, f.back_dpt, calib)
            wrong = align_patterns(p.front, p.back, p.front_dpt, p.back_dpt, calib)
            assert torch.allclose(f.back, expect[1]) and not torch.allclose(f.back, wrong[1])


class TestRuntime:
    def test_volume_follows_vergence_and_report_keys(self):
        clock = VirtualClock()
        spec = DriveSpec.from_display(DISPLAY)
        front, back = homed_drives(clock, spec)
        src = SyntheticSource(
            alternating_path(DISPLAY.fov_rad, fixation_s=1.0), 0.05, seed=2, tracker_delay_s=0.012
        )
        rt = Runtime(
            DISPLAY,
            two_depth_map(),
            src,
            front,
            back,
            constant_decomposer(),
            clock,
            config=RuntimeConfig(accuracy_deg=0.05),
        )
        r = rt.run(240)
        rt.close()
        assert set(r) == {
            "frames",
            "decompositions",
            "samples",
            "latency_ms",
            "drive_faults",
            "volumes_dpt",
            "vergence_dpt",
            "focus_source",
            "mode",
        }
        assert set(r["samples"]) == {
            "received",
            "accepted",
            "without_vergence",
            "dropped",
            "low_confidence",
            "late",
            "reordered",
            "garbage",
        }
        assert set(r["latency_ms"]) == {
            f"{p}{q}" for p in ("", "tracker_", "total_") for q in ("median", "p99")
        }
        assert len(r["volumes_dpt"]) == len(r["vergence_dpt"]) == len(r["focus_source"]) == 240
        assert len(r["mode"]) == 240
        # each frame's mode is the planner's choice for that frame's volume (default thresholds)
        for vol, mode in zip(r["volumes_dpt"], r["mode"]):
            if vol is not None:
                half = (vol[0] - vol[1]) / 2
                assert mode == (
                    "varifocal" if half < 0.08 else "panel_aligned" if half < 0.125 else "layered"
                )
        assert "scene_range" not in r["focus_source"][6:]  # only while waiting for the first sample
        assert r["focus_source"][100] == "both" and r["focus_source"][40] == "both"
        # mid-fixation frames: far fixation on 0.5 dpt, near one on 2.5 dpt
        for frame, truth in ((40, 0.5), (100, 2.5), (160, 0.5), (220, 2.5)):
            near, far = r["volumes_dpt"][frame]
            assert far - 1e-6 <= truth <= near + 1e-6
            assert r["vergence_dpt"][frame] == pytest.approx(truth, abs=0.1)
        lat = r["latency_ms"]
        # the runtime's part: no reordering delay by default (issue 27), shown at the earliest on
        # the next vsync
        assert 1000 / 60 - 1e-6 <= lat["median"] < 80
        # the tracker's own part is the synthetic tracker's 12 ms, and the total adds up
        assert lat["tracker_median"] == pytest.approx(12.0) and lat["tracker_p99"] == pytest.approx(12.0)
        assert lat["total_median"] == pytest.approx(lat["median"] + 12.0)

    def test_mode_thresholds_of_the_planner_config(self):
        """The runtime's modes follow ``PlannerConfig.thresholds`` (``gazelayer run
        --varifocal-below-dpt/--panel-aligned-below-dpt``, e.g. a display's derived ones): the same
        run with a 2 deg tracker is partly layered by the paper's thresholds, all varifocal with
        thresholds above every half-width, and never varifocal (outside zero-width volumes) with
        thresholds below every one."""

        def modes(thresholds):
            clock = VirtualClock()
            front, back = homed_drives(clock, DriveSpec.from_display(DISPLAY))
            src = SyntheticSource(alternating_path(DISPLAY.fov_rad), 2.0, seed=3)
            config = RuntimeConfig(accuracy_deg=2.0, planner=PlannerConfig(thresholds=thresholds))
            rt = Runtime(
                DISPLAY, two_depth_map(), src, front, back, constant_decomposer(), clock, config=config
            )
            r = rt.run(240)
            rt.close()
            return [(m, v) for m, v in zip(r["mode"], r["volumes_dpt"]) if m is not None]

        paper = modes(ModeThresholds())
        assert {m for m, _ in paper} == {"varifocal", "layered"}
        assert {m for m, _ in modes(ModeThresholds(3.0, 4.0))} == {"varifocal"}
        low = modes(ModeThresholds(1e-4, 2e-4))
        assert all(m == "layered" for m, (near, far) in low if near - far > 1e-3)
        assert any(m == "layered" for m, _ in low) and len(low) == len(paper)

    def test_run_cli_refuses_bad_thresholds(self, capsys):
        from gazelayer.cli import main

        args = ["run", "--frames", "2", "--size", "16", "--quiet"]
        assert main([*args, "--varifocal-below-dpt", "0.2", "--panel-aligned-below-dpt", "0.1"]) == 2
        assert "--varifocal-below-dpt/--panel-aligned-below-dpt" in capsys.readouterr().err
        assert main([*args, "--varifocal-below-dpt", "nan"]) == 2

    def test_scene_range_without_samples(self):
        clock = VirtualClock()
        spec = DriveSpec.from_display(DISPLAY)
        front, back = homed_drives(clock, spec)
        src = SyntheticSource(alternating_path(DISPLAY.fov_rad), 0.05, drop_rate=1.0)
        rt = Runtime(DISPLAY, two_depth_map(), src, front, back, constant_decomposer(), clock)
        r = rt.run(30)
        assert r["volumes_dpt"][-1] == [2.5, 0.5] and r["vergence_dpt"][-1] is None
        assert rt._job.estimate.source is FocusSource.SCENE_RANGE

    def test_gaze_far_outside_covers_the_scene_checked_once(self, monkeypatch):
        """A gaze far outside the field: the planner checks it once per frame (``Fused.outside_field``),
        the runtime notes it and covers the scene's range, computed once for the whole run."""
        import gazelayer.fusion as fusion

        calls = []
        original = fusion.scene_range_estimate
        monkeypatch.setattr(
            fusion, "scene_range_estimate", lambda *a, **k: calls.append(1) or original(*a, **k)
        )
        checks = []
        in_field = fusion.gaze_in_field
        monkeypatch.setattr(fusion, "gaze_in_field", lambda *a: checks.append(1) or in_field(*a))
        clock = VirtualClock()
        front, back = homed_drives(clock, DriveSpec.from_display(DISPLAY))
        path = ScriptedPath((Fixation((DISPLAY.fov_rad + math.radians(5), 0.0), 1.0, 10.0),))  # 2 deg slack
        src = SyntheticSource(path, 0.05, seed=1)
        rt = Runtime(DISPLAY, two_depth_map(), src, front, back, constant_decomposer(), clock)
        r = rt.run(30)
        rt.close()
        assert r["volumes_dpt"][-1] == [2.5, 0.5] and r["vergence_dpt"][-1] is None
        assert rt._job.estimate.source is FocusSource.SCENE_RANGE and rt._job.sample_received_s is None
        assert rt.counts["gaze_outside_field"] > 20 and len(calls) == 1
        assert len(checks) == rt.counts["gaze_outside_field"]  # once per frame with a reading

    def test_invalid(self):
        clock = VirtualClock()
        spec = DriveSpec.from_display(DISPLAY)
        f, b = homed_drives(clock, spec)
        src = SyntheticSource(alternating_path(DISPLAY.fov_rad), 0.05)
        with pytest.raises(ValueError, match="depth_dpt"):
            Runtime(DISPLAY, torch.full((16, 16), float("nan")), src, f, b, constant_decomposer(), clock)
        with pytest.raises(ValueError, match=r"depth_dpt is 8 px wide.*window\(8\)"):  # not the field
            Runtime(DISPLAY, torch.ones(16, 8), src, f, b, constant_decomposer(), clock)
        with pytest.raises(ValueError, match="retarget_dpt"):
            RuntimeConfig(retarget_dpt=-1.0)

    def test_real_pipeline(self):
        from gazelayer.scene import builtin

        display = prototype().window(24)
        scene = builtin("candle", n_px=24)
        clock = VirtualClock()
        spec = DriveSpec.from_display(display)
        front, back = homed_drives(clock, spec)
        from gazelayer.tracking.sources import scene_path

        src = SyntheticSource(scene_path(scene.depth_dpt, scene.fov_rad, seed=1), 0.5, seed=3)
        sink = MemorySink(200)
        rt = Runtime(
            display,
            scene.depth_dpt,
            src,
            front,
            back,
            make_decomposer(scene, display),
            clock,
            [sink],
            config=RuntimeConfig(
                accuracy_deg=0.5,
                iterations_per_frame=2,
                planner=PlannerConfig(ntf=NTFSettings(5), warm_start=True),
            ),
        )
        r = rt.run(60)
        rt.close()
        assert rt.worker.failed == 0, list(rt.worker.errors)
        assert r["decompositions"] >= 1
        shown = [f for f in sink.frames if f.job_id > 0]
        assert shown and all(0 <= float(f.back.min()) and float(f.back.max()) <= 1 for f in shown)
        assert shown[-1].back.shape == (3, 24, 24) and shown[-1].front.shape == (3, 12, 12)


class TestMakeDecomposer:
    @staticmethod
    def _setup(config=PlannerConfig(ntf=NTFSettings(3, tol=0.0), layered_start=LayeredStart.TRANSPARENT)):
        display, scene = DISPLAY, ramp_scene()
        return display, scene, make_job(1, Mode.LAYERED, display, scene.depth_dpt, config)

    def test_layered_job_publishes_the_ntf_iterates(self):
        from gazelayer.decompose import ntf
        from gazelayer.render import focal_stack

        display, scene, job = self._setup()
        published = list(make_decomposer(scene, display)(job))
        assert [p.count for p in published] == [1, 2, 3] and [p.final for p in published] == [
            False,
            False,
            True,
        ]
        plan = job.plan
        assert (plan.front_dpt, plan.back_dpt) == (job.volume.near_dpt, job.volume.far_dpt)
        stack = focal_stack(scene, plan.stack_dpt, display.eye)
        seen = []
        ntf(
            stack,
            plan.stack_dpt,
            plan.weights,
            layers.LayerGeometry(job.front_dpt, job.back_dpt, display.fov_rad, display.eye),
            display.front.n_px,
            NTFSettings(
                3,
                0.0,
                relaxation=plan.config.ntf.relaxation,
                momentum=plan.config.ntf.momentum,
                line_search=plan.config.ntf.line_search,
            ),
            callback=lambda i, f, b: seen.append((f, b)),
        )
        for p, (f, b) in zip(published, seen, strict=True):
            assert torch.equal(p.front, f) and torch.equal(p.back, b)

    def test_warm_start_only_when_the_config_asks(self):
        display, scene, cold = self._setup()
        init = (torch.zeros(3, 8, 8), torch.full((3, 16, 16), 0.5))
        for warm in (False, True):
            _, _, job = self._setup(
                PlannerConfig(
                    ntf=NTFSettings(1, tol=0.0), layered_start=LayeredStart.TRANSPARENT, warm_start=warm
                )
            )
            job = dataclasses.replace(job, init=init)
            (p,) = make_decomposer(scene, display)(job)
            (q,) = make_decomposer(scene, display)(dataclasses.replace(job, init=None))
            assert torch.equal(p.back, q.back) is not warm
        with pytest.raises(ValueError, match="init"):
            list(make_decomposer(scene, display)(dataclasses.replace(cold, init=(torch.ones(3, 4, 4),) * 2)))

    def test_newer_job_supersedes_a_running_ntf(self):
        display, scene, job = self._setup(PlannerConfig(ntf=NTFSettings(30, tol=0.0)))
        w = DecompositionWorker(make_decomposer(scene, display), threaded=False)
        w.submit(job)
        assert w.step(2) == 2 and w.latest().job_id == 1 and w.latest().count == 2
        w.submit(dataclasses.replace(job, job_id=2, created_s=0.1))
        w.step(1)
        assert w.latest().job_id == 2 and w.latest().count == 1 and w.superseded == 1 and w.failed == 0
        w.close()

    def test_refuses_a_plan_for_another_display(self):
        display, scene, job = self._setup()
        other = prototype().window(16)
        other = dataclasses.replace(other, near_limit_dpt=4.0)
        with pytest.raises(ValueError, match="another display"):
            list(make_decomposer(scene, other)(job))


class TestRuntimeDrivesWhatOursShows:
    """Issue 14's must-hold: for the same target, the patterns the runtime publishes are, bit for
    bit, those :class:`gazelayer.displays.Ours` evaluates (the planner's steps in order; a job
    superseded early published a prefix of them)."""

    @staticmethod
    def _run(config, frames=90, retarget_dpt=0.1):
        from gazelayer.tracking.sources import scene_path

        display, scene = DISPLAY, ramp_scene()
        clock = VirtualClock()
        front, back = homed_drives(clock, DriveSpec.from_display(display))
        src = SyntheticSource(scene_path(scene.depth_dpt, scene.fov_rad, seed=2), 0.5, seed=4)
        real = make_decomposer(scene, display)
        jobs, published = {}, {}

        def spy(job):  # records what the runtime's worker publishes, changes nothing
            jobs[job.job_id] = job
            for p in real(job):
                published.setdefault(job.job_id, []).append(p)
                yield p

        rt = Runtime(
            display,
            scene.depth_dpt,
            src,
            front,
            back,
            spy,
            clock,
            config=RuntimeConfig(accuracy_deg=0.5, planner=config, retarget_dpt=retarget_dpt),
        )
        rt.run(frames)
        rt.close()
        assert rt.worker.failed == 0, list(rt.worker.errors)
        return display, scene, jobs, published

    @pytest.mark.parametrize("mode", [None, *Mode])
    def test_published_patterns_equal_ours(self, mode):
        from gazelayer import displays

        config = PlannerConfig(mode=mode, ntf=NTFSettings(4, tol=0.0), panel_aligned_refine=2)
        display, scene, jobs, published = self._run(config)
        finished = [j for j, ps in published.items() if ps[-1].final]
        assert finished, "no job ran to the end"
        modes = set()
        for job_id, ps in published.items():
            job = jobs[job_id]
            ours = displays.Ours(display, config)
            target = displays.Target.from_estimate(job.estimate, display)
            plan = ours.plan(target)
            assert (plan.mode, plan.volume, plan.front_dpt, plan.back_dpt) == (
                job.mode,
                job.volume,
                job.front_dpt,
                job.back_dpt,
            )
            seen = []
            shown = ours.show(scene, target, callback=lambda i, f, b, seen=seen: seen.append((i, f, b)))
            assert len(ps) <= len(seen)
            for p, (i, f, b) in zip(ps, seen):
                assert (
                    p.count == i and p.iteration == i and torch.equal(p.front, f) and torch.equal(p.back, b)
                )
            if ps[-1].final:
                assert len(ps) == len(seen)
                assert torch.equal(ps[-1].front, shown.front) and torch.equal(ps[-1].back, shown.back)
                assert (shown.front_dpt, shown.back_dpt, shown.mode) == (p.front_dpt, p.back_dpt, p.mode)
            modes.add(job.mode)
        assert modes == {mode} if mode is not None else len(modes) >= 2, modes

    def test_first_job_with_the_default_warm_start(self):
        """With the runtime's default (warm start on) the first job has nothing to start from,
        so it too publishes what Ours shows."""
        from gazelayer import displays

        config = dataclasses.replace(RuntimeConfig().planner, ntf=NTFSettings(4, tol=0.0), mode=Mode.LAYERED)
        assert config.warm_start
        display, scene, jobs, published = self._run(config, retarget_dpt=1.0)  # fewer jobs
        first = published[1]
        seen = []
        target = displays.Target.from_estimate(jobs[1].estimate, display)
        displays.Ours(display, config).show(scene, target, callback=lambda i, f, b: seen.append((f, b)))
        assert first[-1].final and len(first) == len(seen) >= 2
        for p, (f, b) in zip(first, seen):
            assert torch.equal(p.front, f) and torch.equal(p.back, b)


class _Checker:
    """A sink that checks every frame without keeping it."""

    def __init__(self):
        self.count = 0
        self.bad = 0
        self.stale = 0

    def write(self, f):
        self.count += 1
        for img in (f.front, f.back):
            if not (bool(torch.isfinite(img).all()) and float(img.min()) >= 0 and float(img.max()) <= 1):
                self.bad += 1
        self.stale += f.stale

    def close(self):
        pass


def _soak(
    untraced: int,
    warm: int,
    measured: int,
    stall_at_s: float,
    loss_tol: float,
    garbage_tol: float,
    grow_kib: int,
) -> None:
    """Run virtual-clock frames with 10 % lost samples, 1 % garbage, a NaN pattern every 7th job
    and a back-drive stall at ``stall_at_s``: ``untraced`` frames, then ``warm`` traced ones (long
    enough for every ring buffer to hold only traced objects: the gaze window's 2 x 1024 samples
    take about 1100 frames), then ``measured`` frames over which traced memory may grow by at most
    ``grow_kib`` KiB."""
    frames = untraced + warm + measured
    clock = VirtualClock()
    spec = DriveSpec.from_display(DISPLAY)
    front, back = homed_drives(clock, spec, faults_back=(SimFault(SimFaultKind.STALL, stall_at_s, 1.5),))
    src = SyntheticSource(
        alternating_path(DISPLAY.fov_rad, fixation_s=0.5),
        0.05,
        120.0,
        drop_rate=0.1,
        garbage_rate=0.01,
        seed=5,
    )
    checker = _Checker()
    rt = Runtime(
        DISPLAY,
        two_depth_map(),
        src,
        front,
        back,
        constant_decomposer(3, bad_every=7),
        clock,
        [checker],
        config=RuntimeConfig(accuracy_deg=0.05),
    )
    rt.run(untraced)  # untraced (tracing triples the cost of every allocation)
    tracemalloc.start()
    try:
        rt.run(warm)  # the traced part's own first allocations, and the buffers refilled
        base, _ = tracemalloc.get_traced_memory()
        rt.run(measured)
        end, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    r = rt.report()
    rt.close()
    assert r["frames"] == frames and checker.count == frames and checker.bad == 0
    assert end - base < grow_kib * 1024, f"memory grew by {(end - base) / 1024:.0f} KiB"
    ticks = src.stats.received + src.stats.lost
    assert abs(src.stats.lost / ticks - 0.1) < loss_tol
    assert abs(r["samples"]["garbage"] / ticks - 0.01) < garbage_tol
    stalls = [f for f in r["drive_faults"] if f["kind"] == "stall"]
    assert len(stalls) == 1 and stalls[0]["drive"] == "back"
    assert stall_at_s <= stalls[0]["time_s"] <= stall_at_s + 0.5
    assert (
        rt.worker.rejected > 0 and rt.worker.failed > 0
    )  # the bad decompositions happened, and were survived
    per_second = frames > 3600  # the report keeps one entry per second beyond an hour of frames
    n = math.floor(frames / 60) + 1 if per_second else frames
    assert len(r["volumes_dpt"]) == len(r["vergence_dpt"]) == n


def test_soak_2100_frames():
    """The soak in the default run: 35 s of virtual time (4200 tracker ticks: the loss and garbage
    rates within 4 and 3 standard deviations), memory flat over 600 frames, the stall reported."""
    _soak(300, 1200, 600, 20.0, loss_tol=0.02, garbage_tol=0.005, grow_kib=64)


@pytest.mark.slow
def test_soak_10000_frames():
    """The long soak: 167 s of virtual time, memory flat over 4000 frames."""
    _soak(5000, 1000, 4000, 100.0, loss_tol=0.01, garbage_tol=0.003, grow_kib=128)
