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
and intake as live data, so the per-sample decisions are the live path's.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping
from typing import Any

from gazelayer.checks import real_number
from gazelayer.inputs import InputKind, open_input
from gazelayer.tracking.config import TrackerConfig
from gazelayer.tracking.decode import Decoded, decode_gaze_datum
from gazelayer.tracking.intake import Intake, IntakeSource, Received

__all__ = ["row_datum", "read_gaze_positions", "ReplaySource", "GAZE_POSITIONS_COLUMNS"]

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


def _read_rows(path: str) -> tuple[list[dict[str, Any]], bool]:
    with open_input(path, InputKind.REPLAY) as raw, io.TextIOWrapper(raw, newline="") as f:
        reader = csv.DictReader(f)
        names = reader.fieldnames or []
        if "gaze_timestamp" in names:
            legacy = False
        elif "timestamp" in names:
            legacy = True  # Pupil Player before v1.11
        else:
            raise ValueError(
                f"{path} is not a Pupil Player gaze_positions.csv: no column gaze_timestamp (Pupil >= 1.11) "
                f"or timestamp (older); columns: {names[:8]}"
            )
        missing = [c for c in _REQUIRED if c not in names]
        if missing:
            raise ValueError(f"{path} is not a Pupil Player gaze_positions.csv: missing columns {missing}")
        return [row_datum(r, legacy=legacy) for r in reader], legacy


def read_gaze_positions(path: str | os.PathLike, config: TrackerConfig = TrackerConfig()) -> list[Decoded]:
    """Decode every row of a Pupil Player ``gaze_positions.csv`` (either layout), in file order
    (no reordering: see :class:`ReplaySource` for the live path's timing).

    Raises:
        FileNotFoundError: no such file.
        ValueError: neither layout's columns.
    """
    rows, _ = _read_rows(os.fspath(path))
    return [decode_gaze_datum(r, config) for r in rows]


class ReplaySource(IntakeSource):
    """Replays a Pupil Player ``gaze_positions.csv`` in (scaled) real time on the runtime's clock
    (satisfies :class:`~gazelayer.tracking.intake.GazeSource`): the row with timestamp ``ts``
    arrives at ``start + (ts - ts_first) / speed`` where ``start`` is the first poll's time (a row
    whose timestamp is older than an earlier row's, or unreadable, arrives with its predecessor),
    then passes the same intake as live data (decoding, reordering buffer, counts).

    Args:
        path: the CSV file.
        config: decoding rules.
        speed: playback speed factor (> 0).
        loop: start over at the end (ordering restarts, counted in ``stats.restarts``).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a gaze_positions.csv, or no row with a finite timestamp.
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
        self._rows, self.legacy = _read_rows(self.path)
        ts = [r.get("timestamp") for r in self._rows]
        finite = [t for t in ts if isinstance(t, float) and math.isfinite(t)]
        if not finite:
            raise ValueError(f"{self.path} has no row with a finite gaze timestamp")
        self._ts0 = finite[0]
        self._duration = max(finite) - self._ts0
        self._arrive: list[float] = []
        prev = 0.0
        for t in ts:
            if isinstance(t, float) and math.isfinite(t):
                prev = max(prev, (t - self._ts0) / self.speed)
            self._arrive.append(prev)
        self._start: float | None = None
        self._i = 0
        self._pass = 0

    @property
    def exhausted(self) -> bool:
        """All rows delivered and released (never, when looping)."""
        return not self.loop and self._i >= len(self._rows) and self._intake.buffered == 0

    def poll(self, now_s: float) -> list[Received]:
        now = real_number("now_s", now_s)
        if self._start is None:
            self._start = now
        period = self._duration / self.speed + 1.0 / 200.0
        while True:
            if self._i >= len(self._rows):
                if not self.loop:
                    break
                self._i = 0
                self._pass += 1
                self._intake.restart()
            arrive = self._start + self._pass * period + self._arrive[self._i]
            if arrive > now:
                break
            self._intake.take(self._rows[self._i], arrive)
            self._i += 1
        return self._intake.release(now)
