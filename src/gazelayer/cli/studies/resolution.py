"""``gazelayer evaluate resolution``: the command line of :mod:`gazelayer.evaluate.resolution`."""

from __future__ import annotations

import argparse

from gazelayer.cli import options
from gazelayer.cli.studies._sweep import add_sweep_arguments
from gazelayer.evaluate.quality import QualityConfig
from gazelayer.evaluate.resolution import plot_fig11, resolution_study
from gazelayer.evaluate.setup import StudySize


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    size = {
        "quick": QualityConfig.quick().size,
        "full": QualityConfig.full().size,
        "tiny": StudySize(n_px=24, ntf_iterations=5, max_views_side=5),
    }[args.size]
    res = resolution_study(size=size, scheduler=args.scheduler, cache_dir=args.cache, workers=args.workers)
    print("front/back ratio: " + " ".join(f"{r:g}" for r in res["ratios"]), file=out)
    for c in res["curves"]:
        print(
            f"volume {2 * c['half_width_dpt']:.2f} dpt, offset {c['offset_dpt']:+.2f} dpt: "
            + " ".join(f"{v:.2f}" for v in c["psnr"])
            + " dB",
            file=out,
        )
    options.write_json(options.json_target(args), res)
    if args.plot:
        plot_fig11(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``resolution`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "resolution",
        help="PSNR versus front-layer resolution (Fig. 11)",
        description="PSNR of the confidence-driven display versus the front panel's resolution for two "
        "volume sizes and several focus offsets (Sec. 5.4, Fig. 11).",
    )
    add_sweep_arguments(p)
    p.set_defaults(func=_run)
