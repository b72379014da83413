"""``gazelayer evaluate fixations``: the command line of :mod:`gazelayer.evaluate.fixations`."""

from __future__ import annotations

import argparse
import dataclasses
import math

from gazelayer.cli import options
from gazelayer.cli.studies._sweep import add_sweep_arguments
from gazelayer.evaluate import convergence
from gazelayer.evaluate.fixations import (
    FixationConfig,
    fixation_study,
    markdown_table,
    plot_fixations,
    targets,
    validate_proxy,
)
from gazelayer.fusion import Fusion
from gazelayer.tracking.model import NoiseModel

POSTERIOR_SCALES = (0.01, 100.0)
"""The posterior's error scales the command line accepts (in accuracies or ``eps_dpt``)."""


def _config_from_args(args: argparse.Namespace) -> FixationConfig:
    config = {"quick": FixationConfig.quick, "full": FixationConfig.full, "tiny": FixationConfig.tiny}[
        args.size
    ]()
    changes = {}
    if args.scenes:
        changes["scenes"] = tuple(args.scenes)
    if args.accuracy_deg:
        changes["accuracies_deg"] = tuple(args.accuracy_deg)
    if args.strategies:
        with options.bad_input("--strategies"):
            changes["strategies"] = tuple(Fusion.parse(s) for s in args.strategies)
    for name in (
        "fixations",
        "window_px",
        "precision_deg",
        "vergence_bias_deg",
        "eye_correlation",
        "blink_rate",
        "seed",
    ):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    post = {
        k: getattr(args, f"posterior_{k}")
        for k in ("tail", "gaze_sigma_scale", "vergence_sigma_scale", "cone_coverage")
        if getattr(args, f"posterior_{k}") is not None
    }
    if args.noise:
        changes["noise"] = NoiseModel(args.noise)
    if args.no_quality:
        changes["quality"] = False
    changes["middlebury_scale"] = options.middlebury_scale(args)
    for flag, values, (lo, hi) in (
        ("--accuracy-deg", args.accuracy_deg or (), (options.ACCURACY_DEG[0], 10.0)),
        ("--posterior-gaze-sigma-scale", [args.posterior_gaze_sigma_scale], POSTERIOR_SCALES),
        ("--posterior-vergence-sigma-scale", [args.posterior_vergence_sigma_scale], POSTERIOR_SCALES),
        ("--posterior-cone-coverage", [args.posterior_cone_coverage], (0.01, 0.9999)),
    ):
        for v in values:
            options.require(
                v is None or (math.isfinite(v) and lo <= v <= hi),
                f"{flag} must lie in [{lo:g}, {hi:g}], got {v}",
            )
    if args.fixations is not None:
        options.int_in(args.fixations, "--fixations", 1, 100_000)
    if args.window_px is not None:
        options.int_in(args.window_px, "--window-px", config.eval_px, 1024)
    if args.seed is not None:
        options.seed(args.seed)
    if args.validate is not None:
        options.int_in(args.validate, "--validate", 1, 1000)
        options.require(not args.no_quality, "--validate compares PSNRs: it cannot go with --no-quality")
    with options.bad_input("evaluate fixations"):  # the config checks the other numbers
        if post:
            changes["posterior"] = dataclasses.replace(config.posterior, **post)
        return dataclasses.replace(config, **changes)


def _run(args: argparse.Namespace) -> int:
    config = _config_from_args(args)
    out = options.report_stream(args)
    if args.validate:
        v = validate_proxy(config, args.validate)
        print(
            f"proxy vs full ({len(v['pairs'])} volumes): mean |dPSNR| {v['mean_abs_diff_db']:.2f} dB, "
            f"max {v['max_abs_diff_db']:.2f} dB, Spearman {v['spearman']:.3f} ({v['seconds']:.0f} s)",
            file=out,
        )
        for s, by_acc in v["medians"].items():
            for a, (proxy, full) in by_acc.items():
                print(f"{s} at {a:g} deg: median PSNR {proxy:.1f} dB proxy, {full:.1f} dB full", file=out)
        options.write_json(options.json_target(args), v)
        return 0
    res = fixation_study(config, workers=args.workers, scheduler=args.scheduler, cache_dir=args.cache)
    print(markdown_table(res), file=out)
    print(file=out)
    for t in targets(res):
        if t["strategy"] == "paper":
            continue
        quality = (
            "no quality (--no-quality)"
            if t["psnr_median_change_db"] is None
            else f"median PSNR {t['psnr_median_change_db']:+.2f} dB; p5 {t['psnr_p5_change_db']:+.2f} dB"
        )
        print(
            f"{t['accuracy_deg']:g} deg, {t['strategy']}: miss {t['miss_rate']:.0%} vs paper "
            f"{t['paper_miss_rate']:.0%} (halved: {t['miss_halved']}); {quality}",
            file=out,
        )
    print(f"\n{convergence.sentence(res['convergence'], 'the fixation study')}", file=out)
    print(f"\n{res['seconds']:.0f} s", file=out)
    keep = ("default", "results", "solver", "convergence", "verdict")
    options.write_json(options.json_target(args), {k: res[k] for k in keep})
    options.write_json(args.records, {**res, "targets": targets(res)}, "--records")
    if args.markdown:
        options.write_text(options.output_path(args.markdown, "--markdown"), markdown_table(res) + "\n")
    if args.plot:
        plot_fixations(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``fixations`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "fixations",
        help="miss rate and quality per fusion strategy over simulated fixations (beyond the paper)",
        description="Many simulated fixations per scene through a binocular tracker model, the frame "
        "planner and every fusion strategy: how often the view volume misses the true focus, and the "
        "PSNR at the true focus over the fovea (median, 5th percentile). --json writes {default, "
        "results}; --records every fixation's record and the issue's targets.",
    )
    add_sweep_arguments(p)
    options.add_middlebury_scale(p)
    p.add_argument(
        "--scenes", nargs="+", metavar="NAME", help="scenes (default: hall shelf candle middlebury)"
    )
    p.add_argument("--accuracy-deg", nargs="+", type=float, metavar="DEG", help="tracker accuracies")
    p.add_argument("--strategies", nargs="+", metavar="NAME", help=f"of {[f.value for f in Fusion]}")
    p.add_argument("--fixations", type=int, help="fixations per scene")
    p.add_argument("--window-px", type=int, help="side of the decomposed window per fixation (px)")
    p.add_argument("--noise", choices=[n.value for n in NoiseModel], help="tracker noise model")
    p.add_argument("--precision-deg", type=float, help="per-sample jitter (deg)")
    p.add_argument("--vergence-bias-deg", type=float, help="constant extra convergence (deg)")
    p.add_argument("--eye-correlation", type=float, help="correlation of the two eyes' errors, in [0, 1)")
    p.add_argument("--blink-rate", type=float, help="probability that a sample is lost")
    p.add_argument("--seed", type=int, help="seed of the points and the noise")
    p.add_argument(
        "--posterior-tail", type=float, help="posterior weight left out on each side of its interval"
    )
    p.add_argument("--posterior-gaze-sigma-scale", type=float, help="posterior's gaze error, in accuracies")
    p.add_argument(
        "--posterior-vergence-sigma-scale", type=float, help="posterior's vergence error, in eps_dpt"
    )
    p.add_argument(
        "--posterior-cone-coverage", type=float, help="probability the posterior's gaze cone holds"
    )
    p.add_argument("--no-quality", action="store_true", help="volumes and misses only (fast)")
    p.add_argument("--records", metavar="FILE", help="write every fixation's record and the targets as JSON")
    p.add_argument("--markdown", metavar="FILE", help="write the table as Markdown")
    p.add_argument(
        "--validate",
        type=int,
        metavar="K",
        help="instead of the study: compare the proxy with the full computation on the first K "
        "fixations of each scene and accuracy (--json writes the pairs)",
    )
    p.set_defaults(func=_run)
