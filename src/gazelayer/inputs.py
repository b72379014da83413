"""The one opener of every input file: regular files only, a size cap, image sizes from
the headers before anything is decoded, and no non-finite number in a configuration file.

Every file the program reads on the user's behalf (colour and depth images, calibrations, tracker
configurations, Pupil intrinsics, replay recordings, uploads) goes through :func:`open_input` or
one of the readers built on it:

* **Regular files only.** The path is opened with ``O_NONBLOCK`` (so a named pipe with no writer
  never blocks the opener) and checked with ``fstat`` on the open descriptor (so the check and the
  read see the same file): a directory, a FIFO, a device (``/dev/zero``, ``/dev/null``) or a
  socket is refused by name -- a :class:`~gazelayer.errors.InputError` that says what the path is.
* **A size cap** per kind of file (:class:`InputKind`: its ``max_bytes``), checked before
  anything is read, and again while reading (a file that grows is cut off at the cap and refused).
* **Image sizes from the header** (:func:`image_size`): PNG, JPEG, TIFF, WebP, BMP, PNM, GIF,
  JPEG 2000, Sun raster and AVIF through Pillow, which reads headers lazily; OpenEXR and PFM by
  their own small headers; ``.npy`` arrays by NumPy's header. A format whose size cannot be read
  is refused (:data:`IMAGE_FORMATS` names the accepted ones), so every image's size is known
  before it is decoded.
* **Finite numbers** (:func:`finite_tree`): a configuration's values walked by key, ``inf`` and
  ``NaN`` refused with the key's dotted path (``world_camera.resolution[0]``).

No imports from the package but :mod:`gazelayer.errors`: every stage may use it (rank 0).
"""

from __future__ import annotations

import contextlib
import enum
import fcntl
import math
import os
import pathlib
import stat
import struct
import warnings
from collections.abc import Iterator
from typing import Any, BinaryIO

from gazelayer.errors import InputError

__all__ = [
    "InputKind",
    "IMAGE_FORMATS",
    "open_file",
    "open_input",
    "read_bytes",
    "read_text",
    "regular_file",
    "image_size",
    "npy_shape",
    "finite_tree",
]


class InputKind(enum.Enum):
    """The kinds of input file, each with its size cap (bytes, :attr:`max_bytes`) and its name in
    messages (:attr:`words`)."""

    COLOUR = "colour"
    DEPTH = "depth"
    CALIBRATION = "calibration"
    TRACKER_CONFIG = "tracker config"
    INTRINSICS = "intrinsics"
    REPLAY = "replay"
    UPLOAD = "upload"

    @property
    def max_bytes(self) -> int:
        """The largest file of this kind accepted (bytes)."""
        return _MAX_BYTES[self]

    @property
    def words(self) -> str:
        return self.value


_MAX_BYTES = {
    # an 8192^2 four-channel float32 image is 1 GiB uncompressed; a compressed file is far smaller
    InputKind.COLOUR: 1 << 30,
    InputKind.DEPTH: 1 << 30,  # 8192^2 float64 .npy is 512 MiB
    InputKind.CALIBRATION: 16 << 20,  # a calibration is a few KB of JSON
    InputKind.TRACKER_CONFIG: 1 << 20,  # a TOML file of a dozen keys
    InputKind.INTRINSICS: 16 << 20,  # a msgpack file of a few resolutions
    InputKind.REPLAY: 4 << 30,  # an hour of Pupil Player export at 200 Hz is ~1 GB
    InputKind.UPLOAD: 256 << 20,
}

IMAGE_FORMATS = ("PNG", "JPEG", "TIFF", "WEBP", "BMP", "PPM", "GIF", "JPEG2000", "SUN", "AVIF", "EXR", "PFM")
"""The image formats whose size :func:`image_size` reads from the header (and so the formats the
image loaders accept): Pillow's names, and OpenEXR and PFM read here."""

_PILLOW_FORMATS = IMAGE_FORMATS[:-2]

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a named pipe (FIFO)"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _what(mode: int) -> str:
    return next((words for test, words in _KINDS if test(mode)), "not a regular file")


def _kind(kind: InputKind | str) -> InputKind:
    if isinstance(kind, InputKind):
        return kind
    raise TypeError(f"kind must be an InputKind, got {kind!r}")


def _refuse(path: str, kind: InputKind, mode: int) -> InputError:
    return InputError(f"{kind.words} file {path!r} is {_what(mode)}, not a regular file")


def _check_size(path: str, kind: InputKind, size: int, max_bytes: int) -> None:
    if size > max_bytes:
        raise InputError(
            f"{kind.words} file {path!r} is {size} bytes; at most {max_bytes} bytes are accepted for a "
            f"{kind.words} file"
        )


def regular_file(path: str | os.PathLike, kind: InputKind) -> pathlib.Path:
    """``path`` if it names a regular file (without opening it: ``stat`` only, which never blocks).

    Raises:
        FileNotFoundError: nothing there.
        InputError: a directory, a FIFO, a device or a socket (named as such).
    """
    kind = _kind(kind)
    p = pathlib.Path(os.path.expanduser(os.fspath(path)))
    try:
        mode = os.stat(p).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"{kind.words} file {str(p)!r} does not exist") from None
    if not stat.S_ISREG(mode):
        raise _refuse(str(p), kind, mode)
    return p


def open_file(path: str | os.PathLike, kind: InputKind, *, max_bytes: int | None = None) -> BinaryIO:
    """Open ``path`` for reading in binary, if it is a regular file of at most ``max_bytes``
    (default: ``kind.max_bytes``); the caller closes it (a file read as it is needed, such as a
    streamed replay). :func:`open_input` is the same as a context manager.

    The file is opened with ``O_NONBLOCK`` (a FIFO with no writer does not block the open) and
    checked on the open descriptor; the descriptor is then made blocking again for the read.

    Raises:
        FileNotFoundError: nothing there.
        InputError: a directory, FIFO, device or socket, or a file over the cap.
        OSError: it cannot be opened (no permission).
    """
    kind = _kind(kind)
    cap = kind.max_bytes if max_bytes is None else int(max_bytes)
    p = os.path.expanduser(os.fspath(path))
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise FileNotFoundError(f"{kind.words} file {p!r} does not exist") from None
    except IsADirectoryError:
        raise _refuse(p, kind, stat.S_IFDIR) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _refuse(p, kind, st.st_mode)
        _check_size(p, kind, st.st_size, cap)
        flags = fcntl.fcntl(fd, fcntl.F_GETFL)
        fcntl.fcntl(fd, fcntl.F_SETFL, flags & ~os.O_NONBLOCK)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


@contextlib.contextmanager
def open_input(
    path: str | os.PathLike, kind: InputKind, *, max_bytes: int | None = None
) -> Iterator[BinaryIO]:
    """:func:`open_file` as a context manager: the file is closed on leaving it.

    Raises:
        FileNotFoundError, InputError, OSError: as :func:`open_file`.
    """
    with open_file(path, kind, max_bytes=max_bytes) as f:
        yield f


def read_bytes(path: str | os.PathLike, kind: InputKind, *, max_bytes: int | None = None) -> bytes:
    """The whole of ``path`` (:func:`open_input`'s checks), read at most to the cap: a file that
    grew past the cap since it was opened is refused, not read on."""
    kind = _kind(kind)
    cap = kind.max_bytes if max_bytes is None else int(max_bytes)
    with open_input(path, kind, max_bytes=cap) as f:
        data = f.read(cap + 1)
    _check_size(os.fspath(path), kind, len(data), cap)
    return data


def read_text(path: str | os.PathLike, kind: InputKind, *, max_bytes: int | None = None) -> str:
    """:func:`read_bytes` decoded as UTF-8 (an undecodable file is an :class:`InputError`)."""
    data = read_bytes(path, kind, max_bytes=max_bytes)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{kind.words} file {os.fspath(path)!r} is not UTF-8 text ({exc.reason})") from None


# ----------------------------------------------------------------------------------------------
# sizes from the headers


def _exr_size(head: bytes) -> tuple[int, int] | None:
    """``(H, W)`` from an OpenEXR header's ``dataWindow`` (``box2i``), else ``None``."""
    if head[:4] != b"\x76\x2f\x31\x01":
        return None
    i = 8
    while i < len(head):
        end = head.find(b"\0", i)
        if end <= i:  # the empty name that ends the header, or a truncated one
            return None
        name = head[i:end]
        tend = head.find(b"\0", end + 1)
        if tend < 0 or tend + 5 > len(head):
            return None
        (size,) = struct.unpack_from("<i", head, tend + 1)
        start = tend + 5
        if name == b"dataWindow" and size == 16 and start + 16 <= len(head):
            x0, y0, x1, y1 = struct.unpack_from("<4i", head, start)
            return y1 - y0 + 1, x1 - x0 + 1
        if size < 0:
            return None
        i = start + size
    return None


def _pfm_size(head: bytes) -> tuple[int, int] | None:
    """``(H, W)`` from a PFM header (``PF``/``Pf``, then ``W H``), else ``None``."""
    parts = head.split(maxsplit=3)
    if len(parts) < 3 or parts[0] not in (b"PF", b"Pf"):
        return None
    try:
        return int(parts[2]), int(parts[1])
    except ValueError:
        return None


def _pillow_size(f: BinaryIO, head: bytes) -> tuple[int, int] | None:
    """``(H, W)`` from the header of an image Pillow knows (:data:`IMAGE_FORMATS`), read by the
    format's own plugin as ``PIL.Image.open`` does, but without its decompression-bomb check, which
    would refuse a large size without saying what it is (the caller checks the size itself)."""
    from PIL import Image

    Image.init()
    for name in _PILLOW_FORMATS:
        if name not in Image.OPEN:
            continue  # a Pillow built without this format
        factory, accept = Image.OPEN[name]
        accepted = True if accept is None else accept(head[:16])
        if isinstance(accepted, str) or not accepted:  # a string: Pillow's warning, not a match
            continue
        f.seek(0)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                im = factory(f, "")
        except (OSError, ValueError, SyntaxError, IndexError, TypeError, struct.error, EOFError):
            continue
        w, h = im.size
        return h, w
    return None


def image_size(path: str | os.PathLike, kind: InputKind = InputKind.COLOUR) -> tuple[int, int]:
    """``(H, W)`` of an image file, read from its header (nothing is decoded). The file passes
    :func:`open_input`'s checks first.

    Raises:
        InputError: not an image of :data:`IMAGE_FORMATS` (or its header is unreadable), or
            :func:`open_input`'s refusals.
    """
    kind = _kind(kind)
    p = os.fspath(path)
    with open_input(p, kind) as f:
        head = f.read(1 << 16)
        hw = _exr_size(head) or _pfm_size(head)
        if hw is None:
            hw = _pillow_size(f, head)
    if hw is None:
        raise InputError(
            f"{kind.words} file {p!r} could not be read as an image: no header of "
            f"{', '.join(IMAGE_FORMATS)} (the formats whose size can be checked before decoding)"
        )
    h, w = (int(v) for v in hw)
    if h < 1 or w < 1:
        raise InputError(f"{kind.words} file {p!r}: its header gives an empty size {w}x{h}")
    return h, w


def npy_shape(path: str | os.PathLike, kind: InputKind = InputKind.DEPTH) -> tuple[tuple[int, ...], Any]:
    """``(shape, dtype)`` of a ``.npy`` file, from its header (the data is not read).

    Raises:
        InputError: not a ``.npy`` file, or one whose data is shorter than its header says;
            :func:`open_input`'s refusals.
    """
    import numpy as np

    kind = _kind(kind)
    p = os.fspath(path)
    with open_input(p, kind) as f:
        try:
            version = np.lib.format.read_magic(f)
            reader = (
                np.lib.format.read_array_header_1_0
                if version == (1, 0)
                else np.lib.format.read_array_header_2_0
            )
            shape, _, dtype = reader(f)
        except (ValueError, EOFError, OSError) as exc:
            raise InputError(f"{kind.words} file {p!r} could not be read as a .npy array: {exc}") from None
        expected = f.tell() + math.prod(shape) * dtype.itemsize
        size = os.fstat(f.fileno()).st_size
    if dtype.hasobject:
        raise InputError(f"{kind.words} file {p!r} holds Python objects, not numbers")
    if size < expected:
        raise InputError(f"{kind.words} file {p!r} is truncated: {size} bytes, its header needs {expected}")
    return tuple(int(v) for v in shape), dtype


# ----------------------------------------------------------------------------------------------
# configuration values


def finite_tree(data: Any, where: str, key: str = "") -> Any:
    """``data`` (nested dicts and lists from JSON, TOML or msgpack) if every number in it is
    finite, else an :class:`InputError` naming the key, e.g. ``config.toml: world_camera.resolution[0]
    is inf; numbers must be finite``. Integers too large for a float count as infinite."""
    if isinstance(data, bool):
        return data
    if isinstance(data, float) and not math.isfinite(data):
        raise InputError(f"{where}: {key or 'the value'} is {data!r}; numbers must be finite")
    if isinstance(data, int) and abs(data) > 2**63:
        raise InputError(f"{where}: {key or 'the value'} is {data}, too large; numbers must be finite")
    if isinstance(data, dict):
        for k, v in data.items():
            finite_tree(v, where, f"{key}.{k}" if key else str(k))
    elif isinstance(data, list | tuple):
        for i, v in enumerate(data):
            finite_tree(v, where, f"{key}[{i}]")
    return data
