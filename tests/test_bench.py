"""Benchmark harness (issue 10): the baselines compute what the core computes, and the harness's
output has the documented schema. No timing is asserted."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from gazelayer import bench, decompose, layers, optics, planner, render, timing
from gazelayer.cli import main as cli_main
from gazelayer.focus import ViewVolume

FOV_32 = optics.prototype().window(32).back.fov_rad


def _patterns(front_hw, back_hw, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(3, *front_hw, generator=g), torch.rand(3, *back_hw, generator=g)


class TestSparseSamplingMatrix:
    def test_rows_are_bilinear_weights(self):
        m = bench.sparse_sampling_matrix((12, 10), (6, 5), 0.13, -0.4)
        assert m.shape == (120, 30)
        np.testing.assert_allclose(np.asarray(m.sum(axis=1)).ravel(), 1.0, atol=1e-6)
        assert (m.data >= 0).all()

    def test_matches_grid_sample(self):
        x = torch.rand(2, 7, 9, dtype=torch.float64)
        m = bench.sparse_sampling_matrix((11, 13), (7, 9), 0.3, -0.55)  # shifts reach beyond the edges
        gx = (2 * torch.arange(13, dtype=torch.float64) + 1) / 13 - 1 + 0.3
        gy = (2 * torch.arange(11, dtype=torch.float64) + 1) / 11 - 1 - 0.55
        grid = torch.stack(torch.meshgrid(gx, gy, indexing="xy"), -1)[None]
        ref = torch.nn.functional.grid_sample(
            x[None], grid, mode="bilinear", padding_mode="border", align_corners=False
        )[0]
        got = (m @ x.reshape(2, -1).T.numpy()).T.reshape(2, 11, 13)
        np.testing.assert_allclose(got, ref.numpy(), atol=1e-6)


EQ1 = layers.PupilSampling.EQ1  # the sparse matrices are Eq. 1's pupil grid: the fast model


class TestSparseTwoLayer:
    @pytest.mark.parametrize("focus_dpt", [1.0, 1.17, 1.3, 2.0])
    def test_equals_perceive(self, focus_dpt):
        front, back = _patterns((16, 16), (32, 32))
        ours = layers.perceive(front, back, layers.LayerGeometry(1.3, 1.0, FOV_32), focus_dpt, sampling=EQ1)
        model = bench.SparseTwoLayer.create(
            (16, 16), (32, 32), layers.LayerGeometry(1.3, 1.0, FOV_32), [focus_dpt]
        )
        base = model.perceive(front.numpy(), back.numpy())[0]
        np.testing.assert_allclose(base, ours.numpy(), atol=1e-4)

    def test_non_square_and_stack(self):
        front, back = _patterns((10, 14), (20, 28), seed=3)
        focus = torch.tensor([0.9, 1.4])
        ours = layers.perceive_stack(front, back, layers.LayerGeometry(1.5, 0.8, FOV_32), focus, sampling=EQ1)
        model = bench.SparseTwoLayer.create(
            (10, 14), (20, 28), layers.LayerGeometry(1.5, 0.8, FOV_32), focus.tolist()
        )
        np.testing.assert_allclose(model.perceive(front.numpy(), back.numpy()), ours.numpy(), atol=1e-4)
        assert model.nnz > 0

    @pytest.mark.parametrize(
        "front_hw, back_hw", [((16, 16), (32, 32)), ((10, 10), (24, 24)), ((12, 9), (24, 27))]
    )
    def test_stack_model_equals_sparse(self, front_hw, back_hw):
        """Both code paths of layers.StackModel (translations for integer ratios, grid_sample
        otherwise), forward and per-slice adjoints, against the independent sparse matrices."""
        front, back = _patterns(front_hw, back_hw, seed=5)
        focus = [1.0, 1.25, 1.5, 2.2]  # on the back layer, between, on the front layer, beyond
        geo = layers.LayerGeometry(1.5, 1.0, FOV_32)
        model = layers.StackModel.create(geo, front_hw, back_hw, torch.tensor(focus), sampling=EQ1)
        sparse = bench.SparseTwoLayer.create(front_hw, back_hw, layers.LayerGeometry(1.5, 1.0, FOV_32), focus)
        np.testing.assert_allclose(
            model.perceive(front, back).numpy(), sparse.perceive(front.numpy(), back.numpy()), atol=1e-5
        )
        y = torch.rand(2, 4, 3, *back_hw, generator=torch.Generator().manual_seed(6))
        for layer, fixed in ((layers.Layer.FRONT, back), (layers.Layer.BACK, front)):
            ours = model.adjoint(layer, fixed, y, per_slice=True)
            for g in range(2):
                ref = sparse.adjoint(layer, fixed.numpy(), y[g].numpy())
                np.testing.assert_allclose(ours[g].numpy(), ref, atol=1e-5 * float(np.abs(ref).max()))

    def test_adjoint_is_transpose(self):
        front, back = _patterns((8, 8), (16, 16), seed=1)
        model = bench.SparseTwoLayer.create(
            (8, 8), (16, 16), layers.LayerGeometry(1.4, 1.0, FOV_32), [1.1, 1.3]
        )
        y = np.random.default_rng(0).random((2, 3, 16, 16)).astype(np.float32)
        lhs = float((model.perceive(front.numpy(), back.numpy()) * y).sum())
        rhs = float((model.adjoint(layers.Layer.FRONT, back.numpy(), y).sum(0) * front.numpy()).sum())
        assert lhs == pytest.approx(rhs, rel=1e-4)
        rhs = float((model.adjoint(layers.Layer.BACK, front.numpy(), y).sum(0) * back.numpy()).sum())
        assert lhs == pytest.approx(rhs, rel=1e-4)


class TestSparseNTFIteration:
    @staticmethod
    def _case():
        """A 32-px bench scene's 4-slice stack, uniform weights, layers at 1.3 / 1.0 dpt, its sparse
        model, and the sparse model's first iteration from transparent layers."""
        scene = bench.bench_scene(32)
        depths = render.stack_depths(1.3, 1.0, 0.1)
        stack = render.focal_stack(scene, depths)
        w = torch.full((4,), 0.25, dtype=torch.float64)
        geometry = layers.LayerGeometry(1.3, 1.0, scene.fov_rad)
        model = bench.SparseTwoLayer.create((16, 16), (32, 32), geometry, depths.tolist())
        ones = np.ones((3, 16, 16), np.float32), np.ones((3, 32, 32), np.float32)
        first = bench.sparse_ntf_iteration(model, stack.numpy(), w.numpy(), *ones)

        def ours(iterations):
            return decompose.ntf(
                stack,
                depths,
                w,
                geometry,
                (16, 16),
                decompose.NTFSettings(
                    iterations, 0.0, relaxation=1.0, momentum=False, line_search=False, sampling=EQ1
                ),
            )

        return stack, w, model, first, ours

    def test_equals_one_ntf_iteration(self):
        _, _, _, (f, b, obj), ours = self._case()
        res = ours(1)
        np.testing.assert_allclose(f, res.front.numpy(), atol=1e-4)
        np.testing.assert_allclose(b, res.back.numpy(), atol=1e-4)
        assert obj == pytest.approx(float(res.objective[-1]), rel=1e-3)

    def test_update_continues_the_iteration(self):
        """Two sparse iterations -- the first, then :func:`bench.sparse_ntf_update` from its
        perceived stack (what the bench times) -- equal ``ntf(max_iterations=2)`` under Eq. 1."""
        stack, w, model, (f, b, _), ours = self._case()
        res = ours(2)
        f2, b2, perceived, obj = bench.sparse_ntf_update(
            model, stack.numpy(), w.numpy(), f, b, model.perceive(f, b)
        )
        np.testing.assert_allclose(f2, res.front.numpy(), atol=1e-4)
        np.testing.assert_allclose(b2, res.back.numpy(), atol=1e-4)
        np.testing.assert_allclose(perceived, model.perceive(f2, b2), atol=1e-6)
        assert obj == pytest.approx(float(res.objective[-1]), rel=1e-3)
        assert not np.allclose(f2, f, atol=1e-3)  # the second iteration moved the front


class TestLoopFocalStack:
    def test_equals_focal_stack(self):
        scene = bench.bench_scene(40)
        depths = [0.8, 1.2, 2.5]  # the last blurs by ~ 13 px: render's FFT path
        ours = render.focal_stack(scene, depths)
        base = bench.loop_focal_stack(scene, depths)
        assert base.shape == ours.shape == (3, 3, 40, 40)
        torch.testing.assert_close(base, ours, atol=1e-4, rtol=0)


class TestTiming:
    def test_time_and_floor_positive(self):
        assert bench.time_ms(lambda: torch.ones(10).sum(), "cpu", repeats=2) > 0
        bandwidth = bench.copy_bandwidth("cpu", repeats=1, n_bytes=1 << 20)
        assert bandwidth > 0 and bench.floor_ms(1 << 16, bandwidth) == pytest.approx((1 << 16) / bandwidth)

    @pytest.mark.parametrize("kwargs", [{"repeats": 0}, {"warmup": -1}, {"repeats": 1.5}])
    def test_invalid(self, kwargs):
        with pytest.raises(ValueError, match="repeats"):
            bench.time_ms(lambda: None, "cpu", **kwargs)
        with pytest.raises(ValueError, match="n_bytes"):
            bench.floor_ms(0, 1.0)
        with pytest.raises(ValueError, match="bandwidth"):
            bench.floor_ms(10, 0.0)
        with pytest.raises(ValueError, match="n_bytes"):
            bench.copy_bandwidth("cpu", n_bytes=2)


class TestInterleaved:
    def test_order_and_fields(self):
        calls = []
        a, b = (lambda: calls.append("a")), (lambda: calls.append("b"))
        ta, tb = timing.interleaved([a, b], "cpu", repeats=3, warmup=1)
        assert calls == ["a", "b"] + ["a", "b"] * 3  # warm-ups, then A, B, A, B, ...
        for t in (ta, tb):
            assert len(t.wall_ms) == len(t.cpu_ms) == len(t.minor_faults) == 3
            assert t.ms == min(t.wall_ms) and t.cpu == min(t.cpu_ms) and t.spread >= 0
            assert set(t.to_json()) == {
                "ms",
                "median_ms",
                "cpu_ms",
                "spread",
                "minor_faults_per_call",
                "runs",
            }

    def test_counts_page_faults_and_cpu(self):
        """Touching 64 MiB of fresh memory (above glibc's largest mmap threshold, so mapped anew)
        faults in every page: 16 k of 4 KiB, or 32 where transparent huge pages (2 MiB) back it;
        busy work takes CPU time."""

        def touch():
            np.ones(1 << 24, dtype=np.float32)

        def busy():
            x = 0
            for i in range(200_000):
                x += i

        fresh, work = timing.interleaved([touch, busy], "cpu", repeats=2)
        assert fresh.faults_per_call >= 16
        assert max(work.cpu_ms) > 0

    def test_invalid(self):
        with pytest.raises(ValueError, match="repeats"):
            timing.interleaved([lambda: None], "cpu", repeats=0)
        with pytest.raises(ValueError, match="fns"):
            timing.interleaved([], "cpu")
        with pytest.raises(ValueError, match="runs"):
            timing.Timing((), (), (), (), ())


class TestFloorBytes:
    """The floor counts the bytes of every pass over every pupil view and slice (issue 19)."""

    def test_pass_and_ntf_bytes(self):
        geo = layers.LayerGeometry(1.3, 1.0, FOV_32)
        model = layers.StackModel.create(geo, (16, 16), (32, 32), torch.tensor([1.0, 1.15, 1.3]))
        image = 3 * 32 * 32 * 4
        views = sum(model.n_views)
        assert model.n_views[0] == 1 and model.n_views[2] == 1 and views > 3  # focused on a layer: 1
        assert bench.pass_bytes(model, 3, forward=1) == 3 * views * image
        assert bench.pass_bytes(model, 3, adjoint_stacks=(2,)) == 5 * views * image
        # ntf(max_iterations=1): start, then 2 forward and 2 adjoint passes of 2 stacks: 19 images
        assert bench.ntf_bytes(model, 3, 1) == 19 * views * image
        assert bench.ntf_bytes(model, 3, 4, starts=2) == (6 + 4 * 16) * views * image

    def test_render_bytes(self):
        scene = bench.bench_scene(16)
        assert bench.render_bytes(scene, 2) == 2 * (3 + 1 + 3) * 16 * 16 * 4


class TestRecordTransforms:
    """The recorder sees every transform a call makes, restores :mod:`torch.fft`, and its replay
    makes the same calls."""

    def test_accurate_perceive_transforms(self):
        geo = layers.LayerGeometry(1.3, 1.0, FOV_32)
        model = layers.StackModel.create(geo, (16, 16), (32, 32), [1.15])  # both layers blurred
        front, back = _patterns((16, 16), (32, 32))
        s = model.sampler.slices[0]
        assert all(s.moving) and s.relative is None and s.rows
        model.perceive(front, back)
        log = bench.record_transforms(lambda: model.perceive(front, back))
        # per layer and colour one forward 2-D transform; per row of cells and for the disc one
        # column pass (a line per column of the half spectrum), per cell and for the disc one row
        # pass (a line per row the crop keeps)
        fh, fw = model.sampler.grid.fft_hw
        assert log.planes == 2 * 3
        assert log.lines == 2 * 3 * ((len(s.rows) + 1) * (fw // 2 + 1) + (len(s.area) + 1) * 32)
        assert {c.name for c in log.calls} == {"rfft2", "ifft", "irfft"}
        assert torch.fft.rfft2 is bench.transforms._ORIGINAL["rfft2"]  # restored
        log.replay()()  # same calls on zeros, no error

    def test_restored_after_an_error(self):
        def boom():
            torch.fft.rfft(torch.zeros(4))
            raise RuntimeError("inside")

        with pytest.raises(RuntimeError, match="inside"):
            bench.record_transforms(boom)
        assert all(getattr(torch.fft, n) is bench.transforms._ORIGINAL[n] for n in bench.transforms.RECORDED)

    def test_planes_and_replay(self):
        def work():
            torch.fft.rfft2(torch.rand(2, 5, 8, 6))
            torch.fft.irfft(torch.rand(3, 7, dtype=torch.complex64), 12, -1)
            torch.fft.fft(torch.rand(4, 6, dtype=torch.complex128), dim=0)

        log = bench.record_transforms(work)
        assert [c.count for c in log.calls] == [10, 3, 6] and (log.planes, log.lines) == (10, 9)
        assert dict(log.calls[1].kwargs) == {"n": 12, "dim": -1}
        log.replay()()

    def test_rejects_non_callable(self):
        with pytest.raises(ValueError, match="callable"):
            bench.record_transforms(3)


class TestTwoDimensionalFilters:
    def test_a_copy_without_rows_and_only_for_the_accurate_eye(self):
        geo = layers.LayerGeometry(1.9, 0.7, FOV_32)
        model = layers.StackModel.create(geo, (16, 16), (32, 32), [1.1])
        plain = bench.two_dimensional_filters(model)
        assert model.sampler.slices[0].rows and not plain.sampler.slices[0].rows  # the argument kept
        assert plain.sampler.workspace is not model.sampler.workspace
        eq1 = layers.StackModel.create(geo, (16, 16), (32, 32), [1.1], sampling=EQ1)
        with pytest.raises(ValueError, match="accurate eye"):
            bench.two_dimensional_filters(eq1)


class TestRunBench:
    def test_report_and_json_schema(self):
        cases = ["perceive", "perceive_eq1", "panel_aligned", "align"]
        report = bench.run_bench("cpu", 16, repeats=2, cases=cases)
        data = report.to_json()
        assert set(data) == {"device", "threads", "repeats", "loadavg", "copy_gb_per_s", "cases"}
        assert data["device"] == "cpu" and data["threads"] == torch.get_num_threads()
        assert data["copy_gb_per_s"] > 0 and data["repeats"] == 2 and len(data["loadavg"]) == 3
        assert [c["name"] for c in data["cases"]] == cases
        for c in data["cases"]:
            assert set(c) == bench.CASE_KEYS
            assert c["size"] == 16 and c["ms"] > 0 and c["floor_ms"] > 0 and c["cpu_ms"] >= 0
            assert c["x_floor"] == pytest.approx(c["ms"] / c["floor_ms"])
            runs = c["timing"]["ms"]["runs"]
            assert len(runs["wall_ms"]) == 2 and c["ms"] == min(runs["wall_ms"])  # the minimum
            assert c["minor_faults_per_call"] >= 0 and c["timing"]["ms"]["spread"] >= 0
        perceive, eq1, closed, aligned = data["cases"]
        assert aligned["baseline_ms"] is None and aligned["timing"]["baseline_ms"] is None
        for c in (perceive, eq1, closed):
            assert c["baseline_ms"] == min(c["timing"]["baseline_ms"]["runs"]["wall_ms"])
            assert c["ratio"] == pytest.approx(c["baseline_ms"] / c["ms"])
        # the rows that compare eyes say so; the sparse baseline runs Eq. 1's grid like its row
        assert perceive["eyes"] == "accurate vs Eq. 1" and perceive["detail"]["views"] > 1
        assert perceive["detail"]["transform_planes"] > 0 and perceive["detail"]["transforms_cpu_ms"] > 0
        assert perceive["detail"]["transform_lines"] >= 0
        assert eq1["eyes"] == closed["eyes"] == bench.SAME_EYE
        # same outputs as the baselines
        assert report.cases[1].max_abs_diff < 1e-4 and report.cases[2].max_abs_diff < 1e-4
        table = report.table()
        for word in ("device cpu", "threads", "float32", "16x16", "x floor", "baseline ms", "cpu ms", "eyes"):
            assert word in table

    def test_panel_aligned_planned(self):
        """Warm and cold rows of the closed form as the planner pays it, beside ten Jacobi steps
        (the same patterns with and without the cache, else the case raises)."""
        report = bench.run_bench("cpu", 16, repeats=1, cases=["panel_aligned_planned"])
        warm, cold = report.cases
        assert (warm.name, cold.name) == ("panel_aligned_planned:warm", "panel_aligned_planned:cold")
        assert warm.detail["warm"] and not cold.detail["warm"]
        assert warm.baseline_ms == cold.baseline_ms > 0 and warm.max_abs_diff < 0.05
        d = warm.detail
        assert d["cache"]["hits"] >= 2 and d["cache"]["misses"] == 1  # built once, then reused
        assert d["cached_over_prebuilt"] == pytest.approx(
            d["closed_form_cached_ms"] / d["closed_form_prebuilt_ms"]
        )

    def test_time_to_quality(self, monkeypatch):
        """Three scenes at each size, the first step within 1 dB of the converged or at 40 dB."""
        from gazelayer.bench import quality, targets

        monkeypatch.setattr(targets, "QUALITY_SIZES", (12,))
        monkeypatch.setattr(targets, "PEER_MAX_ITERATIONS", 8)  # a short peer and reference
        monkeypatch.setattr(quality, "_CONVERGED", decompose.NTFSettings(max_iterations=10, tol=1e-4))
        report = bench.run_bench("cpu", 16, repeats=1, cases=["time_to_quality"])
        assert [(c.name, c.size) for c in report.cases] == [
            (f"time_to_quality:{s}", n) for n in (12, 16) for s in ("wall", "planes", "shelf")
        ]
        for c in report.cases:
            d = c.detail
            assert d["criterion_db"] == min(d["converged_db"] - 1.0, 40.0) and d["threads"] == 1
            k = d["step"]
            if k is None:
                assert c.ms is None and all(p < d["criterion_db"] for p in d["psnr_db"])
                continue
            assert d["psnr_db"][k] >= d["criterion_db"] and all(
                p < d["criterion_db"] for p in d["psnr_db"][:k]
            )
            assert c.ms == d["step_ms"][k] and c.cpu_ms == d["step_cpu_ms"][k] >= 0
            # the peer: judged alike, from the same depth split (its first step), same eye
            peer = d["peer"]
            assert c.baseline == "autograd + Adam" and c.eyes == bench.SAME_EYE
            assert len(peer["psnr_db"]) == len(peer["step_ms"]) >= 1
            kp = peer["step"]
            if kp is not None:
                assert c.baseline_ms == peer["step_ms"][kp] and peer["psnr_db"][kp] >= d["criterion_db"]
        json.dumps(report.to_json())

    def test_adam_peer(self):
        """The peer starts from the depth split, takes the asked Adam steps through the
        differentiable model, keeps the patterns in [0, 1] and lowers Eq. 3's objective."""
        from gazelayer.bench.measure import fit_model
        from gazelayer.bench.peer import adam_steps

        display = optics.prototype().window(16)
        scene = bench.bench_planes_scene(16)
        plan = planner.Planner(display).plan(planner.Target(1.15, ViewVolume(1.3, 1.0)))
        steps = list(adam_steps(plan, scene, iterations=25))
        assert [s.ntf_iterations for s in steps] == list(range(26)) and steps[-1].final
        split = decompose.depth_split(
            scene.color, scene.depth_dpt, plan.front_dpt, plan.back_dpt, (8, 8), floor=plan.config.warm_floor
        )
        assert torch.equal(steps[0].front, split[0]) and torch.equal(steps[0].back, split[1])
        stack = render.focal_stack(scene, plan.stack_dpt, display.eye)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad)
        model = fit_model(geometry, (8, 8), (16, 16), plan.stack_dpt)

        def objective(s):
            return float(decompose.weighted_objective(stack, model.perceive(s.front, s.back), plan.weights))

        assert objective(steps[-1]) < 0.9 * objective(steps[0])
        assert all(0 <= float(s.front.min()) and float(s.back.max()) <= 1 for s in steps)
        assert not any(s.front.requires_grad or s.back.requires_grad for s in steps)
        with pytest.raises(ValueError, match="iterations"):
            next(adam_steps(plan, scene, iterations=-1))

    def test_invalid(self):
        with pytest.raises(ValueError, match="cases"):
            bench.run_bench("cpu", 16, cases=["nope"])
        with pytest.raises(ValueError, match="repeats"):
            bench.run_bench("cpu", 16, repeats=0)
        with pytest.raises(ValueError, match="size"):
            bench.bench_scene(4)
        if not torch.cuda.is_available():
            with pytest.raises(ValueError, match="cuda"):
                bench.run_bench("cuda", 16)


class TestCLI:
    def test_json_file(self, tmp_path, capsys):
        out = tmp_path / "b.json"
        rc = cli_main(
            [
                "bench",
                "--size",
                "16",
                "--repeats",
                "1",
                "--cases",
                "perceive,frame_varifocal",
                "--json",
                str(out),
            ]
        )
        assert rc == 0
        data = json.loads(out.read_text())
        assert [c["name"] for c in data["cases"]] == ["perceive", "frame_varifocal"]
        assert set(data["cases"][1]) == bench.CASE_KEYS
        assert "frame_varifocal" in capsys.readouterr().out

    def test_bad_arguments(self, capsys):
        with pytest.raises(SystemExit):
            cli_main(["bench", "--cases", "nope"])
        assert cli_main(["bench", "--size", "4"]) == 2
        assert cli_main(["bench", "--size", "16", "--repeats", "0"]) == 2
        assert "repeats" in capsys.readouterr().err

    def test_time_to_target(self, capsys):
        """Every mode and layered start, (a) first pattern and (b) within 1 dB, with PSNRs that
        say why; the varifocal mode's only step is its target."""
        report = bench.run_bench("cpu", 8, repeats=1, cases=["time_to_target"])
        names = [c.name for c in report.cases]
        variants = {n.split(":", 1)[1] for n in names}
        want = {"varifocal", "panel_aligned"} | {f"layered-{s.value}" for s in planner.LayeredStart}
        default = planner.PlannerConfig().layered_start.value
        coarse = {f"{scene}layered-{s}-coarse" for scene in ("", "planes/") for s in ("transparent", default)}
        coarse |= {
            f"{scene}layered-{default}-{option}"
            for scene in ("", "planes/")
            for option in ("no-line-search", "plain")
        }
        assert want | coarse <= variants and "layered-transparent-warm-jump" in variants
        assert len(names) == 2 * len(variants)
        for c in report.cases:
            d = c.detail
            assert len(d["psnr_db"]) == len(d["step_ms"]) == len(d["ntf_iterations"]) >= 1
            assert all(a <= b for a, b in zip(d["step_ms"], d["step_ms"][1:]))  # times from the target
            if c.name.startswith("to_target_first"):
                assert d["step"] == 0 and c.ms == pytest.approx(d["step_ms"][0] + d["align_ms"])
            elif d["step"] is not None:
                k = d["step"]
                assert d["psnr_db"][k] >= d["converged_db"] - 1.0
                assert all(p < d["converged_db"] - 1.0 for p in d["psnr_db"][:k])
            if c.ms is not None:
                assert c.floor_ms > 0 and c.x_floor == c.ms / c.floor_ms
            assert d["coarse_iterations"] == (10 if d["variant"].endswith("-coarse") else 0)
            paper = "transparent" in d["variant"]  # the paper's NTF, Eq. 4
            plain = paper or d["variant"].endswith("-plain") or d["mode"] == "varifocal"
            assert d["momentum"] is (not plain)
            assert d["line_search"] is (not plain and not d["variant"].endswith("-no-line-search"))
            shown = [p for t, p in zip(d["step_ms"], d["psnr_db"]) if t + d["align_ms"] <= 1000]
            assert d["psnr_at_1s_db"] == (shown[-1] if shown else None)
            if c.name.split(":")[1].startswith("layered"):
                assert c.baseline == "paper's start" and c.baseline_ms > 0
        vf = [c for c in report.cases if c.name.endswith(":varifocal")]
        assert all(c.ms == vf[0].ms and c.detail["psnr_db"] == [math.inf] for c in vf)
        json.dumps(report.to_json())  # serialisable
        assert "to_target_1dB:layered-transparent" in report.table()

    def test_case_names_match(self):
        from gazelayer.cli.bench import CASE_NAMES

        assert CASE_NAMES == bench.CASES

    def test_every_case_has_a_time_estimate(self):
        from gazelayer.cli.bench import CASE_NAMES, CASE_SECONDS_32PX, bench_seconds

        assert set(CASE_SECONDS_32PX) == set(CASE_NAMES)
        every = bench_seconds(32, 1, CASE_NAMES)
        assert every.seconds == pytest.approx(sum(f + 2 * r for f, r in CASE_SECONDS_32PX.values()))
