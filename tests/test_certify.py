"""The convergence certificate of Eq. 3's fit (gazelayer.certify, issue 26): the exact gradient,
the projected gradient (KKT residual) of the box, and the gap to a reference optimum."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import ntf_calls
from gazelayer import certify, decompose, layers, optics
from gazelayer.certify import FitProblem, ReferenceSettings, Solver

FOV8 = optics.prototype().window(8).fov_rad
GEO8 = layers.LayerGeometry(1.5, 1.0, FOV8)
FOCUS = torch.tensor([1.0, 1.25, 1.5], dtype=torch.float64)
W = torch.full((3,), 1 / 3, dtype=torch.float64)


def _rand(*shape, seed=0, lo=0.0, hi=1.0):
    g = torch.Generator().manual_seed(seed)
    return lo + (hi - lo) * torch.rand(*shape, generator=g, dtype=torch.float64)


def _tiny(stack=None) -> FitProblem:
    """8 x 8 back, 4 x 4 front, three slices, float64."""
    return FitProblem(_rand(3, 3, 8, 8, seed=1) if stack is None else stack, FOCUS, W, GEO8, (4, 4))


def _planes(size: int = 32) -> FitProblem:
    """Two textured planes exactly at the layer depths (1.3 and 1.0 dpt, the volume's ends)."""
    from gazelayer import bench, displays, planner, render
    from gazelayer.focus import ViewVolume

    display = optics.prototype().window(size)
    scene = bench.bench_planes_scene(size)
    plan = planner.Planner(display).plan(displays.Target(1.15, ViewVolume(1.3, 1.0)))
    stack = render.focal_stack(scene, plan.stack_dpt, display.eye)
    geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, display.eye)
    return FitProblem(stack, plan.stack_dpt, plan.weights, geometry, display.front_hw((size, size)))


def _ntf(problem: FitProblem, **kw) -> decompose.NTFResult:
    return ntf_calls.ntf(  # the options by name, from the paper's Eq. 4 (tests/ntf_calls.py)
        problem.stack, problem.focus_dpt, problem.weights, problem.geometry, problem.front_hw, **kw
    )


class TestGradient:
    def test_matches_central_differences(self):
        problem = _tiny()
        front, back = _rand(3, 4, 4, seed=2, lo=0.2, hi=0.8), _rand(3, 8, 8, seed=3, lo=0.2, hi=0.8)
        f, gf, gb = certify.objective_and_gradient(problem, front, back)
        for seed in range(3):
            df, db = _rand(3, 4, 4, seed=10 + seed) - 0.5, _rand(3, 8, 8, seed=20 + seed) - 0.5
            h = 1e-6
            plus = certify.objective_and_gradient(problem, front + h * df, back + h * db)[0]
            minus = certify.objective_and_gradient(problem, front - h * df, back - h * db)[0]
            exact = float((gf * df).sum() + (gb * db).sum())
            assert (plus - minus) / (2 * h) == pytest.approx(exact, rel=1e-7, abs=1e-12)
        # the objective is decompose's Eq. 3 of the model's perceived stack
        perceived = problem.model.perceive(front, back)
        assert f == pytest.approx(float(decompose.weighted_objective(problem.stack, perceived, W)), rel=1e-12)

    def test_each_coordinate_of_the_front(self):
        problem = _tiny()
        front, back = _rand(3, 4, 4, seed=4, lo=0.2, hi=0.8), _rand(3, 8, 8, seed=5, lo=0.2, hi=0.8)
        _, gf, _ = certify.objective_and_gradient(problem, front, back)
        for idx in [(0, 0, 0), (1, 2, 3), (2, 3, 1)]:
            e = torch.zeros_like(front)
            e[idx] = 1e-6
            fd = (
                certify.objective_and_gradient(problem, front + e, back)[0]
                - certify.objective_and_gradient(problem, front - e, back)[0]
            ) / 2e-6
            assert fd == pytest.approx(float(gf[idx]), rel=1e-6)

    def test_zero_weight_slices_are_dropped(self):
        w = torch.tensor([0.5, 0.0, 0.5], dtype=torch.float64)
        stack = _rand(3, 3, 8, 8, seed=1)
        problem = FitProblem(stack, FOCUS, w, GEO8, (4, 4))
        other = stack.clone()
        other[1] = 0.0  # the skipped slice's target does not matter
        front, back = _rand(3, 4, 4, seed=2, lo=0.2), _rand(3, 8, 8, seed=3, lo=0.2)
        a = certify.objective_and_gradient(problem, front, back)
        b = certify.objective_and_gradient(FitProblem(other, FOCUS, w, GEO8, (4, 4)), front, back)
        assert a[0] == b[0] and torch.equal(a[1], b[1]) and torch.equal(a[2], b[2])


class TestProjectedGradient:
    def test_the_box_rule(self):
        p = torch.tensor([0.0, 0.0, 0.5, 1.0, 1.0])
        g = torch.tensor([1.0, -2.0, 3.0, 4.0, -5.0])
        assert torch.equal(certify.projected_gradient(p, g), torch.tensor([0.0, -2.0, 3.0, 4.0, 0.0]))
        assert torch.equal(g, torch.tensor([1.0, -2.0, 3.0, 4.0, -5.0]))  # not modified

    def test_zero_at_an_lbfgsb_box_optimum(self):
        """An independent method (scipy's L-BFGS-B on 8 x 8 layers, float64) finds a box optimum
        with many bounds active (a target brighter and darker than two layers can show); there the
        projected gradient vanishes while the gradient does not."""
        from scipy.optimize import minimize

        target = _rand(3, 3, 8, 8, seed=7)
        target[:, :, :4] = 1.0  # brighter than any pair can show off the focused layer
        target[:, :, 6:] = 0.0
        problem = _tiny(target)
        n0 = 3 * 4 * 4

        def fun(x):
            t = torch.from_numpy(x)
            f, gf, gb = certify.objective_and_gradient(
                problem, t[:n0].reshape(3, 4, 4), t[n0:].reshape(3, 8, 8)
            )
            return f, torch.cat([gf.flatten(), gb.flatten()]).numpy()

        x0 = np.full(n0 + 3 * 64, 0.5)
        got = minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=[(0, 1)] * x0.size,
                       options={"maxiter": 5000, "ftol": 0.0, "gtol": 1e-13})  # fmt: skip
        x = torch.from_numpy(got.x)
        front, back = x[:n0].reshape(3, 4, 4), x[n0:].reshape(3, 8, 8)
        start = certify.certify(problem, torch.full((3, 4, 4), 0.5, dtype=torch.float64),
                                torch.full((3, 8, 8), 0.5, dtype=torch.float64))  # fmt: skip
        cert = certify.certify(problem, front, back)
        _, gf, gb = certify.objective_and_gradient(problem, front, back)
        raw = float(torch.cat([gf.flatten(), gb.flatten()]).norm())
        active = int(((x == 0) | (x == 1)).sum())
        assert active > 20  # the box binds
        assert cert.projected_gradient_norm < 1e-6 * start.projected_gradient_norm, (cert, start)
        assert cert.projected_gradient_norm < 1e-3 * raw, (cert.projected_gradient_norm, raw)


class TestCertificate:
    def test_realisable_stack_objective_and_residual_go_to_zero(self):
        """A stack the layers show exactly: the accelerated NTF drives the objective and the KKT
        residual to ~0 (against the start's)."""
        truth = _rand(3, 4, 4, seed=2, lo=0.2), _rand(3, 8, 8, seed=3, lo=0.2)
        problem = _tiny(layers.StackModel.create(GEO8, (4, 4), (8, 8), FOCUS, cell_px=decompose.FIT_CELL_PX,
                                                 dtype=torch.float64).perceive(*truth))  # fmt: skip
        ones = torch.ones(3, 4, 4, dtype=torch.float64), torch.ones(3, 8, 8, dtype=torch.float64)
        start = certify.certify(problem, *ones)
        res = _ntf(problem, max_iterations=2000, tol=0, relaxation=2.0, momentum=True, line_search=True)
        cert = res.certificate(problem)
        assert cert.objective < 1e-8 * start.objective
        assert cert.kkt_residual < 1e-4 * start.kkt_residual
        assert cert.gap is None and cert.converged is None

    def test_two_planes_at_the_layers_gap_goes_to_zero(self):
        """Two textured planes at the layer depths: a long accelerated run is within 0.1 % of the
        reference optimum with a small residual; the paper's Eq. 4 stopped early is far above."""
        problem = _planes(24)
        ones = tuple(torch.ones(s) for s in problem.pattern_shapes())
        ref = certify.reference_optimum(problem, ones, ReferenceSettings(tol=1e-8, max_iterations=3000))
        long = _ntf(problem, max_iterations=800, tol=0, relaxation=2.0, momentum=True, line_search=True)
        early = _ntf(problem, max_iterations=40, tol=5e-3)  # NTFSettings.paper(40): what the studies ran
        good, bad = long.certificate(problem, reference=ref), early.certificate(problem, reference=ref)
        assert abs(good.gap) < 1e-3 and good.converged
        assert bad.gap > certify.GAP_LIMIT and not bad.converged
        assert good.kkt_residual < 0.2 * bad.kkt_residual
        assert good.reference_solver == "ntf" and good.reference == ref.objective

    def test_reference_from_the_pair_is_never_above_it(self):
        problem = _tiny()
        res = _ntf(problem, max_iterations=3, tol=0)
        for solver in (Solver.NTF, Solver.LBFGSB):
            cert = res.certificate(problem, reference=ReferenceSettings(solver, tol=1e-9, max_iterations=500))
            assert cert.reference <= cert.objective and cert.gap >= 0
            assert cert.reference_iterations > 0 and cert.reference_solver == solver.value
        both = certify.certify(
            problem, res.front, res.back, reference=ReferenceSettings(from_transparent=True)
        )
        assert both.gap >= 0 and math.isfinite(both.gap)

    def test_both_reference_solvers_agree(self):
        problem = _tiny()
        ones = tuple(torch.ones(s, dtype=torch.float64) for s in problem.pattern_shapes())
        a = certify.reference_optimum(
            problem, ones, ReferenceSettings(Solver.NTF, tol=1e-12, max_iterations=3000)
        )
        b = certify.reference_optimum(
            problem, ones, ReferenceSettings(Solver.LBFGSB, tol=1e-14, max_iterations=3000)
        )
        assert a.objective == pytest.approx(b.objective, rel=1e-3)

    def test_to_dict(self):
        problem = _tiny()
        d = certify.certify(
            problem, *(torch.ones(s, dtype=torch.float64) for s in problem.pattern_shapes())
        ).to_dict()
        assert set(d) >= {"objective", "projected_gradient_norm", "kkt_residual", "gap", "reference"}

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"weights": torch.tensor([0.5, 0.5, 0.5], dtype=torch.float64)}, "weights"),
            ({"focus_dpt": torch.tensor([1.0, 2.0])}, "focus_dpt"),
            ({"front_hw": (4,)}, "front_hw"),
            ({"geometry": (1.5, 1.0)}, "geometry"),
            ({"cell_px": 0.0}, "cell_px"),
        ],
    )
    def test_invalid_problem(self, kwargs, match):
        args = dict(stack=_rand(3, 3, 8, 8), focus_dpt=FOCUS, weights=W, geometry=GEO8, front_hw=(4, 4))
        with pytest.raises(ValueError, match=match):
            FitProblem(**{**args, **kwargs})

    def test_invalid_pair_and_settings(self):
        problem = _tiny()
        with pytest.raises(ValueError, match="front"):
            certify.certify(
                problem, torch.ones(3, 5, 5, dtype=torch.float64), torch.ones(3, 8, 8, dtype=torch.float64)
            )
        with pytest.raises(ValueError, match="back"):
            certify.certify(problem, torch.ones(3, 4, 4, dtype=torch.float64), torch.full((3, 8, 8), 2.0))
        with pytest.raises(ValueError, match="solver"):
            ReferenceSettings(Solver.PAPER)
        with pytest.raises(ValueError, match="max_iterations"):
            ReferenceSettings(max_iterations=0)
        with pytest.raises(ValueError, match="reference"):
            certify.certify(problem, *(torch.ones(s, dtype=torch.float64) for s in problem.pattern_shapes()),
                            reference=1.0)  # fmt: skip


def test_the_gap_floors_the_reference():
    """Below GAP_FLOOR_MSE the gap is the excess over the floor (an exactly shown stack does not
    divide rounding by rounding); above it, objective / reference - 1."""
    problem = _tiny()
    pair = tuple(torch.ones(s, dtype=torch.float64) for s in problem.pattern_shapes())
    f = certify.objective_and_gradient(problem, *pair)[0]
    for ref in (0.5 * f, 1e-9):
        given = certify.Reference(ref, *pair, 1, 0.0, Solver.NTF)
        cert = certify.certify(problem, *pair, reference=given)
        assert cert.gap == pytest.approx((f - ref) / max(ref, certify.GAP_FLOOR_MSE))
    assert certify.certify(
        problem, *pair, reference=certify.Reference(0.5 * f, *pair, 1, 0.0, Solver.NTF)
    ).gap == (pytest.approx(1.0))
