"""Eye-tracker input: gaze samples and the tracker's focus-distance uncertainty (paper Sec. 3.1).

Gaze sources (synthetic, Pupil Player replay, Pupil Core live), their decoder, intake and
configuration are gathered in :mod:`gazelayer.tracking.sources` (see there for the modules) and
:mod:`gazelayer.tracking.pupil_core`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gazelayer.checks import real_number
from gazelayer.optics import IPD_M

__all__ = ["GazeSample", "uncertainty_dpt"]


def uncertainty_dpt(accuracy_deg: float, ipd_m: float = IPD_M) -> float:
    """Focus-distance uncertainty (dpt) of vergence measured with an eye tracker of angular
    accuracy ``accuracy_deg`` (degrees) and an inter-pupillary distance ``ipd_m`` (metres).

    Dunn's eq. 8 (cited in Sec. 3.1): the vergence angle of a point at ``D`` dpt is
    ``theta = 2 atan(ipd D / 2) ~= ipd * D`` (paraxial), so an angular error ``d_theta`` maps to
    ``d_D = d_theta / ipd``. With ipd = 63 mm, 1, 2, 3 deg give 0.28, 0.55, 0.83 dpt (the paper:
    "about 0.3, 0.6 and 0.9 dpt").
    """
    accuracy = real_number("accuracy_deg", accuracy_deg, positive=True)
    return math.radians(accuracy) / real_number("ipd_m", ipd_m, positive=True)


@dataclass(frozen=True)
class GazeSample:
    """One eye-tracker reading.

    Attributes:
        timestamp_s: time of the sample in seconds (the tracker's clock).
        vergence_dpt: vergence distance in dpt, or ``None`` when unknown (monocular data).
        gaze_rad: 2-D gaze direction ``(x, y)`` in rad, x right, y down, 0 at the field centre.
        confidence: the tracker's confidence in [0, 1].
    """

    timestamp_s: float
    vergence_dpt: float | None
    gaze_rad: tuple[float, float]
    confidence: float

    def __post_init__(self) -> None:
        # stored normalised: plain floats, gaze as a tuple (a list or array argument is copied)
        set_ = lambda name, value: object.__setattr__(self, name, value)  # noqa: E731
        set_("timestamp_s", real_number("timestamp_s", self.timestamp_s))
        if self.vergence_dpt is not None:
            set_("vergence_dpt", real_number("vergence_dpt", self.vergence_dpt, nonnegative=True))
        try:
            gaze = tuple(self.gaze_rad)
        except TypeError:
            raise ValueError(f"gaze_rad must be two finite angles in rad, got {self.gaze_rad!r}") from None
        if len(gaze) != 2:
            raise ValueError(f"gaze_rad must be two finite angles in rad, got {self.gaze_rad!r}")
        set_("gaze_rad", (real_number("gaze_rad[0]", gaze[0]), real_number("gaze_rad[1]", gaze[1])))
        if not 0.0 <= real_number("confidence", self.confidence) <= 1.0:
            raise ValueError(f"confidence must lie in [0, 1], got {self.confidence!r}")
        set_("confidence", float(self.confidence))
