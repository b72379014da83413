"""Pupil's HMD calibration (``GazerHMD3D``, as hmd-eyes uses it) and the ``setup = "hmd"`` preset.

:class:`HmdGazer` builds gaze datums the way Pupil's ``GazerHMD3D`` does once calibrated, written
from the steps of its classes (``gaze_mapping/gazer_3d/gazer_hmd.py``, ``gazer_headset.py``,
``calibrate_3d.calibrate_hmd``, ``utils.get_eye_cam_pose_in_world``, ``camera_models.Dummy_Camera``,
``video_capture/hmd_streaming.py``), not from their code:

* the calibration's world is the HMD's frame: hmd-eyes' reference points (Unity: x right, y up,
  z forward, mm) enter with y multiplied by ``y_flip_factor = -1``, so gaze comes out x right,
  y down, z forward, in mm; each eye's centre is fixed at hmd-eyes' eye translation;
* an eye camera's pose maps the eye model's sphere centre (eye-camera frame) onto that
  translation: ``M_e = [R_e | T_e - R_e s_e]``;
* binocular: both eye centres and normals into the world, the cyclopean normal and centre, the
  plane through the eyes' baseline and the cyclopean normal, both normals projected onto it, the
  midpoint of the two lines' nearest points as ``gaze_point_3d`` (negated if behind), the
  distance from the cyclopean centre kept as the last gaze distance; ``norm_pos`` the point
  projected by the HMD Streaming source's ``Dummy_Camera`` (f = 1000 px, centre, no distortion,
  1280x720 before the first frame), normalised with y flipped;
* monocular: the eye-model point ``normal * last gaze distance + sphere centre``, into the world.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from gazelayer.tracking.camera import WorldCamera, rotation_matrix
from gazelayer.tracking.config import TrackerConfig, TrackerSetup, load_tracker_config
from gazelayer.tracking.decode import GazeKind, SampleStatus, decode_gaze_datum
from gazelayer.tracking.intake import Intake

Y_FLIP = np.array([1.0, -1.0, 1.0])


def _nearest_midpoint(a0, u0, a1, u1):
    """Midpoint of the nearest points of the lines ``a0 + s u0`` and ``a1 + t u1`` (None if parallel)."""
    w = a0 - a1
    aa, bb, cc, dd, ee = u0 @ u0, u0 @ u1, u1 @ u1, u0 @ w, u1 @ w
    den = aa * cc - bb * bb
    if abs(den) < 1e-15:
        return None
    s, t = (bb * ee - cc * dd) / den, (aa * ee - bb * dd) / den
    return (a0 + s * u0 + a1 + t * u1) / 2


class HmdGazer:
    """A calibrated ``GazerHMD3D``: eye translations (HMD frame, mm), eye-camera rotations and the
    eye models' sphere centres (eye-camera frames)."""

    def __init__(self, translations_mm, rotations, spheres_mm, resolution=(1280, 720)):
        self.T = [np.asarray(t, dtype=float) for t in translations_mm]
        self.R = [np.asarray(r, dtype=float) for r in rotations]
        self.s = [np.asarray(s, dtype=float) for s in spheres_mm]
        self.M = []
        for T, R, s in zip(self.T, self.R, self.s):
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = R, T - R @ s
            self.M.append(m)
        w, h = resolution
        self.K = np.array([[1000.0, 0, w / 2], [0, 1000.0, h / 2], [0, 0, 1]])
        self.resolution = resolution
        self.last_gaze_distance = 500.0

    def _world(self, e, p):
        return (self.M[e] @ np.append(p, 1.0))[:3]

    def _norm_pos(self, p_world):
        img, _ = cv2.projectPoints(p_world.reshape(1, 1, 3), np.zeros(3), np.zeros(3), self.K, np.zeros(5))
        x, y = img.reshape(2)
        nx, ny = x / self.resolution[0], 1.0 - y / self.resolution[1]
        return [min(100.0, max(-100.0, nx)), min(100.0, max(-100.0, ny))]

    def pupil_normal(self, e, target_world):
        """The pupil normal (eye-camera frame) of eye ``e`` fixating ``target_world``."""
        v = self.R[e].T @ (np.asarray(target_world) - self.T[e])
        return v / np.linalg.norm(v)

    def binocular(self, n0, n1, ts=1.0, conf=0.95):
        c = [self._world(0, self.s[0]), self._world(1, self.s[1])]
        n = [self.R[0] @ n0, self.R[1] @ n1]
        cyclop_n, cyclop_c = (n[0] + n[1]) / 2, (c[0] + c[1]) / 2
        plane = np.cross(cyclop_n, c[1] - c[0])
        plane /= np.linalg.norm(plane)
        on = [v - (plane @ v) * plane for v in n]
        p = _nearest_midpoint(c[0], on[0], c[1], on[1])
        if p[2] < 0:
            p = -p
        self.last_gaze_distance = float(np.linalg.norm(p - cyclop_c))
        return {
            "topic": "gaze.3d.01.",
            "timestamp": ts,
            "confidence": conf,
            "eye_centers_3d": {"0": c[0].tolist(), "1": c[1].tolist()},
            "gaze_normals_3d": {"0": n[0].tolist(), "1": n[1].tolist()},
            "gaze_point_3d": p.tolist(),
            "norm_pos": self._norm_pos(p),
            "base_data": [{"id": 0, "timestamp": ts}, {"id": 1, "timestamp": ts}],
        }

    def monocular(self, e, normal, ts=1.0, conf=0.95):
        g_eye = normal * self.last_gaze_distance + self.s[e]
        g = self._world(e, g_eye)
        if g[2] < 0:
            g = -g
        return {
            "topic": f"gaze.3d.{e}.",
            "timestamp": ts,
            "confidence": conf,
            "eye_center_3d": self._world(e, self.s[e]).tolist(),
            "gaze_normal_3d": (self.R[e] @ normal).tolist(),
            "gaze_point_3d": g.tolist(),
            "norm_pos": self._norm_pos(g),
            "base_data": [{"id": e, "timestamp": ts}],
        }


def gazer():
    """hmd-eyes' default eye translations (IPD 63 mm), eye cameras below the eyes looking up at
    them, eye models 32-36 mm in front of the cameras."""
    return HmdGazer(
        translations_mm=((31.5, 0.0, 0.0), (-31.5, 0.0, 0.0)),
        rotations=(rotation_matrix([150.0, 20.0, 5.0]), rotation_matrix([150.0, -20.0, -5.0])),
        spheres_mm=((2.0, -1.0, 34.0), (-1.5, 0.5, 33.0)),
    )


UNITY_TARGETS = [  # hmd-eyes' reference frame: x right, y UP, z forward, mm
    (0.0, 0.0, 1000.0),
    (0.0, 300.0, 1000.0),  # above the centre
    (-400.0, -250.0, 800.0),
    (900.0, 500.0, 2000.0),  # 24 deg right, 14 deg up
    (150.0, -60.0, 400.0),
]


def direction_deg(gaze_rad, v):
    a = np.array([math.tan(gaze_rad[0]), math.tan(gaze_rad[1]), 1.0])
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, v))), float(a @ v)))


def test_binocular_hmd_datums_decode_in_the_hmd_frame():
    """Noise-free eye normals: every kind decodes to the direction from the HMD's origin (the
    eyes' midpoint) to the target, with Unity's y up now y down (a target above the centre
    has a negative y angle)."""
    g, cfg = gazer(), TrackerConfig.hmd()
    intake = Intake(cfg)
    for u in UNITY_TARGETS:
        target = np.asarray(u) * Y_FLIP  # Pupil's HMD frame, where the gaze comes out
        n0, n1 = g.pupil_normal(0, target), g.pupil_normal(1, target)
        b = intake.take(g.binocular(n0, n1), 0.0)
        assert b.status is SampleStatus.OK and b.kind is GazeKind.BINOCULAR_3D
        assert direction_deg(b.sample.gaze_rad, target) < 1e-9
        assert b.sample.vergence_dpt == pytest.approx(1000 / np.linalg.norm(target), rel=1e-9)
        for datum in (g.monocular(0, n0), g.monocular(1, n1)):
            m = intake.take(datum, 0.0)
            assert m.kind is GazeKind.EYE_RAY and direction_deg(m.sample.gaze_rad, target) < 1e-9
        flat = {k: v for k, v in g.binocular(n0, n1).items() if k in ("timestamp", "confidence", "norm_pos")}
        f = decode_gaze_datum(flat, cfg)  # the Dummy_Camera sits at the eyes' midpoint: no parallax
        assert f.kind is GazeKind.NORM_POS and direction_deg(f.sample.gaze_rad, target) < 1e-7
    up = intake.take(
        g.binocular(*(g.pupil_normal(e, np.asarray(UNITY_TARGETS[1]) * Y_FLIP) for e in (0, 1))), 0
    )
    assert up.sample.gaze_rad[1] == pytest.approx(-math.atan2(300.0, 1000.0), abs=1e-9)


def test_noisy_normals_follow_pupils_gaze_point():
    """With eye normals that do not meet (0.5 deg noise), Pupil's plane projection gives the gaze
    point; the decoder takes the direction to it from the eyes' midpoint, exactly."""
    g, cfg = gazer(), TrackerConfig.hmd()
    rng = np.random.default_rng(5)
    worst, spread = 0.0, 0.0
    for u in UNITY_TARGETS:
        target = np.asarray(u) * Y_FLIP
        noisy = []
        for e in (0, 1):
            n = g.pupil_normal(e, target) + rng.normal(0.0, math.radians(0.5), 3)
            noisy.append(n / np.linalg.norm(n))
        datum = g.binocular(*noisy)
        d = decode_gaze_datum(datum, cfg)
        c = np.mean([datum["eye_centers_3d"]["0"], datum["eye_centers_3d"]["1"]], axis=0)
        worst = max(worst, direction_deg(d.sample.gaze_rad, np.asarray(datum["gaze_point_3d"]) - c))
        spread = max(spread, direction_deg(d.sample.gaze_rad, target))
    assert worst < 1e-9 and 0.05 < spread < 3.0


def test_dummy_camera_norm_pos_needs_the_preset():
    """``norm_pos`` of HMD gaze comes from Pupil's Dummy_Camera: the preset decodes it within
    1e-7 deg; Pupil Core's default world-camera intrinsics are 1.67 deg off at the centre and
    over 6 deg at the edge (the issue's figures)."""
    g = gazer()
    preset, core = TrackerConfig.hmd(), TrackerConfig()
    errs = {}
    for name, u in (("centre", (0.0, 0.0, 1000.0)), ("edge", (900.0, 500.0, 2000.0))):
        target = np.asarray(u) * Y_FLIP
        datum = g.binocular(g.pupil_normal(0, target), g.pupil_normal(1, target))
        flat = {k: datum[k] for k in ("timestamp", "confidence", "norm_pos")}
        assert direction_deg(decode_gaze_datum(flat, preset).sample.gaze_rad, target) < 1e-7
        errs[name] = direction_deg(decode_gaze_datum(flat, core).sample.gaze_rad, target)
    assert 1.6 < errs["centre"] < 1.7 and errs["edge"] > 6.0


def test_dummy_camera():
    cam = WorldCamera.pupil_dummy((1920, 1080))
    assert cam.camera_matrix == ((1000.0, 0.0, 960.0), (0.0, 1000.0, 540.0), (0.0, 0.0, 1.0))
    assert cam.dist_coefs == (0.0,) * 5
    # the closed form of a pinhole: atan((u - cx) / f)
    d = cam.unproject((0.75, 0.25))
    assert math.atan2(d[0], d[2]) == pytest.approx(math.atan((0.75 * 1920 - 960) / 1000), abs=1e-12)
    assert math.atan2(d[1], d[2]) == pytest.approx(math.atan((0.75 * 1080 - 540) / 1000), abs=1e-12)
    with pytest.raises(ValueError, match="resolution_px"):
        WorldCamera.pupil_dummy("big")


class TestHmdConfigFile:
    def test_setup_hmd(self, tmp_path):
        p = tmp_path / "t.toml"
        p.write_text('[tracker]\nsetup = "hmd"\n[display]\neye = "left"\n')
        cfg = load_tracker_config(p)
        assert cfg.setup is TrackerSetup.HMD and cfg.camera == WorldCamera.pupil_dummy((1280, 720))
        assert cfg.eye.value == "left" and cfg.translation_mm == (0.0, 0.0, 0.0)
        p.write_text('[tracker]\nsetup = "hmd"\n[world_camera]\nresolution = [1920, 1080]\n')
        assert load_tracker_config(p).camera == WorldCamera.pupil_dummy((1920, 1080))

    @pytest.mark.parametrize(
        "text, match",
        [
            ('[tracker]\nsetup = "vr"\n', "tracker.setup must be one of 'core', 'hmd'"),
            ('[display]\neye = "both"\n', "display.eye must be one of"),
            ('[tracker]\nsetup = "hmd"\n[world_camera]\nintrinsics_file = "w.intrinsics"\n', "Dummy_Camera"),
            ("[pose]\ntranslation_mm = [1, 2]\n", "translation_mm"),
            ("[decode]\nmax_reorder_ms = -5\n", "decode.max_reorder_ms"),
        ],
    )
    def test_errors_name_the_key(self, tmp_path, text, match):
        p = tmp_path / "t.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_tracker_config(p)

    def test_pose_translation_and_reorder(self, tmp_path):
        p = tmp_path / "t.toml"
        p.write_text(
            "[pose]\nrotation_deg = [5, 0, 0]\ntranslation_mm = [10, -15, 20]\n[decode]\nmax_reorder_ms = 40\n"
        )
        cfg = load_tracker_config(p)
        assert cfg.translation_mm == (10.0, -15.0, 20.0) and cfg.max_reorder_s == pytest.approx(0.04)
        assert cfg.display_eye_in_camera_mm == pytest.approx(-(cfg.rotation_array.T @ [10.0, -15.0, 20.0]))
