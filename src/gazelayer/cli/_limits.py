"""A command's time limit: which limit holds, and the deadline that stops a command at it.

Not a command (the leading underscore keeps it out of the command discovery). The limit of a
command is ``--max-seconds`` if given, else ``$GAZELAYER_MAX_SECONDS`` if set, else the command's
own default (:data:`gazelayer.cli.options.INTERACTIVE_MAX_SECONDS` for the interactive commands,
none for ``bench``, the studies, ``report``, ``run`` and ``serve``). While the command runs the limit is in
``$GAZELAYER_MAX_SECONDS`` (``none`` for no limit), so that the estimates inside the numerics
(:func:`gazelayer.time_cost.check_seconds`) and the processes a command starts use it too.

The deadline: a timer thread sends ``SIGUSR1`` to the main thread when the limit is reached; its
handler raises :class:`gazelayer.errors.OutOfTime` there (a ``KeyboardInterrupt``: the command
unwinds as after Ctrl-C, its temporary files are removed), even inside a blocking system call.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
from collections.abc import Iterator

from gazelayer.errors import OutOfTime

__all__ = ["MAX_SECONDS_ENV", "resolve", "deadline"]

MAX_SECONDS_ENV = "GAZELAYER_MAX_SECONDS"  # gazelayer.time_cost.MAX_SECONDS_ENV, without importing torch
_SIGNAL = signal.SIGUSR1


def resolve(args, parse) -> float | None:
    """The command's time limit in seconds (``None``: none), from ``args.max_seconds``,
    ``$GAZELAYER_MAX_SECONDS`` and ``args.max_seconds_default``; ``parse`` reads the variable
    (``options.max_seconds_arg``: raises ``argparse.ArgumentTypeError`` on a bad value)."""
    given = getattr(args, "max_seconds", None)
    if given is None:
        text = os.environ.get(MAX_SECONDS_ENV, "").strip()
        given = parse(text) if text else getattr(args, "max_seconds_default", None)
    return None if given is None or math.isinf(given) else float(given)


@contextlib.contextmanager
def deadline(seconds: float | None) -> Iterator[None]:
    """Raise :class:`OutOfTime` in the main thread once ``seconds`` have passed (``None``, or
    not in the main thread: no deadline). ``$GAZELAYER_MAX_SECONDS`` holds the limit meanwhile."""
    previous_env = os.environ.get(MAX_SECONDS_ENV)
    os.environ[MAX_SECONDS_ENV] = "none" if seconds is None else repr(float(seconds))
    main = threading.current_thread() is threading.main_thread()
    armed = threading.Event()
    timer = previous = None
    if seconds is not None and main:

        def _expired(signum, frame) -> None:
            if armed.is_set():
                armed.clear()
                raise OutOfTime(f"ran past the limit of {seconds:g} s")

        ident = threading.get_ident()
        previous = signal.signal(_SIGNAL, _expired)
        timer = threading.Timer(seconds, lambda: armed.is_set() and signal.pthread_kill(ident, _SIGNAL))
        timer.daemon = True
        armed.set()
        timer.start()
    try:
        yield
    finally:
        armed.clear()
        if timer is not None:
            timer.cancel()
            timer.join()
            signal.signal(_SIGNAL, previous)
        if previous_env is None:
            os.environ.pop(MAX_SECONDS_ENV, None)
        else:
            os.environ[MAX_SECONDS_ENV] = previous_env
