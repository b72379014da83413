"""The ``gazelayer`` command line.

Each sub-command lives in its own module of this package and exposes
``register(subparsers) -> None``, which adds an ``argparse`` sub-parser whose ``func`` default
runs the command and returns an exit code. Modules are discovered, so adding a command means
adding a module; :mod:`.options` holds the vocabulary they share.

Exit status: 0 on success; 2 for bad input -- an argparse error or a
:class:`gazelayer.checks.InputError`, reported as one line; 1 for anything else, which is a bug
and is reported with its traceback; 130 after Ctrl-C (``SIGINT``) and 143 after ``SIGTERM``,
which unwinds the same way (:class:`gazelayer.errors.Terminated`: temporary files are removed,
``gazelayer run`` finalises its outputs). A full disk (``ENOSPC``) is exit status 2 with the path
that could not be written (:mod:`gazelayer.atomic` leaves nothing half-written). Every command
has a time limit (``--max-seconds``, :mod:`._limits`): an estimate above it is refused before the
work, and a run past it is stopped the same way as Ctrl-C, with exit status 2. The shared
outputs (``--json``, ``--plot``, ``--out``) are checked before the command starts.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys
import threading
import traceback

from gazelayer.atomic import NO_ROOM
from gazelayer.cli import _limits, options
from gazelayer.errors import InputError, OutOfTime, Terminated

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gazelayer",
        description=(
            "Gaze-contingent layered optical see-through displays with a confidence-driven view "
            "volume: estimate the focus interval from an eye tracker, size the view volume, "
            "decompose focal stacks into two multiplicative layers, align and calibrate moving "
            "panels, drive a headset and reproduce the paper's evaluation."
        ),
    )
    parser.add_argument(
        "--threads",
        dest="torch_threads",
        type=int,
        default=None,
        metavar="N",
        help="CPU threads for torch's numerics (default: $OMP_NUM_THREADS if set, else 1). The "
        "numerics are many small kernels: on a CPU shared with other work, torch's default "
        "thread pool can run them 10-100x slower than one thread does.",
    )
    parser.add_argument(
        "--max-memory",
        metavar="SIZE",
        default=None,
        help="the most memory one computation may take, e.g. 8G or 512M (default: $GAZELAYER_MAX_MEMORY, "
        "else 8G); a larger request is refused before it starts, with what drives its cost",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        register = getattr(module, "register", None)  # the shared options module is no command
        if register is not None:
            register(sub)
    return parser


def torch_threads(requested: int | None) -> int | None:
    """The thread count for torch: ``--threads`` (else ``$OMP_NUM_THREADS``, else 1), capped to
    :func:`options.available_cpus` with a warning on standard error (torch crashes on absurd counts:
    ``--threads 100000`` was a segfault); ``None``: leave torch's own setting."""
    env = os.environ.get("OMP_NUM_THREADS")
    if requested is None and env:
        try:
            requested = int(env)
        except ValueError:
            return None  # torch and OpenMP make of it what they do
        what = f"OMP_NUM_THREADS={env}"
    else:
        what = f"--threads {requested}"
    threads = requested or 1
    cpus = options.available_cpus()
    if threads > cpus:
        print(
            f"gazelayer: warning: {what} is more than the {cpus} CPU(s) here; using {cpus}", file=sys.stderr
        )
        threads = cpus
    return threads


def _bug(args) -> int:
    print(
        f"gazelayer {args.command}: internal error (a bug in gazelayer, not in your input; "
        "please report it with this traceback):",
        file=sys.stderr,
    )
    traceback.print_exc()
    return 1


def _terminate(signum, frame) -> None:
    raise Terminated(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    if args.torch_threads is not None and args.torch_threads < 1:
        parser.error(f"--threads must be >= 1, got {args.torch_threads}")
    from gazelayer import cost

    memory_env = os.environ.get(cost.MAX_MEMORY_ENV)
    if args.max_memory is not None:
        try:
            limit = cost.parse_bytes(args.max_memory)
        except ValueError as exc:
            parser.error(f"--max-memory: {exc}")
        os.environ[cost.MAX_MEMORY_ENV] = str(limit)  # every computation, and every worker process
    else:
        try:
            cost.default_max_bytes()
        except ValueError as exc:
            parser.error(str(exc))
    from gazelayer.heap import keep_temporaries_in_heap

    keep_temporaries_in_heap()  # the FFTs' temporaries from the heap: no page faults per call
    threads = torch_threads(args.torch_threads)
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    try:
        max_seconds = _limits.resolve(args, options.max_seconds_arg)
    except argparse.ArgumentTypeError as exc:
        parser.error(f"${_limits.MAX_SECONDS_ENV}: {exc}")
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)  # unwind like Ctrl-C
    try:
        with _limits.deadline(max_seconds):
            options.check_outputs(args)
            return int(args.func(args) or 0)
    except InputError as exc:
        print(f"gazelayer {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.errno not in NO_ROOM:  # a full disk is the user's, not gazelayer's: exit 2
            return _bug(args)
        print(
            f"gazelayer {args.command}: error: {options.os_error(exc)}; nothing half-written was left",
            file=sys.stderr,
        )
        return 2
    except OutOfTime as exc:
        print(
            f"gazelayer {args.command}: error: {exc} (--max-seconds, ${_limits.MAX_SECONDS_ENV}); "
            "stopped, and nothing half-written was left",
            file=sys.stderr,
        )
        return 2
    except Terminated:
        print(f"gazelayer {args.command}: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    except KeyboardInterrupt:
        print(f"gazelayer {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception:
        return _bug(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if memory_env is None:  # main() may be called in a process that goes on (tests)
            os.environ.pop(cost.MAX_MEMORY_ENV, None)
        else:
            os.environ[cost.MAX_MEMORY_ENV] = memory_env


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
