"""The options every sweep study of ``gazelayer evaluate`` shares (not a study: the leading
underscore keeps it out of the discovery in :mod:`gazelayer.cli.evaluate`)."""

from __future__ import annotations

import argparse

from gazelayer.cli import options


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """The options every sweep study shares: size, scheduler, cache, workers, json, plot."""
    p.add_argument(
        "--quick",
        dest="size",
        action="store_const",
        const="quick",
        default="quick",
        help="quick size (default)",
    )
    p.add_argument(
        "--full", dest="size", action="store_const", const="full", help="the full size (hours on a CPU)"
    )
    p.add_argument("--tiny", dest="size", action="store_const", const="tiny", help="a tiny smoke size")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run the cases on this Dask scheduler")
    p.add_argument("--cache", metavar="DIR", help="per-case result cache (an interrupted sweep resumes)")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default 1: in this process; with N > 1 set OMP_NUM_THREADS=cores/N)",
    )
    options.add_json(p)
    options.add_plot(p, "the figure")
