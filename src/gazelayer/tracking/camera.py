"""The tracker's world camera: ``norm_pos`` <-> viewing direction (paper Sec. 3.1, 4).

Pupil Core reports 2-D gaze as ``norm_pos``, a position in the world camera's image normalised
to [0, 1] with the origin at the image's *bottom left* (y up), and 3-D gaze in that camera's
frame (mm; x right, y down, z forward, the OpenCV convention). Pupil obtains ``norm_pos`` by
projecting the 3-D gaze point through the camera's intrinsics (pinhole matrix and lens
distortion), so a direction is recovered from ``norm_pos`` by the inverse: pixel
``(u, v) = (x W, (1 - y) H)``, undistorted to the ideal image plane, ``(x', y', 1)``.

:class:`WorldCamera` holds the intrinsics in Pupil's own format (``camera_matrix``,
``dist_coefs``, ``cam_type`` ``radial`` = OpenCV's 5..14-coefficient model, ``fisheye`` =
OpenCV's 4-coefficient fisheye model) and does both directions with OpenCV. The defaults are
the estimates Pupil itself ships for its world camera ("Pupil Cam1 ID2", ``camera_models.py``);
:meth:`WorldCamera.from_pupil_intrinsics` reads the ``*.intrinsics`` file that Pupil Capture's
*Camera Intrinsics Estimation* plugin writes (and that every recording carries as
``world.intrinsics``).
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import msgpack
import numpy as np

__all__ = [
    "CameraModel",
    "WorldCamera",
    "PUPIL_WORLD_CAMERA_DEFAULTS",
    "PUPIL_DUMMY_FOCAL_PX",
    "rotation_matrix",
    "NotInImage",
]


class CameraModel(enum.Enum):
    """Lens model of a :class:`WorldCamera` (Pupil's ``cam_type``)."""

    RADIAL = "radial"
    """OpenCV's pinhole model with radial/tangential distortion (``cv2.projectPoints``)."""
    FISHEYE = "fisheye"
    """OpenCV's fisheye model (``cv2.fisheye.projectPoints``), 4 coefficients."""


# Pupil's shipped estimates for its world camera, "Pupil Cam1 ID2" (pupil_src/shared_modules/
# camera_models.py, ``default_intrinsics``): resolution -> (camera matrix, distortion, model).
PUPIL_WORLD_CAMERA_DEFAULTS: dict[tuple[int, int], tuple[tuple, tuple, CameraModel]] = {
    (640, 480): (
        (
            (406.74054872359386, 0.0, 332.0196776862145),
            (0.0, 392.27339466867005, 242.29314229816816),
            (0, 0, 1),
        ),
        (
            -0.4261945257015305,
            0.18094740350081978,
            0.0007881996581097361,
            0.00026392537649318074,
            -0.0367144553787145,
        ),
        CameraModel.RADIAL,
    ),
    (1280, 720): (
        ((829.3510515270362, 0.0, 659.9293047259697), (0.0, 799.5709408845464, 373.0776462356668), (0, 0, 1)),
        (
            -0.43738542863224966,
            0.190570781428104,
            -0.00125233833830639,
            0.0018723428760170056,
            -0.039219091259637684,
        ),
        CameraModel.RADIAL,
    ),
    (1920, 1080): (
        ((843.364676204713, 0.0, 983.8920955744197), (0.0, 819.1042187528645, 537.1633514857654), (0, 0, 1)),
        (-0.1804359422372346, 0.042312699050507684, -0.048304496525298606, 0.022210236517363622),
        CameraModel.FISHEYE,
    ),
}

PUPIL_DUMMY_FOCAL_PX = 1000.0
"""Focal length (px) of Pupil's ``Dummy_Camera``, the HMD Streaming source's intrinsics."""

_RADIAL_COEF_COUNTS = (4, 5, 8, 12, 14)
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
_REPROJECTION_TOLERANCE_PX = 0.05


class NotInImage(ValueError):
    """A ``norm_pos`` the camera model cannot invert (far outside the image, where the
    distortion polynomial folds back) or a direction that does not point into the image."""


def rotation_matrix(value: Any, name: str = "rotation") -> np.ndarray:
    """A proper rotation matrix from ``value``: a 3x3 orthonormal matrix (det +1, to 1e-6), or a
    rotation vector of three components (axis times angle, in **degrees**). Raises
    ``ValueError`` naming ``name`` otherwise."""
    a = np.asarray(value, dtype=np.float64) if _is_numeric_array(value) else None
    if a is None or not np.isfinite(a).all():
        raise ValueError(f"{name} must be a 3x3 rotation matrix or 3 rotation-vector degrees, got {value!r}")
    if a.shape == (3,):
        from scipy.spatial.transform import Rotation

        return Rotation.from_rotvec(a, degrees=True).as_matrix()
    if a.shape != (3, 3):
        raise ValueError(
            f"{name} must be a 3x3 rotation matrix or 3 rotation-vector degrees, got shape {a.shape}"
        )
    if not (np.allclose(a @ a.T, np.eye(3), atol=1e-6) and abs(np.linalg.det(a) - 1) < 1e-6):
        raise ValueError(f"{name} must be orthonormal with determinant +1, got {a.tolist()}")
    return a


def _is_numeric_array(value: Any) -> bool:
    try:
        a = np.asarray(value)
    except (ValueError, TypeError):
        return False
    return a.dtype.kind in "iuf"


@dataclass(frozen=True)
class WorldCamera:
    """Intrinsics of the tracker's world camera, in Pupil's conventions (see the module
    docstring).

    Attributes:
        resolution_px: image size ``(width, height)`` in pixels.
        camera_matrix: 3x3 pinhole matrix ``((fx, 0, cx), (0, fy, cy), (0, 0, 1))`` in pixels.
        dist_coefs: distortion coefficients (OpenCV order; 4, 5, 8, 12 or 14 for
            :attr:`CameraModel.RADIAL`, 4 for :attr:`CameraModel.FISHEYE`).
        model: the lens model.
        name: where the intrinsics came from (for messages).
    """

    resolution_px: tuple[int, int]
    camera_matrix: tuple[tuple[float, float, float], ...]
    dist_coefs: tuple[float, ...]
    model: CameraModel = CameraModel.RADIAL
    name: str = ""

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        res = tuple(self.resolution_px) if isinstance(self.resolution_px, Sequence) else ()
        if len(res) != 2 or not all(
            isinstance(r, int | np.integer) and not isinstance(r, bool) and r > 0 for r in res
        ):
            raise ValueError(
                f"resolution_px must be two positive ints (width, height), got {self.resolution_px!r}"
            )
        set_("resolution_px", (int(res[0]), int(res[1])))
        if not _is_numeric_array(self.camera_matrix) or np.shape(self.camera_matrix) != (3, 3):
            raise ValueError(f"camera_matrix must be 3x3 numbers, got {self.camera_matrix!r}")
        k = np.asarray(self.camera_matrix, dtype=np.float64)
        if not (np.isfinite(k).all() and k[0, 0] > 0 and k[1, 1] > 0 and np.allclose(k[2], (0, 0, 1))):
            raise ValueError(
                f"camera_matrix must be finite with fx, fy > 0 and last row (0, 0, 1), got {k.tolist()}"
            )
        set_("camera_matrix", tuple(tuple(float(v) for v in row) for row in k))
        if not isinstance(self.model, CameraModel):
            raise ValueError(f"model must be a CameraModel, got {self.model!r}")
        d = (
            np.asarray(self.dist_coefs, dtype=np.float64).ravel()
            if _is_numeric_array(self.dist_coefs)
            else None
        )
        counts = _RADIAL_COEF_COUNTS if self.model is CameraModel.RADIAL else (4,)
        if d is None or d.size not in counts or not np.isfinite(d).all():
            raise ValueError(
                f"dist_coefs must be {' or '.join(map(str, counts))} finite numbers for a {self.model.value} "
                f"camera, got {self.dist_coefs!r}"
            )
        set_("dist_coefs", tuple(float(v) for v in d))

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def pupil_dummy(cls, resolution_px: tuple[int, int] = (1280, 720)) -> WorldCamera:
        """Pupil's ``Dummy_Camera`` (``camera_models.py``) at ``resolution_px``: focal length
        :data:`PUPIL_DUMMY_FOCAL_PX` on both axes, principal point at the image centre, no
        distortion. Pupil's HMD Streaming source uses it for ``norm_pos`` while the HMD sends no
        projection matrix of its own (before its first frame it assumes 1280x720)."""
        try:
            w, h = (int(v) for v in resolution_px)
        except (TypeError, ValueError):
            raise ValueError(f"resolution_px must be (width, height) in px, got {resolution_px!r}") from None
        f = PUPIL_DUMMY_FOCAL_PX
        return cls(
            (w, h),
            ((f, 0.0, w / 2.0), (0.0, f, h / 2.0), (0.0, 0.0, 1.0)),
            (0.0, 0.0, 0.0, 0.0, 0.0),
            CameraModel.RADIAL,
            name=f"Pupil Dummy_Camera {w}x{h}",
        )

    @classmethod
    def pupil_default(cls, resolution_px: tuple[int, int] = (1280, 720)) -> WorldCamera:
        """Pupil's shipped estimate for its world camera at ``resolution_px`` (640x480,
        1280x720 -- Pupil Capture's default -- or 1920x1080)."""
        key = tuple(resolution_px)
        if key not in PUPIL_WORLD_CAMERA_DEFAULTS:
            raise ValueError(
                f"resolution_px: Pupil ships world-camera intrinsics for {sorted(PUPIL_WORLD_CAMERA_DEFAULTS)}, "
                f"got {resolution_px!r}; give camera_matrix and dist_coefs instead"
            )
        k, d, model = PUPIL_WORLD_CAMERA_DEFAULTS[key]
        return cls(key, k, d, model, name=f"Pupil Cam1 ID2 default {key[0]}x{key[1]}")

    @classmethod
    def from_pupil_intrinsics(
        cls, path: str | os.PathLike, resolution_px: tuple[int, int] | None = None
    ) -> WorldCamera:
        """Read a Pupil ``*.intrinsics`` file (msgpack: ``{"version": 1, "(W, H)": {"camera_matrix",
        "dist_coefs", "resolution", "cam_type"}, ...}``), as written by Pupil Capture's Camera
        Intrinsics Estimation to ``pupil_capture_settings/<camera name>.intrinsics`` and copied into
        every recording as ``world.intrinsics``.

        Args:
            path: the file.
            resolution_px: which of the file's resolutions to use; may be left out when the file
                holds exactly one.

        Raises:
            FileNotFoundError: no such file.
            ValueError: not a msgpack intrinsics file (Pupil's pre-msgpack pickle format is refused:
                re-save it with a current Pupil Capture), or no entry for the resolution.
        """
        p = os.fspath(path)
        with open(os.path.expanduser(p), "rb") as f:
            raw = f.read()
        try:
            data = msgpack.unpackb(raw, raw=False, strict_map_key=False)
        except Exception as exc:
            raise ValueError(
                f"{p} is not a msgpack Pupil intrinsics file ({type(exc).__name__}); files from Pupil "
                "versions before 1.8 are pickles, which are not read: re-run the estimation in a "
                "current Pupil Capture"
            ) from None
        if not isinstance(data, dict):
            raise ValueError(f"{p} is not a Pupil intrinsics file: top level is {type(data).__name__}")
        entries = {k: v for k, v in data.items() if isinstance(k, str) and k.startswith("(")}
        if resolution_px is None:
            if len(entries) != 1:
                raise ValueError(f"{p} holds intrinsics for {sorted(entries)}: choose one with resolution_px")
            ((key, entry),) = entries.items()
        else:
            key = f"({int(resolution_px[0])}, {int(resolution_px[1])})"
            if key not in entries:
                raise ValueError(f"{p} has no intrinsics for {key}; it holds {sorted(entries)}")
            entry = entries[key]
        try:
            res = tuple(int(v) for v in entry.get("resolution") or key.strip("()").split(","))
            model = CameraModel(entry.get("cam_type", "radial"))
            return cls(res, entry["camera_matrix"], entry["dist_coefs"], model, name=f"{p} {key}")
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"{p} entry {key} is malformed: {exc!r}") from None

    # -- the two directions -------------------------------------------------------------------
    @property
    def _k(self) -> np.ndarray:
        return np.asarray(self.camera_matrix, dtype=np.float64)

    @property
    def _d(self) -> np.ndarray:
        return np.asarray(self.dist_coefs, dtype=np.float64)

    def _pixels(self, xyz: np.ndarray) -> np.ndarray:
        pts = np.asarray(xyz, dtype=np.float64).reshape(-1, 1, 3)
        zero = np.zeros(3)
        if self.model is CameraModel.FISHEYE:
            img, _ = cv2.fisheye.projectPoints(pts, zero, zero, self._k, self._d)
        else:
            img, _ = cv2.projectPoints(pts, zero, zero, self._k, self._d)
        return img.reshape(-1, 2)

    def project(self, direction: Sequence[float]) -> tuple[float, float]:
        """``norm_pos`` (x right, y **up**, [0, 1] across the image) of a 3-D point or direction
        in the camera frame (x right, y down, z forward; any unit).

        Raises:
            NotInImage: the direction does not point in front of the camera.
        """
        v = np.asarray(direction, dtype=np.float64)
        if v.shape != (3,) or not np.isfinite(v).all() or not v[2] > 1e-9 * np.linalg.norm(v):
            raise NotInImage(
                f"direction {np.asarray(direction).tolist()} does not point in front of the camera"
            )
        u, w = self._pixels(v)[0]
        width, height = self.resolution_px
        return float(u / width), float(1.0 - w / height)

    def unproject(self, norm_pos: Sequence[float]) -> np.ndarray:
        """Unit viewing direction (camera frame) of the image point ``norm_pos``; the inverse of
        :meth:`project` (checked: the direction must project back onto the point within
        0.05 px).

        Raises:
            NotInImage: the point is where the lens model cannot be inverted.
        """
        nx, ny = (float(v) for v in norm_pos)
        width, height = self.resolution_px
        px = np.array([[[nx * width, (1.0 - ny) * height]]], dtype=np.float64)
        if self.model is CameraModel.FISHEYE:
            ideal = cv2.fisheye.undistortPoints(px, self._k, self._d, criteria=_UNDISTORT_CRITERIA)
        else:
            ideal = cv2.undistortPoints(px, self._k, self._d, criteria=_UNDISTORT_CRITERIA)
        target = px.reshape(2)
        xy = ideal.reshape(2)
        err = self._reprojection_px(xy, target)
        if not err <= _REPROJECTION_TOLERANCE_PX:
            # OpenCV's fixed-point iteration stalls near the edge of strongly distorted lenses
            # (Pupil's world camera); a least-squares solve of the forward model gets there
            from scipy.optimize import least_squares

            start = xy if np.isfinite(xy).all() else (target - self._k[:2, 2]) / np.diag(self._k)[:2]
            fit = least_squares(
                lambda p: self._pixels(np.array([p[0], p[1], 1.0]))[0] - target, start, xtol=1e-14
            )
            xy = fit.x
            err = self._reprojection_px(xy, target)
        if not err <= _REPROJECTION_TOLERANCE_PX:
            raise NotInImage(
                f"norm_pos {(nx, ny)} lies where the {self.name or 'camera'} lens model does not invert "
                f"(reprojection error {err:.3g} px)"
            )
        d = np.array([xy[0], xy[1], 1.0])
        return d / np.linalg.norm(d)

    def _reprojection_px(self, xy: np.ndarray, target_px: np.ndarray) -> float:
        if not np.isfinite(xy).all():
            return math.inf
        return float(np.hypot(*(self._pixels(np.array([xy[0], xy[1], 1.0]))[0] - target_px)))
