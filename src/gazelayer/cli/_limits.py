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
An exception raised while Python runs a finaliser or a weakref callback is printed and dropped
("Exception ignored in ..."), so while the command still runs the signal is sent again every
:data:`RESEND_S` seconds: a dropped stop is followed by another, and cleanup code that is quicker
than that is never interrupted twice.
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
RESEND_S = 1.0
"""Seconds between two stops of a command still running past its limit (module docstring)."""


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
    armed, done = threading.Event(), threading.Event()
    timer = previous = None
    if seconds is not None and main:

        def _expired(signum, frame) -> None:
            if armed.is_set() and not done.is_set():  # a signal sent as the command ended: none
                armed.clear()
                raise OutOfTime(f"ran past the limit of {seconds:g} s")

        ident = threading.get_ident()

        def _watch() -> None:
            wait = float(seconds)
            while not done.wait(wait):  # past the limit and still running: stop it (again)
                armed.set()
                signal.pthread_kill(ident, _SIGNAL)
                wait = RESEND_S

        previous = signal.signal(_SIGNAL, _expired)
        timer = threading.Thread(target=_watch, name="gazelayer-deadline", daemon=True)
        timer.start()
    try:
        yield
    finally:
        done.set()
        armed.clear()
        if timer is not None:
            timer.join()
            signal.signal(_SIGNAL, previous)
        if previous_env is None:
            os.environ.pop(MAX_SECONDS_ENV, None)
        else:
            os.environ[MAX_SECONDS_ENV] = previous_env
