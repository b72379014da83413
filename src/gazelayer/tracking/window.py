"""From the released samples to one gaze reading per frame (paper Sec. 3.1, 5.3).

:class:`GazeWindow` keeps the recent samples a source released (in timestamp order) and gives
the frame loop one :class:`GazeReading`:

* **nothing fresh**: no sample arrived within ``stale_s`` -> ``None`` (the loop then covers the
  scene's whole depth range, Sec. 5.3);
* **gaze**: the median direction of every sample within ``smoothing_s`` (tracker time) of the
  newest, whatever its kind -- binocular, monocular and 2-D directions share the headset frame;
* **vergence**: only from binocular samples, and only while the newest binocular sample is at
  most ``vergence_fresh_s`` (tracker time) older than the newest sample: the median vergence of
  the binocular samples within ``smoothing_s`` of it. While only monocular or 2-D data is fresh
  the vergence is unknown and the focus stage uses the gaze set W alone (Sec. 3.1); a single
  malformed or monocular datum between binocular ones changes nothing.

A timestamp older than the newest kept one means the tracker's clock restarted: the window
starts afresh.
"""

from __future__ import annotations

import collections
import statistics
from dataclasses import dataclass

from gazelayer.checks import real_number
from gazelayer.tracking.decode import GazeKind
from gazelayer.tracking.intake import Received

__all__ = ["GazeReading", "GazeWindow"]


@dataclass(frozen=True)
class GazeReading:
    """The gaze for one frame.

    Attributes:
        gaze_rad: median direction ``(x, y)`` in rad (headset frame).
        vergence_dpt: median binocular vergence (dpt), or ``None`` when no binocular sample is fresh.
        received_s: arrival (runtime clock, s) of the newest sample used.
        tracker_delay_s: that sample's tracker delay (s), ``None`` when unknown.
        samples: samples behind the direction.
        binocular: binocular samples behind the vergence (0 when it is unknown).
    """

    gaze_rad: tuple[float, float]
    vergence_dpt: float | None
    received_s: float
    tracker_delay_s: float | None
    samples: int
    binocular: int


class GazeWindow:
    """Recent samples -> :class:`GazeReading` (rules in the module docstring).

    Args:
        smoothing_s: median window (s of tracker time; 0: the newest sample only).
        vergence_fresh_s: the newest binocular sample may be this much older (tracker time, s)
            than the newest sample of any kind for its vergence to count.
        stale_s: no sample arrived within this (runtime clock, s): nothing trustworthy.
        capacity: samples kept at most.
    """

    def __init__(
        self,
        smoothing_s: float = 0.1,
        vergence_fresh_s: float = 0.1,
        stale_s: float = 0.25,
        capacity: int = 1024,
    ) -> None:
        self.smoothing_s = real_number("smoothing_s", smoothing_s, nonnegative=True)
        self.vergence_fresh_s = real_number("vergence_fresh_s", vergence_fresh_s, nonnegative=True)
        self.stale_s = real_number("stale_s", stale_s, positive=True)
        self._all: collections.deque[Received] = collections.deque(maxlen=capacity)
        self._binocular: collections.deque[Received] = collections.deque(maxlen=capacity)
        self.restarts = 0

    def push(self, r: Received) -> None:
        """Add one released sample."""
        if self._all and r.sample.timestamp_s < self._all[-1].sample.timestamp_s:
            self._all.clear()
            self._binocular.clear()
            self.restarts += 1
        self._all.append(r)
        if r.kind is GazeKind.BINOCULAR_3D and r.sample.vergence_dpt is not None:
            self._binocular.append(r)

    def __bool__(self) -> bool:
        return bool(self._all)

    def reading(self, now_s: float) -> GazeReading | None:
        """The reading at ``now_s`` (runtime clock, s), or ``None`` when nothing is fresh."""
        now = real_number("now_s", now_s)
        if not self._all:
            return None
        newest = self._all[-1]
        if now - newest.received_s > self.stale_s:
            return None
        t_new = newest.sample.timestamp_s
        recent = _tail(self._all, t_new - self.smoothing_s)
        gx = statistics.median(r.sample.gaze_rad[0] for r in recent)
        gy = statistics.median(r.sample.gaze_rad[1] for r in recent)
        vergence, n_bin = None, 0
        if self._binocular:
            t_bin = self._binocular[-1].sample.timestamp_s
            if t_new - t_bin <= self.vergence_fresh_s:
                bins = _tail(self._binocular, t_bin - self.smoothing_s)
                vergence, n_bin = statistics.median(r.sample.vergence_dpt for r in bins), len(bins)
        return GazeReading((gx, gy), vergence, newest.received_s, newest.tracker_delay_s, len(recent), n_bin)


def _tail(samples: collections.deque[Received], t_from: float) -> list[Received]:
    """The samples with timestamps >= ``t_from`` (newest first; at least the newest)."""
    out = []
    for r in reversed(samples):
        if out and r.sample.timestamp_s < t_from:
            break
        out.append(r)
    return out
