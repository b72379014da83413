"""``gazelayer bench``: ms of the numerical core beside naive baselines and the memory-bandwidth
floor, interleaved (:mod:`gazelayer.bench`; docs/performance/index.md)."""

from __future__ import annotations

import argparse

from gazelayer.cli import options

__all__ = ["register", "CASE_NAMES", "CASE_SECONDS_32PX", "bench_seconds"]

# gazelayer.bench.CASES, repeated here so that --help does not import torch
CASE_NAMES = (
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


#: CPU seconds of each case at 32 px on the development machine: its fixed part (inputs, set-up,
#: the baseline's) and each timed run (warm-up included), from ``run_bench`` at 1 and 3 repeats.
#: Scaled to a size by the FFT work of the padded grid (never below the 32-px figures: small
#: sizes are overhead). Not scaled to the machine: these are the development machine's figures.
CASE_SECONDS_32PX = {
    "focal_stack": (0.35, 0.19),
    "perceive": (0.62, 0.01),
    "perceive_eq1": (0.30, 0.05),
    "perceive_far": (0.40, 0.03),
    "ntf_iteration": (0.50, 0.12),
    "panel_aligned": (0.53, 0.015),
    "panel_aligned_planned": (0.65, 0.03),
    "align": (0.38, 0.01),
    "frame_varifocal": (0.36, 0.015),
    "frame_panel_aligned": (0.36, 0.065),
    "frame_layered": (0.37, 0.18),
    "time_to_target": (15.5, 0.3),
    "time_to_quality": (47.7, 2.1),  # its 96-px scenes and converged references are most of it
}


def bench_seconds(size: int, repeats: int, cases):
    """What ``run_bench`` takes (:mod:`gazelayer.time_cost`): per case its fixed part and
    ``repeats + 1`` timed runs (:data:`CASE_SECONDS_32PX`, scaled to ``size``)."""
    from gazelayer import time_cost

    unit = time_cost.Throughput(1.0, 1.0, 1.0)  # a ratio of FFT work: the throughput cancels
    grow = max(
        1.0, time_cost.fft_seconds((2 * size, 2 * size), 1, unit) / time_cost.fft_seconds((64, 64), 1, unit)
    )
    total = sum(CASE_SECONDS_32PX[c][0] + (repeats + 1) * CASE_SECONDS_32PX[c][1] for c in cases)
    return time_cost.Seconds(
        "bench",
        total * grow,
        {"repeats": repeats, "cases": len(cases), "size_px": size},
        "Fewer --repeats, fewer --cases or a smaller --size are faster.",
    )


def _cases(text: str) -> tuple[str, ...]:
    names = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in names if v not in CASE_NAMES]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown case(s) {bad or text!r}; choose from {', '.join(CASE_NAMES)}"
        )
    return names


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "bench",
        help="benchmark the numerical core against naive baselines and the bandwidth floor",
        description=(
            "Minimum ms of interleaved repeats (A, B, A, B, after a warm-up), with CPU time, the "
            "repeats' spread and page faults per call, of focal-stack rendering, the two-layer "
            "forward model (Eq. 2, perceive: the accurate eye against Eq. 1's grid; perceive_eq1: "
            "Eq. 1's grid), one NTF iteration (Eq. 4), the panel-aligned closed form (Eq. 6) on a "
            "prebuilt system and as the planner pays it (panel_aligned_planned, warm and cold), "
            "pattern alignment (Sec. 3.6), a whole frame per mode, the time from a new target "
            "(a gaze jump) to its first pattern and to a pattern within 1 dB of the converged one "
            "(time_to_target, per mode and layered start) and to a good pattern (time_to_quality: "
            "within 1 dB or at 40 dB, three scenes, 96 px and --size, one thread), each beside a "
            "naive baseline run in the same process on the same inputs (scipy.sparse matrices for "
            "Eq. 2, m = 10 Jacobi iterations of Eq. 5 for Eq. 6, a per-depth-layer loop for "
            "rendering, the paper's transparent start for time_to_target; a row whose two sides "
            "run different eyes says so) and the floor: the bytes the algorithm must touch (per "
            "pupil view and slice for the two-layer model) at the copy bandwidth measured in the "
            "same run. The table names the device, threads, dtype, sizes, bandwidth and load."
        ),
        epilog=(
            "Cases: " + ", ".join(CASE_NAMES) + ". The sparse baseline runs up to 256^2 only. "
            "Threads: gazelayer's global --threads (1 gives steadier figures on a loaded machine). "
            "Example: gazelayer --threads 1 bench --size 256 --cases perceive,ntf_iteration --json bench.json"
        ),
    )
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="where to run (default cpu)")
    options.add_size(
        p,
        what="back-panel pixels across: 256, 720 or 1440 (the reported sizes; any size >= 8 works); "
        f"the front has half as many (default {options.DEFAULT_SIZE_PX})",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=5,
        metavar="N",
        help="interleaved timed runs per figure, the minimum is reported (default 5; ratios want 5 or more)",
    )
    p.add_argument(  # the global option spelled after the command: `gazelayer --threads N bench`
        "--threads", dest="torch_threads", type=int, default=argparse.SUPPRESS, action=options._Renamed,
        new="gazelayer --threads N bench (the global option)", help=argparse.SUPPRESS,
    )  # fmt: skip
    p.add_argument(
        "--cases",
        type=_cases,
        default=CASE_NAMES,
        metavar="A,B,...",
        help="comma-separated subset of the cases (default all)",
    )
    options.add_json(
        p,
        '{"device", "threads", "repeats", "loadavg", "copy_gb_per_s", "cases": [{"name", "size", "ms", '
        '"cpu_ms", "baseline_ms", "baseline_cpu_ms", "ratio", "cpu_ratio", "eyes", "floor_ms", "x_floor", '
        '"minor_faults_per_call", "timing", "detail"}]}',
    )
    p.set_defaults(func=_run)


def _run(args) -> int:
    import torch

    from gazelayer import time_cost
    from gazelayer.bench import run_bench

    options.size_px(args, 8)
    options.int_in(args.repeats, "--repeats", 1, 1000)
    options.require(args.device != "cuda" or torch.cuda.is_available(), "--device cuda: no CUDA device here")
    time_cost.check_seconds(bench_seconds(args.size, args.repeats, args.cases))
    report = run_bench(args.device, args.size, args.repeats, args.cases, progress=True)
    options.write_json(options.json_target(args), report.to_json())
    print(report.table(), file=options.report_stream(args))
    return 0
