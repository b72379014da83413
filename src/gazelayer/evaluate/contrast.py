"""Perceived contrast of sine gratings at equal compute, and the mode thresholds derived from it
(paper Sec. 5.2, Fig. 8).

Method (Sec. 5.2). A vertical sine grating of ``f`` cycles/degree, ``0.5 + 0.4 sin(2 pi f x)``, on
a fronto-parallel plane at the true focus ``D_t`` (1.5 dpt by default) is shown by each display
for an eye tracker of uncertainty ``sigma``: the inferred focus is ``D_i = D_t + eps`` and the
view volume ``2 sigma`` wide, centred on ``D_i``, for offsets ``eps`` evenly in
``[-1.5 sigma, 1.5 sigma]`` (the paper's sampling; at least 7 in the quick size). The eye,
focused at ``D_t``, sees :meth:`gazelayer.displays.Shown.perceive`; the ground truth is
:func:`gazelayer.render.dof_image` at ``D_t``. The relative contrast is the Michelson contrast of
the perceived grating over that of the ground truth, both on the central half of the
row-averaged profile (away from the clamped edges), per frequency and averaged over the
frequencies, averaged over the offsets. Frequencies stop below the back panel's Nyquist limit
(15.6 cpd on the prototype), so the paper's 1-20 cpd become 2-14 cpd.

The modes as the paper defines them, each run by the frame planner
(:func:`gazelayer.planner.steps`, through the registry :func:`gazelayer.displays.architecture`)
exactly as the runtime runs it: *varifocal* (the depth-of-field image on one plane), *panel-aligned*
(the two slices at the layer planes, the closed form of Eq. 6 with m = 10, then ``k`` NTF
iterations, Sec. 3.5) and *layered* (the stack every 0.1 dpt across the volume, NTF with ``k'``
iterations, Sec. 3.4). The contrast is recorded after every step of each run, so one run per
case serves every budget.

Equal compute (:func:`mode_costs`, :func:`iterations_within`). The modes exist for different
budgets: panel-aligned "to provide real-time frame rates" (Sec. 3.5, 5.6). In the same run the
study times each mode's steps on a cost probe (a ``probe_px`` square grating; stack rendering,
the closed form and model set-up included; warm caches, the fastest of ``cost_repeats``: on a
shared machine the other processes only ever add time), converts each compute budget into the
iterations each mode can afford at each ``sigma`` and records both.
The budgets are multiples of the panel-aligned closed form's own cost (its largest over the
sampled ``sigma``: the smallest budget in which it can show anything), plus *converged*: every
mode run until the NTF's tolerance stops it, as the runtime does. A mode that cannot show
anything within a budget (layered needs one iteration, panel-aligned its closed form) is absent
from that budget's curves. A budget allowing more iterations than a run needed to converge uses
the converged patterns.

Mode thresholds (:func:`policy_thresholds`): the robust rule is the pair ``t1 <= t2`` that
maximises the area under the contrast of the policy "varifocal below ``t1``, panel-aligned below
``t2``, layered above" over the sampled ``sigma`` range (curves interpolated linearly in
``sigma``). A crossing caused by noise encloses little area and cannot move the thresholds; the
"last crossing" rule it replaces jumped to whichever crossing came last. Every crossing is still
listed (``crossings``). A threshold at an end of the sampled range is not a threshold: the JSON
says so in ``threshold_notes`` and gives ``None``. :func:`derived_thresholds` returns the
:class:`gazelayer.focus.ModeThresholds` of a display at a budget in ms (default: converged); the
paper's 0.08 / 0.125 dpt stay the planner's documented defaults.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import statistics
import time
from dataclasses import dataclass

import torch

from gazelayer import displays, planner, render
from gazelayer.certify import Solver
from gazelayer.displays import DisplayKind, Shown, Target
from gazelayer.evaluate import convergence
from gazelayer.evaluate.budgets import at as _at
from gazelayer.evaluate.budgets import cumulative_cost as _cost
from gazelayer.evaluate.budgets import iterations_within, monotone_costs, monotone_iterations
from gazelayer.evaluate.contrast_config import ContrastConfig, planner_config
from gazelayer.evaluate.contrast_plot import budget_label, plot_fig8
from gazelayer.evaluate.gratings import grating_scene, michelson
from gazelayer.evaluate.setup import (
    offsets_dpt,
    spec_from_dict,
    spec_to_dict,
)
from gazelayer.evaluate.sweep import run_cases
from gazelayer.evaluate.thresholds import budget_thresholds, crossings, max_rise, policy_thresholds
from gazelayer.evaluate.thresholds import policy as _policy
from gazelayer.focus import ModeThresholds, ViewVolume
from gazelayer.optics import DisplaySpec, prototype
from gazelayer.timing import sync

__all__ = [
    "PAPER_THRESHOLDS_DPT",
    "FORCED",
    "REFERENCE",
    "ContrastConfig",
    "grating_scene",
    "michelson",
    "contrast_case",
    "mode_costs",
    "monotone_costs",
    "iterations_within",
    "monotone_iterations",
    "policy_thresholds",
    "crossings",
    "max_rise",
    "contrast_study",
    "budget_thresholds",
    "budget_label",
    "score",
    "derived_thresholds",
    "plot_fig8",
]

#: The paper's thresholds (Sec. 5.2) for its prototype, in dpt of half-width.
PAPER_THRESHOLDS_DPT = {"varifocal": 0.08, "panel_aligned": 0.125}

#: Ours forced into each of its modes, in the order of the thresholds.
FORCED = (DisplayKind.OURS_VARIFOCAL, DisplayKind.OURS_PANEL_ALIGNED, DisplayKind.OURS_LAYERED)
#: The other architectures of Fig. 8 (not budgeted: static LF runs to convergence).
REFERENCE = (DisplayKind.VARIFOCAL, DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL)
_MODE = {k: k.forced_mode for k in FORCED}

# ----------------------------------------------------------------------------------------------
# the stimulus and the measure (gazelayer.evaluate.gratings) and the configuration
# (gazelayer.evaluate.contrast_config) are imported above


# ----------------------------------------------------------------------------------------------
# one case: every step of one run


def _relative(shown: Shown, true_dpt: float, gt_contrast: float) -> float:
    return michelson(shown.perceive(true_dpt)) / gt_contrast


def score(relative: float) -> float:
    """The relative contrast as the threshold rule counts it: ``1 - |1 - c|``. Contrast above the
    ground truth's (``c > 1``, 1.02-1.07 seen at some offsets) is an error like contrast below it,
    not a gain; folding it (rather than clamping at 1) penalises an overshoot as much as the same
    shortfall."""
    return 1.0 - abs(1.0 - relative)


def contrast_case(case: dict) -> dict:
    """One display, uncertainty and offset: relative contrast per frequency after every step of
    the planner's run (a sweep case).

    ``case``: ``{"kind", "sigma_dpt", "offset_dpt", "true_dpt", "cpd", "width_px", "rows",
    "spec", "run", "check"}`` (``spec`` from :func:`spec_to_dict`, ``run`` from
    :meth:`ContrastConfig.run_settings`; ``check``: also the gap of each fit to the reference
    optimum). A run stops early once its objective is below
    :data:`gazelayer.evaluate.convergence.EXACT_MSE` (the stack shown exactly).

    Returns:
        ``{"per_cpd": [[relative contrast (raw, :func:`score` not applied) after each step] per
        cpd], "iterations": [[NTF iterations of each step] per cpd], "mode", "certificates":
        [the final fit's certificate per cpd, ``None`` without a fit]}``; a display without steps
        (varifocal, conventional, static light field) has one entry per cpd, its final image.
    """
    kind = DisplayKind(case["kind"])
    spec = spec_from_dict(case["spec"]).window(case["width_px"])
    arch = displays.architecture(kind, spec, planner_config(**case["run"]))
    d_t = case["true_dpt"]
    d_i = max(0.0, d_t + case["offset_dpt"])
    target = Target(d_i, ViewVolume.around(d_i, case["sigma_dpt"]))
    check = bool(case.get("check", False))
    reference = dataclasses.replace(
        convergence.REFERENCE,
        max_iterations=int(case.get("reference_iterations", convergence.REFERENCE.max_iterations)),
    )
    per, its, certs, mode = [], [], [], None
    for f in case["cpd"]:
        scene = grating_scene(f, d_t, case["width_px"], spec.back.pitch_rad, rows=case["rows"])
        gt = michelson(render.dof_image(scene, d_t, spec.eye))
        if kind.forced_mode is None:
            shown = arch.show(scene, target)
            per.append([_relative(shown, d_t, gt)])
            its.append([shown.iterations])
            mode = shown.mode.value
            plan = convergence.fixed_plan(arch)
            certs.append(
                None
                if plan is None
                else convergence.fit_certificate(
                    plan, scene, shown.front, shown.back, check=check, reference=reference
                )
            )
            continue
        plan = arch.plan(target)
        mode = plan.mode.value
        curve, counts, last = [], [], None
        for last in planner.steps(plan, scene):
            shown = Shown(
                last.front,
                last.back,
                plan.front_dpt,
                plan.back_dpt,
                plan.mode,
                scene.fov_rad,
                spec.eye.pupil_m,
            )
            curve.append(_relative(shown, d_t, gt))
            counts.append(last.ntf_iterations)
            if last.objectives and last.objectives[-1] <= convergence.EXACT_MSE:
                break
        per.append(curve)
        its.append(counts)
        certs.append(
            convergence.fit_certificate(plan, scene, last.front, last.back, check=check, reference=reference)
        )
    return {"per_cpd": per, "iterations": its, "mode": mode, "certificates": certs}


# ----------------------------------------------------------------------------------------------
# costs and budgets


def mode_costs(
    display: DisplaySpec,
    config: ContrastConfig,
    sigma_dpt: float,
    probe_iterations: int = 4,
    solver: str = "paper",
) -> dict:
    """Wall-clock cost of each mode at ``sigma_dpt`` on the cost probe with the named ``solver``'s
    NTF, in ms (the stack rendering, the closed form and the model set-up included; warm caches).

    The probe is a ``probe_px`` square 8 cpd grating (or the study's grating when
    ``config.probe_px`` is ``None``) at ``config.true_dpt`` with the volume centred on it. Each
    mode's planner run is timed step by step (CUDA synchronised), once to warm up and then
    ``config.cost_repeats`` times; the fastest cumulative time after each step is kept (other
    processes on a shared machine only add time, so the minimum is the robust estimate; it is
    still non-decreasing over the steps).

    Returns:
        ``{"varifocal_ms", "panel_aligned_ms": [after the closed form, + 1, ..., +
        probe_iterations iterations], "layered_ms": [after 1, ..., probe_iterations iterations]}``
        (cumulative ms).
    """
    if not (isinstance(probe_iterations, int) and probe_iterations >= 3):
        raise ValueError(f"probe_iterations must be an int >= 3, got {probe_iterations!r}")
    rows, width = (config.rows, config.width_px) if config.probe_px is None else (config.probe_px,) * 2
    spec = display.window(width)
    nyquist_cpd = 0.5 / math.degrees(spec.back.pitch_rad)
    scene = grating_scene(min(8.0, nyquist_cpd / 2), config.true_dpt, width, spec.back.pitch_rad, rows=rows)
    device = scene.color.device
    base = config.planner_config(solver)
    cfg = dataclasses.replace(
        base,
        ntf=dataclasses.replace(base.ntf, max_iterations=probe_iterations, tol=0.0),
        panel_aligned_refine=probe_iterations,
    )
    target = Target(config.true_dpt, ViewVolume.around(config.true_dpt, sigma_dpt))
    out = {}
    for kind, key in zip(FORCED, ("varifocal_ms", "panel_aligned_ms", "layered_ms")):
        plan = displays.architecture(kind, spec, cfg).plan(target)
        runs = []
        for r in range(config.cost_repeats + 1):
            sync(device)
            t0 = time.perf_counter()
            stamps = []
            for _ in planner.steps(plan, scene):
                sync(device)
                stamps.append(1e3 * (time.perf_counter() - t0))
            if r:  # the first run warms the caches up
                runs.append(stamps)
        fastest = [min(col) for col in zip(*runs)]
        out[key] = fastest[0] if kind is DisplayKind.OURS_VARIFOCAL else fastest
    return out


# ----------------------------------------------------------------------------------------------
# the study


def _cases(config: ContrastConfig, display: DisplaySpec, kinds) -> list[dict]:
    """Every run of the study: the forced modes once per named solver, the other displays once
    (with the certified solver's settings, ``"ntf"``); every case's ``check`` says whether its fits
    are checked against the reference (:func:`gazelayer.evaluate.convergence.checked`, evenly
    over the list)."""
    base = {
        "true_dpt": config.true_dpt,
        "cpd": list(config.cpd),
        "width_px": config.width_px,
        "rows": config.rows,
        "spec": spec_to_dict(display),
        "reference_iterations": config.reference_iterations,
    }
    solvers = list(dict.fromkeys([*config.solvers, Solver.NTF.value]))
    cases = []
    for kind in kinds:
        for solver in solvers if kind in FORCED else [Solver.NTF.value]:
            run = dict(base, kind=kind.value, run=config.run_settings(solver))
            if not kind.uses_target:  # the target is ignored
                cases.append(dict(run, sigma_dpt=config.sigmas_dpt[0], offset_dpt=0.0))
                continue
            for s in config.sigmas_dpt:
                for e in offsets_dpt(s, config.n_offsets, 1.5):
                    cases.append(dict(run, sigma_dpt=s, offset_dpt=e))
    # the checked sample: per solver, over its cases that fit (not the single-plane displays)
    for solver in solvers:
        fits = [c for c in cases if c["run"]["solver"] == solver and _fits(DisplayKind(c["kind"]))]
        picked = convergence.checked(len(fits))
        for i, c in enumerate(fits):
            c["check"] = i in picked
    return cases


def _fits(kind: DisplayKind) -> bool:
    """Whether ``kind``'s runs solve Eq. 3 (two-layer modes and the static light field)."""
    return kind in (DisplayKind.OURS_PANEL_ALIGNED, DisplayKind.OURS_LAYERED, DisplayKind.STATIC_LF)


def _mean(xs):
    xs = list(xs)
    return None if any(x is None for x in xs) else sum(xs) / len(xs)


@dataclass(frozen=True)
class _Runs:
    """The study's run results and how to read curves off them."""

    config: ContrastConfig
    by_case: dict  # (kind, solver, sigma, offset) -> contrast_case's result

    @property
    def sig(self) -> list[float]:
        return list(self.config.sigmas_dpt)

    def offsets(self, s: float) -> list[float]:
        return offsets_dpt(s, self.config.n_offsets, 1.5)

    def results(self, kind: DisplayKind, solver: str, s: float, offset_idx=None) -> list[dict]:
        if not kind.uses_target:
            return [self.by_case[(kind.value, Solver.NTF.value, self.sig[0], 0.0)]]
        solver = solver if kind in FORCED else Solver.NTF.value
        offs = self.offsets(s)
        chosen = offs if offset_idx is None else [offs[o] for o in offset_idx]
        return [self.by_case[(kind.value, solver, s, e)] for e in chosen]

    def curve(self, kind, solver, ks, cpds=None, offset_idx=None, sigma_idx=None, raw=False) -> dict:
        """Per-cpd and mean contrast (:func:`score`, or the ``raw`` ratio) over sigma; ``ks`` the
        NTF iterations per sigma (``None``: the run's last step); optionally only the frequencies
        ``cpds``, the offsets of index ``offset_idx`` and the sigmas of index ``sigma_idx``."""
        cfg = self.config
        cpds = cfg.cpd if cpds is None else cpds
        idx = range(len(self.sig)) if sigma_idx is None else sigma_idx
        measure = (lambda x: x) if raw else score
        per = {}
        for f in cpds:
            j = cfg.cpd.index(f)
            vals = []
            for i in idx:
                k = math.inf if ks is None else ks[i]
                rs = self.results(kind, solver, self.sig[i], offset_idx)
                got = [None if k is None else _at(r["per_cpd"][j], r["iterations"][j], k) for r in rs]
                vals.append(_mean(None if g is None else measure(g) for g in got))
            per[f"{f:g}"] = vals
        mean = [_mean(per[f"{f:g}"][i] for f in cpds) for i in range(len(idx))]
        return {
            "display": kind.value,
            "solver": solver if kind in FORCED else Solver.NTF.value,
            "sigma_dpt": [self.sig[i] for i in idx],
            "relative_contrast": mean,
            "per_cpd": per,
            "max_rise": max_rise(mean),
        }

    def forced(self, solver: str, aff, **subset) -> dict:
        ks = {
            DisplayKind.OURS_VARIFOCAL: [0 if a["varifocal"] else None for a in aff],
            DisplayKind.OURS_PANEL_ALIGNED: [a["panel_aligned"] for a in aff],
            DisplayKind.OURS_LAYERED: [a["layered"] for a in aff],
        }
        return {k: self.curve(k, solver, v, **subset) for k, v in ks.items()}

    def used_iterations(self, solver: str) -> dict:
        """The mean NTF iterations per sigma the runs of ``solver`` took to their end."""
        return {
            name: [
                statistics.fmean(max(it) for r in self.results(kind, solver, s) for it in r["iterations"])
                for s in self.sig
            ]
            for kind, name in (
                (DisplayKind.OURS_PANEL_ALIGNED, "panel_aligned"),
                (DisplayKind.OURS_LAYERED, "layered"),
            )
        }

    def certificates(self, solver: str, kinds) -> list:
        """Every fit's certificate of ``solver``'s runs (the forced modes) and of the other
        displays' (``kinds`` beyond the forced modes: the certified solver's)."""
        out = []
        for kind in kinds:
            if not _fits(kind) or (kind not in FORCED and solver != Solver.NTF.value):
                continue
            for s in self.sig if kind.uses_target else self.sig[:1]:
                for r in self.results(kind, solver, s):
                    out.extend(r["certificates"])
        return out


def _variants(config: ContrastConfig) -> list[tuple[str, dict]]:
    """The sensitivity variants: one setting changed at a time."""
    sig = config.sigmas_dpt
    variants = [(f"without {f:g} cpd", {"cpds": tuple(g for g in config.cpd if g != f)}) for f in config.cpd]
    if len(config.cpd) < 2:
        variants = []
    if config.n_offsets >= 3:
        n = len(range(0, config.n_offsets, 2))
        variants.append(
            (f"every other offset ({n} of {config.n_offsets})", {"offset_idx": range(0, config.n_offsets, 2)})
        )
    if len(sig) >= 4:
        variants.append(
            (
                f"every other sigma ({len(range(0, len(sig), 2))} of {len(sig)})",
                {"sigma_idx": range(0, len(sig), 2)},
            )
        )
    return variants


def _entry(runs: _Runs, solver: str, aff, kinds, head: dict) -> dict:
    """One budget's entry: thresholds, the policy's curve, the references, the forced modes'
    curves and the sensitivity of its thresholds."""
    sig = runs.sig
    forced = runs.forced(solver, aff)
    entry = dict(head, solver=solver)
    entry.update(budget_thresholds(sig, {k.value: c["relative_contrast"] for k, c in forced.items()}))
    mode_of = _policy(sig, *entry["policy_dpt"])
    ours = [forced[FORCED[mode_of(x)]] for x in sig]
    ours_curve = {
        "display": DisplayKind.OURS.value,
        "solver": solver,
        "sigma_dpt": sig,
        "relative_contrast": [o["relative_contrast"][i] for i, o in enumerate(ours)],
        "per_cpd": {f: [o["per_cpd"][f][i] for i, o in enumerate(ours)] for f in ours[0]["per_cpd"]},
    }
    ours_curve["max_rise"] = max_rise(ours_curve["relative_contrast"])
    refs = [runs.curve(k, solver, None) for k in kinds if k not in FORCED]
    entry["curves"] = [ours_curve, *refs, *forced.values()]
    entry["sensitivity"] = []
    for name, subset in _variants(runs.config):
        sub = runs.forced(solver, aff, **subset)
        th = budget_thresholds(
            sub[FORCED[0]]["sigma_dpt"], {k.value: c["relative_contrast"] for k, c in sub.items()}
        )
        entry["sensitivity"].append(
            {
                "variant": name,
                "thresholds_dpt": th["thresholds_dpt"],
                "threshold_notes": th["threshold_notes"],
            }
        )
    return entry


def _to_the_end(runs: _Runs, solver: str, costs, kinds, converged: bool) -> dict:
    """The budget of ``solver``'s runs to their end (its tolerance or cap): the certified
    ``converged`` budget for ``"ntf"``; for ``"paper"`` its runs to its own tolerance (reported
    with their certificate, never called converged). Carries ``"convergence"`` and, with its raw
    curves, what the overshoot rule changes (``"overshoot"``)."""
    sig = runs.sig
    aff = [{"varifocal": True, "panel_aligned": math.inf, "layered": math.inf} for _ in sig]
    used = runs.used_iterations(solver)
    budget_ms = max(
        max(_cost(c["panel_aligned_ms"], math.ceil(pa), 0), _cost(c["layered_ms"], max(1, math.ceil(la)), 1))
        for c, pa, la in zip(costs, used["panel_aligned"], used["layered"])
    )
    head = {"budget_ms": budget_ms, "multiple": None, "converged": converged, "to_tolerance": True}
    entry = _entry(runs, solver, aff, kinds, head)
    entry["iterations"] = used
    block = convergence.summary(runs.certificates(solver, kinds), Solver(solver))
    entry["convergence"] = block
    entry["verdict"] = convergence.verdict(block)
    raw = {k.value: runs.curve(k, solver, None, raw=True)["relative_contrast"] for k in FORCED}
    every = [runs.curve(k, solver, None, raw=True)["relative_contrast"] for k in kinds]
    entry["overshoot"] = {
        "rule": "1 - |1 - c|",
        "max_raw_contrast": max(v for c in every for v in c if v is not None),
        "raw_thresholds_dpt": budget_thresholds(sig, raw)["thresholds_dpt"],
    }
    return entry


def contrast_study(
    display: DisplaySpec | None = None,
    config: ContrastConfig | None = None,
    *,
    kinds=None,
    scheduler: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Fig. 8 at equal compute: relative contrast versus uncertainty for every display, named
    solver and budget, and the thresholds of every budget.

    Args:
        display: the headset (default: the prototype).
        config: the grid (default :meth:`ContrastConfig.quick`).
        kinds: displays to run (default: ours forced into each mode and the references of
            Fig. 8; the forced modes are always run).
        scheduler, cache_dir, workers: see :func:`gazelayer.evaluate.sweep.run_cases`.

    Returns:
        A JSON-ready dict: ``"budgets"``, a list of ``{"solver", "budget_ms", "multiple" (of the
        closed form's cost; ``None`` for explicit budgets and runs to the end), "converged" (the
        certified budget: ``"ntf"`` to its tolerance), "to_tolerance", "iterations":
        {"panel_aligned", "layered"} (per sigma; ``None``: unaffordable; to the end: the mean
        iterations the runs took), "thresholds_dpt": {"varifocal", "panel_aligned"},
        "threshold_notes", "policy_dpt", "crossings", "curves": [{"display", "solver",
        "sigma_dpt", "relative_contrast" (:func:`score`), "per_cpd": {cpd: [...]}, "max_rise"}],
        "sensitivity": [{"variant", "thresholds_dpt", "threshold_notes"}]}`` -- the fixed budgets
        of each solver in ``config.solvers``, then ``"paper"`` to its tolerance (when named) and
        the converged budget last, both with ``"convergence"``, ``"verdict"`` and
        ``"overshoot"``; ``"thresholds_dpt"``, ``"curves"`` and ``"convergence"`` of the
        converged budget; ``"costs"`` per sigma (:func:`mode_costs`, per solver in
        ``"costs_by_solver"``), ``"closed_form_ms"``, ``"device"``, ``"paper_thresholds_dpt"``,
        ``"monotone"`` (the stated tolerance and every curve rising by more) and ``"config"``.
    """
    from gazelayer.evaluate.runtime import device_name

    display = display or prototype()
    config = config or ContrastConfig.quick()
    kinds = list(FORCED) + [k for k in (kinds if kinds is not None else REFERENCE) if k not in FORCED]
    sig = list(config.sigmas_dpt)
    solvers = list(dict.fromkeys([*config.solvers, Solver.NTF.value]))
    raw = {v: [mode_costs(display, config, s, solver=v) for s in sig] for v in solvers}
    costs = {v: monotone_costs(raw[v]) for v in solvers}
    closed_ms = max(c["panel_aligned_ms"][0] for v in solvers for c in costs[v])
    cases = _cases(config, display, kinds)
    results = run_cases(
        contrast_case,
        cases,
        cache_dir=cache_dir,
        scheduler=scheduler,
        workers=workers,
        version="contrast-4",
        desc="contrast",
        progress=progress,
    )
    by_case = {
        (c["kind"], c["run"]["solver"], c["sigma_dpt"], c["offset_dpt"]): r for c, r in zip(cases, results)
    }
    runs = _Runs(config, by_case)
    ladder = (
        [(b, None) for b in config.budgets_ms]
        if config.budgets_ms is not None
        else [(m * closed_ms, m) for m in config.budget_multiples]
    )
    budgets = []
    for solver in config.solvers:
        cap = config.run_settings(solver)["ntf_iterations"]
        for budget_ms, multiple in ladder:
            aff = monotone_iterations([iterations_within(c, budget_ms, cap) for c in costs[solver]])
            head = {"budget_ms": budget_ms, "multiple": multiple, "converged": False, "to_tolerance": False}
            entry = _entry(runs, solver, aff, kinds, head)
            entry["iterations"] = {
                "panel_aligned": [a["panel_aligned"] for a in aff],
                "layered": [a["layered"] for a in aff],
            }
            budgets.append(entry)
    if Solver.PAPER.value in config.solvers:
        budgets.append(_to_the_end(runs, Solver.PAPER.value, costs[Solver.PAPER.value], kinds, False))
    budgets.append(_to_the_end(runs, Solver.NTF.value, costs[Solver.NTF.value], kinds, True))
    default = budgets[-1]
    tol = config.monotone_tolerance
    rising = [
        {
            "budget_ms": b["budget_ms"],
            "solver": b["solver"],
            "converged": b["converged"],
            "display": c["display"],
            "max_rise": c["max_rise"],
        }
        for b in budgets
        for c in b["curves"]
        if c["max_rise"] > tol
    ]
    first = solvers[0]
    return {
        "paper_thresholds_dpt": dict(PAPER_THRESHOLDS_DPT),
        "thresholds_dpt": default["thresholds_dpt"],
        "threshold_notes": default["threshold_notes"],
        "default_budget": "converged",
        "curves": default["curves"],
        "convergence": default["convergence"],
        "verdict": default["verdict"],
        "budgets": budgets,
        "closed_form_ms": closed_ms,
        "costs": [dict(c, sigma_dpt=s) for c, s in zip(costs[first], sig)],
        "costs_by_solver": {v: [dict(c, sigma_dpt=s) for c, s in zip(costs[v], sig)] for v in solvers},
        "measured_costs": [dict(c, sigma_dpt=s) for c, s in zip(raw[first], sig)],
        "device": device_name(torch.device("cpu")),
        "monotone": {"tolerance": tol, "rising_curves": rising},
        "config": config.to_dict(),
    }


@functools.lru_cache(maxsize=16)
def _derived(
    display: DisplaySpec, config: ContrastConfig, cache_dir: str | None
) -> tuple[ModeThresholds, list]:
    res = contrast_study(display, config, kinds=[], cache_dir=cache_dir, workers=1, progress=False)
    ntf = [b for b in res["budgets"] if b.get("solver", Solver.NTF.value) == Solver.NTF.value]
    b = ntf[0] if config.budgets_ms is not None else ntf[-1]
    if b.get("verdict"):
        raise ValueError(f"cannot derive mode thresholds for this display: {b['verdict']}")
    th = b["thresholds_dpt"]
    if th["varifocal"] is None or th["panel_aligned"] is None:
        raise ValueError(
            f"cannot derive mode thresholds for this display at budget {b['budget_ms']:.3g} ms: "
            + "; ".join(b["threshold_notes"] or ["a threshold lies outside the sampled range"])
        )
    return ModeThresholds(th["varifocal"], th["panel_aligned"])


def derived_thresholds(
    display: DisplaySpec | None = None,
    *,
    budget_ms: float | None = None,
    config: ContrastConfig | None = None,
    cache_dir: str | None = None,
) -> ModeThresholds:
    """The mode thresholds of ``display`` from its own contrast analysis (Sec. 5.2) at a compute
    budget, cached in memory per (display, budget, config) and, with ``cache_dir``, per case on
    disk.

    Args:
        display: the headset (default: the prototype).
        budget_ms: the time a frame's decomposition may take on this device, in ms, as timed on
            ``config``'s cost probe (set ``config.probe_px`` to the display's back resolution for
            its real cost); ``None``: every mode run to convergence.
        config: the study's grid (default :meth:`ContrastConfig.quick`).

    Raises:
        ValueError: where the curves give no threshold inside the sampled range (the message
            says which and why); the planner's default :class:`ModeThresholds` are the paper's.
    """
    display = display or prototype()
    if not isinstance(display, DisplaySpec):
        raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
    config = dataclasses.replace(config or ContrastConfig.quick(), solvers=(Solver.NTF.value,))
    if budget_ms is not None:
        if not (isinstance(budget_ms, (int, float)) and math.isfinite(budget_ms) and budget_ms > 0):
            raise ValueError(f"budget_ms must be a positive number of ms or None, got {budget_ms!r}")
        config = dataclasses.replace(config, budgets_ms=(float(budget_ms),))
    return _derived(display, config, None if cache_dir is None else str(cache_dir))
