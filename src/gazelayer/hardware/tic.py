"""A layer drive on a Pololu Tic stepper controller over serial, via ``ticlib`` (paper Sec. 4).

Mapping: virtual-image distance (dpt) -> panel distance from the lens
(:func:`gazelayer.optics.panel_m_from_image_dpt`) -> rail coordinate from the endstop (m) ->
microsteps (``round(x * microsteps_per_m)``, 0 at the endstop). Homing uses the Tic's own
procedure (``go_home``, reverse by default), after which the Tic counts from 0 at the endstop.

Status bits read from the Tic's "misc flags 1" variable (Pololu Tic user's guide, variable
reference): bit 1 "position uncertain", bit 4 "homing active".
"""

from __future__ import annotations

from gazelayer.checks import real_number
from gazelayer.hardware.drive import DriveError, DriveSpec, DriveState, DriveTimeout

__all__ = ["TicDrive", "open_tic_port"]

_POSITION_UNCERTAIN = 1 << 1
_HOMING_ACTIVE = 1 << 4


class TicDrive:
    """A :class:`~gazelayer.hardware.drive.Drive` on a Pololu Tic.

    Args:
        tic: a ``ticlib.TicSerial`` (or anything with its methods: ``set_target_position``,
            ``go_home``, ``exit_safe_start``, ``energize``, ``reset_command_timeout``,
            ``get_current_position``, ``get_target_position``, ``get_misc_flags``, ``deenergize``).
        spec: the rail's mechanics (range and magnifier).
        microsteps_per_m: the Tic's position units per metre of panel travel (step mode,
            motor steps per revolution and lead screw pitch together).
        name: drive name in reports.
        home_forward: home in the forward direction (``go_home(1)``) instead of reverse.
        invert: positive microsteps move the panel away from the lens (towards the endstop).
    """

    def __init__(
        self,
        tic,
        spec: DriveSpec,
        microsteps_per_m: float,
        *,
        name: str = "tic",
        home_forward: bool = False,
        invert: bool = False,
    ) -> None:
        if not isinstance(spec, DriveSpec):
            raise ValueError(f"spec must be a DriveSpec, got {type(spec).__name__}")
        self.tic = tic
        self.spec = spec
        self.microsteps_per_m = real_number("microsteps_per_m", microsteps_per_m, positive=True)
        self.name = str(name)
        self.home_forward = bool(home_forward)
        self._sign = -1 if invert else 1
        self._started = False

    # -- conversions ----------------------------------------------------------------------
    def steps_from_dpt(self, image_dpt: float) -> int:
        """Microsteps (Tic position units) for a virtual image at ``image_dpt`` dpt."""
        return self._sign * round(self.spec.rail_m(image_dpt) * self.microsteps_per_m)

    def dpt_from_steps(self, steps: int) -> float:
        """Virtual-image distance (dpt) of Tic position ``steps``; outside the rail -> DriveError."""
        x = self._sign * steps / self.microsteps_per_m
        slack = 2.0 / self.microsteps_per_m
        if not -slack <= x <= self.spec.range_m + slack:
            raise DriveError(
                f"{self.name}: Tic position {steps} lies off the rail (0..{self.spec.range_m:.4g} m)"
            )
        return self.spec.image_dpt(x)

    def _io(self, what: str, fn, *args):
        try:
            return fn(*args)
        except (RuntimeError, OSError, TimeoutError) as exc:
            # ticlib raises RuntimeError when a read times out or comes back short
            raise DriveTimeout(f"{self.name}: {what} failed: {exc}") from exc
        except Exception as exc:  # serial.SerialException derives from OSError; anything else is a fault
            raise DriveError(f"{self.name}: {what} failed: {exc}") from exc

    def _start(self) -> None:
        if not self._started:
            self._io("exit_safe_start", self.tic.exit_safe_start)
            self._io("energize", self.tic.energize)
            self._started = True

    # -- the Drive interface --------------------------------------------------------------
    def move_to(self, image_dpt: float) -> None:
        steps = self.steps_from_dpt(image_dpt)
        self._start()
        self._io("set_target_position", self.tic.set_target_position, steps)

    def home(self) -> None:
        self._start()
        self._io("go_home", self.tic.go_home, 1 if self.home_forward else 0)

    def state(self) -> DriveState:
        self._io("reset_command_timeout", self.tic.reset_command_timeout)
        flags = self._io("get_misc_flags", self.tic.get_misc_flags)
        cur = self._io("get_current_position", self.tic.get_current_position)
        tgt = self._io("get_target_position", self.tic.get_target_position)
        try:
            bits = int.from_bytes(bytes(flags), "little") if not isinstance(flags, int) else flags
            cur, tgt = int(cur), int(tgt)
        except (TypeError, ValueError) as exc:
            raise DriveError(f"{self.name}: malformed Tic reply: {exc}") from exc
        homing = bool(bits & _HOMING_ACTIVE)
        uncertain = bool(bits & _POSITION_UNCERTAIN)
        if homing or uncertain:  # the count is not referenced to the endstop yet
            pos = target = self.spec.image_dpt(self._sign * cur / self.microsteps_per_m)
        else:
            pos, target = self.dpt_from_steps(cur), self.dpt_from_steps(tgt)
        return DriveState(
            position_dpt=pos,
            target_dpt=target,
            moving=homing or cur != tgt,
            homed=not uncertain and not homing,
            homing=homing,
        )

    def close(self) -> None:
        try:
            self.tic.deenergize()
        except Exception:
            pass


def open_tic_port(device: str, baud: int = 9600, timeout_s: float = 0.005):
    """Open a serial port for Tics (8N1) with a read timeout short enough that a dead drive is
    noticed within one frame (the default 5 ms is well under 1/60 s; a 9600-baud 4-byte reply
    takes about 5 ms, so use 115200 baud for several reads per frame).

    Args:
        device: serial device, e.g. ``/dev/ttyACM0``.
        baud: baud rate (must match the Tic's setting).
        timeout_s: read and write timeout in s.
    """
    import serial  # pyserial, imported here so the rest works without it

    real_number("timeout_s", timeout_s, positive=True)
    return serial.Serial(device, baudrate=int(baud), timeout=timeout_s, write_timeout=timeout_s)
