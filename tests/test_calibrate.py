"""Tests of gazelayer.calibrate: the simulated rig, the board, and the Sec. 3.7 routine."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gazelayer.align import Calibration, Layer, align_patterns
from gazelayer.calibrate import Board, BoardNotFoundError, calibrate, detect_corners, fit_layer_model
from gazelayer.calibrate.check import (
    holdout_corner_errors,
    holdout_positions,
    layer_alignment_errors,
    recovered_summary,
)
from gazelayer.calibrate.sim import Rig
from gazelayer.optics import virtual_image_fov_rad


def run(rig: Rig, **kw):
    return calibrate(
        rig, rig.camera.K, rig.front.n_px, rig.back.n_px, rig.front.range_dpt, rig.back.range_dpt, **kw
    )


@pytest.fixture(scope="module")
def worst():
    """Issue 7's imperfections at their bounds (k1 = +0.2), calibrated from 4 positions per layer."""
    rig = Rig.worst_case(seed=4, k1=0.2)
    return rig, run(rig, n_positions=4)


class TestRig:
    def test_magnification_law(self):
        rig = Rig.ideal()
        for layer in Layer:
            for pos in (0.0, 1.5, 4.0) if layer is Layer.BACK else (1.0, 3.0, 5.0):
                edge = rig.tan_angle(layer, pos, [[1.0, 0.0], [0.0, -1.0]])
                half = math.tan(
                    virtual_image_fov_rad(
                        rig.panel(layer).width_m, pos, rig.lens.magnifier_f_m, rig.lens.eye_relief_m
                    )
                    / 2
                )
                np.testing.assert_allclose(np.abs(edge).max(axis=1), [half, half], rtol=1e-12)

    def test_worst_case_bounds(self):
        s = Rig.worst_case(seed=4, k1=-0.2).summary()
        assert max(
            s["front"]["magnification_change_pct"], s["back"]["magnification_change_pct"]
        ) == pytest.approx(2.0)
        assert abs(s["front"]["rotation_deg"]) == 2.0 and abs(s["back"]["rotation_deg"]) == 2.0
        assert s["k1_tan"][1] == -0.2
        # lateral chromatic shift between R and G at the field's horizontal edge: 1 camera pixel
        rig = Rig.worst_case(seed=4, k1=-0.2)
        half = rig.tan_angle(Layer.FRONT, 5.0, [[1.0, 0.0]])[0, 0]
        shift = abs(s["k1_tan"][0] - s["k1_tan"][1]) * half**3 * rig.camera.fx
        assert shift == pytest.approx(1.0, rel=0.05)

    def test_reference_is_smallest_field(self):
        rig = Rig.realistic(1)
        for layer in Layer:
            lo, hi = rig.panel(layer).range_dpt
            ref = rig.reference_dpt(layer)
            other = lo if ref == hi else hi
            assert rig.field_rad(layer, ref) < rig.field_rad(layer, other)

    def test_render_matches_projection(self):
        rig, board = Rig.realistic(2), Board()
        n = rig.front.n_px
        img = rig(Layer.FRONT, 2.0, board.image(n))
        assert img.shape == (480, 640, 3) and img.dtype == np.uint8
        found = detect_corners(img, board, "test")
        truth = np.stack([rig.project(Layer.FRONT, 2.0, board.corners(n), c) for c in range(3)])
        assert np.linalg.norm(found - truth, axis=-1).max() < 0.1

    def test_deterministic(self):
        rig = Rig.realistic(0, n_front_px=64, n_back_px=128)
        pat = np.random.default_rng(0).uniform(size=(64, 64))
        assert np.array_equal(rig(Layer.FRONT, 3.0, pat), rig(Layer.FRONT, 3.0, pat))

    def test_invalid(self):
        rig = Rig.realistic(0, n_front_px=64, n_back_px=128)
        with pytest.raises(ValueError, match=r"pattern must have shape \(64, 64\)"):
            rig(Layer.FRONT, 3.0, np.zeros((32, 32)))
        with pytest.raises(ValueError, match="outside the back panel's range"):
            rig(Layer.BACK, 4.5, np.zeros((128, 128)))
        with pytest.raises(ValueError, match="layer"):
            rig.panel("front")


class TestBoard:
    def test_corners_on_square_boundaries(self):
        b = Board(cols=6, rows=5, fill=0.9)
        n = 64
        img = b.image(n)
        for x, y in b.corners(n):
            i, j = round((x + 1) * n / 2), round((y + 1) * n / 2)
            assert abs((x + 1) * n / 2 - i) < 1e-12
            # the four pixels around a corner alternate in colour
            q = img[j - 1 : j + 1, i - 1 : i + 1]
            assert q[0, 0] == q[1, 1] and q[0, 1] == q[1, 0] and q[0, 0] != q[0, 1]

    def test_invalid(self):
        with pytest.raises(ValueError, match="differ"):
            Board(cols=8, rows=8)
        with pytest.raises(ValueError, match="too small"):
            Board().square_px(32)

    def test_not_found(self):
        with pytest.raises(
            BoardNotFoundError, match="not found in channel 0 of the camera image of the front panel at 3 dpt"
        ):
            detect_corners(np.zeros((120, 160, 3), np.uint8), Board(), "front panel at 3 dpt")


class TestFitLayerModel:
    def test_recovers_polynomials(self):
        d = np.linspace(0.0, 4.0, 5)
        rot, shear = 0.01, 0.002
        sx, sy = 1 - 0.004 * d + 1e-4 * d**2, 1 - 0.0041 * d
        tx, ty = 0.002 * d, -0.001 * d + 3e-5 * d**2
        r = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
        sh = np.array([[1.0, shear], [0.0, 1.0]])
        m = np.stack(
            [np.hstack([r @ np.diag([a, b]) @ sh, [[u], [v]]]) for a, b, u, v in zip(sx, sy, tx, ty)]
        )
        scale, shift, rot_fit, shear_fit = fit_layer_model(d + 1.0, m, 1.0, degree=2)
        assert rot_fit == pytest.approx(rot, abs=1e-12) and shear_fit == pytest.approx(shear, abs=1e-12)
        np.testing.assert_allclose(scale[0], [1, -0.004, 1e-4], atol=1e-12)
        np.testing.assert_allclose(shift[1], [0, -0.001, 3e-5], atol=1e-12)

    def test_invalid(self):
        with pytest.raises(ValueError, match="affines"):
            fit_layer_model([1.0, 2.0], np.zeros((2, 3, 3)), 1.0)


class TestCalibrate:
    def test_holdout_corners_within_half_a_pixel(self, worst):
        rig, res = worst
        err = holdout_corner_errors(res, rig)
        assert err["front"]["max"] < 0.5 and err["back"]["max"] < 0.5, err

    def test_back_lands_on_front_after_A2(self, worst):
        rig, res = worst
        err = layer_alignment_errors(res, rig)
        assert err["max"] < 0.5, err

    def test_recovered_parameters(self, worst):
        rig, res = worst
        t, r = rig.summary(), recovered_summary(res, rig)
        for layer in ("front", "back"):
            assert r[layer]["reference_dpt"] == t[layer]["reference_dpt"]
            assert r[layer]["magnification_change_pct"] == pytest.approx(
                t[layer]["magnification_change_pct"], abs=0.02
            )
        assert r["back_to_front_rotation_deg"] == pytest.approx(t["back_to_front_rotation_deg"], abs=0.02)
        assert r["back_to_front_scale"] == pytest.approx(t["back_to_front_scale"], abs=1e-4)
        np.testing.assert_allclose(r["k1_tan"], t["k1_tan"], atol=0.01)
        assert max(res.residual_px.values()) < 0.1

    def test_holdout_positions_unseen(self, worst):
        rig, res = worst
        used = {o.position_dpt for o in res.observations if o.layer is Layer.FRONT}
        assert not used & set(holdout_positions(rig.front.range_dpt))
        assert len(holdout_positions(rig.front.range_dpt)) == 10

    def test_aligned_checkerboards_coincide_in_the_camera(self, worst):
        # end to end: align_patterns with the recovered calibration, shown through the true rig
        rig, res = worst
        board = Board()
        pf, pb = 2.3, 1.1
        front = torch.from_numpy(board.image(rig.front.n_px))[None]
        back = torch.from_numpy(board.image(rig.back.n_px))[None]
        fp, bp = align_patterns(front, back, pf, pb, res.calibration, fill=1.0)
        cf = detect_corners(rig(Layer.FRONT, pf, fp.permute(1, 2, 0).numpy()), board, "front")
        cb = detect_corners(rig(Layer.BACK, pb, bp.permute(1, 2, 0).numpy()), board, "back")
        assert np.linalg.norm(cf - cb, axis=-1).max() < 0.5
        # and without alignment they do not
        fi, bi = align_patterns(front, back, pf, pb, Calibration.identity(), fill=1.0)
        ci = detect_corners(rig(Layer.BACK, pb, bi.permute(1, 2, 0).numpy()), board, "back")
        assert np.linalg.norm(cf - ci, axis=-1).max() > 2.0

    def test_json_round_trip(self, worst, tmp_path):
        _, res = worst
        res.calibration.to_json(tmp_path / "c.json")
        assert Calibration.from_json(tmp_path / "c.json") == res.calibration

    def test_board_not_found_names_the_position(self):
        rig = Rig.realistic(0)

        def camera(layer, position_dpt, pattern):
            if layer is Layer.FRONT and position_dpt > 1.0:
                return np.full((480, 640, 3), 40, np.uint8)  # the panel stayed dark
            return rig(layer, position_dpt, pattern)

        with pytest.raises(BoardNotFoundError, match="front panel at 3.000 dpt"):
            calibrate(
                camera,
                rig.camera.K,
                rig.front.n_px,
                rig.back.n_px,
                (1.0, 5.0),
                (0.0, 4.0),
                n_positions=2,
                front_reference_dpt=3.0,
            )

    @pytest.mark.parametrize(
        "kw, match",
        [
            (dict(K=np.eye(2)), "K must be"),
            (dict(n_positions=1), "n_positions"),
            (dict(front_range_dpt=(3.0, 1.0)), "front_range_dpt"),
            (dict(back_px=0), "back_px"),
            (dict(degree=-1), "degree"),
            (dict(back_reference_dpt=7.0), "back_reference_dpt"),
        ],
    )
    def test_invalid(self, kw, match):
        args = dict(
            camera=lambda *a: None,
            K=np.eye(3),
            front_px=64,
            back_px=128,
            front_range_dpt=(1.0, 5.0),
            back_range_dpt=(0.0, 4.0),
        )
        args.update(kw)
        with pytest.raises(ValueError, match=match):
            calibrate(**args)


@pytest.mark.slow
def test_holdout_with_negative_k1_and_six_positions():
    rig = Rig.worst_case(seed=7, k1=-0.2)
    res = run(rig, n_positions=6)
    err = holdout_corner_errors(res, rig)
    assert err["front"]["max"] < 0.5 and err["back"]["max"] < 0.5
    assert layer_alignment_errors(res, rig)["max"] < 0.5
