"""Decomposition order of the panel-aligned initialisation (paper Sec. 5.6, Fig. 13).

The paper: scene (b), a view volume of +-0.1 dpt around a user focus of 0.2 dpt, PSNR "measured
using the average focus distance across the view volume", 38.65 dB at its chosen m = 10. Here: the
built-in ``"shelf"`` (scene (b)) over the prototype's whole field, and the ``n_px`` window of it
whose content lies **inside** the studied volume (:func:`gazelayer.evaluate.windows.volume_window`:
at least 99 % of its pixels within 0.1-0.3 dpt, the most textured such window) -- a window whose
content lay outside the volume would make both targets smooth blurs and the PSNR meaningless. The
frame planner runs the panel-aligned mode exactly as the runtime does (:func:`gazelayer.planner.
steps`, forced ``Mode.PANEL_ALIGNED``): the two slices focused on the layers (front 0.3 dpt, back
0.1 dpt), the closed form of Eq. 6 of order ``m`` as its first step, then ``k`` NTF iterations on
the same two slices (the "initialisation scheme"). The baselines are plain NTF on the same
two-slice stack from transparent layers (the planner's layered mode with a 0.2 dpt spacing, i.e.
the same two slices), with ``k`` iterations and to convergence.

Quality is the PSNR (:func:`gazelayer.metrics.psnr`) of the perceived image
(:meth:`gazelayer.displays.Shown.perceive`, the judging eye) against the depth-of-field ground
truth, averaged over ``n_eval`` focus distances spread evenly across the volume (ends included).
Runtime is the median wall-clock ms of each planner step over ``repeats`` runs after a warm-up
(the closed form's step includes rendering its two slices; the rendering alone is reported
beside), on the device named in the result.
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import torch

from gazelayer import atomic, certify, planner, render
from gazelayer.certify import Solver
from gazelayer.displays import Shown
from gazelayer.evaluate import convergence
from gazelayer.evaluate.windows import crop, full_field_scene, volume_window
from gazelayer.focus import Mode, ViewVolume
from gazelayer.metrics import psnr
from gazelayer.optics import prototype
from gazelayer.planner import LayeredStart, NTFSettings, PlannerConfig, Target
from gazelayer.scene import MIDDLEBURY_SCALE
from gazelayer.timing import sync, time_ms

__all__ = ["PAPER_PSNR_DB_AT_10", "run_init_order", "plot_fig13"]

#: The paper's Fig. 13: PSNR of the closed form at m = 10 on its scene (b).
PAPER_PSNR_DB_AT_10 = 38.65


def _timed_steps(plan: planner.Plan, scene, repeats: int, device) -> tuple[list, list[float]]:
    """The steps of ``plan`` on ``scene`` (from a warm-up run) and the median ms of each step over
    ``repeats`` further runs."""
    steps = list(planner.steps(plan, scene))
    runs = []
    for _ in range(repeats):
        stamps = []
        sync(device)
        t0 = time.perf_counter()
        for _ in planner.steps(plan, scene):
            sync(device)
            stamps.append(1e3 * (time.perf_counter() - t0))
        runs.append([b - a for a, b in zip([0.0, *stamps[:-1]], stamps)])
    return steps, [statistics.median(col) for col in zip(*runs)]


def _certificates(scene, fits) -> list[dict]:
    """The certificates (``Certificate.to_dict``) of ``fits`` (``(plan, last step)`` pairs), each
    with its gap to the reference optimum (:data:`gazelayer.evaluate.convergence.REFERENCE`) of its
    problem: one reference per distinct problem (slices, weights, view cap), solved from the
    first fit of that problem (put the converged fit first)."""
    problems = [convergence.fit_problem(plan, scene) for plan, _ in fits]
    refs, out = {}, []
    for p, (_, step) in zip(problems, fits):
        key = (tuple(p.focus_dpt.tolist()), tuple(p.weights.tolist()), p.max_views_side)
        if key not in refs:
            refs[key] = certify.reference_optimum(p, (step.front, step.back), convergence.REFERENCE)
        out.append(p.certify(step.front, step.back, reference=refs[key]).to_dict())
    return out


def _content_range(depth_dpt: torch.Tensor, far_dpt: float, near_dpt: float) -> dict:
    """The depth range of the window's content (dpt) and the share of it inside the volume."""
    inside = (depth_dpt >= far_dpt - 1e-6) & (depth_dpt <= near_dpt + 1e-6)
    return {
        "min": float(depth_dpt.min()),
        "max": float(depth_dpt.max()),
        "inside": float(inside.float().mean()),
    }


def _check_arguments(orders: list, center_dpt: float, half_width_dpt: float, **counts) -> None:
    """:func:`run_init_order`'s arguments: ``orders`` positive ints, each ``counts`` entry
    ``name=(value, least)`` an int of at least ``least``, a volume of positive half-width whose far
    end is at 0 dpt or beyond; ``ValueError`` naming the first that is not."""
    if not orders or any(isinstance(m, bool) or not isinstance(m, int) or m < 1 for m in orders):
        raise ValueError(f"orders must be positive ints, got {orders!r}")
    for name, (v, low) in counts.items():
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
    if not (half_width_dpt > 0 and center_dpt - half_width_dpt >= 0):
        raise ValueError(
            f"need half_width_dpt > 0 and center_dpt - half_width_dpt >= 0, got "
            f"center_dpt={center_dpt!r}, half_width_dpt={half_width_dpt!r}"
        )


def run_init_order(
    scene_name: str = "shelf",
    n_px: int = 128,
    center_dpt: float = 0.2,
    half_width_dpt: float = 0.1,
    orders=tuple(range(1, 17)),
    refine_iterations: int = 5,
    ntf_iterations: int = convergence.CONVERGED_ITERATIONS,
    n_eval: int = 5,
    repeats: int = 3,
    device: torch.device | str = "cpu",
    progress: bool = False,
    middlebury_scale: float = MIDDLEBURY_SCALE,
) -> dict:
    """The Fig. 13 study: PSNR and runtime versus decomposition order.

    Args:
        scene_name: a scene name (:func:`gazelayer.scene.names`; ``"shelf"`` is the paper's scene (b)).
        n_px: the window's side in back-panel pixels (front ``n_px / 2``).
        center_dpt: the view volume's centre in dpt.
        half_width_dpt: its half-width in dpt (layers at ``center +- half_width``; > 0).
        orders: decomposition orders ``m`` (positive ints).
        refine_iterations: ``k``, NTF iterations after the closed form (>= 1).
        ntf_iterations: cap on the converged baseline's iterations (>= 1): the accelerated NTF
            (the named solver ``ntf``) to :data:`gazelayer.evaluate.convergence.CONVERGED_TOL`.
        n_eval: focus distances (>= 2) spread evenly over the volume for the PSNR.
        repeats: timed repeats (>= 1); the median is reported.
        device: torch device.
        progress: tqdm progress bar on stderr.
        middlebury_scale: scale of the Middlebury miniature when ``scene_name`` is ``"middlebury"``.

    Returns:
        A JSON-ready dict: the setup (the window and the depth range of its content),
        ``orders``, ``closed_form`` / ``refined`` (``psnr_db``, ``ms`` and the refined fit's
        ``gap`` to the reference optimum per order), ``ntf_k`` (Eq. 4, the ``paper`` solver, for
        ``k`` iterations) and ``ntf`` (the converged baseline, solver ``ntf``), each with
        ``solver``, ``psnr_db``, ``ms``, ``iterations``, ``gap``; ``convergence`` and ``verdict``
        (:mod:`gazelayer.evaluate.convergence`; the study has one fit it calls converged, the
        ``ntf`` baseline, checked against the reference, and every budgeted fit's gap to that
        same reference beside its row), ``render_ms`` and the paper's figure at m = 10.
    """
    orders = list(orders)
    _check_arguments(
        orders,
        center_dpt,
        half_width_dpt,
        n_px=(n_px, 8),
        refine_iterations=(refine_iterations, 1),
        ntf_iterations=(ntf_iterations, 1),
        n_eval=(n_eval, 2),
        repeats=(repeats, 1),
    )
    dev = torch.device(device)
    whole = prototype()
    near, far = center_dpt + half_width_dpt, center_dpt - half_width_dpt
    full = full_field_scene(scene_name, whole.back.n_px, whole.back.pitch_rad, middlebury_scale)
    win = volume_window(full, n_px, near, far)
    sc = crop(full, win.row_px, win.col_px, n_px)
    if dev.type != "cpu":
        sc = dataclasses.replace(sc, color=sc.color.to(dev), depth_dpt=sc.depth_dpt.to(dev))
    display = whole.window(n_px)
    content = sc.depth_dpt
    eval_dpt = torch.linspace(far, near, n_eval, dtype=torch.float64)
    truth = render.focal_stack(sc, eval_dpt, display.eye)
    target = Target(center_dpt, ViewVolume(near, far))

    def quality(plan: planner.Plan, step: planner.Step) -> float:
        shown = Shown(
            step.front, step.back, plan.front_dpt, plan.back_dpt, plan.mode, sc.fov_rad, display.eye.pupil_m
        )
        return statistics.fmean(
            psnr(shown.perceive(float(f)).clamp(0, 1), t) for f, t in zip(eval_dpt, truth)
        )

    def plan_for(**kw) -> planner.Plan:  # NTF baselines from the paper's transparent start
        cfg = PlannerConfig(layered_start=LayeredStart.TRANSPARENT, **kw)
        return planner.Planner(display, cfg).plan(target)

    render_ms = time_ms(lambda: render.focal_stack(sc, [far, near], display.eye), dev, repeats=repeats)
    closed_rows, refined_rows = [], []
    from tqdm.auto import tqdm

    fits = []  # (plan, last step) of every fit, for their gaps
    for m in tqdm(orders, desc="init-order", unit="order", disable=not progress):
        plan = plan_for(
            mode=Mode.PANEL_ALIGNED,
            panel_aligned_order=m,
            panel_aligned_refine=refine_iterations,
            ntf=NTFSettings.paper(refine_iterations, 0.0),
        )
        steps, ms = _timed_steps(plan, sc, repeats, dev)
        closed_rows.append((quality(plan, steps[0]), ms[0]))
        refined_rows.append((quality(plan, steps[-1]), sum(ms)))
        fits.append((plan, steps[-1]))
    # plain NTF on the same two slices: the layered mode with one stack interval across the volume
    two = dict(mode=Mode.LAYERED, spacing_dpt=near - far)
    plan_k = plan_for(**two, ntf=NTFSettings.paper(refine_iterations, 0.0))
    if plan_k.stack_dpt.numel() != 2:
        raise RuntimeError(f"expected the two layer slices, got a stack at {plan_k.stack_dpt.tolist()} dpt")
    steps_k, ms_k = _timed_steps(plan_k, sc, repeats, dev)
    converged = convergence.ntf_settings(Solver.NTF, ntf_iterations, convergence.CONVERGED_TOL, None)
    plan_n = plan_for(**two, ntf=converged)
    steps_n, ms_n = _timed_steps(plan_n, sc, repeats, dev)
    certs = _certificates(sc, [(plan_n, steps_n[-1]), (plan_k, steps_k[-1]), *fits])
    gaps = [c["gap"] for c in certs]

    block = convergence.summary([dict(certs[0])], Solver.NTF)  # the one fit called converged
    from gazelayer.evaluate.runtime import device_name

    return {
        "scene": scene_name,
        "n_px": n_px,
        "front_px": display.front.n_px,
        "fov_rad": display.fov_rad,
        "pupil_m": display.eye.pupil_m,
        "front_dpt": near,
        "back_dpt": far,
        "window": win.to_dict(),
        "content_dpt": _content_range(content, far, near),
        "eval_focus_dpt": eval_dpt.tolist(),
        "device": device_name(dev),
        "repeats": repeats,
        "orders": orders,
        "render_ms": render_ms,
        "closed_form": {"psnr_db": [q for q, _ in closed_rows], "ms": [t for _, t in closed_rows]},
        "refined": {
            "ntf_iterations": refine_iterations,
            "psnr_db": [q for q, _ in refined_rows],
            "ms": [t for _, t in refined_rows],
            "gap": gaps[2:],
        },
        "ntf_k": {
            "solver": Solver.PAPER.value,
            "iterations": steps_k[-1].ntf_iterations,
            "psnr_db": quality(plan_k, steps_k[-1]),
            "ms": sum(ms_k),
            "gap": gaps[1],
        },
        "ntf": {
            "solver": Solver.NTF.value,
            "iterations": steps_n[-1].ntf_iterations,
            "psnr_db": quality(plan_n, steps_n[-1]),
            "ms": sum(ms_n),
            "gap": gaps[0],
        },
        "convergence": block,
        "verdict": convergence.verdict(block),
        "paper": {"order": 10, "psnr_db": PAPER_PSNR_DB_AT_10},
    }


def plot_fig13(result: dict, path) -> None:
    """Fig. 13 as a PNG: PSNR (left) and runtime in ms (right) versus the decomposition order."""
    from matplotlib.figure import Figure

    m = result["orders"]
    k = result["refined"]["ntf_iterations"]
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    ax_q, ax_t = fig.subplots(1, 2)
    for ax, key, unit in ((ax_q, "psnr_db", "PSNR (dB)"), (ax_t, "ms", "runtime (ms)")):
        ax.plot(m, result["closed_form"][key], "o-", label="closed form (Eq. 6)")
        ax.plot(m, result["refined"][key], "s-", label=f"closed form + {k} NTF it.")
        ax.axhline(result["ntf_k"][key], color="gray", ls=":", label=f"NTF, {k} it.")
        ax.axhline(result["ntf"][key], color="k", ls="--", label=f"NTF, {result['ntf']['iterations']} it.")
        ax.set_xlabel("decomposition order m")
        ax.set_ylabel(unit)
    ax_q.plot([result["paper"]["order"]], [result["paper"]["psnr_db"]], "r*", ms=10, label="paper, m = 10")
    ax_q.legend(fontsize=7)
    ax_t.set_yscale("log")
    c = result["content_dpt"]
    fig.suptitle(
        f"scene {result['scene']}, {result['n_px']} px window (content {c['min']:.2f}-{c['max']:.2f} dpt), layers "
        f"{result['back_dpt']:.2f}-{result['front_dpt']:.2f} dpt ({result['device']})",
        fontsize=9,
    )
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
