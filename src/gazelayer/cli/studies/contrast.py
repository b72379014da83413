"""``gazelayer evaluate contrast``: the command line of :mod:`gazelayer.evaluate.contrast`."""

from __future__ import annotations

import argparse
import dataclasses

from gazelayer.cli import options
from gazelayer.cli.studies._sweep import add_sweep_arguments
from gazelayer.evaluate.contrast import ContrastConfig, contrast_study
from gazelayer.evaluate.contrast_plot import budget_label, plot_fig8


def _fmt(v) -> str:
    return "–" if v is None else f"{v:.3f}"


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    config = {"quick": ContrastConfig.quick, "full": ContrastConfig.full, "tiny": ContrastConfig.tiny}[
        args.size
    ]()
    if args.budget_ms:
        with options.bad_input("--budget-ms"):
            config = dataclasses.replace(config, budgets_ms=tuple(args.budget_ms))
    res = contrast_study(None, config, scheduler=args.scheduler, cache_dir=args.cache, workers=args.workers)
    print(
        f"closed form (m = 10) costs {res['closed_form_ms']:.1f} ms on the cost probe ({res['device']})",
        file=out,
    )
    for b in res["budgets"]:
        th = b["thresholds_dpt"]
        print(
            f"budget {budget_label(b)}: varifocal below {_fmt(th['varifocal'])} dpt (paper 0.08), "
            f"panel-aligned below {_fmt(th['panel_aligned'])} dpt (paper 0.125)"
            + (f" -- {'; '.join(b['threshold_notes'])}" if b["threshold_notes"] else ""),
            file=out,
        )
        it = b["iterations"]
        print(
            f"   iterations per sigma: panel-aligned {it['panel_aligned']}, layered {it['layered']}", file=out
        )
        if "convergence" in b:
            cv = b["convergence"]
            gap = "–" if cv["max_gap"] is None else f"{100 * cv['max_gap']:.3g} %"
            print(f"   certificate: {cv['checked']} of {cv['cases']} fits checked, max gap {gap}", file=out)
            if b["verdict"]:
                print(f"   {b['verdict']}", file=out)
        for c in b["curves"]:
            print(f"{c['display']:>20}: " + " ".join(_fmt(v) for v in c["relative_contrast"]), file=out)
    options.write_json(options.json_target(args), res)
    if args.plot:
        plot_fig8(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``contrast`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "contrast",
        help="relative contrast at equal compute and derived mode thresholds (Fig. 8)",
        description="Relative Michelson contrast of sine gratings at the true focus versus focus "
        "uncertainty for each display, at several compute budgets (each mode timed in the run), and "
        "the mode thresholds of each budget (Sec. 5.2).",
    )
    add_sweep_arguments(p)
    p.add_argument(
        "--budget-ms",
        type=float,
        nargs="+",
        metavar="MS",
        help="explicit budgets in ms on the cost probe (instead of multiples of the closed form's cost)",
    )
    p.set_defaults(func=_run)
