"""The synthetic eye tracker: a scripted true gaze/focus path seen through a tracker of given
accuracy (paper Sec. 3.1, 5.3).

* :func:`synthetic_sample`: one reading of a known fixation with Gaussian angular and vergence
  error (Dunn's eq. 8);
* :class:`Fixation`, :class:`ScriptedPath`, :func:`scene_path`: fixations and saccades between
  scene points;
* :class:`SyntheticSource`: a :class:`~gazelayer.tracking.intake.GazeSource` that ticks at the
  tracker's rate, encodes each reading as a Pupil datum and decodes it like live data, with
  optional losses, garbage packets, stale timestamps and a fixed tracker delay; seeded.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gazelayer.checks import real_number
from gazelayer.optics import IPD_M
from gazelayer.tracking import GazeSample, uncertainty_dpt
from gazelayer.tracking.config import TrackerConfig
from gazelayer.tracking.decode import encode_gaze_datum
from gazelayer.tracking.intake import Intake, IntakeSource, Received

__all__ = ["synthetic_sample", "Fixation", "ScriptedPath", "scene_path", "SyntheticSource"]


def _check_fraction(name: str, value: Any) -> float:
    v = real_number(name, value)
    if not 0.0 <= v <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return v


# --------------------------------------------------------------------------------------------
# one synthetic reading


def synthetic_sample(
    true_gaze_rad: tuple[float, float],
    true_focus_dpt: float,
    accuracy_deg: float,
    ipd_m: float = IPD_M,
    seed: int | Sequence[int] = 0,
    timestamp_s: float = 0.0,
    confidence: float = 1.0,
) -> GazeSample:
    """One simulated eye-tracker reading of an eye looking at ``true_gaze_rad`` focused (and
    verged) at ``true_focus_dpt``, from a tracker of angular accuracy ``accuracy_deg`` (Sec. 3.1).

    Error model: each gaze component gets independent Gaussian noise of standard deviation
    ``accuracy_deg`` (degrees, converted to rad); the vergence distance gets Gaussian noise of
    standard deviation :func:`gazelayer.tracking.uncertainty_dpt` ``(accuracy_deg, ipd_m)`` (dpt,
    Dunn's eq. 8), clipped at 0 dpt (infinity). Deterministic for a given ``seed``.

    Args:
        true_gaze_rad: true gaze direction ``(x, y)`` in rad.
        true_focus_dpt: true focus (= vergence) distance in dpt, >= 0.
        accuracy_deg: tracker accuracy in degrees (> 0), the std of the angular error.
        ipd_m: inter-pupillary distance in metres.
        seed: seed of the noise (an int or a sequence of ints, as :func:`numpy.random.default_rng`).
        timestamp_s: timestamp of the sample in seconds.
        confidence: the reported confidence in [0, 1].
    """
    if len(true_gaze_rad) != 2:
        raise ValueError(f"true_gaze_rad must be (x, y) in rad, got {true_gaze_rad!r}")
    gx = real_number("true_gaze_rad[0]", true_gaze_rad[0])
    gy = real_number("true_gaze_rad[1]", true_gaze_rad[1])
    focus = real_number("true_focus_dpt", true_focus_dpt, nonnegative=True)
    acc = real_number("accuracy_deg", accuracy_deg, positive=True)
    sigma_dpt = uncertainty_dpt(acc, ipd_m)
    rng = np.random.default_rng(seed)
    ex, ey, ev = rng.standard_normal(3)
    sigma_rad = math.radians(acc)
    return GazeSample(
        timestamp_s=real_number("timestamp_s", timestamp_s),
        vergence_dpt=max(0.0, focus + float(ev) * sigma_dpt),
        gaze_rad=(gx + float(ex) * sigma_rad, gy + float(ey) * sigma_rad),
        confidence=_check_fraction("confidence", confidence),
    )


@dataclass(frozen=True)
class Fixation:
    """A fixation of the scripted path: look at ``gaze_rad`` (rad), focused at ``focus_dpt``, for
    ``duration_s`` seconds."""

    gaze_rad: tuple[float, float]
    focus_dpt: float
    duration_s: float

    def __post_init__(self) -> None:
        if len(self.gaze_rad) != 2:
            raise ValueError(f"gaze_rad must be (x, y) in rad, got {self.gaze_rad!r}")
        for i, g in enumerate(self.gaze_rad):
            real_number(f"gaze_rad[{i}]", g)
        real_number("focus_dpt", self.focus_dpt, nonnegative=True)
        real_number("duration_s", self.duration_s, positive=True)


def _ease(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return 0.5 - 0.5 * math.cos(math.pi * x)


@dataclass(frozen=True)
class ScriptedPath:
    """The true gaze and focus over time: fixations joined by saccades, repeated (Sec. 5.3's
    refocusing user).

    A saccade to the next fixation starts when a fixation ends; the gaze moves there in
    ``saccade_s`` (eased), the focus (vergence/accommodation, slower) in ``vergence_s``; the next
    fixation's duration counts from the saccade's start.

    Attributes:
        fixations: one or more :class:`Fixation`.
        saccade_s: gaze transition time in s (main sequence: tens of ms).
        vergence_s: focus transition time in s (about 0.2-1 s, paper Sec. 4 quotes ~1 s
            accommodation).
        loop: repeat the fixations forever (else hold the last).
    """

    fixations: tuple[Fixation, ...]
    saccade_s: float = 0.04
    vergence_s: float = 0.3
    loop: bool = True

    def __post_init__(self) -> None:
        fx = tuple(self.fixations)
        if not fx or not all(isinstance(f, Fixation) for f in fx):
            raise ValueError("fixations must be a non-empty sequence of Fixation")
        object.__setattr__(self, "fixations", fx)
        real_number("saccade_s", self.saccade_s, nonnegative=True)
        real_number("vergence_s", self.vergence_s, nonnegative=True)

    @property
    def period_s(self) -> float:
        """Duration of one pass through the fixations, in s."""
        return sum(f.duration_s for f in self.fixations)

    def at(self, t_s: float) -> tuple[tuple[float, float], float]:
        """True ``(gaze_rad, focus_dpt)`` at time ``t_s`` (s, >= 0; before 0 the first fixation)."""
        t = real_number("t_s", t_s)
        fx = self.fixations
        n = len(fx)
        period = self.period_s
        if t <= 0:
            return fx[0].gaze_rad, fx[0].focus_dpt
        if self.loop:
            cycles, t = divmod(t, period)
            first_pass = cycles == 0
        else:
            if t >= period:
                return fx[-1].gaze_rad, fx[-1].focus_dpt
            first_pass = True
        start = 0.0
        i = 0
        for i, f in enumerate(fx):  # noqa: B007 (i is used after the loop)
            if t < start + f.duration_s:
                break
            start += f.duration_s
        if i > 0:
            prev = fx[i - 1]
        else:
            prev = fx[0] if first_pass else fx[n - 1]
        dt = t - start
        a = 1.0 if self.saccade_s == 0 else _ease(dt / self.saccade_s)
        b = 1.0 if self.vergence_s == 0 else _ease(dt / self.vergence_s)
        gaze = (
            prev.gaze_rad[0] + a * (f.gaze_rad[0] - prev.gaze_rad[0]),
            prev.gaze_rad[1] + a * (f.gaze_rad[1] - prev.gaze_rad[1]),
        )
        return gaze, prev.focus_dpt + b * (f.focus_dpt - prev.focus_dpt)


def scene_path(
    depth_dpt,
    fov_rad: float,
    n_fixations: int = 6,
    fixation_s: float = 0.8,
    seed: int = 0,
    margin: float = 0.15,
    **kwargs: Any,
) -> ScriptedPath:
    """A :class:`ScriptedPath` between random points of a scene: each fixation looks at a pixel
    (away from the border by ``margin`` of the field) and focuses at its depth.

    Args:
        depth_dpt: ``(H, W)`` depth map in dpt (tensor or array), spanning ``fov_rad`` across.
        fov_rad: angular width of the map in rad.
        n_fixations: number of fixations (>= 1).
        fixation_s: duration of each fixation in s.
        seed: seed of the choice of points.
        margin: fraction of the field kept free at each border, in [0, 0.5).
        **kwargs: passed to :class:`ScriptedPath` (``saccade_s``, ``vergence_s``, ``loop``).
    """
    depth = np.asarray(
        depth_dpt.detach().cpu() if hasattr(depth_dpt, "detach") else depth_dpt, dtype=np.float64
    )
    if depth.ndim != 2 or depth.size == 0:
        raise ValueError(f"depth_dpt must be a 2-D (H, W) map, got shape {depth.shape}")
    if not np.isfinite(depth).all() or (depth < 0).any():
        raise ValueError("depth_dpt must be finite and >= 0 everywhere")
    fov = real_number("fov_rad", fov_rad, positive=True)
    if not (isinstance(n_fixations, int) and n_fixations >= 1):
        raise ValueError(f"n_fixations must be a positive int, got {n_fixations!r}")
    if not 0 <= margin < 0.5:
        raise ValueError(f"margin must lie in [0, 0.5), got {margin!r}")
    h, w = depth.shape
    rng = np.random.default_rng(seed)
    fixations = []
    for _ in range(n_fixations):
        i = int(rng.integers(int(margin * h), max(int(margin * h) + 1, int(math.ceil((1 - margin) * h)))))
        j = int(rng.integers(int(margin * w), max(int(margin * w) + 1, int(math.ceil((1 - margin) * w)))))
        pitch = fov / w
        gaze = (((j + 0.5) / w - 0.5) * fov, ((i + 0.5) - h / 2) * pitch)
        fixations.append(Fixation(gaze, float(depth[i, j]), fixation_s))
    return ScriptedPath(tuple(fixations), **kwargs)


_GARBAGE_KINDS = (
    "not_a_map",
    "no_timestamp",
    "nan_timestamp",
    "string_confidence",
    "confidence_out_of_range",
    "broken_gaze",
)


def _garbage(rng: np.random.Generator, datum: dict[str, Any]) -> Any:
    """A corrupted datum that :func:`decode_gaze_datum` must reject as garbage."""
    kind = _GARBAGE_KINDS[int(rng.integers(len(_GARBAGE_KINDS)))]
    d = dict(datum)
    if kind == "not_a_map":
        return [b"\x00garbage", 1, None]
    if kind == "no_timestamp":
        d.pop("timestamp")
    elif kind == "nan_timestamp":
        d["timestamp"] = float("nan")
    elif kind == "string_confidence":
        d["confidence"] = "high"
    elif kind == "confidence_out_of_range":
        d["confidence"] = 7.5
    else:  # every gaze field unusable
        d["norm_pos"] = [float("inf"), 0.5]
        d["gaze_point_3d"] = [0.0, 0.0, 1e-3]  # vergence of 1e6 dpt: absurd
        d["gaze_normals_3d"] = {"0": [0.0, 0.0, -1.0], "1": [float("nan"), 0.0, 1.0]}
    return d


class SyntheticSource(IntakeSource):
    """A simulated tracker following a :class:`ScriptedPath` (satisfies
    :class:`~gazelayer.tracking.intake.GazeSource`).

    Ticks at ``rate_hz`` on the runtime's clock from the first poll; each tick's reading is
    :func:`synthetic_sample` of the true path (seeded by ``(seed, tick)``), encoded as a Pupil
    datum (:func:`~gazelayer.tracking.decode.encode_gaze_datum`) and decoded like live data. Per tick, with the given
    probabilities, the sample is lost, replaced by a garbage packet, or sent with a timestamp two
    ticks old (out of order: the reordering buffer puts it back in place). Each datum arrives
    ``tracker_delay_s`` after its timestamp (the synthetic tracker's clock is the runtime's, so the
    delay is known exactly). Ticks more than ``max_backlog_s`` before ``now_s`` are counted as
    lost, so a late poll never generates an unbounded burst.

    Args:
        path: the true gaze/focus path.
        accuracy_deg: tracker accuracy in degrees.
        rate_hz: tracker rate in Hz (Pupil Core: 200 Hz).
        drop_rate, garbage_rate, reorder_rate: per-tick probabilities in [0, 1].
        seed: seed of noise and faults.
        ipd_m: inter-pupillary distance in metres.
        confidence: reported confidence in [0, 1].
        config: decoding rules, world camera and pose (also used for encoding).
        max_backlog_s: seconds of past ticks generated at most per poll.
        tracker_delay_s: delay (s, >= 0) between a sample's timestamp and its arrival.
    """

    def __init__(
        self,
        path: ScriptedPath,
        accuracy_deg: float,
        rate_hz: float = 200.0,
        *,
        drop_rate: float = 0.0,
        garbage_rate: float = 0.0,
        reorder_rate: float = 0.0,
        seed: int = 0,
        ipd_m: float = IPD_M,
        confidence: float = 1.0,
        config: TrackerConfig = TrackerConfig(),
        max_backlog_s: float = 1.0,
        tracker_delay_s: float = 0.0,
    ) -> None:
        if not isinstance(path, ScriptedPath):
            raise ValueError(f"path must be a ScriptedPath, got {type(path).__name__}")
        self.path = path
        self.accuracy_deg = real_number("accuracy_deg", accuracy_deg, positive=True)
        self.rate_hz = real_number("rate_hz", rate_hz, positive=True)
        self.drop_rate = _check_fraction("drop_rate", drop_rate)
        self.garbage_rate = _check_fraction("garbage_rate", garbage_rate)
        self.reorder_rate = _check_fraction("reorder_rate", reorder_rate)
        if self.drop_rate + self.garbage_rate + self.reorder_rate > 1:
            raise ValueError("drop_rate + garbage_rate + reorder_rate must not exceed 1")
        self.seed = int(seed)
        self.ipd_m = real_number("ipd_m", ipd_m, positive=True)
        self.confidence = _check_fraction("confidence", confidence)
        self.max_backlog_s = real_number("max_backlog_s", max_backlog_s, positive=True)
        self.tracker_delay_s = real_number("tracker_delay_s", tracker_delay_s, nonnegative=True)
        half = self.ipd_m * 1000.0 / 2
        self._eye_centers_mm = ((half, 0.0, 0.0), (-half, 0.0, 0.0))
        self._intake = Intake(config)
        self._t0: float | None = None
        self._next_tick = 0

    def truth(self, now_s: float) -> tuple[tuple[float, float], float]:
        """The true ``(gaze_rad, focus_dpt)`` at runtime time ``now_s`` (for tests and plots)."""
        return self.path.at(now_s - (self._t0 if self._t0 is not None else now_s))

    def poll(self, now_s: float) -> list[Received]:
        now = real_number("now_s", now_s)
        if self._t0 is None:
            self._t0 = now
        last = math.floor((now - self.tracker_delay_s - self._t0) * self.rate_hz + 1e-9)
        first_kept = max(self._next_tick, last - math.floor(self.max_backlog_s * self.rate_hz))
        self._intake.stats.lost += max(0, first_kept - self._next_tick)
        for k in range(first_kept, last + 1):
            t = self._t0 + k / self.rate_hz
            rng = np.random.default_rng([self.seed, k, 1])
            u = float(rng.random())
            if u < self.drop_rate:
                self._intake.stats.lost += 1
                continue
            gaze, focus = self.path.at(t - self._t0)
            s = synthetic_sample(
                gaze,
                focus,
                self.accuracy_deg,
                self.ipd_m,
                seed=[self.seed, k],
                timestamp_s=t,
                confidence=self.confidence,
            )
            datum = encode_gaze_datum(
                s, self._intake.config, eye_centers_mm=self._eye_centers_mm, integer_keys=bool(k % 2)
            )
            if u < self.drop_rate + self.garbage_rate:
                datum = _garbage(rng, datum)
            elif u < self.drop_rate + self.garbage_rate + self.reorder_rate:
                datum["timestamp"] = t - 2.0 / self.rate_hz
            self._intake.take(datum, t + self.tracker_delay_s, clock_offset_s=0.0)
        self._next_tick = max(self._next_tick, last + 1)
        return self._intake.release(now)
