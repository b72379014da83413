"""Atomic outputs: a file appears under its final name only once it is complete.

Every result the program writes (JSON, Markdown, HTML, PNG, video, calibrations, cache entries)
goes through :func:`replacing`: the writer writes a temporary file in the same folder, named
``.NAME.XXXXXXXX.tmp.SUFFIX`` (hidden, and with the real suffix, so that writers that pick the
format by the file name -- OpenCV, matplotlib -- still do), which is then renamed onto ``NAME``
(:func:`os.replace`, atomic on POSIX file systems). A run that fails or is killed half-way leaves
the previous file (or none) under ``NAME``, never a truncated one; an exception inside the block
removes the temporary file (a ``SIGKILL`` leaves it, under its temporary name). A write that
finds the disk full (``ENOSPC``) raises an ``OSError`` naming the final path, with nothing left
under either name.

A target that exists and is not a regular file (``/dev/null``, a named pipe) cannot be replaced
without destroying it: :func:`replacing` writes straight into it instead (atomicity means
nothing there), and callers that cannot write into a device (a video writer) refuse it with
:func:`is_special`.

No imports from the package: every stage may use it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import pathlib
import stat
import tempfile
from collections.abc import Iterator

__all__ = [
    "replacing",
    "temp_path",
    "write_text",
    "write_bytes",
    "is_special",
    "temp_name_pattern",
    "probe_folder",
    "NO_ROOM",
]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


#: permissions of a new output file: what ``open(path, "w")`` would give (mkstemp's are 0600)
_FILE_MODE = 0o666 & ~_umask()


def is_special(path: str | os.PathLike) -> bool:
    """Whether ``path`` exists and is not a regular file (a device, a pipe, a socket)."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False
    return not stat.S_ISREG(mode) and not stat.S_ISDIR(mode)


def temp_name_pattern(path: str | os.PathLike) -> str:
    """A glob of the temporary names :func:`replacing` uses for ``path`` (tests, clean-ups)."""
    p = pathlib.Path(path)
    return f".{p.stem}.*.tmp{p.suffix}"


def temp_path(path: str | os.PathLike) -> pathlib.Path:
    """A new, empty temporary file next to ``path`` (``.NAME.XXXXXXXX.tmp.SUFFIX``, with the
    permissions a plain ``open(path, "w")`` would give): the file to write and then rename onto
    ``path`` with :func:`os.replace`."""
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    os.chmod(tmp, _FILE_MODE)
    return pathlib.Path(tmp)


@contextlib.contextmanager
def replacing(path: str | os.PathLike, *, allow_empty: bool = False) -> Iterator[pathlib.Path]:
    """Yield a temporary path next to ``path``; when the block ends without an exception, the
    temporary file (which the block must have written) replaces ``path`` atomically.

    The temporary file exists (empty) when the block starts; if it is still empty at the end
    (and not ``allow_empty``), nothing was written: it is removed, ``path`` is left alone and
    :class:`FileNotFoundError` is raised. For a special file (:func:`is_special`) the block gets
    ``path`` itself."""
    path = pathlib.Path(path)
    if is_special(path):
        with _naming(path):
            yield path
        return
    with _naming(path):
        tmp_path = temp_path(path)
    try:
        with _naming(path):
            yield tmp_path
            if not tmp_path.is_file() or (not allow_empty and tmp_path.stat().st_size == 0):
                raise FileNotFoundError(f"nothing was written for {str(path)!r}")
            os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


#: the errors of a write that found no room: a full disk, a full quota, a file over the size limit
NO_ROOM = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


@contextlib.contextmanager
def _naming(path: pathlib.Path) -> Iterator[None]:
    """A write that found no room (:data:`NO_ROOM`: ``ENOSPC`` from a full disk) raises an
    ``OSError`` naming ``path`` -- the file the user asked for, not the temporary one, nor none (a
    ``write`` names no file) -- with the same ``errno``."""
    try:
        yield
    except OSError as exc:
        if exc.errno not in NO_ROOM or exc.filename == str(path):
            raise
        raise OSError(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from exc


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (:func:`replacing`)."""
    write_bytes(path, text.encode())


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`replacing`). (Not ``fsync``-ed: the rename
    guards against a killed process, not against a power cut.)"""
    with replacing(path, allow_empty=True) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)


def probe_folder(folder: str | os.PathLike) -> None:
    """Check that a file can be created in ``folder`` (create and remove a temporary one).

    Raises:
        OSError: the folder cannot be written (its ``strerror`` says why).
    """
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".gazelayer-probe.", suffix=".tmp")
    os.close(fd)
    os.unlink(tmp)
