"""The source interface, and the intake every source shares: decode, reorder, count (Sec. 4).

A source hands each raw datum to its :class:`Intake` (:meth:`Intake.take`) with the time it
arrived on the runtime's clock, then asks for what is ready (:meth:`Intake.release`). The intake
decodes it (:func:`~gazelayer.tracking.decode.decode_gaze_datum`, with the eyes and fused
distance of the last accepted binocular datum as its :class:`~gazelayer.tracking.decode.EyeContext`),
drops low-confidence and garbage datums, and holds the rest in a **reordering buffer**: a sample
leaves the buffer once it has waited the current delay (:attr:`Intake.reorder_s`), together
with every buffered sample that is older (by tracker timestamp), so samples leave in timestamp
order. A sample older than one already released is **late**: counted, never used.

The delay starts at :attr:`TrackerConfig.reorder_s` (default 0: Pupil's matcher publishes the
datums we keep in order, so a sample is released in the poll it arrives in) and is
**adaptive**: each late sample raises it to the wait that would have kept it in order (its
arrival minus the arrival of the oldest released sample newer than it) plus
:data:`~gazelayer.tracking.config.REORDER_MARGIN_S`, if that is at most
:attr:`TrackerConfig.max_reorder_s` (a sample later than that could not have been kept, and
changes nothing); it never shrinks. A timestamp more than
:attr:`TrackerConfig.restart_jump_s` older than the newest is a tracker **restart**: the buffer
is flushed and ordering starts afresh.

Every decision is counted in :class:`SourceStats` and the last few are kept in
:attr:`Intake.log` (:class:`Decision`), which lets a replay be compared with the live path.
"""

from __future__ import annotations

import bisect
import collections
import math
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from gazelayer.checks import real_number
from gazelayer.tracking import GazeSample
from gazelayer.tracking.config import REORDER_MARGIN_S, TrackerConfig
from gazelayer.tracking.decode import Decoded, EyeContext, GazeKind, SampleStatus, decode_gaze_datum

__all__ = ["Received", "SourceStats", "Decision", "GazeSource", "Intake", "IntakeSource"]


@dataclass(frozen=True)
class Received:
    """An accepted sample.

    Attributes:
        sample: the reading.
        received_s: when its datum arrived, on the runtime's clock (s).
        kind: which fields its direction came from (its vergence is known only for
            :attr:`GazeKind.BINOCULAR_3D`).
        eye: 0 or 1 for one eye's data, ``None`` for both.
        tracker_delay_s: ``received_s`` minus the sample's timestamp on the runtime's clock (s):
            the tracker's own pipeline and transport; ``None`` when the clocks are not synchronised.
    """

    sample: GazeSample
    received_s: float
    kind: GazeKind
    eye: int | None = None
    tracker_delay_s: float | None = None


@dataclass
class SourceStats:
    """Counters of one source (mutated only by the source).

    Attributes:
        received: datums that arrived (valid or not).
        accepted: samples released to the runtime.
        without_vergence: of those, with vergence unknown (monocular or 2-D).
        reordered: accepted samples that arrived after a newer one (put back in order).
        lost: samples the tracker never delivered (known to the synthetic tracker only).
        low_confidence, late, garbage: datums dropped for that reason.
        restarts: tracker clock restarts (large timestamp jumps back) and reconnections.
        reorder_growths: times a late sample raised the adaptive reordering delay.
    """

    received: int = 0
    accepted: int = 0
    without_vergence: int = 0
    reordered: int = 0
    lost: int = 0
    low_confidence: int = 0
    late: int = 0
    garbage: int = 0
    restarts: int = 0
    reorder_growths: int = 0

    @property
    def dropped(self) -> int:
        """Samples lost or rejected (low confidence, late); garbage is counted apart."""
        return self.lost + self.low_confidence + self.late


@dataclass(frozen=True)
class Decision:
    """What the intake decided about one datum (``decoded.status`` is final: ``LATE`` when the
    reordering buffer refused it)."""

    decoded: Decoded
    received_s: float


@runtime_checkable
class GazeSource(Protocol):
    """Anything that yields gaze samples: ``poll(now_s)`` returns, without blocking, the samples
    released since the last poll (in timestamp order), ``stats`` counts what happened,
    ``close()`` releases resources."""

    stats: SourceStats

    def poll(self, now_s: float) -> list[Received]: ...

    def close(self) -> None: ...


class Intake:
    """Decoding, reordering and counting shared by every source (one per source).

    Args:
        config: decoding rules and the reordering delay.
        log_size: decisions kept in :attr:`log` (oldest dropped).
        max_buffered: samples held at most (the oldest is released early beyond it).
    """

    def __init__(
        self, config: TrackerConfig = TrackerConfig(), log_size: int = 256, max_buffered: int = 4096
    ) -> None:
        if not isinstance(config, TrackerConfig):
            raise ValueError(f"config must be a TrackerConfig, got {type(config).__name__}")
        self.config = config
        self.stats = SourceStats()
        self.log: collections.deque[Decision] = collections.deque(maxlen=log_size)
        self._max_buffered = int(max_buffered)
        self._buffer: list[tuple[float, int, Received]] = []  # (timestamp, arrival order, sample)
        self._flushed: list[Received] = []
        self._released_ts = -math.inf
        self._newest_ts = -math.inf
        self._seq = 0
        self._recent: collections.deque[tuple[float, float]] = collections.deque(maxlen=log_size)
        self.reorder_s = config.reorder_s
        """The reordering delay now (s): :attr:`TrackerConfig.reorder_s`, raised by late samples."""
        self.context: EyeContext | None = None
        """The last accepted binocular datum's eyes and fused distance (``None`` before one)."""

    def restart(self) -> None:
        """Forget the ordering (after a reconnection: the tracker's clock may have restarted);
        buffered samples are released at the next :meth:`release`."""
        self._flush()
        self.stats.restarts += 1

    def _flush(self) -> None:
        self._flushed.extend(r for _, _, r in self._buffer)
        self._buffer.clear()
        self._recent.clear()
        self._released_ts = -math.inf
        self._newest_ts = -math.inf

    def take(self, datum: Any, received_s: float, clock_offset_s: float | None = None) -> Decoded:
        """Decode one datum that arrived at ``received_s`` (runtime clock, s) and buffer it.

        Args:
            datum: the raw datum.
            received_s: its arrival time.
            clock_offset_s: tracker clock minus runtime clock (s), when known (time sync): gives
                the sample's :attr:`Received.tracker_delay_s`.

        Returns:
            the decision (also appended to :attr:`log`).
        """
        received = real_number("received_s", received_s)
        self.stats.received += 1
        d = decode_gaze_datum(datum, self.config, self.context)
        if d.status is SampleStatus.GARBAGE:
            self.stats.garbage += 1
        elif d.status is SampleStatus.LOW_CONFIDENCE:
            self.stats.low_confidence += 1
        else:
            ts = d.sample.timestamp_s
            newest = max(self._newest_ts, self._released_ts)
            if ts < newest - self.config.restart_jump_s:
                self._flush()
                self.stats.restarts += 1
            if ts <= self._released_ts:
                self.stats.late += 1
                self._grow_delay(ts, received)
                d = Decoded(
                    SampleStatus.LATE,
                    d.sample,
                    d.kind,
                    d.eye,
                    f"older than a released sample by {self._released_ts - ts:.3g} s",
                )
            else:
                delay = None if clock_offset_s is None else received - (ts - clock_offset_s)
                r = Received(d.sample, received, d.kind, d.eye, delay)
                if ts < self._newest_ts:
                    self.stats.reordered += 1
                if d.context is not None:
                    self.context = d.context
                self._newest_ts = max(self._newest_ts, ts)
                bisect.insort(self._buffer, (ts, self._seq, r), key=lambda e: (e[0], e[1]))
                self._seq += 1
                if len(self._buffer) > self._max_buffered:
                    self._release_upto(0)
        self.log.append(Decision(d, received))
        return d

    def _grow_delay(self, ts: float, received: float) -> None:
        """A late sample of timestamp ``ts`` arrived at ``received``: raise the delay to what
        would have held the oldest released sample newer than it until then (unless that is
        beyond :attr:`TrackerConfig.max_reorder_s`)."""
        cap = self.config.max_reorder_s
        if cap <= self.reorder_s:
            return
        newer = [a for t, a in self._recent if t > ts]
        if not newer:
            return
        need = received - min(newer) + REORDER_MARGIN_S
        if self.reorder_s < need <= cap:  # one later than the cap could not have been kept
            self.reorder_s = need
            self.stats.reorder_growths += 1

    def _release_upto(self, i: int) -> list[Received]:
        out = [r for _, _, r in self._buffer[: i + 1]]
        del self._buffer[: i + 1]
        self._released_ts = max(self._released_ts, out[-1].sample.timestamp_s)
        self._recent.extend((r.sample.timestamp_s, r.received_s) for r in out)
        self._flushed.extend(out)
        return out

    def release(self, now_s: float) -> list[Received]:
        """The samples ready at ``now_s`` (runtime clock, s), oldest timestamp first: every sample
        that has waited :attr:`reorder_s`, with every older one still buffered."""
        now = real_number("now_s", now_s)
        last = -1
        for i, (_, _, r) in enumerate(self._buffer):
            if now - r.received_s >= self.reorder_s - 1e-12:
                last = i
        if last >= 0:
            self._release_upto(last)
        out, self._flushed = self._flushed, []
        self.stats.accepted += len(out)
        self.stats.without_vergence += sum(r.sample.vergence_dpt is None for r in out)
        return out

    @property
    def buffered(self) -> int:
        """Samples waiting in the reordering buffer."""
        return len(self._buffer)


class IntakeSource:
    """Base of the sources that decode through an :class:`Intake` (held as ``self._intake``)."""

    _intake: Intake

    @property
    def stats(self) -> SourceStats:
        return self._intake.stats

    @property
    def intake(self) -> Intake:
        """The intake (its :attr:`~Intake.log` holds the recent per-datum decisions)."""
        return self._intake

    def close(self) -> None:
        """Nothing to release (sources with resources override this)."""
