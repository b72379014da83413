"""``gazelayer evaluate quality``: the command line of :mod:`gazelayer.evaluate.quality`."""

from __future__ import annotations

import argparse
import dataclasses

from gazelayer.cli import options
from gazelayer.cli.studies._sweep import add_sweep_arguments
from gazelayer.evaluate.pictures import picture_sheet
from gazelayer.evaluate.quality import QualityConfig, claim_summary, markdown_table, table1
from gazelayer.optics import prototype


def _run(args: argparse.Namespace) -> int:
    from gazelayer.evaluate.contrast import ContrastConfig, derived_thresholds

    out = options.report_stream(args)
    config = {"quick": QualityConfig.quick, "full": QualityConfig.full, "tiny": QualityConfig.tiny}[
        args.size
    ]()
    config = dataclasses.replace(config, middlebury_scale=options.middlebury_scale(args))
    if args.window_px is not None:
        options.require(args.window_px >= 11, f"--window-px must be >= 11, got {args.window_px}")
        config = dataclasses.replace(config, size=dataclasses.replace(config.size, n_px=args.window_px))
    if args.derived_thresholds:
        th = derived_thresholds(prototype(), config=ContrastConfig.quick(), cache_dir=args.cache)
        config = dataclasses.replace(config, thresholds=th)
    res = table1(None, config, scheduler=args.scheduler, cache_dir=args.cache, workers=args.workers)
    print(markdown_table(res["rows"]), file=out)
    print(file=out)
    print(markdown_table(res["rows"], ("psnr", "flip"), with_paper=False), file=out)
    print(file=out)
    for o in res["ordering"].values():
        print(claim_summary(o), file=out)
    options.write_json(options.json_target(args), res)
    if args.plot:
        picture_sheet(options.output_path(args.plot, "--plot"), size=config.size)
    return 0


def register_cli(subparsers) -> None:
    """Add ``quality`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "quality",
        help="image quality per architecture (Table 1, Figs. 9, 10)",
        description="MSE (0-255), SSIM, PSNR and FLIP of every display (ours given a volume, ours with a "
        "simulated tracker through the frame planner, both with and without the diffraction limit, "
        "varifocal, static light field, conventional) on the built-in and Middlebury scenes, three focus "
        "distances and three uncertainties (Table 1), beside the paper's numbers, with every cell "
        "checked against its claim; --plot writes the Fig. 9 picture sheet.",
    )
    add_sweep_arguments(p)
    p.add_argument(
        "--derived-thresholds",
        action="store_true",
        help="use the mode thresholds derived by the contrast study (converged budget) instead of the paper's",
    )
    p.add_argument("--window-px", type=int, default=None, help="evaluated window side in px (quick: 160)")
    options.add_middlebury_scale(p)
    p.set_defaults(func=_run)
