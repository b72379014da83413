"""``gazelayer evaluate STUDY ...``: the paper's studies (Sec. 5).

The studies' command lines are discovered: every module of :mod:`gazelayer.cli.studies` with a
``register_cli(subparsers)`` adds its own sub-command (the studies themselves, in
:mod:`gazelayer.evaluate`, know no parser). They import torch, so they are imported only when a
study is run (or its ``--help`` asked for); ``gazelayer --help`` and ``gazelayer evaluate --help``
stay fast and list the studies by name.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import math
import pkgutil

from gazelayer import atomic
from gazelayer.cli import _limits, options

_HELP = {
    "diffraction": "diffraction-limited view volume (Fig. 7)",
    "contrast": "relative contrast and derived mode thresholds (Fig. 8)",
    "quality": "image quality per architecture (Table 1, Figs. 9, 10)",
    "resolution": "PSNR versus front-layer resolution (Fig. 11)",
    "runtime": "ms per decomposition iteration (Fig. 14)",
    "init-order": "decomposition order of the initialisation (Fig. 13)",
    "fixations": "miss rate and quality per fusion strategy (beyond the paper, Sec. 5.3)",
}


def _study_modules() -> list[str]:
    import gazelayer.cli.studies as pkg

    return sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_"))


def build_study_parser(prog: str = "gazelayer evaluate") -> argparse.ArgumentParser:
    """The parser of all studies, built by importing every :mod:`gazelayer.cli.studies` module
    (each has ``register_cli``)."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Run one of the paper's studies (Sec. 5).", formatter_class=options.Formatter
    )
    sub = parser.add_subparsers(dest="study", metavar="STUDY", required=True)
    for name in _study_modules():
        importlib.import_module(f"gazelayer.cli.studies.{name}").register_cli(sub)
    return parser


def _run(args: argparse.Namespace) -> int:
    parser = build_study_parser()
    if args.study is None:
        parser.print_help()
        return 2
    inner = parser.parse_args([args.study, *args.study_args])
    options.check_outputs(inner)  # --json, --plot: before the study runs
    # the options every sweep shares (gazelayer.cli.studies._sweep.add_sweep_arguments)
    if hasattr(inner, "workers"):
        inner.workers = options.capped_workers(inner.workers)
    options.check_scheduler(getattr(inner, "scheduler", None))
    if getattr(inner, "device", None) is not None:  # the studies that run on a torch device
        options.check_device(inner.device)
    if getattr(inner, "cache", None) is not None:
        inner.cache = str(options.out_dir(inner.cache, "--cache"))
    # the study's own --max-seconds (`gazelayer evaluate STUDY --max-seconds S`): the smaller of it
    # and the command's limit holds, armed like the command's (gazelayer.cli._limits)
    outer = _limits.resolve(argparse.Namespace(), options.max_seconds_arg)
    inner_limit = getattr(inner, "max_seconds", None)
    limit = outer if inner_limit is None or math.isinf(inner_limit) else min(inner_limit, outer or math.inf)
    with _limits.deadline(limit) if limit != outer else contextlib.nullcontext():
        plot = getattr(inner, "plot", None)
        if plot is None or atomic.is_special(plot):
            return int(inner.func(inner) or 0)
        # the study draws its figure into a temporary file, renamed onto --plot once complete
        with atomic.replacing(options.output_path(plot, "--plot")) as tmp:
            inner.plot = str(tmp)
            return int(inner.func(inner) or 0)


def register(subparsers) -> None:
    names = ", ".join(_HELP)
    p = options.add_command(
        subparsers,
        "evaluate",
        help="run one of the paper's studies (Sec. 5): " + names,
        description=(
            "Run one of the paper's studies with the project's own simulation. Studies: "
            + "; ".join(f"{k}: {v}" for k, v in _HELP.items())
            + ". `gazelayer evaluate STUDY --help` shows a study's options; most take --json FILE "
            "and --plot PNG."
        ),
    )
    p.add_argument("study", nargs="?", metavar="STUDY", help="the study to run")
    p.add_argument("study_args", nargs=argparse.REMAINDER, metavar="...", help="the study's options")
    p.set_defaults(func=_run)
