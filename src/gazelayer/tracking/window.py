"""From the released samples to one gaze reading per frame (paper Sec. 3.1, 5.3).

:class:`GazeWindow` keeps the recent samples a source released (in timestamp order) and gives
the frame loop one :class:`Reading` (the project's one reading type):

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
from gazelayer.optics import IPD_M
from gazelayer.tracking.decode import GazeKind
from gazelayer.tracking.intake import Received

__all__ = ["Reading", "GazeReading", "GazeWindow"]


@dataclass(frozen=True)
class Reading:
    """One (smoothed) eye-tracker reading: what the focus stage takes (Sec. 3.1).

    The one reading type of the project: :class:`GazeWindow` (and so the runtime's frame loop)
    makes one per frame, and :class:`gazelayer.planner.Planner`, :func:`gazelayer.fusion.fuse`
    and the studies take it (``gazelayer.planner.Reading`` and ``gazelayer.fusion.Reading`` are
    this class).

    Attributes:
        gaze_rad: gaze direction ``(x, y)`` in rad (x right, y down, 0 at the field centre; the
            headset frame), or ``None`` when unknown.
        vergence_dpt: vergence distance in dpt (>= 0), or ``None`` when unknown (e.g. no fresh
            binocular sample).
        accuracy_deg: the tracker's angular accuracy in degrees (> 0): the gaze cone's half-angle
            and, with ``ipd_m``, the vergence's uncertainty (:func:`gazelayer.tracking.uncertainty_dpt`).
        ipd_m: inter-pupillary distance in m (> 0; default the average, :data:`gazelayer.optics.IPD_M`).
        received_s: arrival (runtime clock, s) of the newest sample behind it; ``None`` when it
            did not come from a source (a reading made by hand or a study).
        tracker_delay_s: that sample's tracker delay (s, timestamp to arrival); ``None`` when unknown.
        samples: samples behind the direction (0: not from a :class:`GazeWindow`).
        binocular: binocular samples behind the vergence (0 when it is unknown or not from a window).
    """

    gaze_rad: tuple[float, float] | None
    vergence_dpt: float | None
    accuracy_deg: float
    ipd_m: float = IPD_M
    received_s: float | None = None
    tracker_delay_s: float | None = None
    samples: int = 0
    binocular: int = 0

    def __post_init__(self) -> None:
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        if self.gaze_rad is not None:
            if not (isinstance(self.gaze_rad, (tuple, list)) and len(self.gaze_rad) == 2):
                raise ValueError(f"gaze_rad must be (x, y) in rad or None, got {self.gaze_rad!r}")
            set_(
                "gaze_rad",
                (real_number("gaze_rad[0]", self.gaze_rad[0]), real_number("gaze_rad[1]", self.gaze_rad[1])),
            )
        if self.vergence_dpt is not None:
            set_("vergence_dpt", real_number("vergence_dpt", self.vergence_dpt, nonnegative=True))
        set_("accuracy_deg", real_number("accuracy_deg", self.accuracy_deg, positive=True))
        set_("ipd_m", real_number("ipd_m", self.ipd_m, positive=True))
        if self.received_s is not None:
            set_("received_s", real_number("received_s", self.received_s))
        if self.tracker_delay_s is not None:
            set_("tracker_delay_s", real_number("tracker_delay_s", self.tracker_delay_s))
        for name in ("samples", "binocular"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{name} must be an int >= 0, got {v!r}")


GazeReading = Reading
"""The former name of :class:`Reading` (``gazelayer.tracking.sources`` exports it); kept as an
alias for one release."""


class GazeWindow:
    """Recent samples -> :class:`Reading` (rules in the module docstring).

    Args:
        smoothing_s: median window (s of tracker time; 0: the newest sample only).
        vergence_fresh_s: the newest binocular sample may be this much older (tracker time, s)
            than the newest sample of any kind for its vergence to count.
        stale_s: no sample arrived within this (runtime clock, s): nothing trustworthy.
        capacity: samples kept at most.
        accuracy_deg: the tracker's angular accuracy in degrees (> 0), attached to every reading.
        ipd_m: the wearer's inter-pupillary distance in m (> 0), attached to every reading.
    """

    def __init__(
        self,
        smoothing_s: float = 0.1,
        vergence_fresh_s: float = 0.1,
        stale_s: float = 0.25,
        capacity: int = 1024,
        *,
        accuracy_deg: float = 1.0,
        ipd_m: float = IPD_M,
    ) -> None:
        self.smoothing_s = real_number("smoothing_s", smoothing_s, nonnegative=True)
        self.vergence_fresh_s = real_number("vergence_fresh_s", vergence_fresh_s, nonnegative=True)
        self.stale_s = real_number("stale_s", stale_s, positive=True)
        self.accuracy_deg = real_number("accuracy_deg", accuracy_deg, positive=True)
        self.ipd_m = real_number("ipd_m", ipd_m, positive=True)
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

    def reading(self, now_s: float) -> Reading | None:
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
        return Reading(
            (gx, gy),
            vergence,
            self.accuracy_deg,
            self.ipd_m,
            newest.received_s,
            newest.tracker_delay_s,
            len(recent),
            n_bin,
        )


def _tail(samples: collections.deque[Received], t_from: float) -> list[Received]:
    """The samples with timestamps >= ``t_from`` (newest first; at least the newest)."""
    out = []
    for r in reversed(samples):
        if out and r.sample.timestamp_s < t_from:
            break
        out.append(r)
    return out
