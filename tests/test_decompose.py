"""NTF decomposition of a focal stack into two layers (gazelayer.decompose; paper Sec. 3.4, Eq. 3-4)."""

from __future__ import annotations

import math

import pytest
import torch

from gazelayer import decompose, layers, optics
from gazelayer.decompose import Update
from ntf_calls import ntf, ntf_steps, settings

FOV = optics.prototype().window(32).fov_rad
D1, D2 = 1.5, 1.0
GEO = layers.LayerGeometry(D1, D2, FOV)
FOCUS = torch.tensor([1.0, 1.25, 1.5])
W = torch.full((3,), 1 / 3)


def _rand(*shape, seed=0, lo=0.2):
    g = torch.Generator().manual_seed(seed)
    return lo + (1 - lo) * torch.rand(*shape, generator=g)


@pytest.fixture(scope="module")
def realisable():
    front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
    return layers.perceive_stack(front, back, GEO, FOCUS)


def _psnr(a, b):
    return 10 * math.log10(1.0 / float(((a - b) ** 2).mean()))


class TestNTF:
    def test_realisable_target_reaches_40db(self, realisable):
        res = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=60, tol=0)
        fit = layers.perceive_stack(res.front, res.back, GEO, FOCUS)
        assert _psnr(fit, realisable) > 40
        # the reported objective is Eq. 3 of the returned patterns, under the eye they were fitted by
        model = layers.StackModel.create(
            layers.LayerGeometry(D1, D2, FOV), (16, 16), (32, 32), FOCUS, cell_px=decompose.FIT_CELL_PX
        )
        fitted = model.perceive(res.front, res.back)
        assert math.isclose(
            float(res.objective[-1]), float(decompose.weighted_objective(realisable, fitted, W)), rel_tol=1e-4
        )

    def test_fit_with_the_eye_that_judges(self, realisable):
        # patterns fitted with Eq. 1's biased grid look worse to the accurate eye (issue 13)
        ev = torch.tensor([1.0, 1.1, 1.25, 1.4, 1.5])
        truth = layers.perceive_stack(*self._truth(), GEO, ev)
        psnr = {}
        for sampling in layers.PupilSampling:
            res = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=40, tol=0, sampling=sampling)
            psnr[sampling] = _psnr(layers.perceive_stack(res.front, res.back, GEO, ev), truth)
            assert bool((res.objective[1:] <= res.objective[:-1] * (1 + 1e-6)).all())
        assert psnr[layers.PupilSampling.ACCURATE] > psnr[layers.PupilSampling.EQ1] + 3

    @staticmethod
    def _truth():
        return _rand(3, 16, 16), _rand(3, 32, 32, seed=1)

    def test_objective_never_increases(self, realisable):
        res = ntf(realisable, FOCUS, torch.tensor([0.5, 0.2, 0.3]), GEO, 16, max_iterations=15, tol=0)
        obj = res.objective
        assert obj.shape == (16,) and res.iterations == 15
        assert bool((obj[1:] <= obj[:-1] * (1 + 1e-6)).all())
        assert float(obj[-1]) < 0.1 * float(obj[0])

    def test_patterns_in_unit_range_and_shapes(self, realisable):
        res = ntf(realisable, FOCUS, W, GEO, (16, 16), max_iterations=5)
        assert res.front.shape == (3, 16, 16) and res.back.shape == (3, 32, 32)
        for p in (res.front, res.back):
            assert float(p.min()) >= 0 and float(p.max()) <= 1

    def test_unrealisable_bright_target_stays_in_range(self):
        # a target brighter than the transparent display can show pushes the update above 1
        target = torch.ones(3, 3, 32, 32)
        res = ntf(target, FOCUS, W, GEO, 16, max_iterations=3)
        assert float(res.front.max()) <= 1 and float(res.back.max()) <= 1
        assert torch.allclose(res.front, torch.ones_like(res.front))

    def test_zeros_in_target_give_no_nan(self):
        target = _rand(3, 3, 32, 32, seed=4, lo=0.0)
        target[:, :, 8:20, 8:20] = 0.0
        for update in Update:
            res = ntf(target, FOCUS, W, GEO, 16, max_iterations=4, update=update)
            assert torch.isfinite(res.front).all() and torch.isfinite(res.back).all()
            assert torch.isfinite(res.objective).all()
        all_black = ntf(torch.zeros(3, 3, 32, 32), FOCUS, W, GEO, 16, max_iterations=3)
        assert torch.isfinite(all_black.front).all() and float(all_black.objective[-1]) < 1e-6

    def test_printed_update_also_fits(self, realisable):
        res = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=10, tol=0, update=Update.PRINTED)
        assert float(res.objective[-1]) < 0.1 * float(res.objective[0])

    def test_printed_equals_ratio_for_a_single_slice(self, realisable):
        kw = dict(max_iterations=3, tol=0)
        a = ntf(realisable[1:2], FOCUS[1:2], torch.ones(1), GEO, 16, **kw)
        b = ntf(realisable[1:2], FOCUS[1:2], torch.ones(1), GEO, 16, update=Update.PRINTED, **kw)
        assert torch.allclose(a.front, b.front, atol=1e-6) and torch.allclose(a.back, b.back, atol=1e-6)

    def test_zero_weight_slices_are_ignored(self, realisable):
        kw = dict(max_iterations=3, tol=0)
        a = ntf(realisable, FOCUS, torch.tensor([0.5, 0.0, 0.5]), GEO, 16, **kw)
        b = ntf(realisable[[0, 2]], FOCUS[[0, 2]], torch.tensor([0.5, 0.5]), GEO, 16, **kw)
        assert torch.allclose(a.front, b.front) and torch.allclose(a.back, b.back)

    def test_tolerance_stops_early(self, realisable):
        res = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=200, tol=0.05)
        assert res.converged and res.iterations < 200 and res.objective.shape == (res.iterations + 1,)
        o = res.objective
        assert abs(float(o[-2] - o[-1])) <= 0.05 * float(o[-2])
        assert abs(float(o[-3] - o[-2])) > 0.05 * float(o[-3])  # it stopped at the first such step
        none = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=0)
        assert none.iterations == 0 and torch.equal(none.front, torch.ones(3, 16, 16))

    def test_callback_sees_every_iteration(self, realisable):
        seen = []
        res = ntf(
            realisable,
            FOCUS,
            W,
            GEO,
            16,
            max_iterations=4,
            tol=0,
            callback=lambda i, f, b: seen.append((i, f.clone(), b.clone())),
        )
        assert [s[0] for s in seen] == [1, 2, 3, 4]
        assert torch.equal(seen[-1][1], res.front) and torch.equal(seen[-1][2], res.back)

    def test_init_is_used_and_not_modified(self, realisable):
        f0, b0 = torch.full((3, 16, 16), 0.7), torch.full((3, 32, 32), 0.9)
        keep = f0.clone()
        res0 = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=0, init=(f0, b0))
        assert torch.equal(res0.front, f0) and torch.equal(f0, keep)
        res = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=2, init=(f0, b0))
        assert torch.equal(f0, keep) and not torch.equal(res.front, f0)

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            (dict(weights=torch.tensor([0.5, 0.5, 0.5])), "sum to 1"),
            (dict(weights=torch.tensor([1.5, -0.5, 0.0])), "weights"),
            (dict(weights=torch.tensor([0.5, 0.5])), "weights"),
            (dict(focus_dpt=torch.tensor([1.0, 1.2])), "focus_dpt"),
            (dict(fov_rad=0.0), "fov_rad"),
            (dict(front_px=0), "front_px"),
            (dict(stack=torch.full((3, 3, 32, 32), float("nan"))), "stack"),
            (dict(stack=torch.full((3, 3, 32, 32), -0.1)), "stack"),
            (dict(stack=torch.ones(3, 32, 32)), "stack"),
            (dict(init=(torch.ones(3, 8, 8), torch.ones(3, 32, 32))), "init front"),
            (dict(init=(torch.ones(3, 16, 16), torch.full((3, 32, 32), 1.5))), "init back"),
            (dict(max_iterations=-1), "max_iterations"),
            (dict(update="printed"), "update"),
            (dict(sampling="eq1"), "sampling"),
            (dict(cell_px=0.0), "cell_px"),
        ],
    )
    def test_invalid_input(self, kwargs, match):
        args = dict(
            stack=torch.full((3, 3, 32, 32), 0.5),
            focus_dpt=FOCUS,
            weights=W,
            front_dpt=D1,
            back_dpt=D2,
            front_px=16,
            fov_rad=FOV,
        )
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            geometry = layers.LayerGeometry(args.pop("front_dpt"), args.pop("back_dpt"), args.pop("fov_rad"))
            ntf(geometry=geometry, **args)
        with pytest.raises(ValueError, match="geometry"):
            ntf(torch.full((3, 3, 32, 32), 0.5), FOCUS, W, (D1, D2, FOV), 16)


class TestNTFSteps:
    def test_same_iterates_as_ntf_with_callback(self, realisable):
        kw = dict(max_iterations=4, tol=0, update=Update.RATIO_OF_SUMS)
        seen = []
        res = ntf(realisable, FOCUS, W, GEO, 16, callback=lambda i, f, b: seen.append((i, f, b)), **kw)
        steps = list(ntf_steps(realisable, FOCUS, W, GEO, 16, **kw))
        assert [s.iteration for s in steps] == [0, 1, 2, 3, 4]
        assert torch.equal(steps[0].front, torch.ones(3, 16, 16)) and torch.equal(
            steps[0].back, torch.ones(3, 32, 32)
        )
        for (i, f, b), s in zip(seen, steps[1:]):
            assert i == s.iteration and torch.equal(f, s.front) and torch.equal(b, s.back)
        assert torch.equal(torch.tensor([s.objective for s in steps], dtype=torch.float64), res.objective)
        assert not any(s.converged for s in steps) and not res.converged

    def test_stops_where_ntf_stops(self, realisable):
        res = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=200, tol=0.05)
        steps = list(ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=200, tol=0.05))
        assert steps[-1].iteration == res.iterations and steps[-1].converged and res.converged
        assert [s.converged for s in steps[:-1]] == [False] * res.iterations
        assert torch.equal(steps[-1].front, res.front) and torch.equal(steps[-1].back, res.back)

    def test_one_run_equals_chained_single_iterations(self, realisable):
        # what a caller publishing every iterate did before: ntf(max_iterations=1) from the last result
        f0, b0 = torch.full((3, 16, 16), 0.7), torch.full((3, 32, 32), 0.9)
        init = (f0, b0)
        chained = []
        for _ in range(3):
            r = ntf(realisable, FOCUS, W, GEO, 16, max_iterations=1, tol=0, init=init)
            init = (r.front, r.back)
            chained.append((r.front, r.back, float(r.objective[-1])))
        steps = list(ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=3, tol=0, init=(f0, b0)))[1:]
        for (f, b, o), s in zip(chained, steps, strict=True):
            assert torch.equal(f, s.front) and torch.equal(b, s.back) and o == s.objective

    def test_checks_arguments_when_called(self, realisable):
        with pytest.raises(ValueError, match="stack"):
            ntf_steps(torch.ones(3, 32, 32), FOCUS, W, GEO, 16)
        with pytest.raises(ValueError, match="tol"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, tol=math.nan)

    def test_close_early(self, realisable):
        it = ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=50, tol=0)
        first = [next(it), next(it)]
        it.close()
        assert next(it, None) is None and first[1].iteration == 1


class TestCandidates:
    """Several starting points (issue 19): the NTF takes the one with the lowest objective."""

    def test_starts_from_the_best_candidate(self, realisable):
        bad, good = (
            (torch.full((3, 16, 16), 0.1), torch.full((3, 32, 32), 0.1)),
            (_rand(3, 16, 16, seed=4), _rand(3, 32, 32, seed=5)),
        )
        kw = dict(max_iterations=2, tol=0)
        alone = {
            k: list(ntf_steps(realisable, FOCUS, W, GEO, 16, init=p, **kw))
            for k, p in (("bad", bad), ("good", good))
        }
        assert alone["good"][0].objective < alone["bad"][0].objective
        for init, cands, want in ((bad, [good], 1), (good, [bad], 0), (None, [bad, good], 2)):
            got = list(ntf_steps(realisable, FOCUS, W, GEO, 16, init=init, candidates=cands, **kw))
            assert all(s.start == want for s in got)
            for s, ref in zip(got, alone["good"], strict=True):  # the same iterates as from the good one
                assert torch.equal(s.front, ref.front) and torch.equal(s.back, ref.back)
                assert s.objective == ref.objective
        res = ntf(realisable, FOCUS, W, GEO, 16, init=bad, candidates=[good], **kw)
        assert torch.equal(res.back, alone["good"][-1].back)

    def test_invalid_candidates(self, realisable):
        with pytest.raises(ValueError, match="candidate 0 back"):
            ntf_steps(
                realisable, FOCUS, W, GEO, 16, candidates=[(torch.ones(3, 16, 16), torch.ones(3, 8, 8))]
            )
        with pytest.raises(ValueError, match="candidate 1 front"):
            ntf_steps(
                realisable,
                FOCUS,
                W,
                GEO,
                16,
                candidates=[
                    (torch.ones(3, 16, 16), torch.ones(3, 32, 32)),
                    (torch.full((3, 16, 16), 2.0), torch.ones(3, 32, 32)),
                ],
            )
        with pytest.raises(ValueError, match="candidates"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, candidates=torch.ones(2))
        with pytest.raises(ValueError, match="grad"):
            ntf_steps(
                realisable,
                FOCUS,
                W,
                GEO,
                16,
                candidates=[(torch.ones(3, 16, 16, requires_grad=True), torch.ones(3, 32, 32))],
            )


class TestRelaxation:
    """Over-relaxed updates (issue 19): ratio^omega, a refused step redone with Eq. 4's."""

    def test_monotone_and_not_worse_than_eq4(self, realisable):
        kw = dict(max_iterations=15, tol=0)
        plain = ntf(realisable, FOCUS, W, GEO, 16, **kw)
        assert torch.equal(ntf(realisable, FOCUS, W, GEO, 16, relaxation=1.0, **kw).back, plain.back)
        for omega in (1.5, 2.0, 3.0):
            res = ntf(realisable, FOCUS, W, GEO, 16, relaxation=omega, **kw)
            obj = res.objective
            assert bool((obj[1:] <= obj[:-1]).all()), omega  # the safeguard keeps it monotone
            assert float(obj[-1]) <= float(plain.objective[-1]), omega
            assert 0 <= float(res.front.min()) and float(res.back.max()) <= 1

    def test_a_refused_step_is_redone_with_eq4(self, realisable):
        steps = list(ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=8, tol=0, relaxation=3.0))
        assert not steps[0].relaxed and not steps[1].relaxed  # the first iteration is Eq. 4's
        # from the same state, a refused relaxed try leaves exactly Eq. 4's step
        for a, b in zip(steps[1:], steps[2:]):
            if not b.relaxed:
                one = list(
                    ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=1, tol=0, init=(a.front, a.back))
                )[1]
                assert torch.equal(one.front, b.front) and torch.equal(one.back, b.back)
                break
        else:
            pytest.fail("omega = 3 was never refused on this case")

    @pytest.mark.parametrize("bad", [0.5, 3.5, math.nan, "2"])
    def test_invalid(self, realisable, bad):
        with pytest.raises(ValueError, match="relaxation"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, relaxation=bad)


class TestThreads:
    def test_result_does_not_depend_on_the_thread_count(self, realisable):
        """Beyond float rounding (issue 19): the same fit on 1 and 2 torch threads."""
        before = torch.get_num_threads()
        out = []
        try:
            for threads in (1, 2):
                torch.set_num_threads(threads)
                for coarse, momentum, line_search in (
                    (0, False, False),
                    (3, False, False),
                    (0, True, False),
                    (0, True, True),
                ):  # plain, coarse-to-fine, momentum, momentum with the line search
                    out.append(
                        ntf(
                            realisable, FOCUS, W, GEO, 16, max_iterations=8, tol=0, relaxation=2.0,
                            coarse_iterations=coarse, momentum=momentum, line_search=line_search,
                        )
                    )  # fmt: skip
        finally:
            torch.set_num_threads(before)
        for one, two in zip(out[:4], out[4:]):
            torch.testing.assert_close(one.front, two.front, atol=1e-5, rtol=0)
            torch.testing.assert_close(one.back, two.back, atol=1e-5, rtol=0)
            torch.testing.assert_close(one.objective, two.objective, atol=0, rtol=1e-5)


class TestWeightedObjective:
    def test_values(self):
        t = torch.zeros(2, 1, 2, 2)
        p = torch.stack([torch.full((1, 2, 2), 0.1), torch.full((1, 2, 2), 0.2)])
        val = decompose.weighted_objective(t, p, torch.tensor([0.25, 0.75]))
        assert math.isclose(float(val), 0.25 * 0.01 + 0.75 * 0.04, rel_tol=1e-6)


class TestCoarseToFine:
    """Coarse-to-fine NTF (issue 19): a fit at half the resolution, upsampled, as one more start."""

    def test_downsample_is_the_area_mean(self):
        x = torch.arange(2 * 4 * 6, dtype=torch.float32).reshape(2, 4, 6)
        want = (x[:, 0::2, 0::2] + x[:, 1::2, 0::2] + x[:, 0::2, 1::2] + x[:, 1::2, 1::2]) / 4
        torch.testing.assert_close(decompose.downsample(x), want)
        stack = torch.stack([x, 2 * x])
        torch.testing.assert_close(decompose.downsample(stack), torch.stack([want, 2 * want]))
        assert decompose.downsample(torch.rand(3, 5, 7)).shape == (3, 3, 4)  # odd sides: ceil
        assert decompose.downsample(torch.rand(3, 1, 1)).shape == (3, 1, 1)

    def test_upsample_is_bilinear_between_the_centres(self):
        # a linear ramp survives the 2x2 means and the bilinear upsampling inside the edge pixels
        ramp = (0.1 + 0.02 * torch.arange(16.0))[None, None, :].expand(3, 8, 16) * 1.0
        up = decompose.upsample(decompose.downsample(ramp), (8, 16))
        torch.testing.assert_close(up[..., 1:-1], ramp[..., 1:-1])
        assert decompose.upsample(torch.full((3, 2, 3), 0.4), (4, 5)).allclose(torch.tensor(0.4))
        clamped = decompose.upsample(torch.tensor([[[0.0, 1.5]]]), (2, 4))  # clamped to [0, 1]
        assert float(clamped.min()) == 0.0 and float(clamped.max()) == 1.0

    def test_the_coarse_start_is_the_upsampled_half_resolution_ntf(self, realisable):
        k = 4
        got = list(ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=2, tol=0, coarse_iterations=k))
        low = ntf(decompose.downsample(realisable), FOCUS, W, GEO, (8, 8), max_iterations=k, tol=0)
        assert got[0].start == 1 and all(s.coarse_iterations == k for s in got)  # better than transparent
        assert torch.equal(got[0].front, decompose.upsample(low.front, (16, 16)))
        assert torch.equal(got[0].back, decompose.upsample(low.back, (32, 32)))
        plain = list(ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=0))
        assert got[0].objective < plain[0].objective

    def test_a_worse_coarse_fit_is_not_taken(self, realisable):
        truth = (_rand(3, 16, 16), _rand(3, 32, 32, seed=1))  # the exact answer as init
        got = list(
            ntf_steps(realisable, FOCUS, W, GEO, 16, max_iterations=1, init=truth, coarse_iterations=3)
        )
        assert got[0].start == 0 and torch.equal(got[0].back, truth[1].to(realisable))
        # with a candidate the coarse fit's index follows the candidates'
        got = list(
            ntf_steps(
                realisable, FOCUS, W, GEO, 16, max_iterations=0, candidates=[truth], coarse_iterations=3
            )
        )
        assert got[0].start == 1

    @staticmethod
    def _planes(size=32):
        from gazelayer import bench, displays, planner, render
        from gazelayer.focus import ViewVolume

        display = optics.prototype().window(size)
        scene = bench.bench_planes_scene(size)
        plan = planner.Planner(display).plan(displays.Target(1.15, ViewVolume(1.3, 1.0)))
        stack = render.focal_stack(scene, plan.stack_dpt, display.eye)
        geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, display.eye)
        return stack, plan.stack_dpt, plan.weights, geometry

    @pytest.mark.parametrize("case", ["realisable", "unrealisable", "planes"])
    def test_reaches_the_plain_objective(self, realisable, case):
        """After enough iterations coarse-to-fine, momentum and the line search with momentum each
        end at most 2 % above the plain NTF's objective (measured: 0.31-1.001 x on the realisable
        and the unrealisable case after 100 iterations or a relative change of 1e-4, 0.97-1.004 x
        on the two-plane case after 300)."""
        if case == "planes":
            args, kw = self._planes(), dict(max_iterations=300, tol=0)
        else:
            stack = realisable if case == "realisable" else _rand(3, 3, 32, 32, seed=9)
            args, kw = (stack, FOCUS, W, GEO), dict(max_iterations=100, tol=1e-4)
        for relaxation in (1.0, 2.0) if case != "planes" else (2.0,):
            plain = ntf(*args, 16, relaxation=relaxation, **kw)
            for option in (
                {"coarse_iterations": 10},
                {"momentum": True},
                {"line_search": True, "momentum": True},
            ):
                got = ntf(*args, 16, relaxation=relaxation, **option, **kw)
                assert float(got.objective[-1]) <= 1.02 * float(plain.objective[-1]), (
                    case,
                    relaxation,
                    option,
                )

    @pytest.mark.parametrize(
        "iterations, momentum", [(8, False), (30, True)]
    )  # the web viewer's refinement; the planner's NTF as Table 1 runs it
    def test_wide_volume_ends_within_1_percent_of_plain_on_the_same_budget(self, iterations, momentum):
        """The static light field's wide volume (layers at 5 and 0.8 dpt, a slice every 0.3 dpt,
        the paper's transparent start): with the same full-resolution iterations, 4 half-resolution
        iterations first end at most 1 % above the plain NTF's objective (measured at 32 and 64 px:
        0.96 x after 8 iterations without momentum, 1.0002 x after 30 with it). Not so on every
        case: on the two planes without momentum it ends 15-23 % above (the static light field page of the docs)."""
        from gazelayer import bench, render

        display = optics.prototype().window(32)
        scene = bench.bench_scene(32)
        dpt = render.stack_depths(5.0, 0.8, 0.3)
        stack = render.focal_stack(scene, dpt.tolist(), display.eye)
        geometry = layers.LayerGeometry(5.0, 0.8, scene.fov_rad, display.eye)
        w = torch.full((len(dpt),), 1 / len(dpt), dtype=torch.float64)
        kw = dict(max_iterations=iterations, tol=0, momentum=momentum, line_search=momentum, max_views_side=3)
        plain = ntf(stack, dpt, w, geometry, 16, **kw)
        got = ntf(stack, dpt, w, geometry, 16, coarse_iterations=4, **kw)
        assert float(got.objective[-1]) <= 1.01 * float(plain.objective[-1])
        assert not torch.equal(got.back, plain.back)  # the coarse fit was taken as the start

    def test_full_resolution_objective_never_increases(self):
        stack, focus, weights, geometry = self._planes(24)
        for relaxation in (1.0, 2.0):
            got = list(
                ntf_steps(
                    stack, focus, weights, geometry, 12, max_iterations=12, tol=0, relaxation=relaxation,
                    coarse_iterations=5,
                )
            )  # fmt: skip
            obj = torch.tensor([s.objective for s in got], dtype=torch.float64)
            assert len(got) == 13 and bool((obj[1:] <= obj[:-1] * (1 + 1e-6)).all())
            assert all(0 <= float(s.front.min()) and float(s.back.max()) <= 1 for s in got)

    def test_odd_sizes(self):
        g = layers.LayerGeometry(D1, D2, FOV)
        stack = _rand(3, 3, 15, 17, seed=3)
        got = list(ntf_steps(stack, FOCUS, W, g, 9, max_iterations=3, tol=0, coarse_iterations=3))
        assert got[-1].front.shape == (3, 8, 9) and got[-1].back.shape == (3, 15, 17)
        assert all(math.isfinite(s.objective) for s in got) and got[-1].objective < got[0].objective

    @pytest.mark.parametrize("bad", [-1, 1.5, True, "3", None])
    def test_invalid(self, realisable, bad):
        with pytest.raises(ValueError, match="coarse_iterations"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, coarse_iterations=bad)

    @pytest.mark.parametrize("option", [{"coarse_iterations": 1}, {"momentum": True}])
    def test_the_memory_check_counts_what_the_options_hold(self, realisable, option):
        """Both fits' models (coarse-to-fine); one more set of views and one stack (momentum)."""
        from gazelayer.errors import CostError

        full = decompose.fit_cost(GEO, (16, 16), (32, 32), FOCUS.tolist(), settings()).bytes
        ntf_steps(realisable, FOCUS, W, GEO, 16, max_bytes=full)
        with pytest.raises(CostError):
            ntf_steps(realisable, FOCUS, W, GEO, 16, max_bytes=full, **option)


class TestMomentum:
    """Nesterov's extrapolation with adaptive restart (issue 19), safeguarded (that it reaches
    the plain objective: :meth:`TestCoarseToFine.test_reaches_the_plain_objective`)."""

    @pytest.mark.parametrize("relaxation", [1.0, 2.0])
    def test_monotone_and_faster_on_two_planes(self, relaxation):
        args = TestCoarseToFine._planes()
        kw = dict(max_iterations=30, tol=0, relaxation=relaxation)
        plain = list(ntf_steps(*args, 16, **kw))
        got = list(ntf_steps(*args, 16, momentum=True, **kw))
        obj = torch.tensor([s.objective for s in got], dtype=torch.float64)
        assert bool((obj[1:] <= obj[:-1] * (1 + 1e-6)).all())
        assert not any(s.extrapolated for s in got[:3]) and any(s.extrapolated for s in got)
        # measured: 0.27 (omega = 1) and 0.49 (omega = 2) times the plain NTF's objective
        assert got[-1].objective < 0.8 * plain[-1].objective
        assert all(0 <= float(s.front.min()) and float(s.back.max()) <= 1 for s in got)

    def test_a_refused_extrapolation_restarts_the_sequence(self):
        args = TestCoarseToFine._planes(24)
        got = list(ntf_steps(*args, 12, max_iterations=40, tol=0, momentum=True, relaxation=2.0))
        flags = [s.extrapolated for s in got]
        refused = [k for k in range(4, len(flags)) if flags[k - 1] and not flags[k]]
        assert refused, "the extrapolation was never refused on this case"
        # restarted (t = 1): the next iteration's extrapolation weight is 0, so it is not tried
        assert all(not flags[k + 1] for k in refused if k + 1 < len(flags))

    @pytest.mark.parametrize("bad", [1, "yes", None])
    def test_invalid(self, realisable, bad):
        with pytest.raises(ValueError, match="momentum"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, momentum=bad)


class TestLineSearch:
    """The exact line search along each half-step's multiplicative direction (issue 19), safeguarded
    (that it reaches the plain objective: :meth:`TestCoarseToFine.test_reaches_the_plain_objective`)."""

    @pytest.mark.parametrize("relaxation", [1.0, 2.0])
    def test_monotone_and_faster_on_two_planes(self, relaxation):
        args = TestCoarseToFine._planes()
        kw = dict(max_iterations=30, tol=0, relaxation=relaxation, momentum=True)
        plain = list(ntf_steps(*args, 16, **kw))
        got = list(ntf_steps(*args, 16, line_search=True, **kw))
        obj = torch.tensor([s.objective for s in got], dtype=torch.float64)
        assert bool((obj[1:] <= obj[:-1] * (1 + 1e-6)).all())
        assert got[0].line_steps == () and all(len(s.line_steps) == 2 for s in got[1:])
        assert any(a != 1.0 for s in got for a in s.line_steps)
        assert all(0 < a <= decompose.LINE_SEARCH_MAX_STEP for s in got for a in s.line_steps)
        assert got[-1].objective < plain[-1].objective
        assert all(0 <= float(s.front.min()) and float(s.back.max()) <= 1 for s in got)

    def test_the_front_step_minimises_the_objective_along_eq4s_direction(self):
        """From an iterate, the line search's front is ``clamp(p + a d)`` with ``d`` Eq. 4's step
        (the plain NTF's first front), at least as good as ``a = 1`` and, where the clamp changed
        nothing, as ``0.9 a`` and ``1.1 a`` (the quadratic's minimiser)."""
        stack, focus, weights, geometry = TestCoarseToFine._planes(24)
        start = list(ntf_steps(stack, focus, weights, geometry, 12, max_iterations=3, tol=0))[-1]
        init = (start.front, start.back)
        one = dict(max_iterations=1, init=init, momentum=True)  # no extrapolation in the first iteration
        eq4 = list(ntf_steps(stack, focus, weights, geometry, 12, **one))[1]
        got = list(ntf_steps(stack, focus, weights, geometry, 12, line_search=True, **one))[1]
        a = got.line_steps[0]
        p0, d = start.front, eq4.front - start.front
        assert a != 1.0
        torch.testing.assert_close(got.front, (p0 + a * d).clamp(0, 1), atol=1e-6, rtol=0)
        model = layers.StackModel.create(
            geometry, (12, 12), (24, 24), focus, cell_px=decompose.FIT_CELL_PX, dtype=stack.dtype
        )

        def objective(s):
            front = (p0 + s * d).clamp(0, 1)
            return float(decompose.weighted_objective(stack, model.perceive(front, start.back), weights))

        assert objective(a) <= objective(1.0)
        if torch.equal((p0 + a * d).clamp(0, 1), p0 + a * d):
            assert objective(a) <= min(objective(0.9 * a), objective(1.1 * a))

    @pytest.mark.parametrize("bad", [1, "yes", None])
    def test_invalid(self, realisable, bad):
        with pytest.raises(ValueError, match="line_search"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, line_search=bad, momentum=True)
        with pytest.raises(ValueError, match="line_search=True needs momentum=True"):
            ntf_steps(realisable, FOCUS, W, GEO, 16, line_search=True)

    def test_the_memory_check_counts_what_it_holds(self, realisable):
        """One more set of views and three stacks beside momentum's."""
        from gazelayer.errors import CostError

        mom = decompose.fit_cost(
            GEO, (16, 16), (32, 32), FOCUS.tolist(), settings(momentum=True), channels=3
        ).bytes
        ntf_steps(realisable, FOCUS, W, GEO, 16, max_bytes=mom, momentum=True)
        with pytest.raises(CostError):
            ntf_steps(realisable, FOCUS, W, GEO, 16, max_bytes=mom, momentum=True, line_search=True)


class TestDepthSplit:
    """:func:`gazelayer.decompose.depth_split` (issue 19): the layered NTF's start from the RGB-D
    scene, each point's attenuation shared between the layers by its depth."""

    FLOOR = 0.05

    @staticmethod
    def _up(x, hw):
        return torch.nn.functional.interpolate(x[None], size=hw, mode="bilinear", align_corners=False)[0]

    def _planes(self):
        """Left half on the front layer (D1), right half on the back (D2), textured at the front's
        resolution (so that the front can show it)."""
        low = _rand(3, 16, 16, seed=3, lo=self.FLOOR)
        color = self._up(low, (32, 32))
        depth = torch.full((32, 32), D2)
        depth[:, :16] = D1
        return low, color, depth

    def test_surfaces_on_the_layers_are_split_exactly(self):
        low, color, depth = self._planes()
        front, back = decompose.depth_split(color, depth, D1, D2, (16, 16), floor=self.FLOOR, cg_steps=60)
        assert front.shape == (3, 16, 16) and back.shape == (3, 32, 32)
        # the central view of the two patterns is the scene, the front carries the front half,
        # but near the step between the halves: the front's bilinear resampling cannot make it,
        # and the least-squares fit rings away from it (decaying ~9x per 4 px)
        seen = self._up(front, (32, 32)) * back
        for cols in (slice(0, 4), slice(16, 32)):
            torch.testing.assert_close(seen[..., cols], color[..., cols], atol=2e-4, rtol=0)
        assert _psnr(seen, color) > 35  # measured 39.4 dB on 32 px, mostly the step's column
        torch.testing.assert_close(front[..., 12:], torch.ones(3, 16, 4), atol=1e-3, rtol=0)
        torch.testing.assert_close(back[..., :4], torch.ones(3, 32, 4), atol=1e-3, rtol=0)
        torch.testing.assert_close(front[..., :3], low[..., :3], atol=1e-3, rtol=0)

    def test_equal_grids_share_the_log_attenuation_by_depth(self):
        color = _rand(3, 8, 8, seed=4)
        depth = torch.linspace(D2 - 0.2, D1 + 0.2, 8)[None, :].expand(8, 8).contiguous()
        front, back = decompose.depth_split(color, depth, D1, D2, (8, 8), floor=self.FLOOR)
        share = ((depth - D2) / (D1 - D2)).clamp(0, 1)
        torch.testing.assert_close(front, color**share)
        torch.testing.assert_close(front * back, color)
        assert torch.equal(front[..., 0], torch.ones(3, 8)) and torch.equal(back[..., -1], torch.ones(3, 8))
        halfway = torch.full((8, 8), (D1 + D2) / 2)
        front, back = decompose.depth_split(color, halfway, D1, D2, (8, 8), floor=self.FLOOR)
        torch.testing.assert_close(front, color.sqrt())
        torch.testing.assert_close(back, color.sqrt())

    def test_cg_converges_to_the_least_squares_front(self):
        """The front is ``argmin ||U f - t||^2`` (here unclamped: every share is the front's and
        the colour lies well inside [0, 1]): the CG residual never grows with the steps and ends
        at the dense least-squares solution of ``U``'s matrix."""
        color = 0.3 + 0.4 * _rand(3, 16, 16, seed=5, lo=0.0)
        depth = torch.full((16, 16), D1)
        basis = torch.eye(64).reshape(64, 1, 8, 8)
        u = torch.nn.functional.interpolate(basis, size=(16, 16), mode="bilinear", align_corners=False)
        u = u.reshape(64, 256).T.double()  # (256 retina px, 64 front px)
        best = torch.linalg.lstsq(u, color.reshape(3, 256).T.double()).solution.T.reshape(3, 8, 8)
        errors = []
        for k in (0, 1, 2, 5, 10, 40):
            front, _ = decompose.depth_split(color, depth, D1, D2, (8, 8), floor=self.FLOOR, cg_steps=k)
            errors.append(float(((self._up(front, (16, 16)) - color) ** 2).sum()))
        assert all(b <= a * (1 + 1e-5) for a, b in zip(errors, errors[1:]))
        torch.testing.assert_close(front.double(), best, atol=1e-4, rtol=0)

    def test_bounds_dtype_and_zero_colour(self):
        color = torch.zeros(3, 32, 32, dtype=torch.float64)
        depth = torch.full((32, 32), 1.2, dtype=torch.float64)
        front, back = decompose.depth_split(color, depth, D1, D2, (16, 16), floor=self.FLOOR)
        assert front.dtype == back.dtype == torch.float64
        for x in (front, back):
            assert torch.isfinite(x).all() and x.min() >= self.FLOOR and x.max() <= 1

    def test_invalid(self):
        color, depth = torch.rand(3, 8, 8), torch.full((8, 8), 1.2)
        ok = dict(front_dpt=D1, back_dpt=D2, front_hw=(4, 4), floor=self.FLOOR)
        bad_depth = depth.clone()
        bad_depth[0, 0] = float("nan")
        cases = [
            ((color, depth.T[:4]), {}, "depth_dpt"),
            ((color, bad_depth), {}, "depth_dpt"),
            ((color, -depth), {}, "depth_dpt"),
            ((color * 2, depth), {}, "color"),
            ((color, depth), {"back_dpt": D1}, "differ"),
            ((color, depth), {"floor": 0.0}, "floor"),
            ((color, depth), {"cg_steps": -1}, "cg_steps"),
            ((color, depth), {"cg_steps": True}, "cg_steps"),
        ]
        for args, kw, match in cases:
            with pytest.raises(ValueError, match=match):
                decompose.depth_split(*args, **{**ok, **kw})
