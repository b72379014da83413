"""Automatic calibration of the alignment warps with a camera at the eye (paper Sec. 3.7).

The camera model is Eq. 10 in the order of :mod:`gazelayer.align`::

    c = K . P . D_{i,c}( A_i . T_i(delta_i) . c~ )

``c~``: a checkerboard corner in the normalised panel frame; ``A_i T_i`` into the reference frame;
``D_{i,c}`` the lens distortion per colour channel; ``P`` the pose of the reference plane
(reference-frame point ``(x, y)`` at ``(x, y, 0)`` of a plane posed by ``rvec, tvec`` in camera
space); ``K`` the camera's intrinsics, known beforehand. The routine:

a. front layer at its reference position (``T_1 = I``, ``A_1 = I``): solve ``P`` and ``D_1`` (Eq. 11,
   Levenberg-Marquardt from ``solvePnP``'s distortion-free pose);
b. step each layer through its range and, with ``P`` and ``D`` fixed, solve the affine
   ``G_i(delta) = A_i T_i(delta)`` at every position;
c. fit the polynomial model of ``T_i`` (scale and translation; rotation and shear fixed);
d. ``A_2 = G_2(delta_2,ref)`` (Eq. 12), the back layer at its reference position, and
   ``T_2(delta) = A_2^-1 G_2(delta)``. The back layer looks through the same lens as the front, so
   ``D_2 = D_1``.

The reference position of each layer is the measured position where the board looks smallest
(the lower bound of the field of view, Sec. 3.6) unless given.

**The camera.** Any callable ``camera(layer, position_dpt, pattern) -> image`` works: it moves
``layer`` (:class:`gazelayer.align.Layer`) to ``position_dpt`` (dpt), shows ``pattern`` on it — a
panel image ``(n_px, n_px)`` float in [0, 1] — and returns the camera image ``(H, W)`` or
``(H, W, 3)`` (RGB, uint8 or float in [0, 1]). :class:`gazelayer.calibrate.sim.Rig` is one. An
adapter for a real headset and camera must:

* drive the actuator and wait until the layer has settled (endstops homed beforehand);
* show ``pattern`` on ``layer`` and make the *other* layer transparent (all ones), backlight on;
* return the frame as the eye would see it: upright and unmirrored (flip it when the optical path
  has a mirror), RGB order (OpenCV captures BGR: ``frame[..., ::-1]``), with the camera's own lens
  distortion removed (``cv2.undistort`` with the camera's calibration) so that ``K`` describes a
  pinhole camera; fixed exposure and focus;
* keep the camera where the eye would be, still, for the whole routine.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from gazelayer.align import (
    N_CHANNELS,
    Calibration,
    Layer,
    LayerCalibration,
    distort,
    reference_from_panel_affine,
)
from gazelayer.calibrate.board import Board, detect_corners

__all__ = [
    "Camera",
    "Pose",
    "Observation",
    "CalibrationResult",
    "calibrate",
    "camera_from_panel",
    "fit_layer_model",
]

Camera = Callable[[Layer, float, np.ndarray], np.ndarray]
"""``camera(layer, position_dpt, pattern) -> image``; see the module docstring."""


@dataclass(frozen=True)
class Pose:
    """``P``: the reference plane in camera space (OpenCV's ``rvec`` in rad, ``tvec`` in the
    reference frame's units)."""

    rvec: tuple[float, float, float]
    tvec: tuple[float, float, float]


@dataclass(frozen=True)
class Observation:
    """The corners found in one capture: ``panel_xy`` ``(N, 2)`` normalised panel frame and
    ``camera_px`` ``(3, N, 2)`` per channel."""

    layer: Layer
    position_dpt: float
    panel_xy: np.ndarray
    camera_px: np.ndarray


@dataclass(frozen=True)
class CalibrationResult:
    """What :func:`calibrate` found.

    Attributes:
        calibration: the :class:`gazelayer.align.Calibration` for :func:`align_patterns`.
        pose: ``P``, the reference plane's pose in camera space.
        K: the camera intrinsics used, 3x3.
        observations: every capture's corners.
        residual_px: per capture ``(layer, position_dpt) -> rms`` reprojection error of the fitted
            model, camera pixels.
    """

    calibration: Calibration
    pose: Pose
    K: np.ndarray
    observations: tuple[Observation, ...]
    residual_px: dict = field(default_factory=dict)

    def camera_px(self, layer: Layer, position_dpt: float, panel_xy, channel: int) -> np.ndarray:
        """Where the fitted model (Eq. 10) puts panel points ``panel_xy`` ``(N, 2)`` of ``layer`` at
        ``position_dpt`` in channel ``channel``, camera pixels ``(N, 2)``."""
        return camera_from_panel(
            self.calibration.layer(layer), self.pose, self.K, position_dpt, panel_xy, channel
        )


# -------------------------------------------------------------------------------------------
# the model in numpy (float64)


def _rot(rvec) -> np.ndarray:
    import cv2

    return cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))[0]


def _distort(xy: np.ndarray, k) -> np.ndarray:
    return distort(torch.from_numpy(np.ascontiguousarray(xy, dtype=np.float64)), k).numpy()


def _affine(m, xy):
    m = np.asarray(m, dtype=np.float64)
    return xy @ m[:, :2].T + m[:, 2]


def _camera_from_seen(seen: np.ndarray, rvec, tvec, K: np.ndarray) -> np.ndarray:
    X = np.concatenate([seen, np.zeros_like(seen[:, :1])], axis=1) @ _rot(rvec).T + np.asarray(
        tvec, dtype=np.float64
    )
    uvw = X @ np.asarray(K, dtype=np.float64).T
    return uvw[:, :2] / uvw[:, 2:]


def camera_from_panel(
    warp: LayerCalibration, pose: Pose, K, position_dpt: float, panel_xy, channel: int
) -> np.ndarray:
    """Eq. 10: camera pixels ``(N, 2)`` of panel points ``panel_xy`` ``(N, 2)`` (normalised panel
    frame) of a layer calibrated by ``warp`` at ``position_dpt`` (dpt), channel ``channel``, seen
    by a camera with intrinsics ``K`` (pixels) looking at the reference plane posed by ``pose``."""
    xy = np.asarray(panel_xy, dtype=np.float64).reshape(-1, 2)
    seen = _distort(_affine(reference_from_panel_affine(warp, position_dpt), xy), warp.distortion[channel])
    return _camera_from_seen(seen, pose.rvec, pose.tvec, K)


# -------------------------------------------------------------------------------------------
# solvers


def _solve_pose_and_distortion(obs: Observation, K: np.ndarray):
    """Eq. 11: ``argmin_{P, D} || c - K P D(c~) ||`` over all channels (k3 held at 0)."""
    import cv2
    from scipy.optimize import least_squares

    obj = np.concatenate([obs.panel_xy, np.zeros((len(obs.panel_xy), 1))], axis=1)
    ok, rvec, tvec = cv2.solvePnP(obj, obs.camera_px[1].reshape(-1, 1, 2), K, None)
    if not ok:
        raise ValueError(f"solvePnP failed for the {obs.layer.value} panel at {obs.position_dpt:.3f} dpt")
    x0 = np.concatenate([np.asarray(rvec).ravel(), np.asarray(tvec).ravel(), np.zeros(4 * N_CHANNELS)])

    def resid(x):
        out = []
        for c in range(N_CHANNELS):
            k1, k2, p1, p2 = x[6 + 4 * c : 10 + 4 * c]
            seen = _distort(obs.panel_xy, (k1, k2, p1, p2, 0.0))
            out.append((_camera_from_seen(seen, x[:3], x[3:6], K) - obs.camera_px[c]).ravel())
        return np.concatenate(out)

    sol = least_squares(resid, x0, method="lm", xtol=1e-12, ftol=1e-12)
    x = sol.x
    pose = Pose(tuple(float(v) for v in x[:3]), tuple(float(v) for v in x[3:6]))
    dist = tuple(tuple(float(v) for v in x[6 + 4 * c : 10 + 4 * c]) + (0.0,) for c in range(N_CHANNELS))
    return pose, dist


def _solve_affine(obs: Observation, pose: Pose, dist, K: np.ndarray) -> np.ndarray:
    """With ``P`` and ``D`` fixed, the 2x3 ``G = A_i T_i(delta)`` of one capture (Sec. 3.7)."""
    from scipy.optimize import least_squares

    def resid(x):
        m = x.reshape(2, 3)
        ref = _affine(m, obs.panel_xy)
        return np.concatenate(
            [
                (
                    _camera_from_seen(_distort(ref, dist[c]), pose.rvec, pose.tvec, K) - obs.camera_px[c]
                ).ravel()
                for c in range(N_CHANNELS)
            ]
        )

    x0 = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0])
    sol = least_squares(resid, x0, method="lm", xtol=1e-12, ftol=1e-12)
    return sol.x.reshape(2, 3)


def fit_layer_model(positions_dpt, affines, reference_dpt: float, degree: int = 2):
    """Step (c): fit ``T(delta) = [R(rot) diag(s_x, s_y) [[1, h], [0, 1]] | t]`` to measured 2x3
    affines ``affines`` ``(K, 2, 3)`` at ``positions_dpt`` ``(K,)`` (dpt): rotation ``rot`` and shear
    ``h`` are the means over the captures; ``s_x, s_y, t_x, t_y`` polynomials of ``degree`` in
    ``delta - reference_dpt``. Returns ``(scale_poly, shift_poly, rotation_rad, shear)``."""
    from numpy.polynomial import polynomial as P

    d = np.asarray(positions_dpt, dtype=np.float64) - reference_dpt
    m = np.asarray(affines, dtype=np.float64)
    if m.ndim != 3 or m.shape[1:] != (2, 3) or len(d) != len(m):
        raise ValueError(f"affines must be (K, 2, 3) with K = len(positions_dpt), got {m.shape}")
    deg = min(int(degree), len(d) - 1)
    if deg < 0:
        raise ValueError("need at least one capture to fit")
    theta = np.arctan2(m[:, 1, 0], m[:, 0, 0])
    rot = float(np.mean(theta))
    co, si = math.cos(rot), math.sin(rot)
    r_inv = np.array([[co, si], [-si, co]])
    u = r_inv @ m[:, :, :2]  # (K, 2, 2), nearly upper triangular
    shear = float(np.mean(u[:, 0, 1] / u[:, 0, 0]))
    sh_inv = np.array([[1.0, -shear], [0.0, 1.0]])
    diag = u @ sh_inv
    sx, sy = diag[:, 0, 0], diag[:, 1, 1]
    scale = tuple(tuple(float(c) for c in P.polyfit(d, v, deg)) for v in (sx, sy))
    shift = tuple(tuple(float(c) for c in P.polyfit(d, m[:, k, 2], deg)) for k in (0, 1))
    return scale, shift, rot, shear


def _observe(camera: Camera, layer: Layer, position_dpt: float, n_px: int, board: Board) -> Observation:
    where = f"{layer.value} panel at {position_dpt:.3f} dpt"
    image = camera(layer, float(position_dpt), board.image(n_px))
    px = detect_corners(image, board, where)
    if px.shape[0] == 1:
        px = np.repeat(px, N_CHANNELS, axis=0)
    if px.shape[0] != N_CHANNELS:
        raise ValueError(f"camera image for the {where} must have 1 or 3 channels, got {px.shape[0]}")
    return Observation(layer, float(position_dpt), board.corners(n_px), px)


def _extent(obs: Observation) -> float:
    g = obs.camera_px[1]
    return float(np.sqrt(((g - g.mean(axis=0)) ** 2).sum(axis=1).mean()))


def _check_range(name: str, rng) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in rng)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (lo, hi) in dpt, got {rng!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo < hi):
        raise ValueError(f"{name} must satisfy 0 <= lo < hi (dpt), got {rng!r}")
    return lo, hi


def calibrate(
    camera: Camera,
    K,
    front_px: int,
    back_px: int,
    front_range_dpt,
    back_range_dpt,
    n_positions: int = 6,
    degree: int = 2,
    board: Board = Board(),
    front_reference_dpt: float | None = None,
    back_reference_dpt: float | None = None,
    progress: bool = False,
) -> CalibrationResult:
    """Sec. 3.7: calibrate ``T_i(delta)``, ``A_2`` and ``D_i`` with a camera at the eye.

    Args:
        camera: ``camera(layer, position_dpt, pattern) -> image`` (see the module docstring).
        K: the camera's 3x3 intrinsics in pixels (determined beforehand).
        front_px, back_px: panel resolutions (pixels across).
        front_range_dpt, back_range_dpt: ``(lo, hi)`` travel range of each layer, dpt.
        n_positions: positions per layer, evenly spaced over its range, ends included (>= 2).
        degree: polynomial degree of the scale and translation model.
        board: the displayed checkerboard.
        front_reference_dpt, back_reference_dpt: the reference positions; ``None`` picks the
            captured position where the board looks smallest (the smallest field).
        progress: show a tqdm bar on stderr.

    Raises:
        BoardNotFoundError (a ``ValueError``): the board was not found in a capture; the message
            names the layer, position and channel.
    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"K must be a finite 3x3 matrix, got shape {K.shape}")
    for name, v in (("front_px", front_px), ("back_px", back_px)):
        if not (isinstance(v, int) and v > 0):
            raise ValueError(f"{name} must be a positive int, got {v!r}")
    if not (isinstance(n_positions, int) and n_positions >= 2):
        raise ValueError(f"n_positions must be an int >= 2, got {n_positions!r}")
    if not (isinstance(degree, int) and degree >= 0):
        raise ValueError(f"degree must be an int >= 0, got {degree!r}")
    ranges = {
        Layer.FRONT: _check_range("front_range_dpt", front_range_dpt),
        Layer.BACK: _check_range("back_range_dpt", back_range_dpt),
    }
    n_px = {Layer.FRONT: front_px, Layer.BACK: back_px}
    refs = {Layer.FRONT: front_reference_dpt, Layer.BACK: back_reference_dpt}
    positions = {}
    for layer in Layer:
        lo, hi = ranges[layer]
        pos = list(np.linspace(lo, hi, n_positions))
        if refs[layer] is not None:
            r = float(refs[layer])
            if not (math.isfinite(r) and lo <= r <= hi):
                raise ValueError(
                    f"{layer.value}_reference_dpt must lie in {ranges[layer]}, got {refs[layer]!r}"
                )
            if min(abs(r - p) for p in pos) > 1e-9:
                pos.append(r)
        positions[layer] = sorted(float(p) for p in pos)

    from tqdm import tqdm

    todo = [(layer, p) for layer in Layer for p in positions[layer]]
    obs = {}
    for layer, p in tqdm(todo, desc="calibrate", unit="capture", disable=not progress):
        obs[(layer, p)] = _observe(camera, layer, p, n_px[layer], board)

    for layer in Layer:
        if refs[layer] is None:
            refs[layer] = min(positions[layer], key=lambda p: _extent(obs[(layer, p)]))
        else:
            refs[layer] = min(positions[layer], key=lambda p: abs(p - float(refs[layer])))

    # (a) Eq. 11: pose and distortion from the front layer in the reference configuration
    pose, dist = _solve_pose_and_distortion(obs[(Layer.FRONT, refs[Layer.FRONT])], K)

    # (b) every capture's G = A_i T_i(delta) with P and D fixed
    g = {key: _solve_affine(o, pose, dist, K) for key, o in obs.items()}

    # (d) Eq. 12: A_2 from the back layer in its reference configuration (T_2 = I)
    a2 = g[(Layer.BACK, refs[Layer.BACK])]
    a2_3 = np.vstack([a2, [0.0, 0.0, 1.0]])
    a2_inv = np.linalg.inv(a2_3)
    alignment = {
        Layer.FRONT: ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        Layer.BACK: tuple(tuple(float(v) for v in row) for row in a2),
    }

    # (c) polynomial model of T_i(delta)
    warps = {}
    for layer in Layer:
        ts = []
        for p in positions[layer]:
            m = g[(layer, p)]
            if layer is Layer.BACK:
                m = (a2_inv @ np.vstack([m, [0.0, 0.0, 1.0]]))[:2]
            ts.append(m)
        scale, shift, rot, shear = fit_layer_model(positions[layer], ts, refs[layer], degree)
        warps[layer] = LayerCalibration(
            reference_dpt=refs[layer],
            scale_poly=scale,
            shift_poly=shift,
            rotation_rad=rot,
            shear=shear,
            alignment=alignment[layer],
            distortion=dist,
            range_dpt=ranges[layer],
        )
    calib = Calibration(warps[Layer.FRONT], warps[Layer.BACK])

    residual = {}
    for (layer, p), o in obs.items():
        pred = np.stack(
            [camera_from_panel(calib.layer(layer), pose, K, p, o.panel_xy, c) for c in range(N_CHANNELS)]
        )
        residual[(layer, p)] = float(np.sqrt(((pred - o.camera_px) ** 2).sum(-1).mean()))
    return CalibrationResult(calib, pose, K, tuple(obs.values()), residual)
