"""Layer actuators: the drive interface, a simulated drive and a Pololu Tic drive (paper Sec. 4).

* :mod:`~gazelayer.hardware.clock`: :class:`RealClock`, :class:`VirtualClock`;
* :mod:`~gazelayer.hardware.drive`: :class:`Drive` protocol, :class:`DriveSpec` (range, lens,
  timing), :class:`DriveState`, errors, :class:`DriveMonitor` (timeouts, stalls, lost steps);
* :mod:`~gazelayer.hardware.simulated`: :class:`SimulatedDrive` with faults;
* :mod:`~gazelayer.hardware.tic`: :class:`TicDrive` over ``ticlib.TicSerial``.
"""

from gazelayer.hardware.clock import Clock, RealClock, VirtualClock
from gazelayer.hardware.drive import (
    Drive,
    DriveError,
    DriveMonitor,
    DriveSpec,
    DriveState,
    DriveTimeout,
    FaultEvent,
    FaultKind,
)
from gazelayer.hardware.simulated import SimFault, SimFaultKind, SimulatedDrive, plan_move
from gazelayer.hardware.tic import TicDrive, open_tic_port

__all__ = [
    "Clock",
    "RealClock",
    "VirtualClock",
    "Drive",
    "DriveError",
    "DriveMonitor",
    "DriveSpec",
    "DriveState",
    "DriveTimeout",
    "FaultEvent",
    "FaultKind",
    "SimFault",
    "SimFaultKind",
    "SimulatedDrive",
    "plan_move",
    "TicDrive",
    "open_tic_port",
]
