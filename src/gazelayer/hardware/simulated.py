"""A simulated layer drive with the prototype's timing and injectable faults (paper Sec. 4).

Motion is planned exactly (no integration error): a time-optimal, acceleration-limited
trapezoidal profile along the rail (linear in the panel's distance from the lens), rest to rest,
re-planned from the current position and velocity when a new target arrives. Everything is a
function of an injected :class:`~gazelayer.hardware.clock.Clock`, so with a virtual clock a test
runs faster than real time and is exactly reproducible.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from gazelayer.checks import real_number
from gazelayer.hardware.clock import Clock
from gazelayer.hardware.drive import DriveSpec, DriveState, DriveTimeout

__all__ = ["SimFaultKind", "SimFault", "Segment", "plan_move", "SimulatedDrive"]


class SimFaultKind(enum.Enum):
    """Faults a :class:`SimulatedDrive` can play."""

    STALL = "stall"
    """The carriage is blocked: it stops where it is (position reports freeze) for the duration,
    then resumes towards its target."""
    TIMEOUT = "timeout"
    """The drive does not answer (every call raises :class:`DriveTimeout`) for the duration;
    the motor keeps executing its last command."""
    LOST_STEPS = "lost_steps"
    """At the fault's time the carriage slips by ``steps`` microsteps that the count does not
    see; homing discovers (and reports) them."""


@dataclass(frozen=True)
class SimFault:
    """One scheduled fault: ``kind`` starting at ``at_s`` (s, drive clock) for ``duration_s``
    (s; ignored for lost steps); ``steps`` microsteps for LOST_STEPS (sign: towards the near
    limit)."""

    kind: SimFaultKind
    at_s: float
    duration_s: float = math.inf
    steps: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.kind, SimFaultKind):
            raise ValueError(f"kind must be a SimFaultKind, got {self.kind!r}")
        real_number("at_s", self.at_s)
        if not (self.duration_s > 0):
            raise ValueError(f"duration_s must be > 0, got {self.duration_s!r}")
        if self.kind is SimFaultKind.LOST_STEPS and not (isinstance(self.steps, int) and self.steps != 0):
            raise ValueError(f"LOST_STEPS needs a non-zero int steps, got {self.steps!r}")


@dataclass(frozen=True)
class Segment:
    """Constant acceleration ``a`` (m/s^2) from ``(t0, x0, v0)`` until ``t1`` (s, m, m/s)."""

    t0: float
    x0: float
    v0: float
    a: float
    t1: float

    def at(self, t: float) -> tuple[float, float]:
        """Position (m) and velocity (m/s) at ``t`` (clipped to the segment)."""
        dt = min(max(t - self.t0, 0.0), self.t1 - self.t0)
        return self.x0 + self.v0 * dt + 0.5 * self.a * dt * dt, self.v0 + self.a * dt


def plan_move(t: float, x: float, v: float, target: float, v_max: float, a_max: float) -> list[Segment]:
    """Time-optimal rest-to-rest profile from position ``x`` (m) moving at ``v`` (m/s) at time
    ``t`` (s) to ``target`` (m), with speed limit ``v_max`` (m/s) and acceleration limit
    ``a_max`` (m/s^2): brake first if moving away or too fast to stop in time, then accelerate,
    cruise if the peak speed would exceed ``v_max``, decelerate. The last segment rests at
    ``target`` forever."""
    segs: list[Segment] = []
    eps = 1e-12
    for _ in range(3):  # at most: brake, then a fresh move from rest
        d = target - x
        if abs(d) <= eps and abs(v) <= eps:
            break
        s = math.copysign(1.0, d) if abs(d) > eps else -math.copysign(1.0, v)
        vs = v * s
        if vs < -eps or (vs > eps and vs * vs / (2 * a_max) > abs(d) + 1e-12):
            tb = abs(v) / a_max
            seg = Segment(t, x, v, -math.copysign(a_max, v), t + tb)
            segs.append(seg)
            x, v, t = seg.at(seg.t1)[0], 0.0, seg.t1
            continue
        vs = max(vs, 0.0)
        dist = abs(d)
        vp = math.sqrt((2 * a_max * dist + vs * vs) / 2)
        if vp <= v_max:
            t1, tc, t2 = (vp - vs) / a_max, 0.0, vp / a_max
            vc = vp
        else:
            vc = v_max
            t1 = max(0.0, (v_max - vs) / a_max)
            t2 = v_max / a_max
            dc = dist - (v_max * v_max - vs * vs) / (2 * a_max) - v_max * v_max / (2 * a_max)
            tc = max(0.0, dc / v_max)
        seg = Segment(t, x, vs * s, s * a_max, t + t1)
        segs.append(seg)
        t = seg.t1
        x = seg.at(t)[0]
        if tc > 0:
            seg = Segment(t, x, s * vc, 0.0, t + tc)
            segs.append(seg)
            t = seg.t1
            x = seg.at(t)[0]
        segs.append(Segment(t, x, s * vc, -s * a_max, t + t2))
        t += t2
        break
    segs.append(Segment(t, target, 0.0, 0.0, math.inf))
    return segs


class SimulatedDrive:
    """A simulated layer drive (satisfies :class:`~gazelayer.hardware.drive.Drive`).

    Starts unhomed with the carriage at ``start_dpt``; :meth:`home` runs it back to the endstop
    at the homing speed (``spec.homing_speed_fraction`` of the maximum), zeroes the count (a
    count that was off is reported in :attr:`DriveState.lost_steps`) and then takes up any
    target given meanwhile. Moves follow :func:`plan_move` with ``spec``'s speed and
    acceleration, so a full-range move takes ``spec.travel_time_s``.

    Args:
        spec: mechanics.
        clock: time source (real or virtual).
        name: drive name in reports.
        faults: scheduled :class:`SimFault`\\ s.
        start_dpt: where the carriage sits before homing (dpt); the middle of the range by default.
        microsteps_per_m: resolution of the count (for lost steps), microsteps per metre.
    """

    def __init__(
        self,
        spec: DriveSpec,
        clock: Clock,
        *,
        name: str = "drive",
        faults: tuple[SimFault, ...] = (),
        start_dpt: float | None = None,
        microsteps_per_m: float = 2.0e5,
    ) -> None:
        if not isinstance(spec, DriveSpec):
            raise ValueError(f"spec must be a DriveSpec, got {type(spec).__name__}")
        self.spec = spec
        self.clock = clock
        self.name = str(name)
        self.faults = tuple(faults)
        for f in self.faults:
            if not isinstance(f, SimFault):
                raise ValueError(f"faults must be SimFault instances, got {f!r}")
        self.microsteps_per_m = real_number("microsteps_per_m", microsteps_per_m, positive=True)
        x0 = spec.range_m / 2 if start_dpt is None else spec.rail_m(start_dpt)
        t = clock.now()
        self._segs = [Segment(t, x0, 0.0, 0.0, math.inf)]
        self._target = x0
        self._pending: float | None = None
        self._homed = False
        self._homing_until: float | None = None
        self._slip = 0.0  # true position = counted position - slip (m)
        self._lost_steps = 0
        self._t = t
        self._done: set[int] = set()  # indices of fault start/end transitions already applied
        self._stalled_until: float | None = None

    # -- motion bookkeeping -------------------------------------------------------------
    def _eval(self, t: float) -> tuple[float, float]:
        for seg in reversed(self._segs):
            if t >= seg.t0:
                return seg.at(t)
        return self._segs[0].at(t)

    def _replan(self, t: float, target: float) -> None:
        x, v = self._eval(t)
        self._segs = plan_move(t, x, v, target, self.spec.max_speed_m_s, self.spec.max_accel_m_s2)

    def _transitions(self) -> list[tuple[float, int, str]]:
        out = []
        for i, f in enumerate(self.faults):
            if f.kind is SimFaultKind.STALL:
                out.append((f.at_s, 2 * i, "stall_start"))
                if math.isfinite(f.duration_s):
                    out.append((f.at_s + f.duration_s, 2 * i + 1, "stall_end"))
            elif f.kind is SimFaultKind.LOST_STEPS:
                out.append((f.at_s, 2 * i, "slip"))
        if self._homing_until is not None:
            out.append((self._homing_until, -1, "homed"))
        return sorted(out)

    def _advance(self, now: float) -> None:
        """Apply every event (fault starts/ends, homing end) up to ``now``, in time order."""
        while True:
            pending = [
                (t, i, k) for t, i, k in self._transitions() if t <= now and (i not in self._done or i == -1)
            ]
            if not pending:
                break
            t, i, kind = pending[0]
            if kind == "homed":
                self._finish_homing(t)
                continue
            self._done.add(i)
            f = self.faults[i // 2]
            if kind == "stall_start":
                x, _ = self._eval(t)
                self._segs = [Segment(t, x, 0.0, 0.0, math.inf)]
                self._stalled_until = t + f.duration_s
                if self._homing_until is not None:
                    self._homing_until = math.inf  # homing cannot finish while blocked
            elif kind == "stall_end":
                self._stalled_until = None
                if self._homing_until is not None:
                    self._start_homing(t)
                else:
                    self._replan(t, self._target)
            elif kind == "slip":
                self._slip += f.steps / self.microsteps_per_m
        self._t = max(self._t, now)

    def _stalled(self, t: float) -> bool:
        return self._stalled_until is not None and t < self._stalled_until

    def _start_homing(self, t: float) -> None:
        x_count, _ = self._eval(t)
        x_true = x_count - self._slip
        speed = self.spec.homing_speed_fraction * self.spec.max_speed_m_s
        dur = max(0.0, x_true) / speed
        self._segs = [
            Segment(t, x_count, -speed, 0.0, t + dur),
            Segment(t + dur, x_count - speed * dur, 0.0, 0.0, math.inf),
        ]
        self._homing_until = t + dur

    def _finish_homing(self, t: float) -> None:
        x_count_at_stop, _ = self._eval(t)
        self._lost_steps = round(x_count_at_stop * self.microsteps_per_m)
        self._slip = 0.0
        self._segs = [Segment(t, 0.0, 0.0, 0.0, math.inf)]
        self._homing_until = None
        self._homed = True
        self._target = 0.0
        if self._pending is not None:
            self._target = self._pending
            self._pending = None
            self._replan(t, self._target)

    def _check_answering(self, now: float, what: str) -> None:
        for f in self.faults:
            if f.kind is SimFaultKind.TIMEOUT and f.at_s <= now < f.at_s + f.duration_s:
                raise DriveTimeout(f"{self.name}: no answer to {what} (simulated timeout)")

    # -- the Drive interface ------------------------------------------------------------
    def move_to(self, image_dpt: float) -> None:
        x = self.spec.rail_m(image_dpt)
        now = self.clock.now()
        self._advance(now)
        self._check_answering(now, "move_to")
        if self._homing_until is not None or not self._homed:
            self._pending = x
            return
        self._target = x
        if not self._stalled(now):
            self._replan(now, x)

    def home(self) -> None:
        now = self.clock.now()
        self._advance(now)
        self._check_answering(now, "home")
        self._homed = False
        if self._stalled(now):
            self._homing_until = math.inf
        else:
            self._start_homing(now)

    def state(self) -> DriveState:
        now = self.clock.now()
        self._advance(now)
        self._check_answering(now, "state")
        x, v = self._eval(now)
        homing = self._homing_until is not None
        target = self._pending if (homing and self._pending is not None) else self._target
        moving = homing or abs(v) > 0 or abs(x - self._target) > 1e-12
        return DriveState(
            position_dpt=self.spec.image_dpt(x),
            target_dpt=self.spec.image_dpt(target),
            moving=bool(moving),
            homed=self._homed,
            homing=homing,
            lost_steps=self._lost_steps,
        )

    def true_position_dpt(self) -> float:
        """Where the carriage physically is (dpt) -- differs from the report after lost steps."""
        now = self.clock.now()
        self._advance(now)
        x, _ = self._eval(now)
        return self.spec.image_dpt(x - self._slip)

    def close(self) -> None:
        pass
