"""The options every sweep study of ``gazelayer evaluate`` shares (not a study: the leading
underscore keeps it out of the discovery in :mod:`gazelayer.cli.evaluate`)."""

from __future__ import annotations

import argparse

from gazelayer.cli import options


def add_size_and_workers(
    p: argparse.ArgumentParser,
    quick: str = "quick size (default)",
    full: str = "the full size (hours on a CPU)",
    tiny: str = "a tiny smoke size",
    scheduler: str = "run the cases on this Dask scheduler",
) -> None:
    """``--quick`` (the default) / ``--full`` / ``--tiny`` into ``args.size``, ``--scheduler`` and
    ``--workers``: what every sweep and the report share (each help text given)."""
    for flag, text in (("--quick", quick), ("--full", full), ("--tiny", tiny)):
        p.add_argument(flag, dest="size", action="store_const", const=flag[2:], default="quick", help=text)
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT", help=scheduler)
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local worker processes (default 1: in this process; with N > 1 set OMP_NUM_THREADS=cores/N)",
    )


def add_sweep_arguments(p: argparse.ArgumentParser) -> None:
    """The options every sweep study shares: size, scheduler, cache, workers, json, plot."""
    add_size_and_workers(p)
    p.add_argument("--cache", metavar="DIR", help="per-case result cache (an interrupted sweep resumes)")
    options.add_json(p)
    options.add_plot(p, "the figure")
