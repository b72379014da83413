"""The world camera (``norm_pos`` <-> direction) and the tracker config file."""

from __future__ import annotations

import math
import pickle

import msgpack
import numpy as np
import pytest

from gazelayer.tracking.camera import (
    PUPIL_WORLD_CAMERA_DEFAULTS,
    CameraModel,
    NotInImage,
    WorldCamera,
    rotation_matrix,
)
from gazelayer.tracking.config import TrackerConfig, load_tracker_config

PINHOLE = WorldCamera((1000, 500), ((800.0, 0, 510.0), (0, 780.0, 240.0), (0, 0, 1)), (0.0,) * 5)


class TestWorldCamera:
    def test_pinhole_closed_form(self):
        """No distortion: pixel = f * (x/z, y/z) + c; norm_pos = (u / W, 1 - v / H) (y up)."""
        for d in ((0.1, -0.2, 1.0), (-0.3, 0.25, 2.0), (0.0, 0.0, 1.0)):
            u = 800 * d[0] / d[2] + 510
            v = 780 * d[1] / d[2] + 240
            assert PINHOLE.project(d) == pytest.approx((u / 1000, 1 - v / 500), abs=1e-12)
            back = PINHOLE.unproject(PINHOLE.project(d))
            assert back == pytest.approx(np.array(d) / np.linalg.norm(d), abs=1e-12)

    @pytest.mark.parametrize("res", sorted(PUPIL_WORLD_CAMERA_DEFAULTS))
    def test_pupil_defaults_invert(self, res):
        """Pupil's shipped intrinsics (strong barrel distortion, or fisheye at 1920x1080): every
        direction within +-30 deg x +-20 deg (the display's 46 deg field and more) projects and
        unprojects to itself, and at 1280x720 and 1920x1080 every point of the image's central
        80 % unprojects to a direction that projects back onto it. (Pupil's radial polynomials
        fold back near the image's edges: there no inverse exists, see ``test_outside_the_model``.)"""
        cam = WorldCamera.pupil_default(res)
        assert cam.model is (CameraModel.FISHEYE if res == (1920, 1080) else CameraModel.RADIAL)
        for ax in np.radians(np.linspace(-30, 30, 13)):
            for ay in np.radians(np.linspace(-20, 20, 9)):
                d = np.array([math.tan(ax), math.tan(ay), 1.0])
                d /= np.linalg.norm(d)
                assert cam.unproject(cam.project(d)) == pytest.approx(d, abs=1e-12)
        if res == (640, 480):
            return
        worst = 0.0
        for nx in np.linspace(0.1, 0.9, 17):
            for ny in np.linspace(0.1, 0.9, 17):
                back = cam.project(cam.unproject((nx, ny)))
                worst = max(worst, abs(back[0] - nx) * res[0], abs(back[1] - ny) * res[1])
        assert worst < 0.05  # px

    def test_distortion_matters(self):
        """Near the image's edge the default lens model moves a direction by tens of pixels from
        where a pinhole would put it: ignoring it would cost degrees."""
        cam = WorldCamera.pupil_default()
        d = cam.unproject((0.1, 0.5))
        pinhole_x = math.atan((0.1 * 1280 - cam.camera_matrix[0][2]) / cam.camera_matrix[0][0])
        assert abs(math.degrees(math.atan2(d[0], d[2]) - pinhole_x)) > 5.0

    def test_outside_the_model(self):
        cam = WorldCamera.pupil_default()
        with pytest.raises(NotInImage, match="does not invert"):
            cam.unproject((-0.45, -0.45))  # beyond the fold of the distortion polynomial
        with pytest.raises(NotInImage, match="in front"):
            cam.project((0.0, 0.0, -1.0))

    @pytest.mark.parametrize(
        "kw,match",
        [
            (dict(resolution_px=(0, 720)), "resolution_px"),
            (dict(resolution_px=(1280.0, 720)), "resolution_px"),
            (dict(camera_matrix=((1, 0, 0), (0, 1, 0))), "camera_matrix"),
            (dict(camera_matrix=((-5, 0, 0), (0, 1, 0), (0, 0, 1))), "camera_matrix"),
            (dict(dist_coefs=(0.1, 0.2, 0.3)), "dist_coefs"),
            (dict(dist_coefs=(float("nan"),) * 5), "dist_coefs"),
            (dict(model="radial"), "model"),
        ],
    )
    def test_invalid(self, kw, match):
        args = (
            dict(resolution_px=(1280, 720), camera_matrix=PINHOLE.camera_matrix, dist_coefs=(0.0,) * 5) | kw
        )
        with pytest.raises(ValueError, match=match):
            WorldCamera(**args)
        with pytest.raises(ValueError, match="resolution_px"):
            WorldCamera.pupil_default((800, 600))


def _intrinsics_file(path, entries):
    data = {"version": 1}
    for (w, h), (k, d, model) in entries.items():
        data[f"({w}, {h})"] = {
            "camera_matrix": k,
            "dist_coefs": [list(d)],
            "resolution": [w, h],
            "cam_type": model,
        }
    path.write_bytes(msgpack.packb(data, use_bin_type=True))
    return path


class TestPupilIntrinsicsFile:
    def test_reads_pupil_captures_calibration(self, tmp_path):
        k = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]]
        p = _intrinsics_file(
            tmp_path / "world.intrinsics", {(1280, 720): (k, (-0.3, 0.1, 0, 0, 0), "radial")}
        )
        cam = WorldCamera.from_pupil_intrinsics(p)
        assert cam.resolution_px == (1280, 720) and cam.camera_matrix[0][0] == 900.0
        assert cam.dist_coefs == (-0.3, 0.1, 0.0, 0.0, 0.0) and cam.model is CameraModel.RADIAL

    def test_choose_a_resolution(self, tmp_path):
        k = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]]
        k2 = [[450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]]
        p = _intrinsics_file(
            tmp_path / "Pupil_Cam1_ID2.intrinsics",
            {(1280, 720): (k, (0,) * 5, "radial"), (640, 480): (k2, (0.1, 0.0, 0.0, 0.0), "fisheye")},
        )
        with pytest.raises(ValueError, match="choose one"):
            WorldCamera.from_pupil_intrinsics(p)
        cam = WorldCamera.from_pupil_intrinsics(p, (640, 480))
        assert cam.model is CameraModel.FISHEYE and cam.resolution_px == (640, 480)
        with pytest.raises(ValueError, match="no intrinsics for"):
            WorldCamera.from_pupil_intrinsics(p, (1920, 1080))

    def test_old_pickle_refused(self, tmp_path):
        p = tmp_path / "old.intrinsics"
        p.write_bytes(pickle.dumps({"camera_matrix": [[1]]}))
        with pytest.raises(ValueError, match="not a msgpack"):
            WorldCamera.from_pupil_intrinsics(p)


class TestRotation:
    def test_vector_and_matrix(self):
        r = rotation_matrix([0.0, 90.0, 0.0])  # 90 deg about y: z -> x
        assert r @ np.array([0.0, 0.0, 1.0]) == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
        assert rotation_matrix(r.tolist()) == pytest.approx(r)

    @pytest.mark.parametrize(
        "bad", [[1.0, 2.0], [[2, 0, 0], [0, 1, 0], [0, 0, 1]], "x", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]]
    )
    def test_invalid(self, bad):
        with pytest.raises(ValueError, match="rotation"):
            rotation_matrix(bad)


class TestConfigFile:
    def test_empty_file_is_the_default(self, tmp_path):
        p = tmp_path / "t.toml"
        p.write_text("")
        assert load_tracker_config(p) == TrackerConfig()

    def test_every_section(self, tmp_path):
        _intrinsics_file(
            tmp_path / "world.intrinsics",
            {(1280, 720): ([[900.0, 0, 640.0], [0, 900.0, 360.0], [0, 0, 1.0]], (0,) * 5, "radial")},
        )
        p = tmp_path / "t.toml"
        p.write_text(
            '[world_camera]\nintrinsics_file = "world.intrinsics"\n'
            "[pose]\nrotation_deg = [3.0, 0.0, 0.0]\n"
            "[decode]\nmin_confidence = 0.7\nreorder_ms = 60\nmonocular_distance_mm = 700\n"
        )
        cfg = load_tracker_config(p)
        assert cfg.camera.camera_matrix[0][0] == 900.0  # relative to the config file's folder
        assert cfg.rotation_array == pytest.approx(rotation_matrix([3.0, 0.0, 0.0]))
        assert (cfg.min_confidence, cfg.reorder_s, cfg.monocular_distance_mm) == (0.7, 0.06, 700.0)

    def test_explicit_intrinsics(self, tmp_path):
        p = tmp_path / "t.toml"
        p.write_text(
            "[world_camera]\nresolution = [1000, 500]\n"
            "camera_matrix = [[800.0, 0, 510.0], [0, 780.0, 240.0], [0, 0, 1]]\n"
            "dist_coefs = [0.0, 0.0, 0.0, 0.0, 0.0]\n"
        )
        assert load_tracker_config(p).camera.camera_matrix == PINHOLE.camera_matrix
        p.write_text("[world_camera]\nresolution = [1920, 1080]\n")
        assert load_tracker_config(p).camera.model is CameraModel.FISHEYE  # Pupil's default there

    @pytest.mark.parametrize(
        "text,match",
        [
            ("[decode]\nmin_confidnce = 0.7\n", "unknown key"),
            ("[camera]\n", "unknown section"),
            (
                "[pose]\nrotation_deg = [0, 0, 0]\nrotation_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n",
                "not both",
            ),
            ("[pose]\nrotation_deg = [0, 0]\n", "pose.rotation_deg"),
            ("[decode]\nreorder_ms = -5\n", "reorder_ms"),
            ("[decode]\nmin_confidence = 1.5\n", "min_confidence"),
            ("[world_camera]\ndist_coefs = [0, 0, 0, 0, 0]\n", "needs"),
            (
                "[world_camera]\nmodel = 'pinhole'\nresolution = [1, 1]\ncamera_matrix = [[1,0,0],[0,1,0],[0,0,1]]\ndist_coefs = [0,0,0,0]\n",
                "model",
            ),
            ("not toml [", "not valid TOML"),
        ],
    )
    def test_errors_name_the_key(self, tmp_path, text, match):
        p = tmp_path / "t.toml"
        p.write_text(text)
        with pytest.raises(ValueError, match=match):
            load_tracker_config(p)


def test_cli_tracker_config(tmp_path, capsys):
    """``gazelayer run --tracker-config``: a bad file is one line of error (exit 2); a good one runs."""
    from gazelayer.cli import main
    from gazelayer.tracking import GazeSample
    from gazelayer.tracking.decode import encode_gaze_datum

    bad = tmp_path / "bad.toml"
    bad.write_text("[decode]\nreorder = 80\n")
    args = ["run", "--tracker", "synthetic", "--size", "16", "--frames", "20", "--iterations", "1", "--quiet"]
    assert main([*args, "--tracker-config", str(bad)]) == 2
    assert "unknown key" in capsys.readouterr().err
    good = tmp_path / "good.toml"
    good.write_text("[pose]\nrotation_deg = [0.5, 0.0, 0.0]\n[decode]\nreorder_ms = 0\n")
    csv_path = tmp_path / "gaze_positions.csv"
    rows = ["gaze_timestamp,confidence,norm_pos_x,norm_pos_y"]
    for k in range(60):
        d = encode_gaze_datum(GazeSample(10 + k / 100, 1.0, (0.0, 0.0), 0.9))
        rows.append(f"{d['timestamp']},{d['confidence']},{d['norm_pos'][0]},{d['norm_pos'][1]}")
    csv_path.write_text("\n".join(rows) + "\n")
    out = tmp_path / "r.json"
    rc = main(["run", "--tracker", f"replay:{csv_path}", "--tracker-config", str(good), "--size", "16"]
              + ["--frames", "30", "--iterations", "1", "--quiet", "--json", str(out)])  # fmt: skip
    assert rc == 0
    import json

    r = json.loads(out.read_text())
    assert r["samples"]["accepted"] > 20 and r["samples"]["without_vergence"] == r["samples"]["accepted"]
    assert "gaze_only" in r["focus_source"]  # 2-D rows: the gaze set alone
