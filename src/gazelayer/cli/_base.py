"""The command line's checks at its boundary: bad input as one line (:func:`require`,
:func:`bad_input`, :func:`os_error`) and deprecation warnings. Re-exported by
:mod:`gazelayer.cli.options`, the vocabulary every command uses; not a command (the leading
underscore keeps it out of the command discovery)."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

from gazelayer.errors import InputError

__all__ = ["deprecated", "require", "bad_input", "os_error"]


def deprecated(old: str, new: str) -> None:
    """Warn on standard error that ``old`` is deprecated in favour of ``new``."""
    print(
        f"gazelayer: warning: {old} is deprecated and will be removed in the next release; use {new}",
        file=sys.stderr,
    )


def require(ok: bool, message: str) -> None:
    """Raise :class:`InputError` with ``message`` (which names the option) unless ``ok``."""
    if not ok:
        raise InputError(message)


@contextlib.contextmanager
def bad_input(what: str) -> Iterator[None]:
    """Inside this block a ``ValueError`` or a missing file is the user's input ``what`` (an
    option or a file) being wrong: it becomes an :class:`InputError` prefixed with ``what``. Any
    ``OSError`` there (a folder given for a file, a device that cannot be opened, no permission)
    is the same. Wrap only the call that takes the user's value, never a computation."""
    try:
        yield
    except InputError:
        raise
    except OSError as exc:
        raise InputError(f"{what}: {os_error(exc)}") from exc
    except ValueError as exc:
        raise InputError(f"{what}: {exc}") from exc


def os_error(exc: OSError) -> str:
    """An ``OSError`` in words: ``'PATH': reason`` (``[Errno 21] Is a directory: '/tmp'`` ->
    ``'/tmp': is a directory``), or its own message when it names no file."""
    if not exc.strerror:
        return str(exc) or type(exc).__name__
    reason = exc.strerror[:1].lower() + exc.strerror[1:]
    return reason if exc.filename is None else f"{str(exc.filename)!r}: {reason}"
