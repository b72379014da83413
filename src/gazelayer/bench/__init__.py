"""Benchmarks of the numerical core against naive baselines and the memory-bandwidth floor
(issues 10, 19 and 28).

Every case times one operation of the pipeline (paper Fig. 2) and its baseline on the same inputs,
**interleaved** (A, B, A, B, ...: :func:`gazelayer.timing.interleaved`, one warm-up run each, then
``repeats`` rounds, ``torch.cuda.synchronize`` around each run on CUDA), so that a change of the
machine's load falls on both; every figure is the **minimum** over the repeats, and every ratio is
of two minima from the same rounds. Beside the wall time each row has the process's CPU time, the
spread of the repeats (``(max - min) / min``) and the minor page faults per call
(``resource.getrusage``); the JSON keeps every repeat. A row's ``eyes`` is ``same`` where both
sides run (or are judged by) the same eye model, else it names the two.

* ``ms``: the project's implementation;
* ``baseline_ms``: a straightforward formulation (:mod:`gazelayer.bench.baselines`) or the
  alternative the row weighs:

  - ``perceive`` (Eq. 2): the accurate eye (the default, issue 13) against the project's Eq. 1
    grid (:attr:`gazelayer.layers.PupilSampling.EQ1`) in the same run: what accuracy costs
    (``eyes``: ``accurate vs Eq. 1``); ``detail`` has both on built models and the built
    perceive's Fourier transforms alone, replayed (:func:`record_transforms`): the floor of an
    eye with these filters in the Fourier domain;
  - ``perceive_eq1``: the Eq. 1 grid on the same inputs against the explicit sparse-matrix
    formulation of tensor-display codes, one ``scipy.sparse`` matrix per pupil view and layer of
    the same grid (:class:`SparseTwoLayer`, matrices built outside the timed region; same eye,
    ``max_abs_diff`` between the two);
  - ``perceive_far``: the accurate eye focused 2 dpt nearer than the front, where it works in the
    frame that moves with one layer (:mod:`gazelayer.layers.relative`), against the same eye kept
    in the present frame with its own cells (``eyes``: two frames of the accurate eye;
    ``max_abs_diff`` between them), Eq. 1's grid in ``detail``;
  - ``ntf_iteration`` (Eq. 4): an iteration with the accurate eye NTF fits with against the
    sparse iteration (Eq. 1's grid: ``eyes`` says so); our Eq. 1 iteration is timed in the same
    rounds and ``detail["same_eye_ratio"]`` is the sparse one over it;
  - ``panel_aligned`` (Eq. 6): the closed form on a system built once against ``m`` Jacobi
    iterations of Eq. 5 (:func:`gazelayer.panel_aligned.panel_aligned_iterate`);
  - ``panel_aligned_planned:warm`` / ``:cold``: :func:`gazelayer.planner.run` of a panel-aligned
    plan (its two slices rendered, the closed form, no refinement), warm (system and spectra from
    an :class:`gazelayer.opcache.OperatorCache` that saw the geometry) and cold (built in the
    call), against the same work with ten Jacobi steps in place of the closed form; ``detail``
    has the closed form alone prebuilt, through the cache and built in the call;
  - focal-stack rendering: a per-focus, per-depth-layer loop of full-frame blurs by the true disc
    (:func:`loop_focal_stack`);
  - alignment and whole frames: none (``None``);

* ``floor_ms`` (issue 19): the bytes the algorithm must touch, at the copy bandwidth measured in
  the same run (:func:`copy_bandwidth`: a ``copy_`` between two buffers larger than the caches).
  For the two-layer model the bytes are counted per pupil view and slice (:func:`pass_bytes`):
  a forward pass reads both layers' views and writes the retinal image (3 images), an adjoint
  pass for ``G`` stacks reads the fixed layer's view and ``G`` retinal images and writes ``G``
  sums (``1 + 2 G``); one NTF iteration is 2 forward passes and two adjoint passes of 2 stacks
  (numerator and denominator), 16 images per view and slice, and its start one forward pass.
  Rendering reads the scene (colour and depth) and writes each slice; the closed form and the
  alignment read their inputs and write their outputs once; whole frames and the time to a target
  add up the passes they made. ``ms / floor_ms`` is the "x floor" column: 1 would be an algorithm
  as fast as memory allows.

The scene is synthetic and deterministic (:func:`bench_scene`, "the wall": seeded noise texture
on a slanted wall with a nearer square), at the prototype's angular pitch (a ``size`` pixel window
of the 46 deg field), so that the number of depth layers and pupil views does not depend on
``size``. Geometry: a layered volume 1.0-1.3 dpt (four slices 0.1 dpt apart), a panel-aligned
volume 1.0-1.2 dpt, a varifocal focus at 1.5 dpt; front panel at half the back's resolution.

``time_to_target`` (issue 19) is what the user waits for after a gaze jump to another depth: the
wall-clock time from the new target (the planner's plan, then :func:`gazelayer.planner.steps`,
exactly what the runtime's worker runs) to (a) the first pattern for it and (b) the first
pattern whose PSNR is within 1 dB of the converged one, each plus one alignment (the
presenter's warp). PSNR: the patterns seen by the judging eye (the accurate eye's 0.5 px cells)
against the plan's focal stack, weighted by its slice weights (Eq. 3 as a mean squared error).
The converged pattern is the best (under the judging eye) of the candidates of
:func:`converged_patterns`, each run to a relative change of 1e-4 (at most 100 iterations).
Layered targets are timed for every :class:`gazelayer.planner.LayeredStart`, cold and with the
previous target's converged patterns as the warm start, after a small move (0.12 dpt) and after a
jump (0.5 dpt), on the benchmark scene (whose noise wall the varifocal image already fits within
1 dB) and on :func:`bench_planes_scene` (``planes/``: two planes at the volume's ends, where it
does not); the paper's start (transparent) runs the paper's NTF
(:meth:`gazelayer.decompose.NTFSettings.paper`, the baseline), every other start the default NTF.
Beside them, on both scenes: coarse-to-fine (``-coarse``:
:attr:`gazelayer.decompose.NTFSettings.coarse_iterations` 10) from the paper's start and from the
default one, and from the default start momentum without the line search (``-no-line-search``)
and the over-relaxed updates alone (``-plain``: neither momentum nor the line search). The runs
of one scene are interleaved; each step's time is the minimum over the repeats. ``detail`` keeps
every step's time, CPU time, spread and PSNR, and the PSNR of the last step shown within 1 s
(``psnr_at_1s_db``, alignment included).

``time_to_quality`` (issue 28) is the time from a new target to the default planner's first good
pattern: the first step within 1 dB of the converged PSNR or at 40 dB or above, whichever comes
first (:data:`~gazelayer.bench.quality.ENOUGH_DB`: "within 1 dB" alone is ill-posed where the
display shows a scene exactly), on the wall and the two planes (the layered volume) and the
built-in shelf (0.8-1.3 dpt: most of its frame), at 96 px and the benchmark's size, on one
thread, beside the peer a researcher would write instead: plain PyTorch, autograd and Adam on the
same eye from the same depth split (:func:`gazelayer.bench.peer.adam_steps`), timed interleaved
with it; ``detail`` has both at "within 1 dB" alone too. No alignment is added.

The package follows the seams: :mod:`~gazelayer.bench.measure` (bandwidth, floors, differences),
:mod:`~gazelayer.bench.inputs` (scenes, geometry, calibration), :mod:`~gazelayer.bench.baselines`,
:mod:`~gazelayer.bench.quality` (timing a target's steps and judging them),
:mod:`~gazelayer.bench.report` (rows, the report, its JSON and table),
:mod:`~gazelayer.bench.cases` (single operations and frames) and :mod:`~gazelayer.bench.targets`
(the new-target cases).
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import torch

from gazelayer.bench.baselines import (
    SPARSE_MAX_PX,
    SparseTwoLayer,
    loop_focal_stack,
    sparse_ntf_iteration,
    sparse_ntf_update,
    sparse_sampling_matrix,
    two_dimensional_filters,
)
from gazelayer.bench.cases import Bench
from gazelayer.bench.inputs import bench_calibration, bench_planes_scene, bench_scene
from gazelayer.bench.measure import copy_bandwidth, floor_ms, ntf_bytes, pass_bytes, render_bytes
from gazelayer.bench.quality import (
    ENOUGH_DB,
    WITHIN_DB,
    Reference,
    TargetRun,
    converged_patterns,
    time_targets,
    time_to_target,
)
from gazelayer.bench.report import CASE_KEYS, SAME_EYE, BenchReport, CaseResult
from gazelayer.bench.targets import time_to_quality_case, time_to_target_case
from gazelayer.bench.transforms import TransformLog, record_transforms
from gazelayer.timing import time_ms

__all__ = [
    "CASES",
    "CASE_KEYS",
    "SAME_EYE",
    "SPARSE_MAX_PX",
    "WITHIN_DB",
    "ENOUGH_DB",
    "CaseResult",
    "BenchReport",
    "time_ms",
    "copy_bandwidth",
    "floor_ms",
    "pass_bytes",
    "ntf_bytes",
    "render_bytes",
    "TargetRun",
    "Reference",
    "time_targets",
    "time_to_target",
    "converged_patterns",
    "bench_scene",
    "bench_planes_scene",
    "bench_calibration",
    "sparse_sampling_matrix",
    "SparseTwoLayer",
    "sparse_ntf_iteration",
    "sparse_ntf_update",
    "loop_focal_stack",
    "two_dimensional_filters",
    "record_transforms",
    "TransformLog",
    "run_bench",
]

#: The cases, in the order they run.
CASES = (
    "focal_stack",
    "perceive",
    "perceive_eq1",
    "perceive_far",
    "ntf_iteration",
    "panel_aligned",
    "panel_aligned_planned",
    "align",
    "frame_varifocal",
    "frame_panel_aligned",
    "frame_layered",
    "time_to_target",
    "time_to_quality",
)

_CASE_FUNCTIONS = {"time_to_target": time_to_target_case, "time_to_quality": time_to_quality_case}


def run_bench(
    device="cpu",
    size: int = 256,
    repeats: int = 5,
    cases: Sequence[str] | None = None,
    progress: bool = False,
) -> BenchReport:
    """Run the benchmark ``cases`` (default all of :data:`CASES`) at ``size`` x ``size`` back pixels
    (>= 8; the reported sizes are 256, 720 and 1440) on ``device``, ``repeats`` interleaved timed
    runs each (after one warm-up; ratios want 5 or more). ``progress`` shows a tqdm bar (stderr)
    over the cases."""
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device cuda requested but torch.cuda.is_available() is False")
    if not (isinstance(repeats, int) and repeats >= 1):
        raise ValueError(f"repeats must be an int >= 1, got {repeats!r}")
    names = tuple(CASES if cases is None else cases)
    unknown = [c for c in names if c not in CASES]
    if unknown or not names:
        raise ValueError(f"cases must be a non-empty subset of {CASES}, got {list(names)}")
    from tqdm.auto import tqdm

    bench = Bench(size, device, repeats)
    results = []
    for name in tqdm(names, desc=f"bench {size}^2", unit="case", disable=not progress, leave=False):
        with torch.no_grad():
            fn = _CASE_FUNCTIONS.get(name)
            got = fn(bench) if fn is not None else getattr(bench, name)()
        results.extend(got if isinstance(got, list) else [got])
    return BenchReport(
        str(device),
        torch.get_num_threads(),
        "float32",
        size,
        bench.front_hw[1],
        tuple(results),
        bench.bandwidth,
        repeats,
        tuple(os.getloadavg()),
    )
