"""``gazelayer report --out DIR [--quick|--full]``: every study of Sec. 5 into one report."""

from __future__ import annotations

import argparse
import json

from gazelayer.cli import options
from gazelayer.cli.studies._sweep import add_size_and_workers
from gazelayer.evaluate.names import REPORT_STUDIES

STUDIES = tuple(REPORT_STUDIES)


def _run(args: argparse.Namespace) -> int:
    from gazelayer.evaluate.report import build_report

    bad = [s for s in args.studies or () if s not in STUDIES]
    options.require(not bad, f"--studies must be among {', '.join(STUDIES)}, got {' '.join(bad)}")
    args.workers = options.capped_workers(args.workers)
    options.check_scheduler(args.scheduler)
    out = options.out_dir(args.out)
    summary = build_report(
        out, args.size, scheduler=args.scheduler, workers=args.workers, studies=args.studies
    )
    plain = json.loads(json.dumps(summary, default=str))  # as in results.json
    options.write_json(options.json_target(args), plain)
    stream = options.report_stream(args)
    files = summary.get("files", ["report.md", "report.html"])
    print(f"wrote {', '.join(f'{out}/{f}' for f in files)} ({len(summary['results'])} studies)", file=stream)
    if files[0] != "report.md":
        print(f"a study failed: the previous {out}/report.md is kept", file=stream)
    for name, err in summary["failed"].items():
        print(f"FAILED {name}: {err}", file=stream)
    return 1 if summary["failed"] else 0


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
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
    options.add_out(
        p, required=True, what="report.md, report.html, results.json, the figures and the case cache"
    )
    add_size_and_workers(
        p,
        quick="quick size (default): about 2-3 h on a 2-core CPU, most of it the certificates' references",
        full="full size: hours on a CPU (use a GPU or --scheduler)",
        tiny="smoke-test size (about a minute)",
        scheduler="run the sweeps on this Dask scheduler",
    )
    p.add_argument(
        "--studies",
        nargs="+",
        metavar="NAME",
        default=None,
        help="only these studies: " + " ".join(STUDIES),
    )
    options.add_json(p, "the summary (results.json's contents)")
    p.set_defaults(func=_run)
