"""Gaze from the display's eye (issue 27): a synthetic rig with known eye centres, a world
camera with a full rigid pose, and fixation points; closed forms for the parallax of monocular
and 2-D data."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gazelayer.tracking.camera import WorldCamera, rotation_matrix
from gazelayer.tracking.config import DisplayEye, TrackerConfig
from gazelayer.tracking.decode import EyeContext, GazeKind, SampleStatus, decode_gaze_datum

# the rig, in the display frame (mm; x right, y down, z along the display's axis; origin at the
# eyes' midpoint): eye 0 (right) and eye 1 (left), a little tilted; the world camera above the
# right eye and in front of the eyes, pitched, yawed and rolled
EYES = (np.array([31.5, 1.2, 0.4]), np.array([-31.5, -1.2, -0.4]))
R_CAM = rotation_matrix([8.0, -5.0, 3.0])  # camera frame -> display frame
T_CAM = np.array([12.0, -28.0, 18.0])  # the camera's origin in the display frame
CAMERA = WorldCamera.pupil_default((1280, 720))  # Pupil's distorted lens
FIXATIONS = [  # display frame, mm: 0.25-3 m, up to 20 deg off-axis
    np.array([0.0, 0.0, 500.0]),
    np.array([90.0, -40.0, 250.0]),
    np.array([-300.0, 150.0, 900.0]),
    np.array([600.0, 500.0, 2800.0]),
    np.array([-20.0, -60.0, 1500.0]),
]
EYE_OF = {DisplayEye.CYCLOPEAN: (EYES[0] + EYES[1]) / 2, DisplayEye.RIGHT: EYES[0], DisplayEye.LEFT: EYES[1]}


def to_camera(p_display: np.ndarray) -> np.ndarray:
    return R_CAM.T @ (p_display - T_CAM)


def config(eye: DisplayEye) -> TrackerConfig:
    """The rig's tracker config: the display frame's origin at the display's eye."""
    return TrackerConfig(camera=CAMERA, rotation=R_CAM, translation_mm=tuple(T_CAM - EYE_OF[eye]), eye=eye)


def datums(p: np.ndarray) -> dict[str, dict]:
    """Pupil's datums of a fixation at ``p`` (display frame): binocular, each eye's monocular
    (gaze point at the distance from the eyes' midpoint, Pupil's rule) and 2-D."""
    c = [to_camera(e) for e in EYES]
    g = to_camera(p)
    n = [(g - ci) / np.linalg.norm(g - ci) for ci in c]
    fused = float(np.linalg.norm(g - (c[0] + c[1]) / 2))
    base = {"timestamp": 1.0, "confidence": 0.97}
    out = {
        "binocular": dict(
            base,
            topic="gaze.3d.01.",
            gaze_point_3d=g.tolist(),
            eye_centers_3d={"0": c[0].tolist(), "1": c[1].tolist()},
            gaze_normals_3d={"0": n[0].tolist(), "1": n[1].tolist()},
            norm_pos=list(CAMERA.project(g)),
        ),
        "2d": dict(base, topic="gaze.2d.01.", norm_pos=list(CAMERA.project(g))),
    }
    for e in (0, 1):
        ge = c[e] + n[e] * fused
        out[f"eye{e}"] = dict(
            base,
            topic=f"gaze.3d.{e}.",
            eye_center_3d=c[e].tolist(),
            gaze_normal_3d=n[e].tolist(),
            gaze_point_3d=ge.tolist(),
            norm_pos=list(CAMERA.project(ge)),
        )
    return out


def error_deg(gaze_rad, v) -> float:
    a = np.array([math.tan(gaze_rad[0]), math.tan(gaze_rad[1]), 1.0])
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, v))), float(a @ v)))


@pytest.mark.parametrize("eye", list(DisplayEye), ids=lambda e: e.value)
def test_rig_every_kind_from_the_display_eye(eye):
    """Binocular, monocular (either eye) and 2-D: the direction from the display's eye to the
    fixation, in the display frame, within 0.05 deg (measured: < 1e-6 deg), the 2-D and
    monocular ones with the binocular datum's context (its eyes and fused distance)."""
    cfg = config(eye)
    worst = 0.0
    for p in FIXATIONS:
        truth = p - EYE_OF[eye]
        ds = datums(p)
        b = decode_gaze_datum(ds["binocular"], cfg)
        assert b.status is SampleStatus.OK and b.kind is GazeKind.BINOCULAR_3D
        assert b.sample.vergence_dpt == pytest.approx(1000 / np.linalg.norm(p), rel=1e-12)  # unchanged
        assert b.context.fused_distance_mm == pytest.approx(np.linalg.norm(truth), rel=1e-12)
        worst = max(worst, error_deg(b.sample.gaze_rad, truth))
        for k, kind in (("eye0", GazeKind.EYE_RAY), ("eye1", GazeKind.EYE_RAY), ("2d", GazeKind.NORM_POS)):
            d = decode_gaze_datum(ds[k], cfg, b.context)
            assert d.status is SampleStatus.OK and d.kind is kind and d.sample.vergence_dpt is None
            worst = max(worst, error_deg(d.sample.gaze_rad, truth))
    assert worst < 0.05
    assert worst < 1e-6


def test_rig_without_context():
    """Before any binocular datum: the display's eye from the pose (its translation), the fused
    distance from a monocular datum's own gaze point (Pupil's last binocular distance, from the
    eyes' midpoint): exact for the cyclopean display; a monocular datum of the display's own eye
    is its gaze normal whatever the distance; 2-D data at the fused distance
    (``monocular_distance_mm``) are exact when the fixation is there."""
    cfg = config(DisplayEye.CYCLOPEAN)
    for p in FIXATIONS:
        ds = datums(p)
        for k in ("eye0", "eye1"):
            assert error_deg(decode_gaze_datum(ds[k], cfg).sample.gaze_rad, p) < 1e-6
        at = TrackerConfig(**{**cfg.__dict__, "monocular_distance_mm": float(np.linalg.norm(p))})
        assert error_deg(decode_gaze_datum(ds["2d"], at).sample.gaze_rad, p) < 1e-6
    for eye, key in ((DisplayEye.RIGHT, "eye0"), (DisplayEye.LEFT, "eye1")):
        for p in FIXATIONS:
            d = decode_gaze_datum(datums(p)[key], config(eye))
            assert error_deg(d.sample.gaze_rad, p - EYE_OF[eye]) < 1e-6


def test_context_follows_the_headset():
    """A monocular datum after the headset slipped: the display's eye keeps its place relative to
    the monocular eye (taken from the last binocular datum), so the direction is still exact."""
    cfg = config(DisplayEye.CYCLOPEAN)
    p = FIXATIONS[2]
    ctx = decode_gaze_datum(datums(p)["binocular"], cfg).context
    shift = np.array([3.0, -2.0, 1.5])  # the eyes 3.9 mm elsewhere in the camera's frame
    moved = EyeContext(tuple(tuple(np.asarray(c) + shift) for c in ctx.eye_centers_mm), ctx.fused_distance_mm)
    d = decode_gaze_datum(datums(p)["eye1"], cfg, moved)
    assert error_deg(d.sample.gaze_rad, p) < 1e-6


def parallax_deg(b_mm: float, fused_mm: float, true_mm: float) -> float:
    """Closed form: a ray from a point ``b_mm`` beside the display's eye O towards a fixation
    ``true_mm`` straight ahead of O, cut at ``fused_mm`` from O, seen from O. With ``g`` the
    angle at the ray's origin between the ray and the direction to O (``sin g = D / sqrt(b^2 +
    D^2)``), the law of sines gives ``asin(b sin g / d) - atan(b / D)``."""
    sin_g = true_mm / math.hypot(b_mm, true_mm)
    return math.degrees(math.asin(b_mm * sin_g / fused_mm) - math.atan(b_mm / true_mm))


@pytest.mark.parametrize("b_mm, expect_deg", [(25.0, 3.9076), (32.0, 5.0054)])
def test_monocular_parallax_closed_form(b_mm, expect_deg):
    """The README's example: an eye ``b`` beside the display's eye, monocular data at the fused
    distance 0.32 m while the fixation moved to 2.5 m. The direction errs by the closed form:
    3.91 deg for 25 mm (the README said 3.3 deg), 5.01 deg for 32 mm; a display serving that
    eye has no error at all."""
    eye0 = np.array([b_mm, 0.0, 0.0])
    p = np.array([0.0, 0.0, 2500.0])
    n = (p - eye0) / np.linalg.norm(p - eye0)
    datum = {
        "timestamp": 0.0,
        "confidence": 1.0,
        "topic": "gaze.3d.0.",
        "eye_center_3d": eye0.tolist(),
        "gaze_normal_3d": n.tolist(),
    }
    ctx = EyeContext((tuple(eye0), tuple(-eye0)), 320.0)  # the last binocular datum: 0.32 m
    d = decode_gaze_datum(datum, TrackerConfig(), ctx)
    err = math.degrees(d.sample.gaze_rad[0])
    assert err == pytest.approx(parallax_deg(b_mm, 320.0, 2500.0), abs=1e-9)
    assert err == pytest.approx(expect_deg, abs=1e-4)
    own = decode_gaze_datum(datum, TrackerConfig(eye=DisplayEye.RIGHT, translation_mm=(-b_mm, 0, 0)), ctx)
    assert own.sample.gaze_rad == pytest.approx((math.atan2(n[0], n[2]), 0.0), abs=1e-12)
    assert error_deg(own.sample.gaze_rad, p - eye0) < 1e-6


def test_2d_parallax_closed_form():
    """The stated 2-D assumption: the fixation lies on the camera's ray at the fused distance.
    A camera 25 mm beside the display's eye, fused 0.32 m, fixation at 2.5 m: the same closed
    form as a monocular eye there (3.91 deg)."""
    cam = WorldCamera((1000, 1000), ((800.0, 0, 500.0), (0, 800.0, 500.0), (0, 0, 1)), (0.0,) * 5)
    cfg = TrackerConfig(camera=cam, translation_mm=(25.0, 0.0, 0.0))
    p_cam = np.array([-25.0, 0.0, 2500.0])  # straight ahead of the display's eye
    datum = {"timestamp": 0.0, "confidence": 1.0, "norm_pos": list(cam.project(p_cam))}
    ctx = EyeContext(((31.5, 0.0, 0.0), (-81.5, 0.0, 0.0)), 320.0)  # eyes' midpoint: the display's eye
    d = decode_gaze_datum(datum, cfg, ctx)
    assert math.degrees(d.sample.gaze_rad[0]) == pytest.approx(parallax_deg(25.0, 320.0, 2500.0), abs=1e-7)
    exact = decode_gaze_datum(datum, cfg, EyeContext(ctx.eye_centers_mm, math.hypot(0, 2500.0)))
    assert exact.sample.gaze_rad == pytest.approx((0.0, 0.0), abs=1e-9)


def test_low_confidence_and_confidence_zero():
    """Confidence 0 (no pupil) is low confidence even with ``min_confidence = 0``, and a datum
    below the threshold whose fields do not decode is low confidence, not garbage."""
    d = datums(FIXATIONS[0])["binocular"]
    assert decode_gaze_datum(dict(d, confidence=0.0), TrackerConfig(min_confidence=0.0)).status is (
        SampleStatus.LOW_CONFIDENCE
    )
    broken = {"timestamp": 1.0, "confidence": 0.0, "norm_pos": [float("nan"), 0.5]}
    got = decode_gaze_datum(broken)
    assert got.status is SampleStatus.LOW_CONFIDENCE and got.sample is None and "no pupil" in got.reason
    assert decode_gaze_datum(dict(broken, confidence=0.9)).status is SampleStatus.GARBAGE


def test_config_checks():
    with pytest.raises(ValueError, match="translation_mm"):
        TrackerConfig(translation_mm=(0.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="translation_mm"):
        TrackerConfig(translation_mm=(1.0, 2.0))
    with pytest.raises(ValueError, match="eye"):
        TrackerConfig(eye="left")
    with pytest.raises(TypeError, match="context"):
        decode_gaze_datum(datums(FIXATIONS[0])["2d"], TrackerConfig(), context=(1, 2))
    with pytest.raises(ValueError, match="fused_distance_mm"):
        EyeContext(((0, 0, 0), (1, 0, 0)), 0.0)
