"""Certified convergence in the studies (issue 26): which solver a study's fits run, the
certificate of each fit (:mod:`gazelayer.certify`), and the ``"convergence"`` summary every
study's JSON and report carry.

**Named solvers** (:class:`gazelayer.certify.Solver`): ``paper`` is Eq. 4 from the transparent
start without acceleration (:meth:`gazelayer.planner.NTFSettings.paper`), what the studies ran
before; ``ntf`` is the accelerated NTF (over-relaxation 2, Nesterov's momentum, the exact line
search: the planner's defaults), also from the transparent start. A study's *converged* budget runs
``ntf`` to :data:`CONVERGED_TOL` (at most :data:`CONVERGED_ITERATIONS` iterations, and a run whose
objective is below :data:`EXACT_MSE` stops there: the layers show the stack exactly to 90 dB).

**Checking.** Every fit gets the certificate's objective and KKT residual (one gradient). A
sample of the fits (:func:`checked`, at least :data:`MIN_CHECKED` and :data:`CHECK_FRACTION` of
them, evenly spread over the study's case list) also gets the gap to the reference optimum
(:data:`REFERENCE`, :class:`gazelayer.certify.ReferenceSettings`' defaults: from the fit's own
patterns the accelerated NTF to a relative change of 1e-5, then L-BFGS-B in float64 to 1e-13,
measured the fastest way to a tight tolerance: ``benchmarks/bench_certify.py``).
:func:`summary` gives ``{"cases", "checked", "max_gap", "median_gap", "reference", ...}``;
:func:`verdict` says when a study's fits are over :data:`gazelayer.certify.GAP_LIMIT`.
"""

from __future__ import annotations

import math
import statistics

import torch

from gazelayer import certify, displays, render
from gazelayer.certify import FitProblem, ReferenceSettings, Solver
from gazelayer.evaluate.sweep import run_cases
from gazelayer.focus import Mode
from gazelayer.layers import LayerGeometry
from gazelayer.planner import NTFSettings, Plan, Planner
from gazelayer.scene import Scene

__all__ = [
    "CONVERGED_TOL",
    "CONVERGED_ITERATIONS",
    "EXACT_MSE",
    "REFERENCE",
    "CHECK_FRACTION",
    "MIN_CHECKED",
    "SOLVERS",
    "ntf_settings",
    "fixed_plan",
    "fit_problem",
    "fit_certificate",
    "checked",
    "summary",
    "verdict",
    "certify_sweep",
    "sentence",
]

#: The converged budget's relative change of the objective per iteration (accelerated NTF).
CONVERGED_TOL = 1e-7
#: The converged budget's cap on iterations.
CONVERGED_ITERATIONS = 600
#: A run whose objective is below this mean squared error (PSNR 90 dB) stops: shown exactly.
EXACT_MSE = 1e-9
#: The reference of the gap (:func:`gazelayer.certify.reference_optimum`), warm-started from the
#: fit it checks, each stage (the accelerated NTF, then L-BFGS-B in float64) capped at 200
#: iterations: uncapped (1000 a stage), one Table 1 fit's reference at 64 px took 587 s wall (load
#: 5-10). A capped reference lies above the optimum, so the gap it gives is a lower bound; the
#: block's ``reference`` records the iterations it took.
REFERENCE = ReferenceSettings(max_iterations=200)
#: The least fraction of a study's fits checked against the reference.
CHECK_FRACTION = 0.1
#: The least number of fits checked (all of them when there are fewer).
MIN_CHECKED = 5
#: The named solvers of the equal-time budgets, by name.
SOLVERS = (Solver.PAPER, Solver.NTF)


def ntf_settings(solver: Solver, max_iterations: int, tol: float, max_views_side: int | None) -> NTFSettings:
    """The planner's NTF settings of a named solver (module docstring), capped at
    ``max_iterations`` full iterations, stopping at the relative change ``tol``, with at most
    ``max_views_side`` pupil cells per side (``None``: no cap)."""
    if solver is Solver.PAPER:
        return NTFSettings.paper(max_iterations, tol, max_views_side=max_views_side)
    if solver is Solver.NTF:
        return NTFSettings(max_iterations, tol, max_views_side=max_views_side)
    raise ValueError(f"solver must be Solver.PAPER or Solver.NTF, got {solver!r}")


def fixed_plan(arch) -> Plan | None:
    """The plan behind a display that shows without a target's decision (the static light
    field's fixed layers), or ``None`` (single planes)."""
    if isinstance(arch, displays.StaticLightField):
        return Planner(arch.display, arch.config).fixed(arch.front_dpt, arch.back_dpt)
    return None


def fit_problem(plan: Plan, scene: Scene) -> FitProblem | None:
    """The Eq. 3 problem the planner's NTF solves for ``plan`` on ``scene`` (the focal stack at the
    plan's slices, its weights, the layers and the view cap of the mode's NTF settings); ``None``
    for a varifocal plan (no fit)."""
    if plan.mode is Mode.VARIFOCAL:
        return None
    cfg = plan.config
    settings = cfg.ntf if plan.mode is Mode.LAYERED else cfg.refine_settings
    eye = plan.display.eye
    stack = render.focal_stack(scene, plan.stack_dpt, eye, max_bytes=cfg.max_bytes)
    geometry = LayerGeometry(plan.front_dpt, plan.back_dpt, scene.fov_rad, eye)
    weights = plan.weights.to(torch.float64)
    front_hw = tuple(int(v) for v in plan.display.front_hw((scene.height, scene.width)))
    return FitProblem(
        stack,
        plan.stack_dpt.to(torch.float64),
        weights,
        geometry,
        front_hw,
        max_views_side=settings.max_views_side,
    )


def fit_certificate(
    plan: Plan,
    scene: Scene,
    front: torch.Tensor,
    back: torch.Tensor,
    *,
    check: bool,
    reference: ReferenceSettings | None = None,
) -> dict | None:
    """The certificate of the patterns a plan's run ended with (``Certificate.to_dict``), with the
    gap to ``reference`` (default :data:`REFERENCE`) when ``check``; ``None`` for a varifocal
    plan."""
    problem = fit_problem(plan, scene)
    if problem is None:
        return None
    reference = REFERENCE if reference is None else reference
    return problem.certify(front, back, reference=reference if check else None).to_dict()


def checked(n: int, fraction: float = CHECK_FRACTION, minimum: int = MIN_CHECKED) -> set[int]:
    """Which of ``n`` cases to check against the reference: ``max(minimum, ceil(fraction n))``
    of them (all when ``n`` is smaller), evenly spread over ``0 .. n - 1``."""
    if isinstance(n, bool) or not (isinstance(n, int) and n >= 0):
        raise ValueError(f"n must be an int >= 0, got {n!r}")
    if not (0 < fraction <= 1):
        raise ValueError(f"fraction must lie in (0, 1], got {fraction!r}")
    k = min(n, max(minimum, math.ceil(fraction * n)))
    return {min(n - 1, (2 * i + 1) * n // (2 * k)) for i in range(k)} if k else set()


def summary(certificates, solver: Solver = Solver.NTF) -> dict:
    """The ``"convergence"`` block of a study from its fits' certificates (dicts of
    :meth:`gazelayer.certify.Certificate.to_dict`; ``None`` entries, fits without NTF, are
    skipped): ``{"solver", "cases", "checked", "max_gap", "median_gap", "converged" (every
    checked gap <= 1 %), "gap_limit", "reference" ({"solver", "tol", "max_iterations"}),
    "max_relative_kkt", "median_relative_kkt"}`` (the residual over every fit)."""
    certs = [c for c in certificates if c is not None]
    gaps = [c["gap"] for c in certs if c.get("gap") is not None]
    kkt = [c["relative_kkt"] for c in certs if math.isfinite(c["relative_kkt"])]
    return {
        "solver": solver.value,
        "cases": len(certs),
        "checked": len(gaps),
        "max_gap": max(gaps) if gaps else None,
        "median_gap": statistics.median(gaps) if gaps else None,
        "converged": bool(gaps) and max(gaps) <= certify.GAP_LIMIT,
        "gap_limit": certify.GAP_LIMIT,
        "reference": {
            "solver": REFERENCE.solver.value + ("+lbfgsb64" if REFERENCE.polish else ""),
            "tol": REFERENCE.tol,
            "polish_tol": REFERENCE.polish_tol if REFERENCE.polish else None,
            "max_iterations": REFERENCE.max_iterations,
        },
        "max_relative_kkt": max(kkt) if kkt else None,
        "median_relative_kkt": statistics.median(kkt) if kkt else None,
    }


def verdict(block: dict) -> str | None:
    """A sentence for a study's verdict when its checked fits are not all within the gap limit
    (``None`` when they are)."""
    if block["checked"] == 0:
        return "no fit was checked against the reference: these numbers are not certified as converged"
    if block["converged"]:
        return None
    return (
        f"NOT CONVERGED: {block['solver']}'s fits are up to {100 * block['max_gap']:.1f} % above the "
        f"reference optimum (median {100 * block['median_gap']:.2f} %, {block['checked']} of "
        f"{block['cases']} fits checked; limit {100 * block['gap_limit']:g} %)"
    )


def _certificates(result: dict) -> list:
    """A sweep result's certificates: its ``"certificates"`` (a case of several fits) or its one
    ``"certificate"``."""
    return list(result["certificates"]) if "certificates" in result else [result.get("certificate")]


def certify_sweep(fn, cases: list[dict], results: list[dict], solver: Solver, *, desc: str, **sweep) -> dict:
    """Check a study's sweep: rerun the :func:`checked` sample of the cases whose result carries a
    certificate (``result["certificate"]`` not ``None``, or a ``result["certificates"]`` list of a
    case of several fits: the cases that turned out to fit) with
    ``check=True`` (their gap to the reference), replace those results in ``results`` (the
    caller's list: the checked runs are the same fits, with the gap), and return the study's
    ``{"convergence": summary(...), "verdict": verdict(...)}``.

    ``fn`` is the sweep's case function (it honours ``case["check"]``), ``sweep`` the keywords of
    :func:`gazelayer.evaluate.sweep.run_cases` (cache, scheduler, workers, version, progress).
    """
    if len(cases) != len(results):
        raise ValueError(f"cases and results must have the same length, got {len(cases)} and {len(results)}")
    fits = [i for i, r in enumerate(results) if any(c is not None for c in _certificates(r))]
    picked = [fits[k] for k in sorted(checked(len(fits)))]
    again = run_cases(fn, [dict(cases[i], check=True) for i in picked], desc=desc, **sweep)
    for i, r in zip(picked, again):
        results[i] = r
    block = summary([c for r in results for c in _certificates(r)], solver)
    return {"convergence": block, "verdict": verdict(block)}


def sentence(block: dict, what: str) -> str:
    """A sentence on a study's ``"convergence"`` block (:func:`summary`) for the report and the
    CLI: which solver, how many fits checked against which reference, the gaps and whether
    ``what``'s numbers are converged."""
    if block["checked"] == 0:
        return f"{what}: no fit was checked against the reference optimum; not certified."
    ref = block["reference"]
    return (
        f"{what} ({block['solver']}): {block['checked']} of {block['cases']} fits checked against the "
        f"reference optimum ({ref['solver']}, tol {ref['tol']:g}); gap max {100 * block['max_gap']:.3g} %, "
        f"median {100 * block['median_gap']:.3g} % (limit {100 * block['gap_limit']:g} %): "
        + ("converged." if block["converged"] else "NOT converged, these are not converged values.")
    )
