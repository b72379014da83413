"""``gazelayer report --out DIR [--quick|--full]``: every study of Sec. 5 into one report."""

from __future__ import annotations

import argparse


def _run(args: argparse.Namespace) -> int:
    from gazelayer.evaluate.report import build_report

    summary = build_report(
        args.out, args.size, scheduler=args.scheduler, workers=args.workers, studies=args.studies
    )
    print(f"wrote {args.out}/report.md and report.html ({len(summary['results'])} studies)")
    for name, err in summary["failed"].items():
        print(f"FAILED {name}: {err}")
    return 1 if summary["failed"] else 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "report",
        help="run every study of the paper's evaluation into report.md / report.html",
        description=(
            "Run the paper's studies (diffraction Fig. 7, contrast Fig. 8, image quality Table 1 and "
            "Figs. 9-10, front resolution Fig. 11, initialisation Fig. 13, runtime Fig. 14) and write "
            "DIR/report.md, DIR/report.html, DIR/results.json and PNG figures, with the paper's values "
            "beside ours. Cases are cached in DIR/cache, so an interrupted report resumes. "
            "Example: gazelayer report --out report --quick"
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--quick",
        dest="size",
        action="store_const",
        const="quick",
        default="quick",
        help="quick size: minutes on a 2-core CPU (default)",
    )
    p.add_argument(
        "--full",
        dest="size",
        action="store_const",
        const="full",
        help="full size: hours on a CPU (use a GPU or --scheduler)",
    )
    p.add_argument(
        "--tiny", dest="size", action="store_const", const="tiny", help="smoke-test size (about a minute)"
    )
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run the sweeps on this Dask scheduler")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default 1: in this process; with N > 1 set OMP_NUM_THREADS=cores/N)",
    )
    p.add_argument(
        "--studies",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only these studies: diffraction contrast quality fig9 fig10 resolution init_order runtime",
    )
    p.set_defaults(func=_run)
