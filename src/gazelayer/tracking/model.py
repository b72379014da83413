"""A binocular eye-tracker model: angular error on each eye, and the gaze and vergence that follow
(paper Sec. 3.1; the tracker the fixation study and ``ours_tracked`` simulate).

Geometry (x right, y down, z forward, metres; the eyes' midpoint at the origin): eye 0 (right) at
``x = +ipd/2``, eye 1 (left) at ``x = -ipd/2``. A point ``P`` seen along the cyclopean direction
``(gx, gy)`` (rad, ``tan gx = Px/Pz``, ``tan gy = Py/Pz``) at ``D`` dpt (``|P| = 1/D``) is seen by
eye ``e`` at azimuth ``atan((Px - x_e) / Pz)`` and elevation ``atan(Py / Pz)``. The tracker measures
both angles of both eyes with an error; the reading is reconstructed as a binocular tracker does
(Pupil Core's ``gaze_point_3d``):

* depth from the azimuths, ``Pz = ipd / (tan az_1 - tan az_0)``, ``Px = Pz (tan az_0 + tan az_1) / 2``,
  ``Py = Pz (tan el_0 + tan el_1) / 2``; the vergence distance is ``1 / |P|`` dpt and the gaze the
  direction of ``P``. Rays that do not converge (``tan az_1 <= tan az_0``) read 0 dpt (optical
  infinity; :func:`gazelayer.tracking.sources.synthetic_sample` clips the same way) with the gaze
  the mean of the two directions.
* Error per eye and per angle, independent between eyes: with ``accuracy_deg`` the standard
  deviation of each eye's angular error per component, the cyclopean gaze errs by
  ``accuracy / sqrt 2`` per component and the vergence angle ``az_1 - az_0`` by ``sqrt 2 *
  accuracy``: ``sqrt 2`` times the focus uncertainty ``eps_dpt = accuracy / ipd`` that the focus
  stage assumes (:func:`gazelayer.tracking.uncertainty_dpt`, Dunn's eq. 8) -- a real difference
  between the per-eye error model and the paper's, which the fixation study keeps.

:class:`NoiseModel` says how the error evolves in time: held over a fixation (a tracker's
*accuracy* is mostly a slowly varying offset, e.g. Pupil Core's 0.6 deg accuracy against 0.02 deg
precision) with a small per-sample jitter (*precision*), or drawn afresh for every sample (white
noise). Optional constant biases (both eyes turned the same way: gaze bias; turned inward:
vergence bias) and losses (a blink drops a sample; a monocular sample loses the vergence).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from gazelayer.checks import real_number
from gazelayer.optics import IPD_M
from gazelayer.tracking import GazeSample

__all__ = ["NoiseModel", "TrackerModel", "EyeError", "reading_from_eyes"]


class NoiseModel(enum.Enum):
    """How a tracker's angular error evolves in time."""

    PER_FIXATION = "per_fixation"
    """Each eye's error of standard deviation ``accuracy_deg`` is drawn once per fixation and held;
    every sample adds white jitter of standard deviation ``precision_deg``."""
    PER_SAMPLE = "per_sample"
    """Each sample draws each eye's error afresh with standard deviation ``accuracy_deg`` (white
    noise, correlated between the eyes by ``eye_correlation``; ``precision_deg`` is not used)."""


def _fraction(name: str, value: float) -> float:
    v = real_number(name, value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return v


def reading_from_eyes(
    azimuth_rad: tuple[float, float], elevation_rad: tuple[float, float], ipd_m: float
) -> tuple[tuple[float, float], float]:
    """The cyclopean gaze ``(x, y)`` in rad and the vergence distance in dpt reconstructed from both
    eyes' measured angles (see the module docstring; eye 0 at ``+ipd/2``, eye 1 at ``-ipd/2``).

    Args:
        azimuth_rad: ``(az_0, az_1)``, each eye's horizontal angle in rad (positive right).
        elevation_rad: ``(el_0, el_1)``, each eye's vertical angle in rad (positive down).
        ipd_m: inter-pupillary distance in m (> 0).
    """
    ipd = real_number("ipd_m", ipd_m, positive=True)
    t0, t1 = math.tan(azimuth_rad[0]), math.tan(azimuth_rad[1])
    ty = (math.tan(elevation_rad[0]) + math.tan(elevation_rad[1])) / 2
    tx = (t0 + t1) / 2
    gaze = (math.atan(tx), math.atan(ty))
    if t1 - t0 <= 0:
        return gaze, 0.0
    pz = ipd / (t1 - t0)
    return gaze, 1.0 / (pz * math.sqrt(1.0 + tx * tx + ty * ty))


def _true_angles(gaze_rad: tuple[float, float], focus_dpt: float, ipd_m: float) -> np.ndarray:
    """``[[az_0, el_0], [az_1, el_1]]`` in rad of an eye pair looking at the point at ``focus_dpt``
    along ``gaze_rad``; a point at 0 dpt (infinity) is seen along the gaze by both eyes."""
    tx, ty = math.tan(gaze_rad[0]), math.tan(gaze_rad[1])
    if focus_dpt == 0:
        return np.array([[gaze_rad[0], gaze_rad[1]]] * 2)
    pz = 1.0 / (focus_dpt * math.sqrt(1.0 + tx * tx + ty * ty))
    half = ipd_m / 2
    el = math.atan(ty)
    return np.array([[math.atan(tx - half / pz), el], [math.atan(tx + half / pz), el]])


@dataclass(frozen=True)
class EyeError:
    """The held part of the error during one fixation: ``offset_rad`` ``(2, 2)``, per eye (rows 0,
    1) and angle (azimuth, elevation), in rad. Zero for :attr:`NoiseModel.PER_SAMPLE`."""

    offset_rad: np.ndarray


@dataclass(frozen=True)
class TrackerModel:
    """A simulated binocular eye tracker (see the module docstring).

    Attributes:
        accuracy_deg: standard deviation of each eye's angular error per component, in degrees (> 0).
        noise: how the error evolves (:class:`NoiseModel`).
        precision_deg: per-sample jitter of each eye per component in degrees (>= 0), added to the
            held error under :attr:`NoiseModel.PER_FIXATION`.
        gaze_bias_deg: constant ``(x, y)`` offset of both eyes in degrees.
        vergence_bias_deg: constant extra convergence in degrees (each eye turned inward by half;
            positive reads nearer).
        eye_correlation: correlation in [0, 1) between the two eyes' held errors (a shared
            calibration error): the gaze errs by ``accuracy sqrt((1 + rho) / 2)``, the vergence angle
            by ``accuracy sqrt(2 (1 - rho))``.
        blink_rate: probability in [0, 1] that a sample is lost (both eyes closed).
        monocular_rate: probability in [0, 1] that a delivered sample has one eye only (vergence
            unknown, gaze from the remaining eye's error).
        ipd_m: inter-pupillary distance in m.
        rate_hz: sample rate in Hz (Pupil Core: 200 Hz).
    """

    accuracy_deg: float
    noise: NoiseModel = NoiseModel.PER_FIXATION
    precision_deg: float = 0.1
    gaze_bias_deg: tuple[float, float] = (0.0, 0.0)
    vergence_bias_deg: float = 0.0
    eye_correlation: float = 0.0
    blink_rate: float = 0.0
    monocular_rate: float = 0.0
    ipd_m: float = IPD_M
    rate_hz: float = 200.0

    def __post_init__(self) -> None:
        real_number("accuracy_deg", self.accuracy_deg, positive=True)
        if not isinstance(self.noise, NoiseModel):
            raise ValueError(f"noise must be a NoiseModel, got {self.noise!r}")
        real_number("precision_deg", self.precision_deg, nonnegative=True)
        if len(tuple(self.gaze_bias_deg)) != 2:
            raise ValueError(f"gaze_bias_deg must be (x, y) in degrees, got {self.gaze_bias_deg!r}")
        bias = tuple(real_number(f"gaze_bias_deg[{i}]", v) for i, v in enumerate(self.gaze_bias_deg))
        object.__setattr__(self, "gaze_bias_deg", bias)
        real_number("vergence_bias_deg", self.vergence_bias_deg)
        if not 0.0 <= real_number("eye_correlation", self.eye_correlation) < 1.0:
            raise ValueError(f"eye_correlation must lie in [0, 1), got {self.eye_correlation!r}")
        _fraction("blink_rate", self.blink_rate)
        _fraction("monocular_rate", self.monocular_rate)
        real_number("ipd_m", self.ipd_m, positive=True)
        real_number("rate_hz", self.rate_hz, positive=True)

    def fixation_error(self, rng: np.random.Generator) -> EyeError:
        """Draw the error held over one fixation (zero under :attr:`NoiseModel.PER_SAMPLE`)."""
        if self.noise is NoiseModel.PER_SAMPLE:
            return EyeError(np.zeros((2, 2)))
        return EyeError(self._correlated(rng) * math.radians(self.accuracy_deg))

    def _correlated(self, rng: np.random.Generator) -> np.ndarray:
        """``(2, 2)`` standard normal errors (eye, angle), correlated between the eyes by ``eye_correlation``."""
        z = rng.standard_normal((2, 2))
        rho = self.eye_correlation
        z[1] = rho * z[0] + math.sqrt(1.0 - rho * rho) * z[1]
        return z

    def _jitter_rad(self) -> float:
        return math.radians(self.accuracy_deg if self.noise is NoiseModel.PER_SAMPLE else self.precision_deg)

    def measure(
        self,
        true_gaze_rad: tuple[float, float],
        true_focus_dpt: float,
        error: EyeError,
        rng: np.random.Generator,
        timestamp_s: float = 0.0,
    ) -> GazeSample | None:
        """One reading of eyes looking along ``true_gaze_rad`` (rad) at ``true_focus_dpt`` (dpt, >= 0);
        ``None`` when the sample is lost to a blink.

        Args:
            true_gaze_rad: true cyclopean gaze ``(x, y)`` in rad.
            true_focus_dpt: true focus (= vergence) distance in dpt.
            error: the fixation's held error (:meth:`fixation_error`).
            rng: random source of the jitter and the losses.
            timestamp_s: the sample's timestamp in s.
        """
        focus = real_number("true_focus_dpt", true_focus_dpt, nonnegative=True)
        gaze = (
            real_number("true_gaze_rad[0]", true_gaze_rad[0]),
            real_number("true_gaze_rad[1]", true_gaze_rad[1]),
        )
        u_blink, u_mono, u_eye = rng.random(3)
        white = self._correlated(rng) if self.noise is NoiseModel.PER_SAMPLE else rng.standard_normal((2, 2))
        jitter = white * self._jitter_rad()
        if u_blink < self.blink_rate:
            return None
        angles = _true_angles(gaze, focus, self.ipd_m) + error.offset_rad + jitter
        bx, by = (math.radians(b) for b in self.gaze_bias_deg)
        half_v = math.radians(self.vergence_bias_deg) / 2
        angles += np.array([[bx - half_v, by], [bx + half_v, by]])
        if u_mono < self.monocular_rate:
            eye = int(u_eye < 0.5)
            # one eye: its error on the cyclopean direction (parallax not modelled), vergence unknown
            err = angles[eye] - _true_angles(gaze, focus, self.ipd_m)[eye]
            return GazeSample(timestamp_s, None, (gaze[0] + float(err[0]), gaze[1] + float(err[1])), 1.0)
        measured, vergence = reading_from_eyes(
            (float(angles[0, 0]), float(angles[1, 0])), (float(angles[0, 1]), float(angles[1, 1])), self.ipd_m
        )
        return GazeSample(timestamp_s, vergence, measured, 1.0)

    def fixation(
        self,
        true_gaze_rad: tuple[float, float],
        true_focus_dpt: float,
        duration_s: float,
        rng: np.random.Generator,
        start_s: float = 0.0,
    ) -> list[GazeSample]:
        """The samples of one fixation of ``duration_s`` s from ``start_s`` s, at :attr:`rate_hz`
        (one held error drawn for the whole fixation; blinks left out)."""
        duration = real_number("duration_s", duration_s, positive=True)
        error = self.fixation_error(rng)
        n = max(1, math.ceil(duration * self.rate_hz - 1e-9))
        out = []
        for k in range(n):
            s = self.measure(true_gaze_rad, true_focus_dpt, error, rng, start_s + k / self.rate_hz)
            if s is not None:
                out.append(s)
        return out
