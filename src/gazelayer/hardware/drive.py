"""The layer-drive interface, its mechanics and a watchdog (paper Sec. 4).

A drive moves one panel along its rail behind the magnifier. Commands and reports are in the
panel's virtual-image distance (dpt); mechanically the rail is linear in the panel's distance
``s`` from the lens (m), ``s = 1 / (D + 1/f)`` (:func:`gazelayer.optics.panel_m_from_image_dpt`).
Rail coordinate ``x = s_home - s`` (m): 0 at the endstop (the far limit, where homing ends, as
the prototype's actuators move "backward ... until the endstops are triggered"), growing towards
the near limit.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from gazelayer.checks import real_number
from gazelayer.hardware.clock import Clock
from gazelayer.optics import DisplaySpec, panel_m_from_image_dpt

__all__ = [
    "DriveError",
    "DriveTimeout",
    "FaultKind",
    "FaultEvent",
    "DriveSpec",
    "DriveState",
    "Drive",
    "DriveMonitor",
]


class DriveError(RuntimeError):
    """A drive failed (base class)."""


class DriveTimeout(DriveError):
    """A drive did not answer in time."""


class FaultKind(enum.Enum):
    """Drive faults the runtime reports."""

    TIMEOUT = "timeout"
    """The drive stopped answering (or answered later than allowed)."""
    STALL = "stall"
    """The drive should be moving but its position does not change."""
    LOST_STEPS = "lost_steps"
    """Homing found the counted position off the endstop."""
    ERROR = "error"
    """The drive reported an error."""
    RECOVERED = "recovered"
    """A previous timeout or stall ended."""


@dataclass(frozen=True)
class FaultEvent:
    """One reported drive fault: which drive, what, when (s, runtime clock), details."""

    drive: str
    kind: FaultKind
    time_s: float
    detail: str = ""

    def to_dict(self) -> dict:
        return {"drive": self.drive, "kind": self.kind.value, "time_s": self.time_s, "detail": self.detail}


@dataclass(frozen=True)
class DriveSpec:
    """Mechanics of one layer's drive.

    Attributes:
        near_limit_dpt: nearest reachable virtual image (dpt).
        far_limit_dpt: farthest reachable virtual image (dpt), the endstop.
        magnifier_f_m: magnifier focal length (m).
        travel_time_s: time for a move across the whole range, from rest to rest (s); the
            prototype's actuators take about one second.
        accel_fraction: fraction of ``travel_time_s`` spent accelerating (and as much
            decelerating) on a full-range move, in (0, 0.5]; 0.5 is a triangular profile.
        homing_speed_fraction: homing speed as a fraction of the maximum speed, in (0, 1].
    """

    near_limit_dpt: float = 5.0
    far_limit_dpt: float = 0.0
    magnifier_f_m: float = 0.07
    travel_time_s: float = 1.0
    accel_fraction: float = 0.2
    homing_speed_fraction: float = 0.5

    def __post_init__(self) -> None:
        near = real_number("near_limit_dpt", self.near_limit_dpt)
        far = real_number("far_limit_dpt", self.far_limit_dpt)
        if not 0 <= far < near:
            raise ValueError(f"need 0 <= far_limit_dpt < near_limit_dpt, got {far}, {near}")
        real_number("magnifier_f_m", self.magnifier_f_m, positive=True)
        real_number("travel_time_s", self.travel_time_s, positive=True)
        if not 0 < real_number("accel_fraction", self.accel_fraction) <= 0.5:
            raise ValueError(f"accel_fraction must lie in (0, 0.5], got {self.accel_fraction!r}")
        if not 0 < real_number("homing_speed_fraction", self.homing_speed_fraction) <= 1:
            raise ValueError(f"homing_speed_fraction must lie in (0, 1], got {self.homing_speed_fraction!r}")

    @classmethod
    def from_display(cls, display: DisplaySpec, **kwargs) -> DriveSpec:
        """The drive of a :class:`~gazelayer.optics.DisplaySpec` (its range, lens and travel time)."""
        return cls(
            display.near_limit_dpt,
            display.far_limit_dpt,
            display.magnifier_f_m,
            display.travel_time_s,
            **kwargs,
        )

    @functools.cached_property
    def home_panel_m(self) -> float:
        """Panel distance from the lens at the endstop (m)."""
        return float(panel_m_from_image_dpt(self.far_limit_dpt, self.magnifier_f_m))

    @functools.cached_property
    def range_m(self) -> float:
        """Length of the rail between the limits (m)."""
        return self.home_panel_m - float(panel_m_from_image_dpt(self.near_limit_dpt, self.magnifier_f_m))

    @property
    def max_speed_m_s(self) -> float:
        """Cruise speed (m/s) of the trapezoidal profile that crosses the range in ``travel_time_s``."""
        return self.range_m / (self.travel_time_s * (1 - self.accel_fraction))

    @property
    def max_accel_m_s2(self) -> float:
        """Acceleration (m/s^2) of that profile."""
        return self.max_speed_m_s / (self.accel_fraction * self.travel_time_s)

    def check_dpt(self, image_dpt: float, name: str = "image_dpt") -> float:
        """``image_dpt`` if it lies in the reachable range (1e-9 dpt slack), else ``ValueError``."""
        d = real_number(name, image_dpt)
        if not self.far_limit_dpt - 1e-9 <= d <= self.near_limit_dpt + 1e-9:
            raise ValueError(
                f"{name} = {d} dpt lies outside the drive's range [{self.far_limit_dpt}, {self.near_limit_dpt}] dpt"
            )
        return min(max(d, self.far_limit_dpt), self.near_limit_dpt)

    def rail_m(self, image_dpt: float) -> float:
        """Rail coordinate ``x`` (m from the endstop) of a virtual image at ``image_dpt``."""
        d = self.check_dpt(image_dpt)
        # the magnifier relation of optics.panel_m_from_image_dpt, in scalar arithmetic (this
        # runs several times per frame)
        return self.home_panel_m - 1.0 / (d + 1.0 / self.magnifier_f_m)

    def image_dpt(self, rail_m: float) -> float:
        """Virtual-image distance (dpt) of the panel at rail coordinate ``rail_m`` (clipped to the
        rail)."""
        x = min(max(real_number("rail_m", rail_m), 0.0), self.range_m)
        # optics.image_dpt_from_panel_m in scalar arithmetic, clipped against rounding
        d = 1.0 / (self.home_panel_m - x) - 1.0 / self.magnifier_f_m
        return min(max(d, self.far_limit_dpt), self.near_limit_dpt)


@dataclass(frozen=True)
class DriveState:
    """One status report of a drive.

    Attributes:
        position_dpt: where the drive says the panel's virtual image is now (dpt).
        target_dpt: where it is going (dpt).
        moving: the panel is moving (or homing).
        homed: the position is referenced to the endstop.
        homing: homing is in progress.
        lost_steps: microsteps by which the count was off at the last homing (0 if none).
    """

    position_dpt: float
    target_dpt: float
    moving: bool
    homed: bool
    homing: bool = False
    lost_steps: int = 0


@runtime_checkable
class Drive(Protocol):
    """A layer's drive: move to a virtual-image distance, report position and motion, home
    against the endstop. Every call returns promptly; a drive that does not answer raises
    :class:`DriveTimeout`, other failures :class:`DriveError`."""

    name: str
    spec: DriveSpec

    def move_to(self, image_dpt: float) -> None:
        """Start moving towards ``image_dpt`` (dpt, inside ``spec``'s range); returns at once.
        Before homing has finished the target is kept and taken up afterwards."""
        ...

    def state(self) -> DriveState:
        """Read position, target, motion and homing state."""
        ...

    def home(self) -> None:
        """Start homing against the endstop; returns at once."""
        ...

    def close(self) -> None: ...


class DriveMonitor:
    """Watchdog around a :class:`Drive`, polled once per frame.

    Reports (as :class:`FaultEvent`, once per episode, plus a ``RECOVERED`` event when it ends):
    a drive that raises or answers later than ``answer_timeout_s`` (TIMEOUT, so a dead drive is
    caught in the frame it first fails), one that should move but whose position has not changed
    by ``stall_tol_dpt`` for ``stall_s`` (STALL), lost steps found at homing (LOST_STEPS), other
    errors (ERROR). :attr:`last_good` keeps the last state read, so the presenter keeps aligning
    for the last known position.

    Args:
        drive: the drive.
        clock: the runtime's clock.
        answer_timeout_s: longest acceptable call (s), normally one frame period.
        stall_s: time without progress that counts as a stall (s).
        stall_tol_dpt: position change (dpt) that counts as progress.
        wall_timer: measures call durations (s); by default the run's own clock
            (``clock.now``), so a virtual clock -- which does not move during a call -- gives no
            false timeouts when the computer is busy, and a real clock measures real time.
    """

    def __init__(
        self,
        drive: Drive,
        clock: Clock,
        *,
        answer_timeout_s: float = 1 / 60,
        stall_s: float = 0.1,
        stall_tol_dpt: float = 1e-4,
        wall_timer: Callable[[], float] | None = None,
    ) -> None:
        self.drive = drive
        self.clock = clock
        self.answer_timeout_s = real_number("answer_timeout_s", answer_timeout_s, positive=True)
        self.stall_s = real_number("stall_s", stall_s, positive=True)
        self.stall_tol_dpt = real_number("stall_tol_dpt", stall_tol_dpt, positive=True)
        self._timer = clock.now if wall_timer is None else wall_timer
        self.last_good: DriveState | None = None
        self.responding = True
        self.stalled = False
        self._progress_pos: float | None = None
        self._progress_t = 0.0
        self._lost_reported = 0

    def _event(self, kind: FaultKind, detail: str) -> FaultEvent:
        return FaultEvent(self.drive.name, kind, self.clock.now(), detail)

    def call(self, what: str, fn, *args):
        """Run one drive call under the watchdog: ``(result or None, events)``."""
        events: list[FaultEvent] = []
        t0 = self._timer()
        try:
            out = fn(*args)
        except DriveTimeout as exc:
            if self.responding:
                events.append(self._event(FaultKind.TIMEOUT, f"{what}: {exc}"))
            self.responding = False
            return None, events
        except (DriveError, OSError) as exc:
            if self.responding:
                events.append(self._event(FaultKind.ERROR, f"{what}: {exc}"))
            self.responding = False
            return None, events
        took = self._timer() - t0
        if took > self.answer_timeout_s:
            if self.responding:
                events.append(self._event(FaultKind.TIMEOUT, f"{what} took {took * 1e3:.1f} ms"))
            self.responding = False
            return out, events
        if not self.responding:
            events.append(self._event(FaultKind.RECOVERED, f"{what} answered again"))
            self.responding = True
        return out, events

    def move_to(self, image_dpt: float) -> list[FaultEvent]:
        """Command a move under the watchdog; the fault events it raised."""
        _, events = self.call("move_to", self.drive.move_to, image_dpt)
        return events

    def update(self) -> tuple[DriveState | None, list[FaultEvent]]:
        """Read the drive's state under the watchdog and check for stalls and lost steps.

        Returns ``(state, events)``; ``state`` is the last good one when the drive did not
        answer (``None`` before any answer)."""
        st, events = self.call("state", self.drive.state)
        if st is None:
            return self.last_good, events
        now = self.clock.now()
        if st.lost_steps != self._lost_reported:
            self._lost_reported = st.lost_steps
            if st.lost_steps:
                events.append(
                    self._event(FaultKind.LOST_STEPS, f"homing found the count off by {st.lost_steps} steps")
                )
        should_move = (
            st.moving and not st.homing and abs(st.target_dpt - st.position_dpt) > self.stall_tol_dpt
        )
        if (
            self._progress_pos is None
            or abs(st.position_dpt - self._progress_pos) > self.stall_tol_dpt
            or not should_move
        ):
            self._progress_pos, self._progress_t = st.position_dpt, now
            if self.stalled:
                self.stalled = False
                events.append(self._event(FaultKind.RECOVERED, f"moving again at {st.position_dpt:.3f} dpt"))
        elif not self.stalled and now - self._progress_t >= self.stall_s:
            self.stalled = True
            events.append(
                self._event(
                    FaultKind.STALL,
                    f"no progress for {now - self._progress_t:.3f} s at {st.position_dpt:.3f} dpt (target {st.target_dpt:.3f} dpt)",
                )
            )
        self.last_good = st
        return st, events
