"""The benchmark's cases of a new target: ``time_to_target`` (issue 19: the first pattern and one
within 1 dB of the converged, per mode and layered start) and ``time_to_quality`` (issue 28: the
default planner's first good pattern on three scenes at two sizes, one thread). See
:mod:`gazelayer.bench` for what they measure."""

from __future__ import annotations

import contextlib
import dataclasses
import functools

import torch

from gazelayer import align, decompose, displays, optics, planner, scene
from gazelayer.bench.inputs import (
    LAYERED_DPT,
    PANEL_ALIGNED_DPT,
    VARIFOCAL_DPT,
    bench_calibration,
    bench_planes_scene,
    bench_scene,
)
from gazelayer.bench.measure import nbytes
from gazelayer.bench.peer import ADAM_LR, adam_steps
from gazelayer.bench.quality import ENOUGH_DB, WITHIN_DB, Reference, TargetRun, psnr_db, time_targets
from gazelayer.bench.report import CaseResult
from gazelayer.focus import Mode, ViewVolume

__all__ = ["time_to_target_case", "time_to_quality_case", "QUALITY_SIZES", "QUALITY_SCENES"]

#: the previous targets of ``time_to_target``: the layered volume moved by these (dpt)
_MOVES_DPT = {"small": -0.12, "jump": 0.5}
#: the paper's NTF (Eq. 4) in ``time_to_target``, from its transparent start (the baseline)
_PAPER = decompose.NTFSettings.paper()
#: ``time_to_target``'s options beside the default NTF (from the default start, and
#: coarse-to-fine from the paper's too): coarse-to-fine (half-resolution iterations before the
#: full NTF; the coarse fit of both benchmark scenes has converged after 10: the same PSNR after
#: 30), momentum without the line search, and neither (the over-relaxed updates alone)
_OPTIONS = {
    "coarse": decompose.NTFSettings(coarse_iterations=10),
    "no-line-search": decompose.NTFSettings(line_search=False),
    "plain": decompose.NTFSettings(momentum=False, line_search=False),
}
#: ``time_to_quality`` runs at these sizes and at the benchmark's own
QUALITY_SIZES = (96,)
#: ``time_to_quality``'s scenes: the benchmark's wall, its two planes and the built-in shelf
QUALITY_SCENES = ("wall", "planes", "shelf")
#: the shelf's layered volume (near, far dpt): most of its frame at 96 px (5-95 % of its depths:
#: 0.79-1.21 dpt), about the planner's own volume for a gaze at its centre at 2 deg accuracy
#: (1.24-0.79 dpt at 96 px, 1.42-0.78 at 256), the same at every size
SHELF_DPT = (1.3, 0.8)
#: the most Adam iterations the peer of ``time_to_quality`` is given
PEER_MAX_ITERATIONS = 150


def _layered_target() -> displays.Target:
    near, far = LAYERED_DPT
    return displays.Target((near + far) / 2, ViewVolume(near, far))


def _variants(bench) -> list[tuple]:
    """``(label, target, config, init)`` of every run of ``time_to_target``."""
    f = VARIFOCAL_DPT
    near, far = LAYERED_DPT
    variants = [
        ("varifocal", displays.Target(f, ViewVolume(f + 0.05, f - 0.05)), planner.PlannerConfig(), None),
        (
            "panel_aligned",
            displays.Target(sum(PANEL_ALIGNED_DPT) / 2, ViewVolume(*PANEL_ALIGNED_DPT)),
            planner.PlannerConfig(),
            None,
        ),
    ]
    layered = _layered_target()
    previous = {}
    for label, move in _MOVES_DPT.items():
        prev = planner.Planner(bench.display).plan(
            displays.Target((near + far) / 2 + move, ViewVolume(near + move, far + move))
        )
        last = planner.run(prev, bench.scene)
        previous[label] = (last.front, last.back)
    default = planner.PlannerConfig().layered_start
    paper = planner.LayeredStart.TRANSPARENT

    def cold(start, ntf=None):  # the paper's start with the paper's NTF
        ntf = ntf or (_PAPER if start is paper else decompose.NTFSettings())
        return planner.PlannerConfig(layered_start=start, ntf=ntf)

    for start in planner.LayeredStart:
        variants.append((f"layered-{start.value}", layered, cold(start), None))
        if start in (paper, default):
            warm = dataclasses.replace(cold(start), warm_start=True)
            for label, init in previous.items():
                variants.append((f"layered-{start.value}-warm-{label}", layered, warm, init))
    options = [  # coarse-to-fine from the paper's start too, the others from the default's
        (
            f"layered-{paper.value}-coarse",
            layered,
            cold(paper, dataclasses.replace(_PAPER, coarse_iterations=10)),
            None,
        )
    ] + [
        (f"layered-{default.value}-{name}", layered, cold(default, ntf), None)
        for name, ntf in _OPTIONS.items()
    ]
    variants += options
    for start in planner.LayeredStart:  # the scene where a plane is no answer
        variants.append((f"planes/layered-{start.value}", layered, cold(start), None))
    variants += [(f"planes/{label}", *rest) for label, *rest in options]
    return variants


def _ntf_of(plan: planner.Plan) -> decompose.NTFSettings | None:
    return {Mode.LAYERED: plan.config.ntf, Mode.PANEL_ALIGNED: plan.config.refine_settings}.get(plan.mode)


def _run_detail(label: str, plan: planner.Plan, run: TargetRun, align_ms: float) -> dict:
    ntf = _ntf_of(plan)
    return {
        "variant": label,
        "mode": plan.mode.value,
        "psnr_db": list(run.psnr_db),
        "converged_db": run.converged_db,
        "step_ms": list(run.step_ms),
        "step_cpu_ms": list(run.step_cpu_ms),
        "step_spread": list(run.step_spread),
        "ntf_iterations": list(run.ntf_iterations),
        "coarse_iterations": 0 if ntf is None else ntf.coarse_iterations,
        "momentum": ntf is not None and ntf.momentum,
        "line_search": ntf is not None and ntf.line_search,
        "align_ms": align_ms,
        "psnr_at_1s_db": next(
            (p for t, p in zip(run.step_ms[::-1], run.psnr_db[::-1]) if t + align_ms <= 1000.0), None
        ),
    }


def time_to_target_case(bench) -> list[CaseResult]:
    """(a) the first pattern and (b) a pattern within 1 dB of the converged one after a new
    target, per mode; layered per start, cold and warm (see :mod:`gazelayer.bench`). The runs of
    one scene are timed interleaved, so the ratios to the paper's start come from the same
    rounds."""
    calib = bench_calibration()
    front, back = bench.patterns()
    (t_align,) = bench.time(lambda: align.align_patterns(front, back, *LAYERED_DPT, calib))
    align_ms, align_bytes = t_align.ms, nbytes(front, back, front, back)
    planes = bench_planes_scene(bench.size, bench.device)
    variants = _variants(bench)
    plans = [planner.Planner(bench.display, config).plan(target) for _, target, config, _ in variants]
    scenes = [planes if label.startswith("planes/") else bench.scene for label, *_ in variants]
    references: dict = {}
    for s, plan in zip(scenes, plans):
        key = (s.name, plan.mode)  # every start of one target shares its reference
        if key not in references:
            references[key] = Reference.of(s, plan, bench.device)
    runs: dict[int, TargetRun] = {}
    for s in (bench.scene, planes):
        idx = [k for k, sk in enumerate(scenes) if sk is s]
        timed = time_targets(
            s,
            [(plans[k], variants[k][3]) for k in idx],
            repeats=bench.repeats,
            device=bench.device,
            references=[references[s.name, plans[k].mode] for k in idx],
        )
        runs.update(zip(idx, timed))
    out, baseline = [], {}
    for k, (label, _, _, _) in enumerate(variants):
        plan, run = plans[k], runs[k]
        detail = _run_detail(label, plan, run, align_ms)
        for what, idx in (("first", 0), ("1dB", run.within())):
            ms = None if idx is None else run.step_ms[idx] + align_ms
            cpu = None if idx is None else run.step_cpu_ms[idx] + t_align.cpu
            floor = None if idx is None else bench.floor(run.floor_bytes[idx] + align_bytes)
            group = label.split("layered-")[0]  # the scene
            if label.endswith("layered-transparent"):
                baseline[group, what] = (ms, cpu)
            base, base_cpu = (
                baseline.get((group, what), (None, None)) if "layered-" in label else (None, None)
            )
            psnr = "never" if idx is None else f"{run.psnr_db[idx]:.1f} dB"
            if plan.mode is Mode.VARIFOCAL:
                psnr = "exact (the target is this image)"
            out.append(
                CaseResult(
                    f"to_target_{what}:{label}",
                    bench.size,
                    ms,
                    base,
                    floor,
                    "paper's start" if base is not None else "",
                    f"{psnr} (converged {run.converged_db:.1f} dB), step "
                    f"{'-' if idx is None else idx + 1} of {len(run.psnr_db)}, "
                    f"{'-' if idx is None else run.ntf_iterations[idx]} NTF iterations, + align",
                    detail={**detail, "step": idx},
                    cpu_ms=cpu,
                    baseline_cpu_ms=base_cpu,
                )
            )
    return out


@contextlib.contextmanager
def _threads(n: int):
    """torch's intra-op threads set to ``n`` inside, restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _quality_scene(name: str, size: int, device):
    if name == "wall":
        return bench_scene(size, device)
    if name == "planes":
        return bench_planes_scene(size, device)
    return scene.named(name, size, device=device)


def _quality_plan(name: str, display: optics.DisplaySpec) -> planner.Plan:
    """The default planner's plan: the layered volume of the benchmark for its own scenes,
    :data:`SHELF_DPT` for the shelf."""
    maker = planner.Planner(display)
    if name in ("wall", "planes"):
        return maker.plan(_layered_target())
    near, far = SHELF_DPT
    return maker.plan(displays.Target((near + far) / 2, ViewVolume(near, far)))


def _peer_iterations(plan: planner.Plan, s, ref: Reference) -> int:
    """The Adam iterations the peer needs (an untimed run of :data:`PEER_MAX_ITERATIONS`) to be
    good and within 1 dB of the converged PSNR (the later of the two; the cap if never)."""
    bar = ref.converged_db - WITHIN_DB
    for st in adam_steps(plan, s, iterations=PEER_MAX_ITERATIONS):
        if psnr_db(ref.judge, ref.stack, ref.weights, st.front, st.back) >= bar:
            return st.ntf_iterations
    return PEER_MAX_ITERATIONS


def _at(run: TargetRun, k: int | None) -> tuple[float | None, float | None]:
    return (None, None) if k is None else (run.step_ms[k], run.step_cpu_ms[k])


def _where(run: TargetRun, k: int | None) -> str:
    if k is None:
        return "never"
    return f"{run.step_ms[k]:.0f} ms / CPU {run.step_cpu_ms[k]:.0f} ms ({run.ntf_iterations[k]} it.)"


def _quality_row(name: str, size: int, plan: planner.Plan, run: TargetRun, peer: TargetRun) -> CaseResult:
    good, good_peer = run.within(WITHIN_DB, ENOUGH_DB), peer.within(WITHIN_DB, ENOUGH_DB)
    near, peer_near = run.within(WITHIN_DB), peer.within(WITHIN_DB)
    detail = _run_detail(name, plan, run, 0.0)
    detail.update(
        step=good,
        volume_dpt=[plan.volume.near_dpt, plan.volume.far_dpt],
        slices=len(plan.stack_dpt),
        threads=torch.get_num_threads(),
        criterion_db=min(run.converged_db - WITHIN_DB, ENOUGH_DB),
        within_db_step=near,
        within_db_ms=_at(run, near)[0],
        within_db_cpu_ms=_at(run, near)[1],
        peer={
            "lr": ADAM_LR,
            "psnr_db": list(peer.psnr_db),
            "step_ms": list(peer.step_ms),
            "step_cpu_ms": list(peer.step_cpu_ms),
            "step": good_peer,
            "within_db_step": peer_near,
            "within_db_ms": _at(peer, peer_near)[0],
            "within_db_cpu_ms": _at(peer, peer_near)[1],
        },
    )
    psnr = "never" if good is None else f"{run.psnr_db[good]:.1f} dB"
    return CaseResult(
        f"time_to_quality:{name}",
        size,
        _at(run, good)[0],
        _at(peer, good_peer)[0],
        None,
        baseline="autograd + Adam",
        note=(
            f"{plan.mode.value} {plan.volume.near_dpt:.2f}-{plan.volume.far_dpt:.2f} dpt, "
            f"{len(plan.stack_dpt)} slices: {psnr} (converged {run.converged_db:.1f} dB), step "
            f"{'-' if good is None else good + 1} of {len(run.psnr_db)}, Adam {_where(peer, good_peer)}; "
            f"within 1 dB alone: ours {_where(run, near)}, Adam {_where(peer, peer_near)}; "
            f"{torch.get_num_threads()} thread(s)"
        ),
        detail=detail,
        cpu_ms=_at(run, good)[1],
        baseline_cpu_ms=_at(peer, good_peer)[1],
    )


def time_to_quality_case(bench) -> list[CaseResult]:
    """The time from a new target to the default planner's first good pattern: within
    :data:`~gazelayer.bench.quality.WITHIN_DB` of the converged PSNR or at
    :data:`~gazelayer.bench.quality.ENOUGH_DB` or above, whichever comes first, on the wall,
    the two planes and the shelf, at :data:`QUALITY_SIZES` and the benchmark's size, on one
    thread (the case sets it and restores it), interleaved with the autograd + Adam peer on the
    same eye from the same depth split (:func:`gazelayer.bench.peer.adam_steps`, run for the
    iterations it needs to be good and within 1 dB). No alignment is added."""
    out = []
    sizes = sorted({*QUALITY_SIZES, bench.size})
    with _threads(1) if bench.device.type == "cpu" else contextlib.nullcontext():
        for size in sizes:
            display = optics.prototype().window(size)
            for name in QUALITY_SCENES:
                s = _quality_scene(name, size, bench.device)
                plan = _quality_plan(name, display)
                if plan.mode is not Mode.LAYERED:
                    raise RuntimeError(f"time_to_quality's {name} planned {plan.mode}, not layered")
                ref = Reference.of(s, plan, bench.device)
                peer = functools.partial(adam_steps, iterations=_peer_iterations(plan, s, ref))
                run, peer_run = time_targets(
                    s,
                    [(plan, None), (plan, None)],
                    repeats=bench.repeats,
                    device=bench.device,
                    references=[ref, ref],
                    steps_fns=[None, peer],
                )
                out.append(_quality_row(name, size, plan, run, peer_run))
    return out
