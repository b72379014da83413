"""The headset's frame loop (paper Fig. 2, Sec. 3.1-3.6, 4).

Per frame (one refresh of the front panel, 60 Hz on the prototype):

1. read the samples the source released (non-blocking, in timestamp order after its
   reordering buffer) into a :class:`~gazelayer.tracking.window.GazeWindow`: median gaze of
   every kind over ``smoothing_s``, vergence only from binocular samples no older than
   ``vergence_fresh_s`` than the newest sample;
2. the frame planner (:class:`gazelayer.planner.Planner`): focus estimate (W alone when the
   vergence is unknown, e.g. while only monocular data is fresh; the scene's whole depth range
   only when no sample arrived within ``stale_s`` or the gaze lies far outside the field, Sec.
   5.3), view volume clamped to the display, mode, layer positions
   (:meth:`~gazelayer.planner.Planner.plan`);
3. when the volume moved by more than ``retarget_dpt`` or the mode changed: a new decomposition
   job with that plan (its last patterns passed along as the warm start) and new drive targets,
   the plan's layer positions (front -> near end, back -> far end; both at the focus plane in
   varifocal mode);
4. read both drives through their watchdogs (timeouts, stalls, lost steps are reported; a silent
   drive keeps its last known position);
5. present: the newest published patterns, warped by :func:`gazelayer.align.align_patterns` for
   the drives' *current* positions (the magnification compensation of Sec. 3.6), checked finite
   and clamped to [0, 1]; a frame that fails repeats the last good one (counted, reported);
6. (virtual clock) run ``iterations_per_frame`` decomposition iterations, which the next frame
   shows; with a real clock the worker runs on its own thread all along;
7. wait for the next vsync.

Nothing escapes: every stage's exception is caught, counted and reported, and the loop keeps the
last good state. Histories are fixed-size ring buffers, so memory stays flat in long runs.

Latency is reported in two parts: the runtime's (a sample's arrival -> the first presented frame
of the job it started, including the source's reordering delay) and the tracker's own (the
sample's timestamp -> its arrival, known when the source synchronises the clocks, e.g. Pupil
Remote's time sync).
"""

from __future__ import annotations

import collections
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from gazelayer.align import Calibration, align_patterns
from gazelayer.checks import real_number
from gazelayer.focus import FocusEstimate, FocusSource, Mode, ViewVolume
from gazelayer.fusion import Fused
from gazelayer.hardware import Clock, Drive, DriveMonitor, FaultEvent, FaultKind, VirtualClock
from gazelayer.optics import IPD_M, DisplaySpec
from gazelayer.planner import Plan, Planner, PlannerConfig, check_depth
from gazelayer.runtime.sinks import PresentedFrame, Sink
from gazelayer.runtime.worker import Decomposer, DecompositionWorker, Job, Patterns
from gazelayer.tracking.intake import GazeSource
from gazelayer.tracking.window import GazeWindow, Reading

__all__ = ["RuntimeConfig", "Runtime"]


@dataclass(frozen=True)
class RuntimeConfig:
    """Settings of the frame loop.

    Attributes:
        accuracy_deg: the tracker's angular accuracy (deg), for the focus stage (Sec. 3.1).
        ipd_m: inter-pupillary distance (m).
        smoothing_s: samples of the last ``smoothing_s`` seconds (tracker time) are median-filtered
            (s; 0: newest only).
        vergence_fresh_s: the vergence counts while the newest binocular sample is at most this
            much (s, tracker time) older than the newest sample; else it is unknown (gaze only).
        stale_s: no sample arrived within this (s) means nothing trustworthy: cover the scene range.
        retarget_dpt: a new job and new drive targets only when a volume end moves by more than
            this (dpt) or the mode changes, so decompositions get to converge.
        iterations_per_frame: decomposition iterations per frame with a virtual clock.
        planner: the frame planner's settings (mode thresholds, NTF, panel-aligned refinement,
            warm start; by default the planner's defaults with ``warm_start`` on).
        history_frames: frames of volume/vergence history kept (ring buffer).
        latency_samples: latency measurements kept (ring buffer).
        max_events: fault events and notes kept (oldest dropped; counts are kept).
        stall_s: a drive that should move but does not for this long is stalled (s).
    """

    accuracy_deg: float = 1.0
    ipd_m: float = IPD_M
    smoothing_s: float = 0.1
    vergence_fresh_s: float = 0.1
    stale_s: float = 0.25
    retarget_dpt: float = 0.1
    iterations_per_frame: int = 1
    planner: PlannerConfig = field(default_factory=lambda: PlannerConfig(warm_start=True))
    history_frames: int = 36_000
    latency_samples: int = 65_536
    max_events: int = 1000
    stall_s: float = 0.1

    def __post_init__(self) -> None:
        real_number("accuracy_deg", self.accuracy_deg, positive=True)
        real_number("ipd_m", self.ipd_m, positive=True)
        real_number("smoothing_s", self.smoothing_s, nonnegative=True)
        real_number("vergence_fresh_s", self.vergence_fresh_s, nonnegative=True)
        real_number("stale_s", self.stale_s, positive=True)
        real_number("retarget_dpt", self.retarget_dpt, nonnegative=True)
        real_number("stall_s", self.stall_s, positive=True)
        for name in ("iterations_per_frame", "history_frames", "latency_samples", "max_events"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v > 0):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        if not isinstance(self.planner, PlannerConfig):
            raise ValueError(f"planner must be a PlannerConfig, got {type(self.planner).__name__}")


_SOURCES = list(FocusSource)
_MODES = list(Mode)


def _ms(lat: dict[str, float | None], prefix: str) -> str:
    med, p99 = lat[f"{prefix}median"], lat[f"{prefix}p99"]
    return "n/a" if med is None else f"median {med:.1f} ms, p99 {p99:.1f} ms"


def _stats(ms: np.ndarray, prefix: str) -> dict[str, float | None]:
    return {
        f"{prefix}median": float(np.median(ms)) if ms.size else None,
        f"{prefix}p99": float(np.percentile(ms, 99)) if ms.size else None,
    }


class _Ring:
    """Fixed-capacity float64 ring buffer of rows."""

    def __init__(self, capacity: int, width: int) -> None:
        self._a = np.full((capacity, width), np.nan)
        self._n = 0

    def push(self, row: Sequence[float]) -> None:
        self._a[self._n % self._a.shape[0]] = row
        self._n += 1

    def rows(self) -> np.ndarray:
        cap = self._a.shape[0]
        if self._n <= cap:
            return self._a[: self._n].copy()
        i = self._n % cap
        return np.concatenate([self._a[i:], self._a[:i]])

    def __len__(self) -> int:
        return min(self._n, self._a.shape[0])


class _Waiting(Exception):
    """No gaze yet at start-up (within ``stale_s``): no target yet."""


def _brief(exc: BaseException) -> str:
    return traceback.format_exception_only(type(exc), exc)[-1].strip()


class Runtime:
    """The gaze-contingent display loop (see the module docstring).

    Args:
        display: the display (panel sizes, refresh rates, reachable range).
        depth_dpt: ``(H, W)`` depth map of the shown scene (dpt), spanning ``display.fov_rad``.
        source: the gaze source.
        front, back: the layers' drives.
        decomposer: ``job -> iterator of Patterns`` (see :mod:`gazelayer.runtime.worker`).
        clock: real or virtual clock (drives should share it).
        sinks: receivers of every presented frame.
        config: loop settings.
        calib: alignment calibration (default :meth:`Calibration.identity`).
        align_fn: the warp, ``align_fn(front, back, front_dpt, back_dpt, calib)``; injectable for tests.
        threaded: run the decomposition on its own thread; default: unless the clock is virtual.
    """

    def __init__(
        self,
        display: DisplaySpec,
        depth_dpt: torch.Tensor,
        source: GazeSource,
        front: Drive,
        back: Drive,
        decomposer: Decomposer,
        clock: Clock,
        sinks: Sequence[Sink] = (),
        *,
        config: RuntimeConfig = RuntimeConfig(),
        calib: Calibration | None = None,
        align_fn: Callable[..., tuple[torch.Tensor, torch.Tensor]] = align_patterns,
        threaded: bool | None = None,
    ) -> None:
        if not isinstance(display, DisplaySpec):
            raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
        if not isinstance(config, RuntimeConfig):
            raise ValueError(f"config must be a RuntimeConfig, got {type(config).__name__}")
        check_depth(depth_dpt, display)  # an (H, W) map spanning the display's field
        if not bool(torch.isfinite(depth_dpt).all()) or bool((depth_dpt < 0).any()):
            raise ValueError("depth_dpt must be finite and >= 0 dpt everywhere")
        self.display = display
        self.planner = Planner(display, config.planner)
        self.depth_dpt = depth_dpt
        self.source = source
        self.clock = clock
        self.config = config
        self.calib = Calibration.identity() if calib is None else calib
        self.align_fn = align_fn
        self.sinks = list(sinks)
        self.period_s = 1.0 / display.front.refresh_hz
        self.monitors = {
            "front": DriveMonitor(front, clock, answer_timeout_s=self.period_s, stall_s=config.stall_s),
            "back": DriveMonitor(back, clock, answer_timeout_s=self.period_s, stall_s=config.stall_s),
        }
        if threaded is None:
            threaded = not isinstance(clock, VirtualClock)
        self.worker = DecompositionWorker(decomposer, threaded=threaded)
        # the gaze window, with the fusion strategy's temporal state (gazelayer.fusion.Fuser)
        self._gaze = config.planner.fusion.fuser(
            GazeWindow(
                config.smoothing_s,
                config.vergence_fresh_s,
                config.stale_s,
                accuracy_deg=config.accuracy_deg,
                ipd_m=config.ipd_m,
            )
        )
        self._scene_fused: Fused | None = None
        self._job_id = 0
        self._job: Job | None = None
        self._targets = {"front": None, "back": None}
        self._positions: dict[str, float | None] = {"front": None, "back": None}
        self._last_good: tuple[torch.Tensor, torch.Tensor] | None = None
        self._last_presented_job = -1
        self._reading_by_job: collections.OrderedDict[int, Reading | None] = collections.OrderedDict()
        self._vergence_used: float | None = None
        self._volume: ViewVolume | None = None
        self._mode: Mode | None = None
        self._source_kind: FocusSource | None = None
        self._latency = _Ring(config.latency_samples, 2)  # runtime, tracker (NaN: unknown)
        self._history = _Ring(config.history_frames, 7)  # frame, time, near, far, vergence, source, mode
        self.faults: collections.deque[FaultEvent] = collections.deque(maxlen=config.max_events)
        self.notes: collections.deque[str] = collections.deque(maxlen=config.max_events)
        self.counts: collections.Counter[str] = collections.Counter()
        self.frames = 0
        self._t0: float | None = None
        self._started = False
        self._closed = False

    # -- bookkeeping ------------------------------------------------------------------------
    def _note(self, counter: str, text: str) -> None:
        self.counts[counter] += 1
        if self.counts[counter] <= 3 or self.counts[counter] % 1000 == 0:
            self.notes.append(f"frame {self.frames}: {text} ({counter} x{self.counts[counter]})")

    def _faults(self, events: list[FaultEvent]) -> None:
        for e in events:
            self.faults.append(e)
            self.counts[f"drive_{e.kind.value}"] += 1

    def start(self) -> None:
        """Home both drives (non-blocking) and fix the vsync schedule; called by the first
        :meth:`step` if not before."""
        if self._started:
            return
        self._started = True
        self._t0 = self.clock.now()
        for mon in self.monitors.values():
            _, ev = mon.call("home", mon.drive.home)
            self._faults(ev)

    # -- stages ------------------------------------------------------------------------------
    def _read_tracker(self, now: float) -> None:
        try:
            for r in self.source.poll(now):
                self._gaze.push(r)
        except Exception as exc:
            self._note("tracker_errors", f"gaze source failed: {_brief(exc)}")

    def _scene_range(self) -> Fused:
        if self._scene_fused is None:
            self._scene_fused = self.planner.estimate(self.depth_dpt, None)
        return self._scene_fused

    def _estimate(self, now: float) -> tuple[Fused, Reading | None] | None:
        """The planner's estimate for this frame and the reading behind it (``None`` when the
        estimate covers the scene's range for want of a usable reading); ``None`` while starting
        up. The gaze is checked against the field once, by the planner (``Fused.outside_field``)."""
        reading = self._gaze.reading(now)
        if reading is None and not self._gaze and now - self._t0 < self.config.stale_s:
            return None  # starting up: give the tracker ``stale_s`` before falling back
        if reading is None:
            return self._scene_range(), None
        # the scene's range is computed once per scene (75 ms of CPU at 1440 px), not per frame
        fused = self.planner.estimate(self.depth_dpt, reading, scene_range=self._scene_range().estimate)
        if fused.outside_field:
            self._note(
                "gaze_outside_field", f"gaze {reading.gaze_rad} outside the field: covering the scene range"
            )
            return fused, None
        return fused, reading

    def _retarget(self, now: float, est: FocusEstimate, plan: Plan, reading: Reading | None) -> None:
        job = self._job
        volume, mode = plan.volume, plan.mode
        moved = (
            job is None
            or mode is not job.mode
            or abs(volume.near_dpt - job.volume.near_dpt) > self.config.retarget_dpt
            or abs(volume.far_dpt - job.volume.far_dpt) > self.config.retarget_dpt
            or (est.source is FocusSource.SCENE_RANGE) != (job.estimate.source is FocusSource.SCENE_RANGE)
        )
        if not moved:
            return
        last = self.worker.latest()
        self._job_id += 1
        self._job = Job(
            self._job_id,
            plan,
            est,
            now,
            reading.received_s if reading is not None else None,
            init=(last.front, last.back) if last is not None else None,
        )
        self._reading_by_job[self._job_id] = reading
        while len(self._reading_by_job) > 16:
            self._reading_by_job.popitem(last=False)
        self.worker.submit(self._job)
        for name, target in (("front", plan.front_dpt), ("back", plan.back_dpt)):
            self._targets[name] = target
            self._faults(self.monitors[name].move_to(target))

    def _read_drives(self) -> None:
        for name, mon in self.monitors.items():
            st, ev = mon.update()
            self._faults(ev)
            if st is not None:
                self._positions[name] = st.position_dpt

    def _blank(self) -> tuple[torch.Tensor, torch.Tensor]:
        dev = self.depth_dpt.device
        f, b = self.display.front.n_px, self.display.back.n_px
        return torch.ones(3, f, f, device=dev), torch.zeros(3, b, b, device=dev)

    def _present(self, index: int, t: float) -> PresentedFrame:
        p: Patterns | None = self.worker.latest()
        stale = False
        if p is None:
            front_img, back_img = self._last_good if self._last_good is not None else self._blank()
            mode, job_id, it = (self._mode or Mode.LAYERED), -1, 0
        else:
            mode, job_id, it = p.mode, p.job_id, p.count
        pos_f = (
            self._positions["front"] if self._positions["front"] is not None else (p.front_dpt if p else 0.0)
        )
        pos_b = self._positions["back"] if self._positions["back"] is not None else (p.back_dpt if p else 0.0)
        if p is not None:
            try:
                front_img, back_img = self.align_fn(p.front, p.back, pos_f, pos_b, self.calib)
                if not (bool(torch.isfinite(front_img).all()) and bool(torch.isfinite(back_img).all())):
                    raise FloatingPointError("aligned frame is not finite")
                lo = min(float(front_img.min()), float(back_img.min()))
                hi = max(float(front_img.max()), float(back_img.max()))
                if lo < 0 or hi > 1:
                    if lo < -1e-4 or hi > 1 + 1e-4:
                        self._note(
                            "clamped_frames", f"aligned values in [{lo:.4g}, {hi:.4g}] clamped to [0, 1]"
                        )
                    front_img, back_img = front_img.clamp(0, 1), back_img.clamp(0, 1)
                self._last_good = (front_img, back_img)
            except Exception as exc:
                stale = True
                self._note("stale_frames", f"presenting the last good frame: {_brief(exc)}")
                front_img, back_img = self._last_good if self._last_good is not None else self._blank()
            if not stale and p.job_id != self._last_presented_job:
                self._last_presented_job = p.job_id
                reading = self._reading_by_job.get(p.job_id)
                if reading is not None:
                    tracker = reading.tracker_delay_s
                    self._latency.push([t - reading.received_s, np.nan if tracker is None else tracker])
        return PresentedFrame(
            index, t, front_img, back_img, float(pos_f), float(pos_b), mode, job_id, it, stale
        )

    # -- the loop ------------------------------------------------------------------------------
    def step(self) -> PresentedFrame:
        """Run one frame and wait for the next vsync; returns the presented frame."""
        if self._closed:
            raise RuntimeError("runtime is closed")
        self.start()
        index = self.frames
        t_frame = self._t0 + index * self.period_s
        now = self.clock.now()
        if now > t_frame + self.period_s:  # fell behind: skip the missed vsyncs
            missed = int((now - t_frame) / self.period_s)
            self._note("missed_vsyncs", f"{missed} vsync(s) missed")
            self._t0 += missed * self.period_s
            t_frame += missed * self.period_s
        self._read_tracker(now)
        try:
            got = self._estimate(now)
            if got is None:
                raise _Waiting
            fused, reading = got
            plan = self.planner.plan(self.planner.target(fused))
            self._volume, self._mode = plan.volume, plan.mode
            self._vergence_used = None if reading is None else reading.vergence_dpt
            self._source_kind = fused.estimate.source
            self._retarget(now, fused.estimate, plan, reading)
        except _Waiting:
            pass
        except Exception as exc:
            self._note("focus_errors", f"focus stage failed, keeping the last target: {_brief(exc)}")
        self._read_drives()
        frame = self._present(index, max(now, t_frame))
        for sink in self.sinks:
            try:
                sink.write(frame)
            except Exception as exc:
                self._note("sink_errors", f"{type(sink).__name__} failed: {_brief(exc)}")
        vol = self._volume
        self._history.push(
            [
                index,
                frame.time_s,
                vol.near_dpt if vol else np.nan,
                vol.far_dpt if vol else np.nan,
                np.nan if self._vergence_used is None else self._vergence_used,
                np.nan if self._source_kind is None else _SOURCES.index(self._source_kind),
                np.nan if self._mode is None else _MODES.index(self._mode),
            ]
        )
        self.frames += 1
        if not self.worker.threaded:
            self.worker.step(self.config.iterations_per_frame)
        self.clock.sleep_until(self._t0 + self.frames * self.period_s)
        return frame

    def run(self, frames: int, on_frame: Callable[[PresentedFrame], None] | None = None) -> dict[str, Any]:
        """Run ``frames`` frames (calling ``on_frame`` after each), then return :meth:`report`."""
        if not (isinstance(frames, int) and frames >= 0):
            raise ValueError(f"frames must be an int >= 0, got {frames!r}")
        for _ in range(frames):
            f = self.step()
            if on_frame is not None:
                on_frame(f)
        return self.report()

    def close(self) -> None:
        """Stop the worker, close sinks, source and drives (errors are noted, not raised)."""
        if self._closed:
            return
        self._closed = True
        self.worker.close()
        for thing in (*self.sinks, self.source, *(m.drive for m in self.monitors.values())):
            try:
                thing.close()
            except Exception as exc:
                self.notes.append(f"closing {type(thing).__name__}: {_brief(exc)}")

    def __enter__(self) -> Runtime:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- reports -------------------------------------------------------------------------------
    def latencies_ms(self) -> np.ndarray:
        """Runtime latencies kept so far (a sample's arrival -> the first presented frame of the job
        it started), in ms."""
        return self._latency.rows()[:, 0] * 1e3

    def tracker_delays_ms(self) -> np.ndarray:
        """The tracker's own delays (sample timestamp -> arrival) of the same samples, in ms (NaN
        where the source's clock is not synchronised)."""
        return self._latency.rows()[:, 1] * 1e3

    def history(self) -> np.ndarray:
        """``(n, 7)`` rows ``frame, time_s, near_dpt, far_dpt, vergence_dpt, source, mode`` (NaN =
        unknown; ``source`` indexes ``list(FocusSource)``, ``mode`` ``list(Mode)``: the mode of the
        plan targeted at that frame)."""
        return self._history.rows()

    def focus_sources(self) -> list[FocusSource | None]:
        """The focus estimate's source per kept frame (``None`` before the first estimate)."""
        return [None if not np.isfinite(c) else _SOURCES[int(c)] for c in self._history.rows()[:, 5]]

    def report(self, per_frame_up_to: int = 3600) -> dict[str, Any]:
        """The run's summary with exactly the keys of ``gazelayer run --json``.

        ``volumes_dpt`` / ``vergence_dpt`` / ``focus_source`` / ``mode`` hold one entry per presented frame for
        runs of up to ``per_frame_up_to`` frames, else one per second. ``latency_ms``: ``median`` /
        ``p99`` of the runtime's part (arrival -> presented), ``tracker_*`` of the tracker's own
        delay (timestamp -> arrival) and ``total_*`` of their sum, ``None`` without time sync."""
        lat = self.latencies_ms()
        trk = self.tracker_delays_ms()
        both = np.isfinite(trk)
        h = self.history()
        if len(h) > per_frame_up_to:
            sec = np.floor((h[:, 1] - h[0, 1]) + 1e-9)
            keep = np.concatenate([[True], sec[1:] != sec[:-1]])
            h = h[keep]
        st = self.source.stats
        return {
            "frames": self.frames,
            "decompositions": self.worker.finished,
            "samples": {
                "received": st.received,
                "accepted": st.accepted,
                "without_vergence": st.without_vergence,
                "dropped": st.dropped,
                "low_confidence": st.low_confidence,
                "late": st.late,
                "reordered": st.reordered,
                "garbage": st.garbage,
            },
            "latency_ms": {
                **_stats(lat, ""),
                **_stats(trk[both], "tracker_"),
                **_stats(lat[both] + trk[both], "total_"),
            },
            "drive_faults": [e.to_dict() for e in self.faults if e.kind is not FaultKind.RECOVERED],
            "volumes_dpt": [[float(r[2]), float(r[3])] if np.isfinite(r[2]) else None for r in h],
            "vergence_dpt": [float(r[4]) if np.isfinite(r[4]) else None for r in h],
            "focus_source": [_SOURCES[int(r[5])].value if np.isfinite(r[5]) else None for r in h],
            "mode": [_MODES[int(r[6])].value if np.isfinite(r[6]) else None for r in h],
        }

    def status_line(self) -> str:
        """One line: volume, mode, drive positions, iteration, latency."""
        vol = self._volume
        p = self.worker.latest()
        lat = self.latencies_ms()
        pos = " ".join(f"{n} {v:.2f}" if v is not None else f"{n} ?" for n, v in self._positions.items())
        return (
            f"frame {self.frames} | volume "
            + (f"{vol.far_dpt:.2f}-{vol.near_dpt:.2f} dpt" if vol else "-")
            + f" | {self._mode.value if self._mode else '-'} | drives {pos} dpt"
            + f" | job {p.job_id if p else '-'} step {p.count if p else 0}"
            + (f" | latency {lat[-1]:.0f} ms" if lat.size else "")
        )

    def summary_lines(self) -> list[str]:
        """Human-readable final summary, including every kind of trouble met."""
        r = self.report()
        lat = r["latency_ms"]
        st = self.source.stats
        lines = [
            f"frames presented: {r['frames']}",
            f"decompositions finished: {r['decompositions']} (superseded {self.worker.superseded}, failed {self.worker.failed})",
            f"samples: received {st.received}, accepted {st.accepted} ({st.without_vergence} without vergence, "
            f"{st.reordered} put back in order), dropped {st.dropped} (lost {st.lost}, low confidence "
            f"{st.low_confidence}, late {st.late}), garbage {st.garbage}",
            "latency sample arrival -> presented pattern (runtime): " + _ms(lat, ""),
            "latency sample timestamp -> arrival (tracker): "
            + (
                _ms(lat, "tracker_") if lat["tracker_median"] is not None else "n/a (clocks not synchronised)"
            ),
        ]
        if lat["total_median"] is not None:
            lines.append("latency total: " + _ms(lat, "total_"))
        for e in self.faults:
            lines.append(f"drive {e.drive}: {e.kind.value} at {e.time_s:.3f} s: {e.detail}")
        troubles = {k: v for k, v in self.counts.items() if not k.startswith("drive_")}
        if troubles:
            lines.append(
                "kept running through: " + ", ".join(f"{k} {v}" for k, v in sorted(troubles.items()))
            )
        lines.extend(self.notes)
        lines.extend(f"decomposition: {e}" for e in self.worker.errors)
        return lines
