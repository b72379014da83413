"""The program's own exception types (no imports, so that the command line's ``--help`` stays light).

:class:`InputError` is the one exception that means "the user's input is wrong" at a boundary of
the program (a command-line value, a file named on the command line): the CLI answers it with one
line and exit status 2. A plain ``ValueError`` from inside the numerics is a bug, not bad input.
"""

from __future__ import annotations

__all__ = ["InputError", "CostError", "Terminated", "OutOfTime"]


class InputError(ValueError):
    """Bad input from outside the program, raised at a boundary (the CLI's options, the files it
    was given). Its message is one line that names the option or file and what is wrong with it."""


class CostError(InputError):
    """A computation would need more memory than its limit (:func:`gazelayer.cost.check`): the
    request is too large -- a size, a diopter range, a pupil, a slice count. At a boundary it is
    bad input like any other (one line, exit status 2); its message says what drives the cost and
    how to change the limit."""


class Terminated(KeyboardInterrupt):
    """The process was asked to stop (``SIGTERM``): raised in the main thread by the command
    line's signal handler, so that it unwinds like Ctrl-C (``KeyboardInterrupt``) -- temporary
    files are removed, ``gazelayer run`` finalises its video and JSON -- instead of dying where it
    stands."""


class OutOfTime(KeyboardInterrupt):
    """The command ran past its time limit (``--max-seconds``): raised in the main thread when the
    limit is reached, so that it unwinds like Ctrl-C (temporary files are removed, nothing
    half-written is left); the command line answers it with one line and exit status 2."""
