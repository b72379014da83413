"""Pupil Core gaze datums -> :class:`~gazelayer.tracking.GazeSample` (paper Sec. 3.1, 4).

One decoder for every gaze topic Pupil publishes, classified by the datum's fields (the topic
is only a hint for the eye):

* :attr:`GazeKind.BINOCULAR_3D` (``gaze.3d.01.``: ``gaze_point_3d``, ``eye_centers_3d``,
  ``gaze_normals_3d``, per-eye maps keyed 0/1 as ints or strings): vergence distance
  ``1000 / |gaze_point_3d - mean(eye centres)|`` dpt (Pupil's 3-D unit is the mm); direction of
  ``gaze_point_3d``.
* :attr:`GazeKind.EYE_RAY` (``gaze.3d.0.`` / ``gaze.3d.1.``: ``eye_center_3d``,
  ``gaze_normal_3d``; or a binocular datum whose gaze point is unusable, then from the mean eye
  centre and mean normal): vergence unknown; direction of the point ``c + n d`` on the eye's ray,
  ``d`` the datum's own gaze distance ``|gaze_point_3d - c|`` (Pupil puts a monocular gaze point
  at the last binocular gaze distance) or :attr:`TrackerConfig.monocular_distance_mm`.
* :attr:`GazeKind.NORM_POS` (``gaze.2d.*``, or 3-D fields unusable): vergence unknown; direction
  of ``norm_pos`` through the world camera's intrinsics (:meth:`WorldCamera.unproject`).

Every direction is taken from the world camera's origin -- the frame of ``gaze_point_3d`` and of
``norm_pos`` alike, so that the three kinds agree for one fixation -- then rotated into the
headset frame (:attr:`TrackerConfig.rotation`) and given as ``(atan(x/z), atan(y/z))`` rad, x
right, y down. Nothing depends on the display window's size.

A datum below :attr:`TrackerConfig.min_confidence` is :attr:`SampleStatus.LOW_CONFIDENCE`; one
without a valid timestamp, confidence or any usable gaze field is :attr:`SampleStatus.GARBAGE`.
:func:`encode_gaze_datum` builds datums the way Pupil's 3-D and 2-D mappers do (the synthetic
tracker and the tests use it).
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gazelayer.checks import real_number
from gazelayer.tracking import GazeSample
from gazelayer.tracking.camera import NotInImage
from gazelayer.tracking.config import TrackerConfig

__all__ = ["GazeKind", "SampleStatus", "Decoded", "decode_gaze_datum", "encode_gaze_datum", "gaze_direction"]


class GazeKind(enum.Enum):
    """Which fields a sample's direction (and vergence) came from."""

    BINOCULAR_3D = "binocular_3d"
    """Binocular 3-D gaze point: direction and vergence."""
    EYE_RAY = "eye_ray"
    """One eye's ray (monocular 3-D), or both eyes' mean ray: direction, vergence unknown."""
    NORM_POS = "norm_pos"
    """2-D ``norm_pos`` through the world camera: direction, vergence unknown."""


class SampleStatus(enum.Enum):
    """What became of one datum."""

    OK = "ok"
    """Decoded and accepted (its :class:`GazeKind` says whether the vergence is known)."""
    LOW_CONFIDENCE = "low_confidence"
    """Confidence below the threshold: dropped."""
    GARBAGE = "garbage"
    """Undecodable, missing or absurd fields: dropped."""
    LATE = "late"
    """Older than a sample already released by the reordering buffer: counted, not used."""


@dataclass(frozen=True)
class Decoded:
    """Result of :func:`decode_gaze_datum`. ``sample`` and ``kind`` are ``None`` for garbage;
    ``eye`` is 0 or 1 for one eye's data, ``None`` for both or unknown; ``reason`` says why a
    datum was dropped or why a richer kind was not possible."""

    status: SampleStatus
    sample: GazeSample | None
    kind: GazeKind | None = None
    eye: int | None = None
    reason: str = ""


class _Bad(Exception):
    pass


def _num(x: Any, what: str) -> float:
    try:
        return real_number(what, x)
    except ValueError as exc:
        raise _Bad(str(exc)[:120]) from None


def _vec(x: Any, n: int, what: str) -> np.ndarray:
    if isinstance(x, str | bytes) or not isinstance(x, Sequence | np.ndarray):
        raise _Bad(f"{what} is not a vector: {x!r}"[:120])
    if len(x) != n:
        raise _Bad(f"{what} must have {n} components, got {len(x)}")
    return np.array([_num(v, what) for v in x], dtype=np.float64)


_MISSING = object()


def _get(d: Mapping, key: str, default: Any = _MISSING) -> Any:
    if key in d:
        return d[key]
    kb = key.encode()
    if kb in d:
        return d[kb]
    if default is _MISSING:
        raise _Bad(f"missing field {key!r}")
    return default


def _has(d: Mapping, key: str) -> bool:
    return _get(d, key, None) is not None


def _eye(d: Any, eye: int, what: str) -> Any:
    """Per-eye entry of a binocular field; older Pupil versions use integer keys, newer strings."""
    if not isinstance(d, Mapping):
        raise _Bad(f"{what} is not a map of eyes")
    for k in (eye, str(eye), str(eye).encode()):
        if k in d:
            return d[k]
    raise _Bad(f"{what} has no eye {eye}")


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 0:
        raise _Bad(f"{what} is zero")
    return v / n


def gaze_direction(v: Sequence[float], config: TrackerConfig = TrackerConfig()) -> tuple[float, float]:
    """Headset-frame gaze angles ``(atan(x/z), atan(y/z))`` (rad) of a direction ``v`` in the
    world camera's frame, rotated by ``config.rotation``.

    Raises:
        ValueError: the direction does not point forward in the headset frame.
    """
    try:
        return _angles(np.asarray(v, dtype=np.float64), config)
    except _Bad as exc:
        raise ValueError(str(exc)) from None


def _angles(v_cam: np.ndarray, cfg: TrackerConfig) -> tuple[float, float]:
    v = cfg.rotation_array @ v_cam
    norm = float(np.linalg.norm(v))
    if not (np.isfinite(v).all() and norm > 0 and v[2] > 1e-6 * norm):
        raise _Bad(f"direction {v_cam.tolist()} does not point forward")
    return math.atan2(v[0], v[2]), math.atan2(v[1], v[2])


def _binocular(d: Mapping, cfg: TrackerConfig) -> tuple[float, np.ndarray]:
    """Vergence (dpt) and the gaze point (camera frame, mm)."""
    c0 = _vec(_eye(_get(d, "eye_centers_3d"), 0, "eye_centers_3d"), 3, "eye_centers_3d[0]")
    c1 = _vec(_eye(_get(d, "eye_centers_3d"), 1, "eye_centers_3d"), 3, "eye_centers_3d[1]")
    p = _vec(_get(d, "gaze_point_3d"), 3, "gaze_point_3d")
    dist_mm = float(np.linalg.norm(p - (c0 + c1) / 2))
    if not dist_mm > 0:
        raise _Bad("gaze_point_3d coincides with the eyes")
    vergence = 1000.0 / dist_mm
    if vergence > cfg.max_vergence_dpt:
        raise _Bad(f"vergence {vergence:.3g} dpt is nearer than {cfg.max_vergence_dpt} dpt")
    if not p[2] > 0:
        raise _Bad(f"gaze_point_3d {p.tolist()} is behind the camera")
    return vergence, p


def _ray_point(c: np.ndarray, n: np.ndarray, gaze_point: Any, cfg: TrackerConfig) -> np.ndarray:
    """The fixation on the ray ``c + t n``: at the datum's own gaze distance if it has a usable
    gaze point, else at ``monocular_distance_mm``."""
    dist = cfg.monocular_distance_mm
    if gaze_point is not None:
        try:
            t = float(np.linalg.norm(_vec(gaze_point, 3, "gaze_point_3d") - c))
            if t >= 1000.0 / cfg.max_vergence_dpt:
                dist = t
        except _Bad:
            pass
    return c + n * dist


def _monocular(d: Mapping, cfg: TrackerConfig) -> np.ndarray:
    c = _vec(_get(d, "eye_center_3d"), 3, "eye_center_3d")
    n = _unit(_vec(_get(d, "gaze_normal_3d"), 3, "gaze_normal_3d"), "gaze_normal_3d")
    return _ray_point(c, n, _get(d, "gaze_point_3d", None), cfg)


def _mean_ray(d: Mapping, cfg: TrackerConfig) -> np.ndarray:
    """Both eyes' mean ray (from the mean eye centre, or the origin without centres)."""
    normals = _get(d, "gaze_normals_3d")
    n0 = _unit(_vec(_eye(normals, 0, "gaze_normals_3d"), 3, "gaze_normals_3d[0]"), "gaze_normals_3d[0]")
    n1 = _unit(_vec(_eye(normals, 1, "gaze_normals_3d"), 3, "gaze_normals_3d[1]"), "gaze_normals_3d[1]")
    try:
        centres = _get(d, "eye_centers_3d")
        c = (
            _vec(_eye(centres, 0, "eye_centers_3d"), 3, "") + _vec(_eye(centres, 1, "eye_centers_3d"), 3, "")
        ) / 2
    except _Bad:
        c = np.zeros(3)
    return _ray_point(c, _unit(n0 + n1, "mean gaze normal"), None, cfg)


def _norm_pos(d: Mapping, cfg: TrackerConfig) -> np.ndarray:
    nx, ny = _vec(_get(d, "norm_pos"), 2, "norm_pos")
    e = cfg.max_norm_pos_excess
    if not (-e <= nx <= 1 + e and -e <= ny <= 1 + e):
        raise _Bad(f"norm_pos {(nx, ny)} far outside [0, 1]")
    try:
        return cfg.camera.unproject((nx, ny))
    except NotInImage as exc:
        raise _Bad(str(exc)[:160]) from None


_TOPIC_EYE = re.compile(r"gaze\.(?:2d|3d)\.([01])\.")


def _eye_id(d: Mapping) -> int | None:
    """0 or 1 for one eye's datum (from the topic, else from a one-element ``base_data``)."""
    topic = _get(d, "topic", None)
    if isinstance(topic, bytes):
        topic = topic.decode("utf-8", "replace")
    if isinstance(topic, str):
        m = _TOPIC_EYE.match(topic)
        if m:
            return int(m.group(1))
    base = _get(d, "base_data", None)
    if isinstance(base, Sequence) and not isinstance(base, str | bytes) and len(base) == 1:
        b = base[0]
        i = _get(b, "id", None) if isinstance(b, Mapping) else None
        if i in (0, 1) and not isinstance(i, bool):
            return int(i)
    return None


def decode_gaze_datum(datum: Any, config: TrackerConfig = TrackerConfig()) -> Decoded:
    """Classify one Pupil gaze datum and convert it to a :class:`GazeSample` (rules in the module
    docstring). Never raises on bad data: garbage comes back as :attr:`SampleStatus.GARBAGE`
    with a reason.

    Args:
        datum: a mapping with Pupil's gaze fields (``timestamp`` s, ``confidence`` 0..1,
            ``norm_pos``, 3-D fields in mm), string or bytes keys.
        config: camera, pose and thresholds.
    """
    if not isinstance(datum, Mapping):
        return Decoded(SampleStatus.GARBAGE, None, reason=f"not a map: {type(datum).__name__}")
    try:
        ts = _num(_get(datum, "timestamp"), "timestamp")
        conf = _num(_get(datum, "confidence"), "confidence")
        if not 0.0 <= conf <= 1.0:
            raise _Bad(f"confidence {conf} outside [0, 1]")
    except _Bad as exc:
        return Decoded(SampleStatus.GARBAGE, None, reason=str(exc))
    eye = _eye_id(datum)
    vergence: float | None = None
    gaze: tuple[float, float] | None = None
    kind: GazeKind | None = None
    reasons: list[str] = []
    binocular = _has(datum, "eye_centers_3d") or _has(datum, "gaze_normals_3d")
    attempts = []
    if binocular:
        attempts.append((GazeKind.BINOCULAR_3D, _binocular))
        attempts.append((GazeKind.EYE_RAY, lambda d, c: (None, _mean_ray(d, c))))
    elif _has(datum, "eye_center_3d") or _has(datum, "gaze_normal_3d"):
        attempts.append((GazeKind.EYE_RAY, lambda d, c: (None, _monocular(d, c))))
    attempts.append((GazeKind.NORM_POS, lambda d, c: (None, _norm_pos(d, c))))
    for k, attempt in attempts:
        try:
            v, point = attempt(datum, config)
            gaze = _angles(point, config)
        except _Bad as exc:
            reasons.append(f"{k.value}: {exc}")
            continue
        vergence, kind = v, k
        break
    if kind is None:
        return Decoded(SampleStatus.GARBAGE, None, eye=eye, reason="; ".join(reasons))
    sample = GazeSample(timestamp_s=ts, vergence_dpt=vergence, gaze_rad=gaze, confidence=conf)
    if binocular:
        eye = None
    if conf < config.min_confidence:
        return Decoded(
            SampleStatus.LOW_CONFIDENCE, sample, kind, eye, f"confidence {conf:.3g} < {config.min_confidence}"
        )
    return Decoded(SampleStatus.OK, sample, kind, eye, "; ".join(reasons))


def _fixation_point(
    gaze_rad: tuple[float, float], distance_mm: float, cyclop: np.ndarray, cfg: TrackerConfig
) -> np.ndarray:
    """The point seen from the camera's origin in headset direction ``gaze_rad`` that lies
    ``distance_mm`` from the cyclopean eye ``cyclop`` (camera frame, mm)."""
    d = cfg.rotation_array.T @ np.array([math.tan(gaze_rad[0]), math.tan(gaze_rad[1]), 1.0])
    d /= np.linalg.norm(d)
    b = float(d @ cyclop)
    disc = b * b - float(cyclop @ cyclop) + distance_mm**2
    if disc < 0:
        raise ValueError(f"no point {distance_mm} mm from the eyes along {gaze_rad}")
    return d * (b + math.sqrt(disc))


def encode_gaze_datum(
    sample: GazeSample,
    config: TrackerConfig = TrackerConfig(),
    *,
    kind: GazeKind = GazeKind.BINOCULAR_3D,
    eye: int = 0,
    eye_centers_mm: tuple[Sequence[float], Sequence[float]] = ((31.5, 0.0, 0.0), (-31.5, 0.0, 0.0)),
    integer_keys: bool = False,
    min_vergence_dpt: float = 1e-4,
) -> dict[str, Any]:
    """A Pupil gaze datum for ``sample``, built as Pupil's mappers build theirs.

    The fixation lies along ``sample.gaze_rad`` (headset frame, seen from the camera's origin)
    at ``1000 / vergence_dpt`` mm from the eyes' midpoint (vergences below ``min_vergence_dpt``
    are placed at ``1 / min_vergence_dpt`` m; a sample without vergence at
    ``config.monocular_distance_mm``).

    * :attr:`GazeKind.BINOCULAR_3D` (topic ``gaze.3d.01.``; needs a vergence): gaze point = the
      fixation, unit normals from each eye centre to it, ``norm_pos`` its projection.
      :func:`decode_gaze_datum` inverts this exactly (to rounding).
    * :attr:`GazeKind.EYE_RAY` (``gaze.3d.<eye>.``): eye ``eye``'s centre and unit normal towards
      the fixation, gaze point on that ray at the fixation's distance from the eyes' midpoint
      (Pupil's monocular rule: the last binocular gaze distance), ``norm_pos`` its projection.
    * :attr:`GazeKind.NORM_POS` (``gaze.2d.01.``): only ``norm_pos``, the fixation's projection.

    Args:
        sample: the reading (timestamp, confidence, direction, vergence).
        config: camera and pose.
        kind: which datum to build.
        eye: the eye of an :attr:`GazeKind.EYE_RAY` datum (0 = right, x > 0, as in Pupil).
        eye_centers_mm: centres of eye 0 and eye 1 in the camera frame (mm); default 63 mm apart
            around the camera's origin.
        integer_keys: integer per-eye keys (Pupil before v1.9) instead of strings.
        min_vergence_dpt: see above.
    """
    if not isinstance(kind, GazeKind):
        raise ValueError(f"kind must be a GazeKind, got {kind!r}")
    if eye not in (0, 1) or isinstance(eye, bool):
        raise ValueError(f"eye must be 0 or 1, got {eye!r}")
    centres = [np.asarray(c, dtype=np.float64) for c in eye_centers_mm]
    if len(centres) != 2 or any(c.shape != (3,) or not np.isfinite(c).all() for c in centres):
        raise ValueError(f"eye_centers_mm must be two 3-vectors in mm, got {eye_centers_mm!r}")
    cyclop = (centres[0] + centres[1]) / 2
    if sample.vergence_dpt is None:
        if kind is GazeKind.BINOCULAR_3D:
            raise ValueError("a binocular datum needs a sample with a vergence")
        distance = config.monocular_distance_mm
    else:
        distance = 1000.0 / max(
            sample.vergence_dpt, real_number("min_vergence_dpt", min_vergence_dpt, positive=True)
        )
    p = _fixation_point(sample.gaze_rad, distance, cyclop, config)
    out: dict[str, Any] = {"timestamp": sample.timestamp_s, "confidence": sample.confidence}
    key = (lambda k: k) if integer_keys else str
    if kind is GazeKind.BINOCULAR_3D:
        normals = [(p - c) / np.linalg.norm(p - c) for c in centres]
        out.update(
            topic="gaze.3d.01.",
            norm_pos=list(config.camera.project(p)),
            gaze_point_3d=p.tolist(),
            eye_centers_3d={key(i): centres[i].tolist() for i in (0, 1)},
            gaze_normals_3d={key(i): normals[i].tolist() for i in (0, 1)},
            base_data=[_pupil_stub(sample, 0), _pupil_stub(sample, 1)],
        )
    elif kind is GazeKind.EYE_RAY:
        c = centres[eye]
        n = (p - c) / np.linalg.norm(p - c)
        g = c + n * float(np.linalg.norm(p - cyclop))
        out.update(
            topic=f"gaze.3d.{eye}.",
            norm_pos=list(config.camera.project(g)),
            gaze_point_3d=g.tolist(),
            eye_center_3d=c.tolist(),
            gaze_normal_3d=n.tolist(),
            base_data=[_pupil_stub(sample, eye)],
        )
    else:
        out.update(
            topic="gaze.2d.01.",
            norm_pos=list(config.camera.project(p)),
            base_data=[_pupil_stub(sample, 0), _pupil_stub(sample, 1)],
        )
    return out


def _pupil_stub(sample: GazeSample, eye: int) -> dict[str, Any]:
    """The fields of a pupil datum that gaze consumers read from ``base_data``."""
    return {
        "topic": f"pupil.{eye}",
        "id": eye,
        "timestamp": sample.timestamp_s,
        "confidence": sample.confidence,
    }
