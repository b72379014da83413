"""Gaze sources: one interface, three trackers (paper Sec. 3.1, 4).

Every source turns tracker data into :class:`~gazelayer.tracking.GazeSample`\\ s through the same
decoder (:func:`decode_gaze_datum`), which reads a datum in the layout of the Pupil Core network
API (``gaze.3d.01.`` binocular, ``gaze.3d.0.`` / ``gaze.2d.*`` monocular) and classifies it:

* :attr:`SampleStatus.OK`: binocular 3-D gaze. Vergence distance ``= 1000 / |gaze_point_3d -
  mean(eye_centers_3d)|`` dpt (Pupil's 3-D units are mm); gaze direction: the ray from the mean eye
  centre to ``gaze_point_3d`` (the mean of ``gaze_normals_3d`` when that point is unusable), as
  ``(atan(x/z), atan(y/z))`` in Pupil's world-camera frame (x right, y down, z forward), i.e. on
  the display's field when the tracker is calibrated on the display.
  (The ray rather than the mean normal: for a near, eccentric fixation the mean of the two
  normals deviates from the ray by about ``(ipd / 2r)^2 sin(2 theta) / 2``, 0.5 deg at 5 dpt and
  23 deg, as large as the tracker error itself.)
* :attr:`SampleStatus.MONOCULAR`: no usable gaze point and eye centres (missing, monocular or
  absurd): vergence unknown (``None``) -- the focus stage then uses the gaze set W alone (Sec.
  3.1); gaze from the mean of ``gaze_normals_3d`` if usable, else 2-D gaze from ``norm_pos``
  (origin bottom left, y up, mapped linearly onto ``fov_rad``).
* :attr:`SampleStatus.LOW_CONFIDENCE`: ``confidence`` below the threshold: dropped.
* :attr:`SampleStatus.GARBAGE`: not a datum, or timestamp / confidence / all gaze fields missing,
  non-numeric, non-finite or absurd: dropped.

Sources then drop samples whose timestamp does not increase (:attr:`SampleStatus.OUT_OF_ORDER`;
a jump back of more than ``restart_jump_s`` is taken as a tracker restart and accepted) and count
everything in :class:`SourceStats`. Sources:

* :class:`SyntheticSource`: a scripted true gaze/focus path (:class:`ScriptedPath`: fixations
  and saccades between scene points) seen through a tracker of given accuracy
  (:func:`synthetic_sample`), with optional losses, garbage packets and reordering; seeded.
* :class:`ReplaySource`: Pupil Player's ``gaze_positions.csv`` (:func:`read_gaze_positions`).
* :class:`gazelayer.tracking.pupil_core.PupilCoreSource`: the live network API.
"""

from __future__ import annotations

import csv
import enum
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from gazelayer.checks import real_number
from gazelayer.tracking import GazeSample, uncertainty_dpt

__all__ = [
    "synthetic_sample",
    "SampleStatus",
    "DecodeConfig",
    "Decoded",
    "decode_gaze_datum",
    "encode_gaze_datum",
    "Received",
    "SourceStats",
    "GazeSource",
    "Intake",
    "Fixation",
    "ScriptedPath",
    "scene_path",
    "SyntheticSource",
    "read_gaze_positions",
    "ReplaySource",
]

_PROTOTYPE_FOV_RAD = math.radians(46.0)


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
    ipd_m: float = 0.063,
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


# --------------------------------------------------------------------------------------------
# decoding Pupil datums


class SampleStatus(enum.Enum):
    """What the decoder and the ordering check made of one datum."""

    OK = "ok"
    """Binocular 3-D gaze: direction and vergence."""
    MONOCULAR = "monocular"
    """2-D gaze only (monocular data, or missing/absurd 3-D fields): vergence unknown."""
    LOW_CONFIDENCE = "low_confidence"
    """Confidence below the threshold: dropped."""
    GARBAGE = "garbage"
    """Undecodable, missing or absurd fields: dropped."""
    OUT_OF_ORDER = "out_of_order"
    """Timestamp not after the previous accepted sample's: dropped."""


@dataclass(frozen=True)
class DecodeConfig:
    """How datums become samples.

    Attributes:
        fov_rad: angular width (rad) onto which ``norm_pos`` [0, 1] maps (the display's field).
        min_confidence: samples below this confidence (Pupil's 0..1) are dropped; Pupil Labs
            recommend 0.6.
        max_vergence_dpt: vergence distances nearer than this (dpt) are absurd (default 10 dpt,
            10 cm); the 3-D fields are then ignored and the sample falls back to 2-D.
        max_norm_pos_excess: ``norm_pos`` may leave [0, 1] by this much (gaze slightly outside
            the field) before it counts as absurd.
        restart_jump_s: a timestamp that jumps back by more than this (s) is a tracker restart
            (accepted, ordering restarts); a smaller step back is out of order.
    """

    fov_rad: float = _PROTOTYPE_FOV_RAD
    min_confidence: float = 0.6
    max_vergence_dpt: float = 10.0
    max_norm_pos_excess: float = 0.5
    restart_jump_s: float = 1.0

    def __post_init__(self) -> None:
        fov = real_number("fov_rad", self.fov_rad, positive=True)
        if fov >= math.pi:
            raise ValueError(f"fov_rad must lie in (0, pi), got {self.fov_rad!r}")
        _check_fraction("min_confidence", self.min_confidence)
        real_number("max_vergence_dpt", self.max_vergence_dpt, positive=True)
        real_number("max_norm_pos_excess", self.max_norm_pos_excess, nonnegative=True)
        real_number("restart_jump_s", self.restart_jump_s, positive=True)


@dataclass(frozen=True)
class Decoded:
    """Result of :func:`decode_gaze_datum`: ``sample`` is ``None`` for garbage; ``reason`` says
    why a datum was not :attr:`SampleStatus.OK`."""

    status: SampleStatus
    sample: GazeSample | None
    reason: str = ""


class _Bad(Exception):
    pass


def _num(x: Any, what: str) -> float:
    try:
        return real_number(what, x)
    except ValueError as exc:
        raise _Bad(str(exc)[:120]) from None


def _vec(x: Any, n: int, what: str) -> np.ndarray:
    if isinstance(x, (str, bytes)) or not isinstance(x, (Sequence, np.ndarray)):
        raise _Bad(f"{what} is not a vector: {x!r}"[:120])
    if len(x) != n:
        raise _Bad(f"{what} must have {n} components, got {len(x)}")
    return np.array([_num(v, what) for v in x], dtype=np.float64)


def _get(d: Mapping, key: str) -> Any:
    if key in d:
        return d[key]
    kb = key.encode()
    if kb in d:
        return d[kb]
    raise _Bad(f"missing field {key!r}")


def _eye(d: Any, eye: int, what: str) -> Any:
    """Per-eye entry of a binocular field; older Pupil versions use integer keys, newer strings."""
    if not isinstance(d, Mapping):
        raise _Bad(f"{what} is not a map of eyes")
    for k in (eye, str(eye), str(eye).encode()):
        if k in d:
            return d[k]
    raise _Bad(f"{what} has no eye {eye}")


def _direction_to_rad(v: np.ndarray, what: str) -> tuple[float, float]:
    norm = float(np.linalg.norm(v))
    if not norm > 0 or v[2] <= 1e-6 * norm:
        raise _Bad(f"{what} does not point forward: {v.tolist()}")
    return math.atan2(v[0], v[2]), math.atan2(v[1], v[2])


def _binocular(d: Mapping, cfg: DecodeConfig) -> tuple[float, tuple[float, float]]:
    """Vergence (dpt) and gaze (rad) from the gaze point and the eye centres."""
    c0 = _vec(_eye(_get(d, "eye_centers_3d"), 0, "eye_centers_3d"), 3, "eye_centers_3d[0]")
    c1 = _vec(_eye(_get(d, "eye_centers_3d"), 1, "eye_centers_3d"), 3, "eye_centers_3d[1]")
    p = _vec(_get(d, "gaze_point_3d"), 3, "gaze_point_3d")
    ray = p - (c0 + c1) / 2
    dist_mm = float(np.linalg.norm(ray))
    if not dist_mm > 0:
        raise _Bad("gaze_point_3d coincides with the eyes")
    vergence = 1000.0 / dist_mm
    if vergence > cfg.max_vergence_dpt:
        raise _Bad(f"vergence {vergence:.3g} dpt is nearer than {cfg.max_vergence_dpt} dpt")
    return vergence, _direction_to_rad(ray, "gaze_point_3d - eye centres")


def _normals(d: Mapping) -> tuple[float, float]:
    """Gaze (rad) from the mean of the two unit gaze normals."""
    n0 = _vec(_eye(_get(d, "gaze_normals_3d"), 0, "gaze_normals_3d"), 3, "gaze_normals_3d[0]")
    n1 = _vec(_eye(_get(d, "gaze_normals_3d"), 1, "gaze_normals_3d"), 3, "gaze_normals_3d[1]")
    l0, l1 = float(np.linalg.norm(n0)), float(np.linalg.norm(n1))
    if not (l0 > 0 and l1 > 0):
        raise _Bad("zero gaze normal")
    return _direction_to_rad(n0 / l0 + n1 / l1, "gaze_normals_3d")


def _norm_pos(d: Mapping, cfg: DecodeConfig) -> tuple[float, float]:
    nx, ny = _vec(_get(d, "norm_pos"), 2, "norm_pos")
    e = cfg.max_norm_pos_excess
    if not (-e <= nx <= 1 + e and -e <= ny <= 1 + e):
        raise _Bad(f"norm_pos {(nx, ny)} far outside [0, 1]")
    return (nx - 0.5) * cfg.fov_rad, (0.5 - ny) * cfg.fov_rad


def decode_gaze_datum(datum: Any, config: DecodeConfig = DecodeConfig()) -> Decoded:
    """Classify one Pupil gaze datum and convert it to a :class:`GazeSample` (see the module
    docstring for the rules). Never raises on bad data: garbage comes back as
    :attr:`SampleStatus.GARBAGE` with a reason.

    Args:
        datum: a mapping with Pupil's gaze fields (``timestamp`` s, ``confidence`` 0..1,
            ``norm_pos``, and for binocular 3-D gaze ``gaze_point_3d``, ``eye_centers_3d``,
            ``gaze_normals_3d`` in mm, per-eye maps keyed 0/1 as ints or strings).
        config: thresholds and the field of view for ``norm_pos``.
    """
    if not isinstance(datum, Mapping):
        return Decoded(SampleStatus.GARBAGE, None, f"not a map: {type(datum).__name__}")
    try:
        ts = _num(_get(datum, "timestamp"), "timestamp")
        conf = _num(_get(datum, "confidence"), "confidence")
        if not 0.0 <= conf <= 1.0:
            raise _Bad(f"confidence {conf} outside [0, 1]")
    except _Bad as exc:
        return Decoded(SampleStatus.GARBAGE, None, str(exc))
    try:
        vergence, gaze = _binocular(datum, config)
        status, reason = SampleStatus.OK, ""
    except _Bad as exc3d:
        vergence, status, reason = None, SampleStatus.MONOCULAR, str(exc3d)
        try:
            gaze = _normals(datum)
        except _Bad as exc_n:
            try:
                gaze = _norm_pos(datum, config)
            except _Bad as exc2d:
                return Decoded(SampleStatus.GARBAGE, None, f"{exc3d}; {exc_n}; {exc2d}")
    sample = GazeSample(timestamp_s=ts, vergence_dpt=vergence, gaze_rad=gaze, confidence=conf)
    if conf < config.min_confidence:
        return Decoded(
            SampleStatus.LOW_CONFIDENCE, sample, f"confidence {conf:.3g} < {config.min_confidence}"
        )
    return Decoded(status, sample, reason)


def encode_gaze_datum(
    sample: GazeSample,
    ipd_m: float = 0.063,
    fov_rad: float = _PROTOTYPE_FOV_RAD,
    *,
    integer_keys: bool = False,
    min_vergence_dpt: float = 1e-4,
) -> dict[str, Any]:
    """A binocular Pupil ``gaze.3d.01.`` datum that decodes back to ``sample`` (the inverse of
    :func:`decode_gaze_datum` for samples with a vergence; monocular samples give a 2-D datum).

    Eye centres at ``(-+ipd/2, 0, 0)`` mm (eye 0 on the right, x right), the gaze point at the
    vergence distance along the gaze direction from their midpoint, unit normals from each eye to
    that point. A vergence of 0 dpt is placed at ``1 / min_vergence_dpt`` m.

    Args:
        sample: the reading to encode.
        ipd_m: inter-pupillary distance in metres.
        fov_rad: field (rad) that ``norm_pos`` [0, 1] spans.
        integer_keys: use integer per-eye keys (older Pupil versions) instead of strings.
        min_vergence_dpt: vergences below this (dpt) are encoded at this distance.
    """
    gx, gy = sample.gaze_rad
    nx, ny = gx / fov_rad + 0.5, 0.5 - gy / fov_rad
    out: dict[str, Any] = {
        "topic": "gaze.2d.0.",
        "timestamp": sample.timestamp_s,
        "confidence": sample.confidence,
        "norm_pos": [nx, ny],
    }
    if sample.vergence_dpt is None:
        return out
    d = np.array([math.tan(gx), math.tan(gy), 1.0])
    d /= np.linalg.norm(d)
    p = d * 1000.0 / max(sample.vergence_dpt, min_vergence_dpt)
    half = ipd_m * 1000.0 / 2
    c = {0: np.array([half, 0.0, 0.0]), 1: np.array([-half, 0.0, 0.0])}
    n = {k: (p - v) / np.linalg.norm(p - v) for k, v in c.items()}
    key = (lambda k: k) if integer_keys else str
    out.update(
        topic="gaze.3d.01.",
        gaze_point_3d=p.tolist(),
        eye_centers_3d={key(k): v.tolist() for k, v in c.items()},
        gaze_normals_3d={key(k): v.tolist() for k, v in n.items()},
    )
    return out


# --------------------------------------------------------------------------------------------
# the source interface


@dataclass(frozen=True)
class Received:
    """An accepted sample and when it arrived on the runtime's clock (``received_s``, s)."""

    sample: GazeSample
    received_s: float
    status: SampleStatus


@dataclass
class SourceStats:
    """Counters of one source (mutated only by the source).

    Attributes:
        received: datums that arrived (valid or not).
        accepted: samples handed on (OK or MONOCULAR).
        monocular: of those, with vergence unknown.
        lost: samples the tracker never delivered (known to :class:`SyntheticSource`, which
            simulates the losses).
        low_confidence, out_of_order, garbage: datums dropped for that reason.
        restarts: tracker clock restarts (large timestamp jumps back) and reconnections.
    """

    received: int = 0
    accepted: int = 0
    monocular: int = 0
    lost: int = 0
    low_confidence: int = 0
    out_of_order: int = 0
    garbage: int = 0
    restarts: int = 0

    @property
    def dropped(self) -> int:
        """Samples lost or rejected (low confidence, out of order); garbage is counted apart."""
        return self.lost + self.low_confidence + self.out_of_order


@runtime_checkable
class GazeSource(Protocol):
    """Anything that yields gaze samples: ``poll(now_s)`` returns, without blocking, the samples
    accepted since the last poll (oldest first), ``stats`` counts what happened, ``close()``
    releases resources."""

    stats: SourceStats

    def poll(self, now_s: float) -> list[Received]: ...

    def close(self) -> None: ...


class Intake:
    """Decoding, ordering and counting shared by every source (one per source)."""

    def __init__(self, config: DecodeConfig = DecodeConfig()) -> None:
        if not isinstance(config, DecodeConfig):
            raise ValueError(f"config must be a DecodeConfig, got {type(config).__name__}")
        self.config = config
        self.stats = SourceStats()
        self._last_ts = -math.inf

    def restart(self) -> None:
        """Forget the ordering (after a reconnection: the tracker's clock may have restarted)."""
        self._last_ts = -math.inf
        self.stats.restarts += 1

    def take(self, datum: Any, received_s: float) -> Received | None:
        """Decode one datum; the accepted sample, or ``None`` (counted) when dropped."""
        self.stats.received += 1
        d = decode_gaze_datum(datum, self.config)
        if d.status is SampleStatus.GARBAGE:
            self.stats.garbage += 1
            return None
        if d.status is SampleStatus.LOW_CONFIDENCE:
            self.stats.low_confidence += 1
            return None
        ts = d.sample.timestamp_s
        if ts <= self._last_ts:
            if self._last_ts - ts <= self.config.restart_jump_s:
                self.stats.out_of_order += 1
                return None
            self.stats.restarts += 1
        self._last_ts = ts
        self.stats.accepted += 1
        if d.status is SampleStatus.MONOCULAR:
            self.stats.monocular += 1
        return Received(d.sample, float(received_s), d.status)


# --------------------------------------------------------------------------------------------
# synthetic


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


class SyntheticSource:
    """A simulated tracker following a :class:`ScriptedPath` (satisfies :class:`GazeSource`).

    Ticks at ``rate_hz`` on the runtime's clock from the first poll; each tick's reading is
    :func:`synthetic_sample` of the true path (seeded by ``(seed, tick)``), encoded as a Pupil
    datum (:func:`encode_gaze_datum`) and decoded like live data. Per tick, with the given
    probabilities, the sample is lost, replaced by a garbage packet, or sent with a stale
    timestamp (out of order). Ticks more than ``max_backlog_s`` before ``now_s`` are counted as
    lost, so a late poll never generates an unbounded burst.

    Args:
        path: the true gaze/focus path.
        accuracy_deg: tracker accuracy in degrees.
        rate_hz: tracker rate in Hz (Pupil Core: 200 Hz).
        drop_rate, garbage_rate, reorder_rate: per-tick probabilities in [0, 1].
        seed: seed of noise and faults.
        ipd_m: inter-pupillary distance in metres.
        confidence: reported confidence in [0, 1].
        config: decoding rules (its ``fov_rad`` is also used for encoding).
        max_backlog_s: seconds of past ticks generated at most per poll.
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
        ipd_m: float = 0.063,
        confidence: float = 1.0,
        config: DecodeConfig = DecodeConfig(),
        max_backlog_s: float = 1.0,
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
        self._intake = Intake(config)
        self._t0: float | None = None
        self._next_tick = 0

    @property
    def stats(self) -> SourceStats:
        return self._intake.stats

    def truth(self, now_s: float) -> tuple[tuple[float, float], float]:
        """The true ``(gaze_rad, focus_dpt)`` at runtime time ``now_s`` (for tests and plots)."""
        return self.path.at(now_s - (self._t0 if self._t0 is not None else now_s))

    def poll(self, now_s: float) -> list[Received]:
        now = real_number("now_s", now_s)
        if self._t0 is None:
            self._t0 = now
        last = math.floor((now - self._t0) * self.rate_hz + 1e-9)
        first_kept = max(self._next_tick, last - math.floor(self.max_backlog_s * self.rate_hz))
        self._intake.stats.lost += max(0, first_kept - self._next_tick)
        out = []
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
            datum = encode_gaze_datum(s, self.ipd_m, self._intake.config.fov_rad, integer_keys=bool(k % 2))
            if u < self.drop_rate + self.garbage_rate:
                datum = _garbage(rng, datum)
            elif u < self.drop_rate + self.garbage_rate + self.reorder_rate:
                datum["timestamp"] = t - 2.0 / self.rate_hz
            r = self._intake.take(datum, t)
            if r is not None:
                out.append(r)
        self._next_tick = max(self._next_tick, last + 1)
        return out

    def close(self) -> None:
        pass


# --------------------------------------------------------------------------------------------
# replay of Pupil Player exports

_CSV_REQUIRED = ("gaze_timestamp", "confidence", "norm_pos_x", "norm_pos_y")


def _csv_float(row: Mapping[str, str], key: str) -> float | None:
    v = row.get(key)
    if v is None or v.strip() == "":
        return None
    try:
        return float(v)
    except ValueError:
        return float("nan")


def _row_datum(row: Mapping[str, str]) -> dict[str, Any]:
    d: dict[str, Any] = {
        "timestamp": _csv_float(row, "gaze_timestamp"),
        "confidence": _csv_float(row, "confidence"),
        "norm_pos": [_csv_float(row, "norm_pos_x"), _csv_float(row, "norm_pos_y")],
    }
    d = {k: v for k, v in d.items() if v is not None}
    if d.get("norm_pos") and None in d["norm_pos"]:
        d.pop("norm_pos")

    def vec(prefix: str, suffixes=("x", "y", "z")) -> list[float] | None:
        vals = [_csv_float(row, f"{prefix}_{s}") for s in suffixes]
        return None if any(v is None for v in vals) else vals

    p = vec("gaze_point_3d")
    c0, c1 = vec("eye_center0_3d"), vec("eye_center1_3d")
    n0, n1 = vec("gaze_normal0"), vec("gaze_normal1")
    if p is not None:
        d["gaze_point_3d"] = p
    if c0 is not None and c1 is not None:
        d["eye_centers_3d"] = {0: c0, 1: c1}
    if n0 is not None and n1 is not None:
        d["gaze_normals_3d"] = {0: n0, 1: n1}
    return d


def read_gaze_positions(path: str | os.PathLike, config: DecodeConfig = DecodeConfig()) -> list[Decoded]:
    """Decode every row of a Pupil Player ``gaze_positions.csv`` export (columns
    ``gaze_timestamp, world_index, confidence, norm_pos_x, norm_pos_y, base_data,
    gaze_point_3d_x/y/z, eye_center0_3d_x/y/z, gaze_normal0_x/y/z, eye_center1_3d_x/y/z,
    gaze_normal1_x/y/z``), in file order. Rows with empty 3-D fields (monocular) decode to 2-D gaze
    with vergence unknown.

    Args:
        path: the CSV file.
        config: decoding rules.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a required column is missing.
    """
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in _CSV_REQUIRED if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(
                f"{os.fspath(path)} is not a Pupil Player gaze_positions.csv: missing columns {missing}"
            )
        return [decode_gaze_datum(_row_datum(row), config) for row in reader]


class ReplaySource:
    """Replays a Pupil Player ``gaze_positions.csv`` in (scaled) real time on the runtime's clock
    (satisfies :class:`GazeSource`): the row with timestamp ``ts`` arrives at
    ``start + (ts - ts_first) / speed`` where ``start`` is the first poll's time.

    Args:
        path: the CSV file.
        config: decoding rules.
        speed: playback speed factor (> 0).
        loop: start over at the end (ordering restarts, counted in ``stats.restarts``).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        config: DecodeConfig = DecodeConfig(),
        *,
        speed: float = 1.0,
        loop: bool = False,
    ) -> None:
        self.path = os.fspath(path)
        self.speed = real_number("speed", speed, positive=True)
        self.loop = bool(loop)
        self._intake = Intake(config)
        with open(self.path, newline="") as f:
            reader = csv.DictReader(f)
            missing = [c for c in _CSV_REQUIRED if c not in (reader.fieldnames or [])]
            if missing:
                raise ValueError(
                    f"{self.path} is not a Pupil Player gaze_positions.csv: missing columns {missing}"
                )
            self._rows = [_row_datum(r) for r in reader]
        ts = [r.get("timestamp") for r in self._rows]
        finite = [t for t in ts if isinstance(t, float) and math.isfinite(t)]
        if not finite:
            raise ValueError(f"{self.path} has no row with a finite gaze_timestamp")
        self._ts0 = finite[0]
        self._duration = max(finite) - self._ts0
        # arrival offsets: rows with a broken timestamp arrive with their predecessor
        self._arrive: list[float] = []
        prev = 0.0
        for t in ts:
            if isinstance(t, float) and math.isfinite(t):
                prev = max(prev, (t - self._ts0) / self.speed)
            self._arrive.append(prev)
        self._start: float | None = None
        self._i = 0
        self._pass = 0

    @property
    def stats(self) -> SourceStats:
        return self._intake.stats

    @property
    def exhausted(self) -> bool:
        """All rows delivered (never, when looping)."""
        return not self.loop and self._i >= len(self._rows)

    def poll(self, now_s: float) -> list[Received]:
        now = real_number("now_s", now_s)
        if self._start is None:
            self._start = now
        out = []
        period = self._duration / self.speed + 1.0 / 200.0
        while True:
            if self._i >= len(self._rows):
                if not self.loop:
                    break
                self._i = 0
                self._pass += 1
                self._intake.restart()
            arrive = self._start + self._pass * period + self._arrive[self._i]
            if arrive > now:
                break
            r = self._intake.take(self._rows[self._i], arrive)
            self._i += 1
            if r is not None:
                out.append(r)
        return out

    def close(self) -> None:
        pass
