"""How tracker data becomes gaze samples: the tracker config (paper Sec. 3.1, 4).

One frozen :class:`TrackerConfig` holds everything the decoder and the sources need: the
tracker's set-up (Pupil Core on a headset, or Pupil's HMD calibration), the world camera's
intrinsics (for ``norm_pos``), the world camera's full rigid pose relative to the display (the
*display frame* every gaze direction is given in), the eye the display serves, the
plausibility thresholds, and the reordering buffer. :func:`load_tracker_config` reads it from a
small TOML file (``gazelayer run --tracker-config FILE``)::

    [tracker]
    setup = "core"                 # or "hmd": Pupil's HMD calibration (hmd-eyes), see below

    [display]
    eye = "cyclopean"              # the eye the display serves: "cyclopean", "left" or "right"

    [world_camera]                 # leave out for Pupil's default world camera at 1280x720
    intrinsics_file = "world.intrinsics"   # Pupil Capture's own camera calibration, or:
    # resolution = [1280, 720]
    # camera_matrix = [[829.35, 0, 659.93], [0, 799.57, 373.08], [0, 0, 1]]
    # dist_coefs = [-0.4374, 0.1906, -0.00125, 0.00187, -0.0392]
    # model = "radial"             # or "fisheye"

    [pose]                         # world camera -> display frame; default identity
    rotation_deg = [0.0, 0.0, 0.0]         # rotation vector (axis * angle, degrees), or:
    # rotation_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    translation_mm = [0.0, 0.0, 0.0]       # the world camera's origin in the display frame

    [decode]
    min_confidence = 0.6
    max_vergence_dpt = 10.0
    reorder_ms = 0                 # fixed part of the reordering delay
    max_reorder_ms = 80            # the adaptive delay grows up to this when late samples appear
    restart_jump_s = 1.0
    monocular_distance_mm = 500

Every key is optional; an unknown key is an error (a typo must not silently leave a default).

**The display frame** (mm; x right, y down, z along the display's axis) has its origin at the
eye the display serves, where the display's design puts it. A point ``p`` in the world camera's
frame is ``R p + t`` in it (``R`` = ``[pose]``'s rotation, ``t`` = ``translation_mm``). Gaze
directions are taken from the display's eye: Pupil's measured eye centres when a datum (or the
last binocular datum) carries them, the origin (``-R^T t`` in the camera's frame) otherwise.

**Set-ups.** ``setup = "core"`` (default): Pupil Core's world camera is the tracker's frame, with
Pupil's shipped intrinsics (or ``[world_camera]``). ``setup = "hmd"``: Pupil's HMD calibration
(``GazerHMD3D``, used by hmd-eyes) fits the eyes in the HMD's own frame (mm, with Unity's y up
flipped to y down before the fit, so its gaze arrives x right, y down, z forward) and projects
``norm_pos`` through Pupil's ``Dummy_Camera`` (f = 1000 px, principal point at the image centre,
no distortion); the preset's defaults are that camera at 1280x720 and the identity pose (the
HMD's origin is the display's eye). ``[world_camera]`` with ``resolution`` sets the
dummy camera's size; ``[pose]`` still applies.
"""

from __future__ import annotations

import enum
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gazelayer.checks import real_number
from gazelayer.tracking.camera import CameraModel, WorldCamera, rotation_matrix

__all__ = ["TrackerConfig", "TrackerSetup", "DisplayEye", "load_tracker_config"]

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


class TrackerSetup(enum.Enum):
    """How the tracker is calibrated, which fixes its frame and its ``norm_pos`` camera."""

    CORE = "core"
    """Pupil Core (on a headset): gaze in the world camera's frame, ``norm_pos`` in its image."""
    HMD = "hmd"
    """Pupil's HMD calibration (``GazerHMD3D``, hmd-eyes): gaze in the HMD's frame (mm, y down
    after Pupil's y flip), ``norm_pos`` through Pupil's ``Dummy_Camera``."""


class DisplayEye(enum.Enum):
    """The eye a display serves: every gaze direction is taken from it."""

    CYCLOPEAN = "cyclopean"
    """The midpoint of Pupil's two eye centres."""
    LEFT = "left"
    """The user's left eye (Pupil's eye 1, x < 0)."""
    RIGHT = "right"
    """The user's right eye (Pupil's eye 0, x > 0)."""

    @property
    def pupil_id(self) -> int | None:
        """Pupil's id of this eye (0 right, 1 left), ``None`` for the cyclopean eye."""
        return {DisplayEye.RIGHT: 0, DisplayEye.LEFT: 1}.get(self)


@dataclass(frozen=True)
class TrackerConfig:
    """Decoding, ordering and geometry of one eye tracker.

    Attributes:
        camera: the world camera whose image ``norm_pos`` is normalised to.
        rotation: 3x3 rotation taking directions in the world camera's frame to the display frame
            (x right, y down, z along the display's axis; module docstring); identity when the
            camera looks along the display's axis.
        translation_mm: the world camera's origin in the display frame (mm), whose origin is the
            display's eye: ``p_display = rotation @ p_camera + translation_mm``. It places the
            display's eye for data that carry no eye centre (2-D ``norm_pos`` before any 3-D
            datum); Pupil's own eye centres take precedence when known.
        eye: the eye the display serves (:class:`DisplayEye`); directions are taken from it.
        setup: the tracker's set-up (:class:`TrackerSetup`; :meth:`hmd` builds the HMD preset).
        min_confidence: samples below this confidence (Pupil's 0..1) are dropped; Pupil Labs
            recommend 0.6, and Pupil itself maps pupils below 0.6 monocularly.
        max_vergence_dpt: a binocular gaze point nearer than this (dpt; default 10 dpt, 10 cm) is
            absurd: its vergence is not used, its direction comes from the eye rays.
        max_norm_pos_excess: ``norm_pos`` may leave [0, 1] by this much before it counts as absurd.
        restart_jump_s: a timestamp that jumps back by more than this (s) is a tracker restart
            (ordering restarts); a smaller step back is a late sample.
        reorder_s: samples wait at least this long (s, on the runtime's clock) in the
            reordering buffer; 0 (the default): none. Pupil's matcher publishes the datums we
            keep (confidence >= 0.6) in timestamp order, so a fixed delay only adds latency.
        max_reorder_s: the **adaptive** delay's cap (s; 0: fixed at ``reorder_s``). A sample
            older than one already released is late (counted, not used); each late sample raises
            the delay to what would have kept it (its arrival minus the arrival of the oldest
            released sample newer than it) plus :data:`REORDER_MARGIN_S`, when that is within
            this cap (a later one could not have been kept and changes nothing). The delay never
            shrinks within a source's life.
        monocular_distance_mm: distance (mm) along a monocular eye ray at which the fixation is
            placed when the datum carries no gaze point of its own (Pupil's initial gaze distance,
            500 mm); Pupil's monocular datums place theirs at the last binocular gaze distance.
    """

    camera: WorldCamera = field(default_factory=WorldCamera.pupil_default)
    rotation: tuple[tuple[float, float, float], ...] = _IDENTITY
    translation_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    eye: DisplayEye = DisplayEye.CYCLOPEAN
    setup: TrackerSetup = TrackerSetup.CORE
    min_confidence: float = 0.6
    max_vergence_dpt: float = 10.0
    max_norm_pos_excess: float = 0.5
    restart_jump_s: float = 1.0
    reorder_s: float = 0.0
    max_reorder_s: float = 0.08
    monocular_distance_mm: float = 500.0

    def __post_init__(self) -> None:
        if not isinstance(self.camera, WorldCamera):
            raise ValueError(f"camera must be a WorldCamera, got {type(self.camera).__name__}")
        r = rotation_matrix(self.rotation, "rotation")
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in r))
        t = np.asarray(self.translation_mm, dtype=np.float64) if _numeric(self.translation_mm) else None
        if t is None or t.shape != (3,) or not np.isfinite(t).all():
            raise ValueError(f"translation_mm must be 3 finite numbers (mm), got {self.translation_mm!r}")
        object.__setattr__(self, "translation_mm", tuple(float(v) for v in t))
        if not isinstance(self.eye, DisplayEye):
            raise ValueError(f"eye must be a DisplayEye, got {self.eye!r}")
        if not isinstance(self.setup, TrackerSetup):
            raise ValueError(f"setup must be a TrackerSetup, got {self.setup!r}")
        c = real_number("min_confidence", self.min_confidence)
        if not 0.0 <= c <= 1.0:
            raise ValueError(f"min_confidence must lie in [0, 1], got {self.min_confidence!r}")
        real_number("max_vergence_dpt", self.max_vergence_dpt, positive=True)
        real_number("max_norm_pos_excess", self.max_norm_pos_excess, nonnegative=True)
        real_number("restart_jump_s", self.restart_jump_s, positive=True)
        real_number("reorder_s", self.reorder_s, nonnegative=True)
        real_number("max_reorder_s", self.max_reorder_s, nonnegative=True)
        real_number("monocular_distance_mm", self.monocular_distance_mm, positive=True)

    @classmethod
    def hmd(cls, resolution_px: tuple[int, int] = (1280, 720), **kwargs: Any) -> TrackerConfig:
        """The preset for Pupil's HMD calibration (``GazerHMD3D`` / hmd-eyes): gaze in the HMD's
        frame (mm, y down), ``norm_pos`` through Pupil's ``Dummy_Camera`` of ``resolution_px``
        (the HMD Streaming source's size; 1280x720 before its first frame), the identity pose;
        other fields from ``kwargs``."""
        kwargs.setdefault("camera", WorldCamera.pupil_dummy(resolution_px))
        return cls(setup=TrackerSetup.HMD, **kwargs)

    @property
    def rotation_array(self) -> np.ndarray:
        """:attr:`rotation` as a ``(3, 3)`` float64 array."""
        return np.asarray(self.rotation, dtype=np.float64)

    @property
    def translation_array(self) -> np.ndarray:
        """:attr:`translation_mm` as a ``(3,)`` float64 array (mm)."""
        return np.asarray(self.translation_mm, dtype=np.float64)

    @property
    def display_eye_in_camera_mm(self) -> np.ndarray:
        """The display frame's origin (the display's eye) in the world camera's frame (mm)."""
        return -(self.rotation_array.T @ self.translation_array)


REORDER_MARGIN_S = 0.005
"""Added to the delay a late sample asks for (s): one Pupil eye-camera period at 200 Hz."""


def _numeric(value: Any) -> bool:
    try:
        return np.asarray(value).dtype.kind in "iuf"
    except (ValueError, TypeError):
        return False


_SECTIONS = {
    "tracker": {"setup"},
    "display": {"eye"},
    "world_camera": {"intrinsics_file", "resolution", "camera_matrix", "dist_coefs", "model"},
    "pose": {"rotation_deg", "rotation_matrix", "translation_mm"},
    "decode": {
        "min_confidence",
        "max_vergence_dpt",
        "max_norm_pos_excess",
        "restart_jump_s",
        "reorder_ms",
        "max_reorder_ms",
        "monocular_distance_mm",
    },
}


def _enum(enum_type: type[enum.Enum], value: Any, where: str) -> Any:
    try:
        return enum_type(value)
    except ValueError:
        known = ", ".join(repr(e.value) for e in enum_type)
        raise ValueError(f"{where} must be one of {known}, got {value!r}") from None


def _camera(sec: dict[str, Any], base_dir: str, where: str, setup: TrackerSetup) -> WorldCamera:
    res = sec.get("resolution")
    if res is not None and not (isinstance(res, list) and len(res) == 2):
        raise ValueError(f"{where}: world_camera.resolution must be [width, height], got {res!r}")
    if setup is TrackerSetup.HMD:
        extra = sorted(set(sec) - {"resolution"})
        if extra:
            raise ValueError(
                f'{where}: setup = "hmd" uses Pupil\'s Dummy_Camera; [world_camera] takes only resolution, '
                f"got {extra}"
            )
        return WorldCamera.pupil_dummy(tuple(res) if res else (1280, 720))
    if "intrinsics_file" in sec:
        extra = {"camera_matrix", "dist_coefs", "model"} & set(sec)
        if extra:
            raise ValueError(f"{where}: world_camera.intrinsics_file excludes {sorted(extra)}")
        path = os.path.join(base_dir, os.path.expanduser(str(sec["intrinsics_file"])))
        return WorldCamera.from_pupil_intrinsics(path, tuple(res) if res else None)
    if "camera_matrix" in sec or "dist_coefs" in sec:
        missing = [k for k in ("resolution", "camera_matrix", "dist_coefs") if k not in sec]
        if missing:
            raise ValueError(f"{where}: world_camera needs {missing} with explicit intrinsics")
        try:
            model = CameraModel(sec.get("model", "radial"))
        except ValueError:
            raise ValueError(
                f"{where}: world_camera.model must be radial or fisheye, got {sec['model']!r}"
            ) from None
        return WorldCamera(tuple(res), sec["camera_matrix"], sec["dist_coefs"], model, name=where)
    if "model" in sec:
        raise ValueError(f"{where}: world_camera.model needs camera_matrix and dist_coefs")
    return WorldCamera.pupil_default(tuple(res) if res else (1280, 720))


def load_tracker_config(path: str | os.PathLike) -> TrackerConfig:
    """Read a tracker config TOML file (format in the module docstring).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not TOML, an unknown section or key, or a bad value (the message names it).
    """
    p = os.fspath(path)
    with open(p, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{p} is not valid TOML: {exc}") from None
    for name, sec in data.items():
        if name not in _SECTIONS or not isinstance(sec, dict):
            raise ValueError(f"{p}: unknown section [{name}] (known: {', '.join(sorted(_SECTIONS))})")
        unknown = sorted(set(sec) - _SECTIONS[name])
        if unknown:
            raise ValueError(f"{p}: unknown key(s) {unknown} in [{name}] (known: {sorted(_SECTIONS[name])})")
    try:
        setup = _enum(TrackerSetup, data.get("tracker", {}).get("setup", "core"), "tracker.setup")
        kw: dict[str, Any] = {
            "setup": setup,
            "eye": _enum(DisplayEye, data.get("display", {}).get("eye", "cyclopean"), "display.eye"),
        }
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
    kw["camera"] = _camera(data.get("world_camera", {}), os.path.dirname(p), p, setup)
    pose = dict(data.get("pose", {}))
    if "translation_mm" in pose:
        kw["translation_mm"] = pose.pop("translation_mm")
    if len(pose) > 1:
        raise ValueError(f"{p}: [pose] takes rotation_deg or rotation_matrix, not both")
    for key, value in pose.items():
        try:
            kw["rotation"] = rotation_matrix(value, f"pose.{key}")
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None
    try:
        for key, value in data.get("decode", {}).items():
            if key in ("reorder_ms", "max_reorder_ms"):
                name = key[: -len("_ms")] + "_s"
                kw[name] = real_number(f"decode.{key}", value, nonnegative=True) / 1000.0
            else:
                kw[key] = value
        return TrackerConfig(**kw)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
