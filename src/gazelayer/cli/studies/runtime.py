"""``gazelayer evaluate runtime``: the command line of :mod:`gazelayer.evaluate.runtime`."""

from __future__ import annotations

import argparse

import torch

from gazelayer.cli import options
from gazelayer.evaluate.runtime import MIN_VOLUME_DPT, plot_fig14, runtime_study


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    options.require(
        all(2 <= r <= 3756 for r in args.resolutions),
        f"--resolutions must lie in 2..3756 px (120 deg at the prototype's pitch), got {args.resolutions}",
    )
    options.require(
        all(MIN_VOLUME_DPT <= v <= 3.0 for v in args.volumes),
        f"--volumes must lie in [{MIN_VOLUME_DPT}, 3] dpt (centred at 1.5), got {args.volumes}",
    )
    options.int_in(args.iterations, "--iterations", 1, 1000)
    if args.max_views_side is not None:
        options.int_in(args.max_views_side, "--max-views-side", 1, 64)
    res = runtime_study(
        tuple(args.resolutions),
        tuple(args.volumes),
        args.iterations,
        args.device,
        max_views_side=args.max_views_side,
    )
    print(f"device: {res['device']}", file=out)
    print("| back px | volume (dpt) | slices | views (total) | ms / iteration | first step ms |", file=out)
    print("|---|---|---|---|---|---|", file=out)
    for r in res["rows"]:
        print(
            f"| {r['back_px']} | {r['volume_dpt']:.2f} | {r['n_slices']} | {r['n_views']} | "
            f"{r['ms_per_iteration']:.1f} | {r['first_step_ms']:.1f} |",
            file=out,
        )
    options.write_json(options.json_target(args), res)
    if args.plot:
        plot_fig14(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``runtime`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "runtime",
        help="ms per decomposition iteration (Fig. 14)",
        description="Median ms of one NTF iteration of the planner's layered mode versus view-volume "
        "size at several resolutions, with the slice and pupil-view counts (Sec. 5.7, Fig. 14), on the "
        "chosen device.",
    )
    p.add_argument(
        "--resolutions", type=int, nargs="+", default=[64, 96, 128], help="back-panel pixels across"
    )
    p.add_argument(
        "--volumes", type=float, nargs="+", default=[0.2, 0.4, 0.6, 0.8, 1.0], help="volume sizes in dpt"
    )
    p.add_argument("--iterations", type=int, default=3, help="timed iterations per case")
    p.add_argument(
        "--max-views-side", type=int, default=None, help="cap on the pupil grid's side (default: Eq. 1)"
    )
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", help="torch device")
    options.add_json(p)
    options.add_plot(p, "Fig. 14")
    p.set_defaults(func=_run)
