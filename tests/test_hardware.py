"""Drives: mechanics, the simulated drive and its faults, the watchdog, the Pololu Tic bytes."""

from __future__ import annotations

import math

import pytest
from ticlib import TicSerial

from gazelayer.hardware import (
    DriveMonitor,
    DriveSpec,
    FaultKind,
    SimFault,
    SimFaultKind,
    SimulatedDrive,
    TicDrive,
    VirtualClock,
    plan_move,
)
from gazelayer.optics import image_dpt_from_panel_m, panel_m_from_image_dpt, prototype


def settle(drive, clock, dt=1e-3, limit_s=10.0):
    t0 = clock.now()
    while drive.state().moving:
        clock.advance(dt)
        assert clock.now() - t0 < limit_s, "drive never settled"
    return clock.now() - t0


class TestDriveSpec:
    def test_conversions_match_optics(self):
        spec = DriveSpec()
        for d in (0.0, 0.7, 2.5, 5.0):
            x = spec.rail_m(d)
            assert x == pytest.approx(spec.home_panel_m - panel_m_from_image_dpt(d, 0.07), abs=1e-15)
            assert spec.image_dpt(x) == pytest.approx(
                float(image_dpt_from_panel_m(spec.home_panel_m - x)), abs=1e-9
            )
        assert spec.range_m == pytest.approx(0.07 - 1 / (5 + 1 / 0.07))

    def test_profile_matches_travel_time(self):
        spec = DriveSpec(travel_time_s=1.0, accel_fraction=0.2)
        segs = plan_move(0.0, 0.0, 0.0, spec.range_m, spec.max_speed_m_s, spec.max_accel_m_s2)
        assert segs[-1].t0 == pytest.approx(1.0)
        assert segs[-1].x0 == spec.range_m and segs[-1].v0 == 0.0

    def test_short_move_is_triangular(self):
        a, d = 2.0, 0.01
        segs = plan_move(0.0, 0.0, 0.0, d, 10.0, a)
        assert segs[-1].t0 == pytest.approx(2 * math.sqrt(d / a))
        assert max(abs(s.at(s.t1)[1]) for s in segs[:-1]) == pytest.approx(math.sqrt(a * d))

    def test_reversal_brakes_first(self):
        segs = plan_move(0.0, 0.005, 0.05, 0.0, 0.1, 1.0)
        assert segs[0].a == -1.0 and segs[0].t1 == pytest.approx(0.05)  # brake to rest
        x_end, v_end = segs[-2].at(segs[-2].t1)
        assert x_end == pytest.approx(0.0, abs=1e-12) and v_end == pytest.approx(0.0, abs=1e-12)
        # accelerations never exceed the limit, speed never exceeds the cap
        assert all(abs(s.a) <= 1.0 and abs(s.at(s.t1)[1]) <= 0.1 + 1e-12 for s in segs[:-1])

    @pytest.mark.parametrize(
        "kw",
        [
            dict(near_limit_dpt=-1.0),
            dict(far_limit_dpt=6.0),
            dict(travel_time_s=0.0),
            dict(accel_fraction=0.7),
            dict(magnifier_f_m=float("nan")),
        ],
    )
    def test_invalid(self, kw):
        with pytest.raises(ValueError):
            DriveSpec(**kw)

    def test_out_of_range_target(self):
        with pytest.raises(ValueError, match="image_dpt"):
            DriveSpec().rail_m(6.0)

    def test_from_display(self):
        spec = DriveSpec.from_display(prototype())
        assert (spec.near_limit_dpt, spec.far_limit_dpt, spec.travel_time_s) == (5.0, 0.0, 1.0)


class TestSimulatedDrive:
    def test_homing_then_pending_target(self):
        clock = VirtualClock()
        d = SimulatedDrive(DriveSpec(), clock, start_dpt=3.0)
        assert not d.state().homed
        d.home()
        d.move_to(2.0)  # given while homing: taken up afterwards
        st = d.state()
        assert st.homing and st.moving and st.target_dpt == pytest.approx(2.0)
        settle(d, clock)
        st = d.state()
        assert st.homed and st.position_dpt == pytest.approx(2.0) and st.lost_steps == 0

    def test_full_range_takes_travel_time(self):
        clock = VirtualClock()
        d = SimulatedDrive(DriveSpec(travel_time_s=1.0), clock, start_dpt=0.0)
        d.home()
        settle(d, clock)
        d.move_to(5.0)
        assert settle(d, clock) == pytest.approx(1.0, abs=2e-3)
        assert d.state().position_dpt == pytest.approx(5.0)

    def test_positions_are_monotone_along_a_move(self):
        clock = VirtualClock()
        d = SimulatedDrive(DriveSpec(), clock, start_dpt=0.0)
        d.home()
        settle(d, clock)
        d.move_to(4.0)
        pos = []
        for _ in range(70):
            clock.advance(1 / 60)
            pos.append(d.state().position_dpt)
        assert all(b >= a for a, b in zip(pos, pos[1:])) and pos[-1] == pytest.approx(4.0)

    def test_stall_freezes_then_resumes(self):
        clock = VirtualClock()
        d = SimulatedDrive(
            DriveSpec(), clock, start_dpt=0.0, faults=(SimFault(SimFaultKind.STALL, 1.0, 0.5),)
        )
        d.home()
        settle(d, clock)
        clock.sleep_until(0.9)
        d.move_to(5.0)
        clock.sleep_until(1.1)
        p1 = d.state().position_dpt
        clock.sleep_until(1.4)
        st = d.state()
        assert st.position_dpt == p1 and st.moving
        clock.sleep_until(3.0)
        assert d.state().position_dpt == pytest.approx(5.0)

    def test_lost_steps_found_at_homing(self):
        clock = VirtualClock()
        d = SimulatedDrive(
            DriveSpec(),
            clock,
            start_dpt=0.0,
            microsteps_per_m=1e5,
            faults=(SimFault(SimFaultKind.LOST_STEPS, 0.5, steps=40),),
        )
        d.home()
        settle(d, clock)
        d.move_to(3.0)
        clock.advance(2.0)
        assert d.state().position_dpt == pytest.approx(3.0)
        assert d.true_position_dpt() < 3.0  # the carriage slipped back
        d.home()
        settle(d, clock)
        assert d.state().lost_steps == 40

    def test_invalid(self):
        with pytest.raises(ValueError, match="spec"):
            SimulatedDrive("spec", VirtualClock())
        with pytest.raises(ValueError):
            SimFault(SimFaultKind.LOST_STEPS, 1.0)
        d = SimulatedDrive(DriveSpec(), VirtualClock())
        with pytest.raises(ValueError, match="image_dpt"):
            d.move_to(-1.0)


def _still() -> float:
    """A wall timer that does not move: a call's duration is 0, so a call that takes long on a
    loaded machine is never a TIMEOUT (the tests that want one give their own ticks)."""
    return 0.0


class TestDriveMonitor:
    def _homed(self, faults=()):
        clock = VirtualClock()
        d = SimulatedDrive(DriveSpec(), clock, name="back", start_dpt=0.0, faults=faults)
        d.home()
        settle(d, clock)
        return clock, d

    def test_timeout_detected_within_one_frame(self):
        clock, d = self._homed(faults=(SimFault(SimFaultKind.TIMEOUT, 1.0, 0.5),))
        mon = DriveMonitor(d, clock, answer_timeout_s=1 / 60, wall_timer=_still)
        events_at = []
        clock.sleep_until(0.99)
        for _ in range(60):
            st, ev = mon.update()
            events_at += [(e.kind, e.time_s) for e in ev]
            assert st is not None  # the last good state is kept
            clock.advance(1 / 60)
        kinds = [k for k, _ in events_at]
        assert kinds == [FaultKind.TIMEOUT, FaultKind.RECOVERED]
        assert 1.0 <= events_at[0][1] < 1.0 + 1 / 60

    def test_slow_answer_is_a_timeout(self):
        clock, d = self._homed()
        ticks = iter([0.0, 0.05, 1.0, 1.001])
        mon = DriveMonitor(d, clock, answer_timeout_s=1 / 60, wall_timer=lambda: next(ticks))
        _, ev = mon.update()
        assert [e.kind for e in ev] == [FaultKind.TIMEOUT]
        _, ev = mon.update()
        assert [e.kind for e in ev] == [FaultKind.RECOVERED]

    def test_stall_reported_once(self):
        clock, d = self._homed(faults=(SimFault(SimFaultKind.STALL, 1.0, 1.0),))
        mon = DriveMonitor(d, clock, stall_s=0.1, wall_timer=_still)
        clock.sleep_until(1.0)
        d.move_to(4.0)
        kinds = []
        for _ in range(150):
            clock.advance(1 / 60)
            kinds += [e.kind for e in mon.update()[1]]
        assert kinds == [FaultKind.STALL, FaultKind.RECOVERED]

    def test_lost_steps_reported(self):
        clock, d = self._homed(faults=(SimFault(SimFaultKind.LOST_STEPS, 5.0, steps=-25),))
        mon = DriveMonitor(d, clock, wall_timer=_still)
        assert mon.update()[1] == []
        clock.sleep_until(5.1)
        d.home()
        settle(d, clock)
        _, ev = mon.update()
        assert [e.kind for e in ev] == [FaultKind.LOST_STEPS] and "-25" in ev[0].detail


# ----------------------------------------------------------------------------------------------
# Pololu Tic over a fake serial port


def tic32(value: int) -> bytes:
    """The Tic's 32-bit write encoding (Pololu Tic user's guide, serial command encoding):
    MSbs byte (bit 7 of each data byte), then four 7-bit data bytes, least significant first."""
    v = value & 0xFFFFFFFF
    data = [(v >> s) & 0xFF for s in (0, 8, 16, 24)]
    return bytes([sum(((b >> 7) & 1) << i for i, b in enumerate(data))] + [b & 0x7F for b in data])


class FakeTicPort:
    """A serial port that records the bytes written and emulates a Tic's variable replies."""

    def __init__(self):
        self.written = bytearray()
        self.current = 0
        self.target = 0
        self.flags = 0
        self.dead = False

    def write(self, data: bytes) -> int:
        if self.dead:
            raise OSError("port gone")
        self.written += data
        self._last = bytes(data)
        return len(data)

    def read(self, n: int) -> bytes:
        if self.dead:
            return b""
        cmd = self._last
        if cmd[0] == 0xAA:  # Pololu protocol: strip 0xAA, device number
            cmd = bytes([cmd[2] | 0x80]) + cmd[3:]
        assert cmd[0] == 0xA1, f"not a get-variable command: {cmd.hex()}"
        offset, length = cmd[1], cmd[2]
        assert length == n
        table = {
            0x01: self.flags.to_bytes(1, "little"),
            0x0A: self.target.to_bytes(4, "little", signed=True),
            0x22: self.current.to_bytes(4, "little", signed=True),
        }
        return table[offset]

    def take(self) -> bytes:
        out, self.written = bytes(self.written), bytearray()
        return out


class TestTicDrive:
    def _drive(self, port, **kw):
        return TicDrive(TicSerial(port, **kw), DriveSpec(), microsteps_per_m=2.0e5, name="front")

    def test_move_sends_exact_bytes(self):
        port = FakeTicPort()
        drive = self._drive(port)
        steps = round(DriveSpec().rail_m(2.0) * 2.0e5)
        assert drive.steps_from_dpt(2.0) == steps
        drive.move_to(2.0)
        # exit safe start (0x83), energize (0x85), set target position (0xE0 + 32-bit value)
        assert port.take() == bytes([0x83, 0x85, 0xE0]) + tic32(steps)
        drive.move_to(0.5)
        assert port.take() == bytes([0xE0]) + tic32(drive.steps_from_dpt(0.5))

    def test_known_encoding(self):
        # 1000 = 0b111_1101000: data bytes 0xE8 0x03 -> MSbs 0x01, then 0x68 0x03 0x00 0x00
        assert tic32(1000) == bytes([0x01, 0x68, 0x03, 0x00, 0x00])
        port = FakeTicPort()
        TicSerial(port).set_target_position(1000)
        assert port.take() == bytes([0xE0, 0x01, 0x68, 0x03, 0x00, 0x00])

    def test_pololu_protocol_and_homing(self):
        port = FakeTicPort()
        drive = self._drive(port, device_number=14)
        drive.home()
        assert port.take() == bytes([0xAA, 14, 0x03, 0xAA, 14, 0x05, 0xAA, 14, 0x17, 0x00])

    def test_state_reads_position(self):
        port = FakeTicPort()
        drive = self._drive(port)
        port.current, port.target = drive.steps_from_dpt(1.0), drive.steps_from_dpt(3.0)
        st = drive.state()
        assert port.take() == bytes([0x8C, 0xA1, 0x01, 0x01, 0xA1, 0x22, 0x04, 0xA1, 0x0A, 0x04])
        assert st.position_dpt == pytest.approx(1.0, abs=1e-3) and st.target_dpt == pytest.approx(
            3.0, abs=1e-3
        )
        assert st.moving and st.homed
        port.flags = 1 << 4  # homing active
        st = drive.state()
        assert st.homing and not st.homed and st.moving

    def test_dead_port_is_a_timeout(self):
        port = FakeTicPort()
        drive = self._drive(port)
        clock = VirtualClock()
        # with the wall clock, a loaded machine made the first, healthy call "late" (a TIMEOUT
        # already), and the dead port's then went unreported (one event per episode)
        mon = DriveMonitor(drive, clock, wall_timer=_still)
        assert mon.update()[0] is not None
        port.dead = True
        st, ev = mon.update()
        assert [e.kind for e in ev] == [FaultKind.TIMEOUT] and st is mon.last_good

    def test_off_rail_position_is_an_error(self):
        port = FakeTicPort()
        drive = self._drive(port)
        port.current = port.target = -10_000
        with pytest.raises(Exception, match="off the rail"):
            drive.state()
