"""How tracker data becomes gaze samples: the tracker config (paper Sec. 3.1, 4).

One frozen :class:`TrackerConfig` holds everything the decoder and the sources need: the world
camera's intrinsics (for ``norm_pos``), the world camera's orientation relative to the display's
virtual image (the *headset frame* every gaze direction is given in), the plausibility
thresholds, and the reordering buffer. :func:`load_tracker_config` reads it from a small TOML
file (``gazelayer run --tracker-config FILE``)::

    [world_camera]                 # leave out for Pupil's default world camera at 1280x720
    intrinsics_file = "world.intrinsics"   # Pupil Capture's own camera calibration, or:
    # resolution = [1280, 720]
    # camera_matrix = [[829.35, 0, 659.93], [0, 799.57, 373.08], [0, 0, 1]]
    # dist_coefs = [-0.4374, 0.1906, -0.00125, 0.00187, -0.0392]
    # model = "radial"             # or "fisheye"

    [pose]                         # world camera -> display's virtual image; default identity
    rotation_deg = [0.0, 0.0, 0.0]         # rotation vector (axis * angle, degrees), or:
    # rotation_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]

    [decode]
    min_confidence = 0.6
    max_vergence_dpt = 10.0
    reorder_ms = 80
    restart_jump_s = 1.0
    monocular_distance_mm = 500

Every key is optional; an unknown key is an error (a typo must not silently leave a default).
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gazelayer.checks import real_number
from gazelayer.inputs import InputKind, finite_tree, read_text
from gazelayer.tracking.camera import CameraModel, WorldCamera, rotation_matrix

__all__ = ["TrackerConfig", "load_tracker_config"]

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True)
class TrackerConfig:
    """Decoding, ordering and geometry of one eye tracker.

    Attributes:
        camera: the world camera whose image ``norm_pos`` is normalised to.
        rotation: 3x3 rotation taking directions in the world camera's frame to the headset frame
            (the display's virtual image: x right, y down, z along the display's axis); identity
            when the camera looks along the display's axis. Both frames share their origin: the
            translation between the camera and the eye is not modelled (see the README).
        min_confidence: samples below this confidence (Pupil's 0..1) are dropped; Pupil Labs
            recommend 0.6, and Pupil itself maps pupils below 0.6 monocularly.
        max_vergence_dpt: a binocular gaze point nearer than this (dpt; default 10 dpt, 10 cm) is
            absurd: its vergence is not used, its direction comes from the eye rays.
        max_norm_pos_excess: ``norm_pos`` may leave [0, 1] by this much before it counts as absurd.
        restart_jump_s: a timestamp that jumps back by more than this (s) is a tracker restart
            (ordering restarts); a smaller step back is a late sample.
        reorder_s: samples wait this long (s, on the runtime's clock) in the reordering buffer, so
            that Pupil's monocular and binocular streams (out of timestamp order by up to ~60 ms)
            leave it in order; a sample older than one already released is late (counted, not
            used). 0 disables the buffer.
        monocular_distance_mm: distance (mm) along a monocular eye ray at which the fixation is
            placed when the datum carries no gaze point of its own (Pupil's initial gaze distance,
            500 mm); Pupil's monocular datums place theirs at the last binocular gaze distance.
    """

    camera: WorldCamera = field(default_factory=WorldCamera.pupil_default)
    rotation: tuple[tuple[float, float, float], ...] = _IDENTITY
    min_confidence: float = 0.6
    max_vergence_dpt: float = 10.0
    max_norm_pos_excess: float = 0.5
    restart_jump_s: float = 1.0
    reorder_s: float = 0.08
    monocular_distance_mm: float = 500.0

    def __post_init__(self) -> None:
        if not isinstance(self.camera, WorldCamera):
            raise ValueError(f"camera must be a WorldCamera, got {type(self.camera).__name__}")
        r = rotation_matrix(self.rotation, "rotation")
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in r))
        c = real_number("min_confidence", self.min_confidence)
        if not 0.0 <= c <= 1.0:
            raise ValueError(f"min_confidence must lie in [0, 1], got {self.min_confidence!r}")
        real_number("max_vergence_dpt", self.max_vergence_dpt, positive=True)
        real_number("max_norm_pos_excess", self.max_norm_pos_excess, nonnegative=True)
        real_number("restart_jump_s", self.restart_jump_s, positive=True)
        real_number("reorder_s", self.reorder_s, nonnegative=True)
        real_number("monocular_distance_mm", self.monocular_distance_mm, positive=True)

    @property
    def rotation_array(self) -> np.ndarray:
        """:attr:`rotation` as a ``(3, 3)`` float64 array."""
        return np.asarray(self.rotation, dtype=np.float64)


_SECTIONS = {
    "world_camera": {"intrinsics_file", "resolution", "camera_matrix", "dist_coefs", "model"},
    "pose": {"rotation_deg", "rotation_matrix"},
    "decode": {
        "min_confidence",
        "max_vergence_dpt",
        "max_norm_pos_excess",
        "restart_jump_s",
        "reorder_ms",
        "monocular_distance_mm",
    },
}


def _camera(sec: dict[str, Any], base_dir: str, where: str) -> WorldCamera:
    res = sec.get("resolution")
    if res is not None and not (isinstance(res, list) and len(res) == 2):
        raise ValueError(f"{where}: world_camera.resolution must be [width, height], got {res!r}")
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
    try:
        data = tomllib.loads(read_text(p, InputKind.TRACKER_CONFIG))  # a regular file, size-capped
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p} is not valid TOML: {exc}") from None
    finite_tree(data, p)  # inf and nan by key
    for name, sec in data.items():
        if name not in _SECTIONS or not isinstance(sec, dict):
            raise ValueError(f"{p}: unknown section [{name}] (known: {', '.join(sorted(_SECTIONS))})")
        unknown = sorted(set(sec) - _SECTIONS[name])
        if unknown:
            raise ValueError(f"{p}: unknown key(s) {unknown} in [{name}] (known: {sorted(_SECTIONS[name])})")
    kw: dict[str, Any] = {"camera": _camera(data.get("world_camera", {}), os.path.dirname(p), p)}
    pose = data.get("pose", {})
    if len(pose) > 1:
        raise ValueError(f"{p}: [pose] takes rotation_deg or rotation_matrix, not both")
    for key, value in pose.items():
        try:
            kw["rotation"] = rotation_matrix(value, f"pose.{key}")
        except ValueError as exc:
            raise ValueError(f"{p}: {exc}") from None
    for key, value in data.get("decode", {}).items():
        if key == "reorder_ms":
            kw["reorder_s"] = real_number("decode.reorder_ms", value, nonnegative=True) / 1000.0
        else:
            kw[key] = value
    try:
        return TrackerConfig(**kw)
    except ValueError as exc:
        raise ValueError(f"{p}: {exc}") from None
