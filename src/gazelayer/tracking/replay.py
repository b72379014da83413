"""Replay of Pupil Player's ``gaze_positions.csv`` export, with the live path's rules (Sec. 4).

Pupil Player's Raw Data Exporter writes one row per gaze datum. Since Pupil v1.11 the columns are
``gaze_timestamp, world_index, confidence, norm_pos_x, norm_pos_y, base_data, gaze_point_3d_x/y/z,
eye_center0_3d_x/y/z, gaze_normal0_x/y/z, eye_center1_3d_x/y/z, gaze_normal1_x/y/z``; a
binocular 3-D datum fills every column, a monocular one its own eye's centre and normal (and the
gaze point), a 2-D datum none of the 3-D columns, and ``base_data`` lists the pupil datums as
``"<timestamp>-<eye id>"`` separated by spaces. Files from before v1.11 name the first columns
``timestamp, index`` and put a monocular datum's centre and normal in the eye-0 columns whatever
its eye (the eye is then read from ``base_data``); both layouts are read.

Each row becomes the datum Pupil published (:func:`row_datum`) and goes through the same decoder
and intake as live data, so the per-sample decisions are the live path's. Files are read as a
stream (blank lines anywhere, leading ones included, are skipped), through :func:`open_replay`
(regular files only).
"""

from __future__ import annotations

import collections
import csv
import math
import os
import stat
from collections.abc import Iterator, Mapping
from typing import Any, BinaryIO

from gazelayer.checks import real_number
from gazelayer.tracking.config import TrackerConfig
from gazelayer.tracking.decode import Decoded, SampleStatus, decode_gaze_datum
from gazelayer.tracking.intake import Intake, IntakeSource, Received

__all__ = [
    "row_datum",
    "open_replay",
    "iter_gaze_positions",
    "read_gaze_positions",
    "ReplaySource",
    "GAZE_POSITIONS_COLUMNS",
]

GAZE_POSITIONS_COLUMNS = (
    "gaze_timestamp",
    "world_index",
    "confidence",
    "norm_pos_x",
    "norm_pos_y",
    "base_data",
    *(f"gaze_point_3d_{a}" for a in "xyz"),
    *(f"eye_center0_3d_{a}" for a in "xyz"),
    *(f"gaze_normal0_{a}" for a in "xyz"),
    *(f"eye_center1_3d_{a}" for a in "xyz"),
    *(f"gaze_normal1_{a}" for a in "xyz"),
)
"""The columns of a Pupil Player (>= v1.11) ``gaze_positions.csv``, in order."""

_REQUIRED = ("confidence", "norm_pos_x", "norm_pos_y")


def _float(row: Mapping[str, str], key: str) -> float | None:
    v = row.get(key)
    if v is None or v.strip() == "":
        return None
    try:
        return float(v)
    except ValueError:
        return math.nan  # the decoder calls it garbage, naming the field


def _vec(row: Mapping[str, str], prefix: str) -> list[float] | None:
    vals = [_float(row, f"{prefix}_{a}") for a in "xyz"]
    return None if any(v is None for v in vals) else vals


def _base_data(text: str | None) -> list[dict[str, Any]] | None:
    """``"12.3-0 12.4-1"`` -> ``[{"timestamp": 12.3, "id": 0}, ...]`` (``None`` when unreadable)."""
    if not text or not text.strip():
        return None
    out = []
    for item in text.split():
        ts, _, eye = item.rpartition("-")
        try:
            out.append({"timestamp": float(ts), "id": int(eye)})
        except ValueError:
            return None
    return out


def row_datum(row: Mapping[str, str], *, legacy: bool = False) -> dict[str, Any]:
    """The gaze datum a ``gaze_positions.csv`` row was exported from (empty cells -> missing
    fields, unreadable numbers -> NaN, so the decoder rejects them by name).

    Args:
        row: the row, column name -> cell text.
        legacy: the pre-v1.11 layout (column ``timestamp``; a monocular datum's centre and normal
            in the eye-0 columns, its eye in ``base_data``).
    """
    d: dict[str, Any] = {}
    ts = _float(row, "timestamp" if legacy else "gaze_timestamp")
    conf = _float(row, "confidence")
    nx, ny = _float(row, "norm_pos_x"), _float(row, "norm_pos_y")
    if ts is not None:
        d["timestamp"] = ts
    if conf is not None:
        d["confidence"] = conf
    if nx is not None and ny is not None:
        d["norm_pos"] = [nx, ny]
    base = _base_data(row.get("base_data"))
    if base is not None:
        d["base_data"] = base
    p = _vec(row, "gaze_point_3d")
    if p is not None:
        d["gaze_point_3d"] = p
    eyes = {}
    for e in (0, 1):
        c, n = _vec(row, f"eye_center{e}_3d"), _vec(row, f"gaze_normal{e}")
        if c is not None and n is not None:
            eyes[e] = (c, n)
    if len(eyes) == 2:
        d["topic"] = "gaze.3d.01."
        d["eye_centers_3d"] = {e: eyes[e][0] for e in (0, 1)}
        d["gaze_normals_3d"] = {e: eyes[e][1] for e in (0, 1)}
    elif len(eyes) == 1:
        ((e, (c, n)),) = eyes.items()
        if legacy:
            e = base[0]["id"] if base is not None and len(base) == 1 and base[0]["id"] in (0, 1) else None
        if e is not None:
            d["topic"] = f"gaze.3d.{e}."
        d["eye_center_3d"] = c
        d["gaze_normal_3d"] = n
    return d


_OUTLIER_ROW_LOOKAHEAD = 2
"""Rows read ahead of the one being delivered (to tell an outlier timestamp from a restart)."""
_MAX_WARNED_LINES = 5
"""Unreadable lines named one by one in :attr:`ReplaySource.warnings` (the rest are counted)."""


def open_replay(path: str | os.PathLike) -> BinaryIO:
    """Open a replay file for reading (binary): a regular file only (not a folder, a FIFO or a
    device, which could block or never end).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a regular file.
    """
    p = os.fspath(path)
    st = os.stat(p)
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{p} is a directory, not a gaze_positions.csv")
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{p} is not a regular file (a FIFO, device or socket)")
    return open(p, "rb")


class _RowStream:
    """The rows of a ``gaze_positions.csv`` as datums, read as they are needed: the header (after
    any leading blank lines) is read and checked at construction; blank lines are skipped.

    Raises (construction):
        FileNotFoundError, ValueError: see :func:`open_replay`; not a gaze_positions.csv.
    """

    def __init__(self, path: str) -> None:
        self.path = path
        self._f = open_replay(path)
        self.size_bytes = os.fstat(self._f.fileno()).st_size
        self.bytes_read = 0
        self._reader = csv.reader(self._lines())
        try:
            names = self._next_row()
        except StopIteration:
            names = None
        except BaseException:
            self.close()
            raise
        if names is None:
            self.close()
            raise ValueError(f"{path} is empty: not a Pupil Player gaze_positions.csv")
        names = [n.strip() for n in names]
        if "gaze_timestamp" in names:
            self.legacy = False
        elif "timestamp" in names:
            self.legacy = True  # Pupil Player before v1.11
        else:
            self.close()
            raise ValueError(
                f"{path} is not a Pupil Player gaze_positions.csv: no column gaze_timestamp (Pupil >= 1.11) "
                f"or timestamp (older); columns: {names[:8]}"
            )
        missing = [c for c in _REQUIRED if c not in names]
        if missing:
            self.close()
            raise ValueError(f"{path} is not a Pupil Player gaze_positions.csv: missing columns {missing}")
        self._names = names

    def _lines(self) -> Iterator[str]:
        for raw in self._f:
            self.bytes_read += len(raw)
            yield raw.decode("utf-8", "replace")

    @property
    def line(self) -> int:
        """Lines read so far (the line number of the last row)."""
        return self._reader.line_num

    def _next_row(self) -> list[str]:
        """The next non-blank row (``StopIteration`` at the end).

        Raises:
            ValueError: a cell over the CSV field limit, or a row the csv module cannot parse,
                naming the file and line.
        """
        while True:
            try:
                row = next(self._reader)
            except csv.Error as exc:
                if "field limit" in str(exc):
                    raise ValueError(
                        f"{self.path}, line {self.line}: a cell is longer than the CSV field limit "
                        f"({csv.field_size_limit()} characters); the cells of a gaze_positions.csv are "
                        "short, so the file is corrupt or not a Pupil Player export"
                    ) from None
                raise ValueError(f"{self.path}, line {self.line}: not readable as CSV ({exc})") from None
            if any(cell.strip() for cell in row):
                return row

    def next_datum(self) -> tuple[int, dict[str, Any]]:
        """``(line, datum)`` of the next row (``StopIteration`` at the end; ``ValueError``: see
        :meth:`_next_row`)."""
        row = self._next_row()
        return self.line, row_datum(dict(zip(self._names, row)), legacy=self.legacy)

    def close(self) -> None:
        self._f.close()


def iter_gaze_positions(path: str | os.PathLike) -> Iterator[dict[str, Any]]:
    """The datums of a Pupil Player ``gaze_positions.csv`` (either layout), in file order, read as
    they are consumed.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a regular file, neither layout's columns, or an unreadable line (named).
    """
    rows = _RowStream(os.fspath(path))
    try:
        while True:
            try:
                yield rows.next_datum()[1]
            except StopIteration:
                return
    finally:
        rows.close()


def read_gaze_positions(path: str | os.PathLike, config: TrackerConfig = TrackerConfig()) -> list[Decoded]:
    """Decode every row of a Pupil Player ``gaze_positions.csv`` (either layout), in file order
    (no reordering: see :class:`ReplaySource` for the live path's timing), each with the eyes
    and fused distance of the last accepted binocular row before it, as the live intake does.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a regular file, neither layout's columns, or an unreadable line (named).
    """
    out, context = [], None
    for datum in iter_gaze_positions(path):
        d = decode_gaze_datum(datum, config, context)
        if d.status is SampleStatus.OK and d.context is not None:
            context = d.context
        out.append(d)
    return out


def _timestamp(datum: Mapping[str, Any]) -> float | None:
    t = datum.get("timestamp")
    return t if isinstance(t, float) and math.isfinite(t) else None


class ReplaySource(IntakeSource):
    """Replays a Pupil Player ``gaze_positions.csv`` in (scaled) real time on the runtime's clock
    (satisfies :class:`~gazelayer.tracking.intake.GazeSource`): the row with timestamp ``ts``
    arrives at ``start + (ts - ts_first) / speed`` where ``start`` is the first poll's time (a row
    whose timestamp is older than an earlier row's, or unreadable, arrives with its predecessor),
    then passes the same intake as live data (decoding, reordering buffer, counts).

    The file is **streamed**: construction reads the header and the first rows only, each poll
    reads the rows that are due (:attr:`bytes_read` of :attr:`size_bytes` tells the progress).
    A row whose timestamp lies more than :attr:`TrackerConfig.restart_jump_s` from both its
    predecessor's and its successor's while those two agree (e.g. one ``1e308`` in a recording)
    is **dropped** and counted (:attr:`outliers`, :attr:`warnings`); the stream goes on. A
    restart (a jump that the following rows keep) is not an outlier. A line the csv module
    cannot read (a cell over the field limit) is a ``ValueError`` at construction when it is
    among the first rows, and later a dropped, counted row named in :attr:`warnings`.

    Args:
        path: the CSV file.
        config: decoding rules.
        speed: playback speed factor (> 0).
        loop: start over at the end (ordering restarts, counted in ``stats.restarts``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a regular file or not a gaze_positions.csv, an unreadable line among the
            first rows, or no finite timestamp among them.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        config: TrackerConfig = TrackerConfig(),
        *,
        speed: float = 1.0,
        loop: bool = False,
    ) -> None:
        self.path = os.fspath(path)
        self.speed = real_number("speed", speed, positive=True)
        self.loop = bool(loop)
        self._intake = Intake(config)
        self.outliers = 0
        self._first_outlier: tuple[int, float] | None = None
        self._bad_lines: list[str] = []
        self._bad_count = 0
        self._start: float | None = None
        self._pass = 0
        self._period: float | None = None
        self._open(strict=True)
        if all(_timestamp(d) is None for _, d in self._ahead):
            self._rows.close()
            raise ValueError(f"{self.path} has no row with a finite gaze timestamp among its first rows")
        self._ts0: float | None = None  # the first delivered row's timestamp

    def _open(self, strict: bool) -> None:
        self._rows = _RowStream(self.path)
        self.legacy = self._rows.legacy
        self._ahead: collections.deque[tuple[int, dict[str, Any]]] = collections.deque()
        self._eof = False
        self._prev_ts: float | None = None
        self._prev_arrive = 0.0
        try:
            self._fill()
        except ValueError:
            if strict:
                self._rows.close()
                raise

    def _fill(self) -> None:
        """Read ahead to :data:`_OUTLIER_ROW_LOOKAHEAD` rows after the current one."""
        while not self._eof and len(self._ahead) <= _OUTLIER_ROW_LOOKAHEAD:
            try:
                self._ahead.append(self._rows.next_datum())
            except StopIteration:
                self._eof = True
            except ValueError as exc:
                if self._start is None:  # among the first rows: the file is refused
                    raise
                self._intake.stats.received += 1
                self._intake.stats.garbage += 1
                self._bad_count += 1
                if len(self._bad_lines) < _MAX_WARNED_LINES:
                    self._bad_lines.append(str(exc))

    @property
    def bytes_read(self) -> int:
        """Bytes of the file read so far in this pass."""
        return self._rows.bytes_read

    @property
    def size_bytes(self) -> int:
        """The file's size in bytes."""
        return self._rows.size_bytes

    @property
    def warnings(self) -> list[str]:
        """What the replay dropped and why (for the run's JSON ``warnings``)."""
        out = []
        if self.outliers:
            line, ts = self._first_outlier
            out.append(
                f"replay {self.path}: {self.outliers} row(s) dropped with a timestamp far outside their "
                f"neighbours' (the first at line {line}: {ts:.6g} s)"
            )
        out += [f"replay: {m}; row dropped" for m in self._bad_lines]
        if self._bad_count > len(self._bad_lines):
            out.append(f"replay {self.path}: {self._bad_count - len(self._bad_lines)} more unreadable lines")
        return out

    def _is_outlier(self, ts: float) -> bool:
        """Whether the current row (``self._ahead[0]``, timestamp ``ts``) is an outlier."""
        jump = self._intake.config.restart_jump_s
        nxt = [t for _, d in list(self._ahead)[1:] if (t := _timestamp(d)) is not None]
        if self._prev_ts is not None:
            if abs(ts - self._prev_ts) <= jump:
                return False
            return not nxt or (abs(nxt[0] - self._prev_ts) <= jump and abs(nxt[0] - ts) > jump)
        return len(nxt) >= 2 and abs(ts - nxt[0]) > jump and abs(nxt[0] - nxt[1]) <= jump

    @property
    def exhausted(self) -> bool:
        """All rows delivered and released (never, when looping)."""
        return not self.loop and self._eof and not self._ahead and self._intake.buffered == 0

    def _next_pass(self) -> bool:
        """At the end of the file: start the next pass when looping (``False`` otherwise)."""
        if not self.loop:
            return False
        if self._period is None:
            self._period = self._prev_arrive + 1.0 / 200.0
        self._rows.close()
        self._open(strict=False)
        self._pass += 1
        self._intake.restart()
        return bool(self._ahead)

    def poll(self, now_s: float) -> list[Received]:
        now = real_number("now_s", now_s)
        if self._start is None:
            self._start = now
        while True:
            if not self._ahead and not self._next_pass():
                break
            line, datum = self._ahead[0]
            ts = _timestamp(datum)
            if ts is not None and self._is_outlier(ts):
                self._ahead.popleft()
                self._fill()
                self.outliers += 1
                self._first_outlier = self._first_outlier or (line, ts)
                continue
            if ts is not None and self._ts0 is None:
                self._ts0 = ts
            arrive = self._prev_arrive
            if ts is not None:
                arrive = max(arrive, (ts - self._ts0) / self.speed)
            at = self._start + self._pass * (self._period or 0.0) + arrive
            if at > now:
                break
            self._ahead.popleft()
            self._fill()
            if ts is not None:
                self._prev_ts = ts
            self._prev_arrive = arrive
            self._intake.take(datum, at)
        return self._intake.release(now)

    def close(self) -> None:
        """Close the file."""
        self._rows.close()
