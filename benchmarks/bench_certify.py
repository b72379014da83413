"""Which reference solver of the convergence certificate (gazelayer.certify) is fastest to a tight
tolerance: the accelerated NTF or scipy's L-BFGS-B through the exact adjoints.

    python benchmarks/bench_certify.py                 # the cases below, 1 thread
    python benchmarks/bench_certify.py --repeats 5     # interleaved repeats (min taken)
    python benchmarks/bench_certify.py --gaps          # the gap of the studies' solver settings
    python benchmarks/bench_certify.py --table1 160    # the gap along Table 1's fits per budget
    python benchmarks/bench_certify.py --ceilings 64   # a wide volume's offsets beside their ceiling
    python benchmarks/bench_certify.py --planner-choice 64   # would another planner choice win that cell?
    python benchmarks/bench_certify.py --reference-choice 64 # a cheaper reference for the checks?

Each solver starts from transparent layers on the same problem; its objective is recorded against
wall time after every iteration. ``best`` is the lowest objective any solver reached; the table
gives each solver's wall and CPU seconds until its objective is within 1 % and 0.1 % of ``best``
(``-``: never), its final objective over ``best`` and its iterations. Repeats are interleaved
(A, B, A, B, ...) and the minimum time is taken (contention only adds time).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from gazelayer import bench, certify, decompose, displays, layers, optics, planner, render
from gazelayer.evaluate.contrast import grating_scene
from gazelayer.focus import Mode, ViewVolume


def planes(size: int) -> certify.FitProblem:
    display = optics.prototype().window(size)
    scene = bench.bench_planes_scene(size)
    plan = planner.Planner(display).plan(displays.Target(1.15, ViewVolume(1.3, 1.0)))
    return _problem(display, scene, plan)


def grating(sigma_dpt: float, cpd: float = 8.0, width: int = 64) -> certify.FitProblem:
    display = optics.prototype().window(width)
    scene = grating_scene(cpd, 1.5, width, display.back.pitch_rad)
    cfg = planner.PlannerConfig(mode=Mode.LAYERED)
    plan = planner.Planner(display, cfg).plan(
        displays.Target(1.5, ViewVolume(1.5 + sigma_dpt, 1.5 - sigma_dpt))
    )
    return _problem(display, scene, plan)


def _problem(display, scene, plan) -> certify.FitProblem:
    stack = render.focal_stack(scene, plan.stack_dpt, display.eye)
    geometry = layers.LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, display.eye)
    return certify.FitProblem(
        stack, plan.stack_dpt, plan.weights, geometry, display.front_hw(tuple(stack.shape[-2:]))
    )


def trace_ntf(problem: certify.FitProblem, iterations: int, tol: float):
    t0, c0 = time.perf_counter(), time.process_time()
    out = []
    settings = decompose.NTFSettings(max_iterations=iterations, tol=tol)  # the accelerated NTF
    for s in decompose.ntf_steps(
        problem.stack, problem.focus_dpt, problem.weights, problem.geometry, problem.front_hw, settings
    ):
        out.append((time.perf_counter() - t0, time.process_time() - c0, s.objective))
    return out


def trace_lbfgsb(problem: certify.FitProblem, iterations: int, tol: float, dtype=torch.float32):
    from scipy.optimize import minimize

    if dtype != problem.stack.dtype:
        problem = certify.FitProblem(
            problem.stack.to(dtype), problem.focus_dpt, problem.weights, problem.geometry, problem.front_hw
        )
    shapes = problem.pattern_shapes()
    n0 = math.prod(shapes[0])
    t0, c0 = time.perf_counter(), time.process_time()
    out, last = [], {}

    def fun(x):
        t = torch.from_numpy(x).to(dtype)
        f, gf, gb = certify.objective_and_gradient(
            problem, t[:n0].reshape(shapes[0]), t[n0:].reshape(shapes[1])
        )
        last["f"] = f
        return f, torch.cat([gf.flatten(), gb.flatten()]).double().numpy()

    def callback(_x):
        out.append((time.perf_counter() - t0, time.process_time() - c0, last["f"]))

    x0 = np.ones(n0 + math.prod(shapes[1]))
    minimize(
        fun, x0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * x0.size, callback=callback,
        options={"maxiter": iterations, "ftol": tol, "gtol": 0.0, "maxcor": 20},
    )  # fmt: skip
    return out


def _time_to(trace, level):
    for wall, cpu, f in trace:
        if f <= level:
            return wall, cpu
    return None


def gaps() -> None:
    """The gap to the reference of each solver setting on the 8 cpd grating at 64 x 8 px (true
    focus 1.5 dpt; the reference: the accelerated NTF to 1e-7, no polish, as first measured)."""
    from gazelayer.evaluate import contrast
    from gazelayer.evaluate.convergence import fit_problem
    from gazelayer.planner import LayeredStart, NTFSettings, PlannerConfig

    spec = optics.prototype().window(64)
    ref = certify.ReferenceSettings(tol=1e-7, max_iterations=2000, polish=False)
    settings = {
        "paper, 40 it, tol 5e-3": NTFSettings.paper(40, 5e-3, max_views_side=15),
        "ntf, tol 5e-3": NTFSettings(400, 5e-3, max_views_side=15),
        "ntf, tol 1e-6, <= 400 it": NTFSettings(400, 1e-6, max_views_side=15),
    }
    scene = contrast.grating_scene(8.0, 1.5, 64, spec.back.pitch_rad)
    print("settings | mode | sigma | offset | iterations | gap")
    for name, ntf in settings.items():
        for mode in (Mode.PANEL_ALIGNED, Mode.LAYERED):
            for sigma, off in ((0.1, 0.0), (0.2, -0.2), (0.3, 0.3)):
                cfg = PlannerConfig(
                    mode=mode, ntf=ntf, panel_aligned_refine=ntf.max_iterations,
                    layered_start=LayeredStart.TRANSPARENT,
                )  # fmt: skip
                plan = planner.Planner(spec, cfg).plan(
                    displays.Target(1.5 + off, ViewVolume.around(1.5 + off, sigma))
                )
                last = planner.run(plan, scene)
                cert = fit_problem(plan, scene).certify(last.front, last.back, reference=ref)
                print(
                    f"{name} | {mode.value} | {sigma} | {off} | {last.ntf_iterations} | {100 * cert.gap:.3g} %"
                )


#: The Table 1 cells of ``--table1``: (scene, row, sigma or None, focus). The audit's two (the
#: candle's centre at 0.6, Middlebury's back at 0.9; ours and the static LF) and a sample of others.
TABLE1_CELLS = (
    ("candle", "ours", 0.6, "center"),
    ("candle", "static_lf", None, "center"),
    ("middlebury", "ours", 0.9, "back"),
    ("middlebury", "static_lf", None, "back"),
    ("hall", "ours", 0.3, "front"),
    ("shelf", "ours_tracked", 0.6, "back"),
    ("hall", "static_lf", None, "center"),
)
#: The budgets (iteration caps) ``--table1`` reports the gap at.
BUDGETS = (30, 60, 100, 150, 200, 300, 400, 600)


def table1_budget(n_px: int, cells, cap: int, offsets: int | None, reference: bool = True) -> None:
    """The gap to the reference along one NTF run per Table 1 case (at most ``cap`` iterations,
    the certified tolerance): the run to a smaller cap is a prefix of it, so one trace gives the
    gap and the time of every budget. Prints one line per case. Without ``reference`` the gap is
    to the trace's own last objective (a lower bound on the true gap; ``ref s`` is then 0)."""

    from gazelayer.evaluate import convergence, quality

    cases, meta = _table1_cases(n_px, {"ntf_iterations": cap})
    head = " | ".join(f"gap@{b}" for b in BUDGETS)
    print(f"cell | offset | mode | iters | wall/cpu s | it to 1 % | wall/cpu s to 1 % | {head} | ref s")
    for cell in cells:
        key = (cell[0], quality.Row(cell[1]), cell[2], cell[3])
        picked = [c for c, m in zip(cases, meta) if m == key][: offsets or None]
        for j, case in enumerate(picked):
            plan, scene = quality.case_plan(case)
            if plan is None or plan.mode is Mode.VARIFOCAL:
                print(f"{cell} | {j} | varifocal: no fit")
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            at = {}
            for step in planner.steps(plan, scene):
                at[step.ntf_iterations] = (time.perf_counter() - t0, time.process_time() - c0)
                last = step
            problem = convergence.fit_problem(plan, scene)
            if reference:
                ref = certify.reference_optimum(problem, (last.front, last.back), convergence.REFERENCE)
                best, ref_s = ref.objective, ref.seconds
            else:
                best, ref_s = min(last.objectives), 0.0
            floor = max(best, certify.GAP_FLOOR_MSE)
            gap = [(f - best) / floor for f in last.objectives]
            k1 = next((k for k, g in enumerate(gap) if g <= certify.GAP_LIMIT), None)
            t1 = at.get(k1)
            cells = [f"{100 * gap[min(b, len(gap) - 1)]:.2f}%" for b in BUDGETS]
            t_all = at[last.ntf_iterations]
            print(
                f"{cell} | {j} | {plan.mode.value} | {last.ntf_iterations} | {t_all[0]:.1f}/{t_all[1]:.1f} | "
                f"{k1 if k1 is not None else '-'} | {f'{t1[0]:.1f}/{t1[1]:.1f}' if t1 else '-'} | "
                f"{' | '.join(cells)} | {ref_s:.1f}",
                flush=True,
            )


def _table1_cases(n_px: int, size: dict | None = None, **config) -> tuple[list, list]:
    """Table 1's sweep cases and their keys at ``n_px`` windows: the study's default configuration
    with ``config`` fields and ``size`` fields of its :class:`~gazelayer.evaluate.setup.StudySize`
    replaced."""
    import dataclasses

    from gazelayer.evaluate import quality

    base = quality.QualityConfig()
    cfg = dataclasses.replace(base, size=dataclasses.replace(base.size, n_px=n_px, **(size or {})), **config)
    cases, meta, _ = quality.table1_cases(optics.prototype(), cfg)
    return cases, meta


def _cell_cases(n_px: int, scene: str, focus: str, sigma_dpt: float, rows) -> tuple[list, list]:
    """Table 1's sweep cases and their keys for one cell (``scene``, ``focus``, ``sigma_dpt``) and
    ``rows`` at ``n_px`` windows (the 2 deg tracker of the quick study's sigma 0.6)."""
    return _table1_cases(
        n_px,
        scenes=(scene,),
        foci=(focus,),
        uncertainties_dpt=(sigma_dpt,),
        tracker_accuracy_deg=(2.0,),
        rows=tuple(rows),
    )


def ceilings(n_px: int, cell=("candle", "ours", 0.6, "center")) -> None:
    """One Table 1 cell per offset at ``n_px``, the study's quick budget: ours beside the
    single-slice ceiling on the same layers (:func:`gazelayer.evaluate.quality.single_slice_ceiling`):
    is a wide volume weak at its centre by the display's physics or by the stack's weighting?"""

    from gazelayer.evaluate import quality

    cases, _ = _cell_cases(n_px, cell[0], cell[3], cell[2], (quality.Row(cell[1]),))
    print(
        "true dpt | inferred dpt | volume dpt | mode | it | ours MSE (PSNR) | ceiling MSE (PSNR, it) | wall/cpu s"
    )
    for c in cases:
        t0, c0 = time.perf_counter(), time.process_time()
        r = quality.quality_case(dict(c, ceiling=True))
        m, top = r["metrics"][0], r["ceiling"]
        vol = "-".join(f"{v:.2f}" for v in r["volume_dpt"])
        ceil = "-" if top is None else f"{top['mse']:.2f} ({top['psnr']:.1f} dB, {top['iterations']})"
        print(
            f"{c['true_dpt'][0]:.3f} | {c['inferred_dpt']:.3f} | {vol} | {r['mode']} | {r['iterations']} | "
            f"{m['mse']:.2f} ({m['psnr']:.1f} dB) | {ceil} | "
            f"{time.perf_counter() - t0:.0f}/{time.process_time() - c0:.0f}",
            flush=True,
        )


#: ``--planner-choice``'s variants of a layered plan: where its layers go and how its slices weigh.
CHOICES = (
    "planner: layers at the volume's ends, uniform weights",
    "back layer at the estimate",
    "front layer at the estimate",
    "half the weight on the estimate's slices",
)


def _choice(plan, name: str):
    """``plan`` changed as ``name`` of :data:`CHOICES` says (``None`` where it changes nothing)."""
    import dataclasses

    from gazelayer import decide

    est = plan.focus_dpt
    if name == CHOICES[0]:
        return plan
    if name == CHOICES[1]:
        return dataclasses.replace(plan, back_dpt=est) if est > plan.back_dpt else None
    if name == CHOICES[2]:
        return dataclasses.replace(plan, front_dpt=est) if est < plan.front_dpt else None
    one = torch.ones(1, dtype=torch.float64)
    at_est = decide.slice_weights(plan.stack_dpt, torch.tensor([est], dtype=torch.float64), one)
    return dataclasses.replace(plan, weights=0.5 * plan.weights + 0.5 * at_est.to(plan.weights))


def planner_choice(n_px: int, cell=("candle", 0.6, "center"), reference: bool = True) -> None:
    """Issue 26's question for a wide volume weak at its centre: would another planner choice win
    the cell? Table 1's cell (scene, sigma, focus) at ``n_px``, every offset of the estimate, each
    variant of :data:`CHOICES` fitted by the studies' converged budget (the accelerated NTF to
    :data:`gazelayer.evaluate.convergence.CONVERGED_TOL`, at most ``CONVERGED_ITERATIONS``) and
    certified (its gap to the reference, ``reference``), scored by the MSE (0-255) at the true
    focus; the static light field of the same window, converged the same way, beside them."""
    import dataclasses

    from gazelayer import metrics
    from gazelayer.evaluate import convergence, quality

    cases, meta = _cell_cases(n_px, cell[0], cell[2], cell[1], (quality.Row.OURS, quality.Row.STATIC_LF))
    full = optics.prototype()
    print("row | true dpt | estimate dpt | layers dpt | iters | MSE (PSNR) | relative KKT | gap | wall/cpu s")
    scores: dict[str, list[float]] = {}
    for case, key in zip(cases, meta):
        plan, scene = quality.case_plan(case)
        if plan is None or plan.mode is Mode.VARIFOCAL:
            print(f"{key[1].value} | varifocal: no fit")
            continue
        ntf = dataclasses.replace(
            plan.config.ntf, max_iterations=convergence.CONVERGED_ITERATIONS, tol=convergence.CONVERGED_TOL
        )
        plan = dataclasses.replace(plan, config=dataclasses.replace(plan.config, ntf=ntf))
        d_t = float(case["true_dpt"][0])
        scale = float(case["middlebury_scale"])
        gt = quality.window_ground_truth(case["scene"], full, tuple(case["window"]), case["n_px"], d_t, scale)
        names = CHOICES if key[1] is quality.Row.OURS else ("static light field",)
        for name in names:
            p = _choice(plan, name) if key[1] is quality.Row.OURS else plan
            if p is None:
                print(f"{name} | {d_t:.2f} | {plan.focus_dpt:.2f} | the planner's already")
                scores.setdefault(name, []).append(scores[CHOICES[0]][-1])
                continue
            t0, c0 = time.perf_counter(), time.process_time()
            last = planner.run(p, scene)
            shown = displays.Shown(
                last.front, last.back, p.front_dpt, p.back_dpt, p.mode, scene.fov_rad, p.display.eye.pupil_m
            )
            seen = shown.perceive(d_t).clamp(0, 1)
            mse = metrics.mse255(seen, gt)
            problem = convergence.fit_problem(p, scene)
            ref = convergence.REFERENCE if reference else None
            cert = problem.certify(last.front, last.back, reference=ref)
            gap = "-" if cert.gap is None else f"{100 * cert.gap:.2f} %"
            scores.setdefault(name, []).append(mse)
            print(
                f"{name} | {d_t:.2f} | {plan.focus_dpt:.2f} | {p.front_dpt:.2f}/{p.back_dpt:.2f} | "
                f"{last.ntf_iterations} | {mse:.2f} ({metrics.psnr(seen, gt):.1f} dB) | "
                f"{cert.relative_kkt:.2e} | {gap} | {time.perf_counter() - t0:.0f}/{time.process_time() - c0:.0f}",
                flush=True,
            )
    print("mean MSE over the offsets:")
    for name, v in scores.items():
        print(f"  {name}: {sum(v) / len(v):.2f} ({', '.join(f'{x:.1f}' for x in v)})")


def reference_choice(n_px: int, iterations: int = 400) -> None:
    """Which reference the studies' checks can afford: on Table 1's checked sample at ``n_px``
    (the fits :func:`gazelayer.evaluate.convergence.checked` picks, fitted as the study fits them),
    the studies' reference (:data:`gazelayer.evaluate.convergence.REFERENCE`: the accelerated NTF
    from the fit, then L-BFGS-B in float64) beside L-BFGS-B in float64 alone from the fit (at most
    ``iterations``, the same tolerance as the polish). Prints each fit's objective, both
    references' objectives, gaps and wall/CPU seconds, and how far the cheaper one lies above the
    studies' (a positive excess: it stopped short of the optimum the other found)."""
    from gazelayer.evaluate import convergence, quality

    cases, meta = _table1_cases(n_px)
    plans = [quality.case_plan(c) for c in cases]
    fits = [i for i, (plan, _) in enumerate(plans) if plan is not None and plan.mode is not Mode.VARIFOCAL]
    picked = [fits[k] for k in sorted(convergence.checked(len(fits)))]
    alone = certify.ReferenceSettings(
        solver=certify.Solver.LBFGSB,
        tol=convergence.REFERENCE.polish_tol,
        max_iterations=iterations,
        polish=False,
    )
    print(f"{len(cases)} cases, {len(fits)} fits, {len(picked)} checked")
    print(
        "case | fit objective | studies' ref (gap, it, wall/cpu s) | L-BFGS-B alone (gap, it, wall/cpu s) | excess"
    )
    for i in picked:
        plan, scene = plans[i]
        last = planner.run(plan, scene)
        problem = convergence.fit_problem(plan, scene)
        f = certify.objective_and_gradient(problem, last.front, last.back)[0]
        row = []
        for settings in (convergence.REFERENCE, alone):
            c0 = time.process_time()
            ref = certify.reference_optimum(problem, (last.front, last.back), settings)
            gap = (f - ref.objective) / max(ref.objective, certify.GAP_FLOOR_MSE)
            row.append((ref, gap, time.process_time() - c0))
        (a, ga, ca), (b, gb, cb) = row
        excess = (b.objective - a.objective) / max(a.objective, certify.GAP_FLOOR_MSE)
        key = "/".join(str(getattr(v, "value", v)) for v in meta[i])
        print(
            f"{key} | {f:.4e} | {a.objective:.4e} ({100 * ga:.2f} %, {a.iterations}, {a.seconds:.0f}/{ca:.0f}) | "
            f"{b.objective:.4e} ({100 * gb:.2f} %, {b.iterations}, {b.seconds:.0f}/{cb:.0f}) | {100 * excess:+.3f} %",
            flush=True,
        )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=1)
    p.add_argument("--iterations", type=int, default=3000)
    p.add_argument("--gaps", action="store_true", help="the gap table of the studies' solver settings")
    p.add_argument("--table1", type=int, metavar="N_PX", help="the gap along Table 1 fits at N_PX windows")
    p.add_argument("--cap", type=int, default=600, help="--table1: the traced run's iteration cap")
    p.add_argument("--offsets", type=int, default=None, help="--table1: at most this many offsets per cell")
    p.add_argument("--no-reference", action="store_true", help="--table1: gap to the trace's own end")
    p.add_argument("--cells", default=None, help="--table1: which of TABLE1_CELLS, e.g. 1,3 (default: all)")
    p.add_argument(
        "--ceilings", type=int, metavar="N_PX", help="the candle's centre at 0.6 beside its ceiling"
    )
    p.add_argument(
        "--planner-choice",
        type=int,
        metavar="N_PX",
        help="the candle's centre at 0.6: other layers or weights",
    )
    p.add_argument(
        "--reference-choice",
        type=int,
        metavar="N_PX",
        help="Table 1's checked fits: the studies' reference beside L-BFGS-B alone",
    )
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    if args.reference_choice:
        reference_choice(args.reference_choice)
        return 0
    if args.planner_choice:
        planner_choice(args.planner_choice, reference=not args.no_reference)
        return 0
    if args.ceilings:
        ceilings(args.ceilings)
        return 0
    if args.table1:
        cells = TABLE1_CELLS if args.cells is None else [TABLE1_CELLS[int(i)] for i in args.cells.split(",")]
        table1_budget(args.table1, cells, args.cap, args.offsets, not args.no_reference)
        return 0
    if args.gaps:
        gaps()
        return 0
    cases = {"planes 32 px": planes(32), "planes 48 px": planes(48), "grating 8 cpd s0.2": grating(0.2)}
    solvers = {
        "ntf (accelerated)": lambda pr: trace_ntf(pr, args.iterations, 1e-9),
        "l-bfgs-b float32": lambda pr: trace_lbfgsb(pr, args.iterations, 1e-12),
        "l-bfgs-b float64": lambda pr: trace_lbfgsb(pr, args.iterations, 1e-12, torch.float64),
    }
    print("case | solver | best | final/best | iters | to 1 % wall/cpu s | to 0.1 % wall/cpu s")
    for name, pr in cases.items():
        traces = {k: [] for k in solvers}
        for _ in range(args.repeats):
            for k, run in solvers.items():
                traces[k].append(run(pr))
        best = min(t[-1][2] for ts in traces.values() for t in ts)
        for k, ts in traces.items():
            cells = []
            for level in (1.01 * best, 1.001 * best):
                got = [x for x in (_time_to(t, level) for t in ts) if x is not None]
                cells.append(f"{min(g[0] for g in got):.2f}/{min(g[1] for g in got):.2f}" if got else "-")
            t = ts[0]
            print(
                f"{name} | {k} | {best:.5g} | {t[-1][2] / best:.4f} | {len(t) - 1} | {cells[0]} | {cells[1]}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
