"""Pupil Core gaze datums -> :class:`~gazelayer.tracking.GazeSample` (paper Sec. 3.1, 4).

One decoder for every gaze topic Pupil publishes, classified by the datum's fields (the topic
is only a hint for the eye). Every direction is **from the display's eye to the fixation
point**, in the display frame (:class:`~gazelayer.tracking.config.TrackerConfig`: the world
camera's rigid pose ``p_display = R p_camera + t``, the eye the display serves), given as
``(atan(x/z), atan(y/z))`` rad, x right, y down:

* :attr:`GazeKind.BINOCULAR_3D` (``gaze.3d.01.``: ``gaze_point_3d``, ``eye_centers_3d``,
  ``gaze_normals_3d``, per-eye maps keyed 0/1 as ints or strings): the fixation is
  ``gaze_point_3d``; the display's eye is the midpoint of the two eye centres (cyclopean), eye 1
  (left) or eye 0 (right). Vergence ``1000 / |gaze_point_3d - mean(eye centres)|`` dpt (Pupil's
  3-D unit is the mm), whatever the display's eye.
* :attr:`GazeKind.EYE_RAY` (``gaze.3d.0.`` / ``gaze.3d.1.``: ``eye_center_3d``,
  ``gaze_normal_3d``; or a binocular datum whose gaze point is unusable, then the mean eye
  centre and mean normal): vergence unknown; the fixation is the point on the eye's ray at the
  **fused distance** from the display's eye (below).
* :attr:`GazeKind.NORM_POS` (``gaze.2d.*``, or 3-D fields unusable): vergence unknown; the
  fixation is the point on the world camera's ray through ``norm_pos``
  (:meth:`WorldCamera.unproject`) at the fused distance from the display's eye. *Parallax
  assumption:* the fixation is at the fused distance; when it is really at ``D_true`` the
  direction errs by about ``b |1/D_fused - 1/D_true|`` rad, ``b`` the camera's offset from the
  display's eye across the line of sight (Pupil's own monocular ``norm_pos`` has the same).

The fused distance and, for data without eye centres, the eyes come from an :class:`EyeContext`:
what the last accepted binocular datum measured (the intake keeps it). Without one, the fused
distance is a monocular datum's own (Pupil puts its gaze point at the last binocular gaze
distance) or :attr:`TrackerConfig.monocular_distance_mm`, and the display's eye is the display
frame's origin (``-R^T t`` in the camera's frame). A monocular datum of the eye the display
serves needs neither: its direction is its own gaze normal.

A datum below :attr:`TrackerConfig.min_confidence`, or of confidence 0 (no pupil), is
:attr:`SampleStatus.LOW_CONFIDENCE` (with a sample when its fields decode); one without a valid
timestamp, confidence or any usable gaze field is :attr:`SampleStatus.GARBAGE`.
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
from gazelayer.tracking.config import DisplayEye, TrackerConfig

__all__ = [
    "GazeKind",
    "SampleStatus",
    "Decoded",
    "EyeContext",
    "decode_gaze_datum",
    "encode_gaze_datum",
    "gaze_direction",
]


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
class EyeContext:
    """What one binocular datum measured of the eyes, for the data that do not (monocular and
    2-D datums that follow it).

    Attributes:
        eye_centers_mm: Pupil's eye 0 (right) and eye 1 (left) centres in the tracker's frame (mm).
        fused_distance_mm: distance (mm) from the display's eye to that datum's gaze point.
    """

    eye_centers_mm: tuple[tuple[float, float, float], tuple[float, float, float]]
    fused_distance_mm: float

    def __post_init__(self) -> None:
        c = np.asarray(self.eye_centers_mm, dtype=np.float64)
        if c.shape != (2, 3) or not np.isfinite(c).all():
            raise ValueError(f"eye_centers_mm must be two 3-vectors (mm), got {self.eye_centers_mm!r}")
        object.__setattr__(self, "eye_centers_mm", tuple(tuple(float(v) for v in row) for row in c))
        object.__setattr__(
            self, "fused_distance_mm", real_number("fused_distance_mm", self.fused_distance_mm, positive=True)
        )


@dataclass(frozen=True)
class Decoded:
    """Result of :func:`decode_gaze_datum`. ``sample`` and ``kind`` are ``None`` for garbage;
    ``eye`` is 0 or 1 for one eye's data, ``None`` for both or unknown; ``reason`` says why a
    datum was dropped or why a richer kind was not possible; ``context`` is what an accepted
    binocular datum measured of the eyes (``None`` otherwise)."""

    status: SampleStatus
    sample: GazeSample | None
    kind: GazeKind | None = None
    eye: int | None = None
    reason: str = ""
    context: EyeContext | None = None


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
    """Display-frame gaze angles ``(atan(x/z), atan(y/z))`` (rad) of a direction ``v`` in the
    world camera's frame, rotated by ``config.rotation`` (a direction: the translation plays
    no part).

    Raises:
        ValueError: the direction does not point forward in the display frame.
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


def _along(origin: np.ndarray, u: np.ndarray, centre: np.ndarray, distance_mm: float) -> np.ndarray:
    """The point ``origin + s u`` (``s > 0``, ``u`` a unit vector) at ``distance_mm`` from
    ``centre``."""
    w = origin - centre
    b = float(u @ w)
    disc = b * b - float(w @ w) + distance_mm * distance_mm
    s = -b + math.sqrt(disc) if disc >= 0 else -1.0
    if not s > 0:
        raise _Bad(f"no point {distance_mm:.4g} mm from the display's eye along the ray")
    return origin + s * u


def _eye_of(centres: tuple[np.ndarray, np.ndarray], eye: DisplayEye) -> np.ndarray:
    """The display's eye from Pupil's eye 0 (right) and eye 1 (left) centres."""
    if eye is DisplayEye.CYCLOPEAN:
        return (centres[0] + centres[1]) / 2
    return centres[eye.pupil_id]


def _context_eye(cfg: TrackerConfig, ctx: EyeContext | None) -> np.ndarray:
    """The display's eye for a datum without eye centres (tracker frame, mm)."""
    if ctx is None:
        return cfg.display_eye_in_camera_mm
    c = ctx.eye_centers_mm
    return _eye_of((np.asarray(c[0]), np.asarray(c[1])), cfg.eye)


def _binocular(d: Mapping, cfg: TrackerConfig) -> tuple[float, np.ndarray, np.ndarray, EyeContext]:
    """Vergence (dpt), the gaze point and the display's eye (tracker frame, mm), and the context."""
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
    e = _eye_of((c0, c1), cfg.eye)
    fused = float(np.linalg.norm(p - e))
    if not fused > 0:
        raise _Bad("gaze_point_3d coincides with the display's eye")
    return vergence, p, e, EyeContext((tuple(c0), tuple(c1)), fused)


def _fused_mm(cfg: TrackerConfig, ctx: EyeContext | None, own_mm: float | None = None) -> float:
    """The fused distance: the last binocular datum's, else the datum's own, else the default."""
    if ctx is not None:
        return ctx.fused_distance_mm
    if own_mm is not None and own_mm >= 1000.0 / cfg.max_vergence_dpt:
        return own_mm
    return cfg.monocular_distance_mm


def _monocular(
    d: Mapping, eye: int | None, cfg: TrackerConfig, ctx: EyeContext | None
) -> tuple[np.ndarray, np.ndarray]:
    """The fixation and the display's eye of one eye's ray (tracker frame, mm)."""
    c = _vec(_get(d, "eye_center_3d"), 3, "eye_center_3d")
    n = _unit(_vec(_get(d, "gaze_normal_3d"), 3, "gaze_normal_3d"), "gaze_normal_3d")
    if eye is not None and eye == cfg.eye.pupil_id:
        return c + n * cfg.monocular_distance_mm, c  # the display's own eye: its gaze normal
    if ctx is not None and eye is not None:
        # the display's eye where the last binocular datum had it relative to this eye
        e = c + (_context_eye(cfg, ctx) - np.asarray(ctx.eye_centers_mm[eye]))
    else:
        e = _context_eye(cfg, ctx)
    own = None
    g = _get(d, "gaze_point_3d", None)
    if g is not None:
        try:
            own = float(np.linalg.norm(_vec(g, 3, "gaze_point_3d") - c))
        except _Bad:
            own = None
    return _along(c, n, e, _fused_mm(cfg, ctx, own)), e


def _mean_ray(d: Mapping, cfg: TrackerConfig, ctx: EyeContext | None) -> tuple[np.ndarray, np.ndarray]:
    """Both eyes' mean ray (from the mean eye centre, or the display's eye without centres)."""
    normals = _get(d, "gaze_normals_3d")
    n0 = _unit(_vec(_eye(normals, 0, "gaze_normals_3d"), 3, "gaze_normals_3d[0]"), "gaze_normals_3d[0]")
    n1 = _unit(_vec(_eye(normals, 1, "gaze_normals_3d"), 3, "gaze_normals_3d[1]"), "gaze_normals_3d[1]")
    try:
        centres = _get(d, "eye_centers_3d")
        c0 = _vec(_eye(centres, 0, "eye_centers_3d"), 3, "")
        c1 = _vec(_eye(centres, 1, "eye_centers_3d"), 3, "")
        c, e = (c0 + c1) / 2, _eye_of((c0, c1), cfg.eye)
    except _Bad:
        c = e = _context_eye(cfg, ctx)
    return _along(c, _unit(n0 + n1, "mean gaze normal"), e, _fused_mm(cfg, ctx)), e


def _norm_pos(d: Mapping, cfg: TrackerConfig, ctx: EyeContext | None) -> tuple[np.ndarray, np.ndarray]:
    """The fixation on the camera's ray through ``norm_pos``, and the display's eye."""
    nx, ny = _vec(_get(d, "norm_pos"), 2, "norm_pos")
    e = cfg.max_norm_pos_excess
    if not (-e <= nx <= 1 + e and -e <= ny <= 1 + e):
        raise _Bad(f"norm_pos {(nx, ny)} far outside [0, 1]")
    try:
        u = cfg.camera.unproject((nx, ny))
    except NotInImage as exc:
        raise _Bad(str(exc)[:160]) from None
    eye = _context_eye(cfg, ctx)
    return _along(np.zeros(3), u, eye, _fused_mm(cfg, ctx)), eye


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


def decode_gaze_datum(
    datum: Any, config: TrackerConfig = TrackerConfig(), context: EyeContext | None = None
) -> Decoded:
    """Classify one Pupil gaze datum and convert it to a :class:`GazeSample` (rules in the module
    docstring). Never raises on bad data: garbage comes back as :attr:`SampleStatus.GARBAGE`
    with a reason.

    Args:
        datum: a mapping with Pupil's gaze fields (``timestamp`` s, ``confidence`` 0..1,
            ``norm_pos``, 3-D fields in mm), string or bytes keys.
        config: camera, pose, the display's eye and thresholds.
        context: the last accepted binocular datum's eyes and fused distance (for monocular and
            2-D datums); ``None``: the config's display eye and default distance.
    """
    if not isinstance(datum, Mapping):
        return Decoded(SampleStatus.GARBAGE, None, reason=f"not a map: {type(datum).__name__}")
    if context is not None and not isinstance(context, EyeContext):
        raise TypeError(f"context must be an EyeContext or None, got {type(context).__name__}")
    try:
        ts = _num(_get(datum, "timestamp"), "timestamp")
        conf = _num(_get(datum, "confidence"), "confidence")
        if not 0.0 <= conf <= 1.0:
            raise _Bad(f"confidence {conf} outside [0, 1]")
    except _Bad as exc:
        return Decoded(SampleStatus.GARBAGE, None, reason=str(exc))
    eye = _eye_id(datum)
    low = conf < config.min_confidence or conf == 0.0
    low_reason = f"confidence {conf:.3g} < {config.min_confidence}" if conf else "confidence 0 (no pupil)"
    binocular = _has(datum, "eye_centers_3d") or _has(datum, "gaze_normals_3d")
    attempts = []
    if binocular:
        attempts.append((GazeKind.BINOCULAR_3D, lambda d, c, x: _binocular(d, c)))
        attempts.append((GazeKind.EYE_RAY, lambda d, c, x: (None, *_mean_ray(d, c, x), None)))
    elif _has(datum, "eye_center_3d") or _has(datum, "gaze_normal_3d"):
        attempts.append((GazeKind.EYE_RAY, lambda d, c, x: (None, *_monocular(d, eye, c, x), None)))
    attempts.append((GazeKind.NORM_POS, lambda d, c, x: (None, *_norm_pos(d, c, x), None)))
    reasons: list[str] = []
    for kind, attempt in attempts:
        try:
            vergence, point, from_eye, ctx = attempt(datum, config, context)
            gaze = _angles(point - from_eye, config)
        except _Bad as exc:
            reasons.append(f"{kind.value}: {exc}")
            continue
        sample = GazeSample(timestamp_s=ts, vergence_dpt=vergence, gaze_rad=gaze, confidence=conf)
        eye_out = None if binocular else eye
        if low:
            return Decoded(SampleStatus.LOW_CONFIDENCE, sample, kind, eye_out, low_reason)
        return Decoded(SampleStatus.OK, sample, kind, eye_out, "; ".join(reasons), ctx)
    if low:  # a datum without a pupil often carries no usable gaze either: still low confidence
        return Decoded(SampleStatus.LOW_CONFIDENCE, None, None, eye, low_reason + "; " + "; ".join(reasons))
    return Decoded(SampleStatus.GARBAGE, None, eye=eye, reason="; ".join(reasons))


def _fixation(
    gaze_rad: tuple[float, float], distance_mm: float, centres: list[np.ndarray], cfg: TrackerConfig
) -> np.ndarray:
    """The point (tracker frame, mm) seen from the display's eye in display-frame direction
    ``gaze_rad`` that lies ``distance_mm`` from the eyes' midpoint."""
    u = cfg.rotation_array.T @ np.array([math.tan(gaze_rad[0]), math.tan(gaze_rad[1]), 1.0])
    u /= np.linalg.norm(u)
    try:
        return _along(
            _eye_of((centres[0], centres[1]), cfg.eye), u, (centres[0] + centres[1]) / 2, distance_mm
        )
    except _Bad:
        raise ValueError(f"no point {distance_mm} mm from the eyes along {gaze_rad}") from None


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

    The fixation lies along ``sample.gaze_rad`` (display frame, seen from ``config.eye``) at
    ``1000 / vergence_dpt`` mm from the eyes' midpoint (vergences below ``min_vergence_dpt``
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
        config: camera, pose and the display's eye.
        kind: which datum to build.
        eye: the eye of an :attr:`GazeKind.EYE_RAY` datum (0 = right, x > 0, as in Pupil).
        eye_centers_mm: centres of eye 0 and eye 1 in the tracker's frame (mm); default 63 mm
            apart around the camera's origin.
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
    p = _fixation(sample.gaze_rad, distance, centres, config)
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
