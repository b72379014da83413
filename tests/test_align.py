"""Tests of gazelayer.align: the warps T_i, A_2, D_i and align_patterns / unalign_patterns
(paper Sec. 3.6, Eqs. 9-10)."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from gazelayer.align import (
    N_CHANNELS,
    SCHEMA_VERSION,
    Calibration,
    Layer,
    LayerCalibration,
    align_patterns,
    distort,
    panel_from_seen,
    pixel_grid,
    reference_from_panel,
    reference_from_panel_affine,
    seen_from_panel,
    unalign_patterns,
    undistort,
    valid_mask,
)


def headset() -> Calibration:
    """A plausible calibration: 1.8 % magnification change, rotations, shifts, shear, distortion
    and lateral chromatic aberration (coefficients in reference-frame units)."""
    dist = tuple((k1, 0.004, 8e-4, -6e-4, 0.0) for k1 in (0.042, 0.036, 0.030))
    front = LayerCalibration(
        reference_dpt=5.0,
        scale_poly=((1.0, -0.0045, 1e-5), (1.0, -0.0044)),
        shift_poly=((0.0, 0.0021), (0.0, -0.0012, 2e-5)),
        rotation_rad=0.004,
        shear=0.001,
        distortion=dist,
        range_dpt=(1.0, 5.0),
    )
    th = math.radians(-3.0)
    s = 1.011
    a2 = ((s * math.cos(th), -s * math.sin(th), 0.006), (s * math.sin(th), s * math.cos(th), -0.004))
    back = dataclasses.replace(
        front,
        reference_dpt=4.0,
        alignment=a2,
        range_dpt=(0.0, 4.0),
        rotation_rad=-0.002,
        shift_poly=((0.0, -0.0015), (0.0, 0.0018)),
    )
    return Calibration(front, back)


def smooth(c: int, n: int, device="cpu") -> torch.Tensor:
    """A smooth pattern (periods of 16 pixels and more) in [0.1, 0.9]."""
    g = pixel_grid(n, n, device=device)
    x, y = g[..., 0], g[..., 1]
    chans = [
        0.5
        + 0.2 * torch.sin(math.pi * (k + 1) * x * n / 64) * torch.cos(math.pi * y * n / 48 + k)
        + 0.15 * x * y
        for k in range(c)
    ]
    return torch.stack(chans)


class TestCalibration:
    def test_identity_is_the_default(self):
        c = Calibration.identity()
        assert c == Calibration()
        assert c.front.T(2.5) == ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
        assert c.back.distortion == ((0.0,) * 5,) * N_CHANNELS

    def test_frozen(self):
        with pytest.raises(dataclasses.FrozenInstanceError):
            Calibration.identity().front = LayerCalibration()

    def test_json_round_trip(self, tmp_path):
        c = headset()
        path = tmp_path / "calib.json"
        c.to_json(path)
        d = json.loads(path.read_text())
        assert d["version"] == SCHEMA_VERSION and d["schema"] == "gazelayer.calibration"
        assert Calibration.from_json(path) == c

    def test_truncated_file(self, tmp_path):
        path = tmp_path / "calib.json"
        headset().to_json(path)
        path.write_text(path.read_text()[:200])
        with pytest.raises(ValueError, match=r"calib\.json is not valid JSON \(truncated\?\)"):
            Calibration.from_json(path)

    def test_wrong_version(self, tmp_path):
        path = tmp_path / "calib.json"
        d = headset().to_dict()
        d["version"] = SCHEMA_VERSION + 1
        path.write_text(json.dumps(d))
        with pytest.raises(
            ValueError, match=f"schema version {SCHEMA_VERSION + 1}.*reads version {SCHEMA_VERSION}"
        ):
            Calibration.from_json(path)

    def test_not_a_calibration(self, tmp_path):
        path = tmp_path / "other.json"
        path.write_text(json.dumps({"hello": 1}))
        with pytest.raises(ValueError, match="not a gazelayer calibration"):
            Calibration.from_json(path)

    def test_missing_and_bad_fields(self, tmp_path):
        d = headset().to_dict()
        del d["back"]["distortion"]
        with pytest.raises(ValueError, match="back is missing distortion"):
            Calibration.from_dict(d)
        d = headset().to_dict()
        d["front"]["distortion"][0][0] = float("nan")
        with pytest.raises(ValueError, match="distortion"):
            Calibration.from_dict(d)

    def test_front_alignment_must_be_identity(self):
        with pytest.raises(ValueError, match="A_1 = I"):
            Calibration(headset().back, headset().back)

    def test_invalid_fields(self):
        with pytest.raises(ValueError, match="reference_dpt"):
            LayerCalibration(reference_dpt=-1.0)
        with pytest.raises(ValueError, match="alignment"):
            LayerCalibration(alignment=((1.0, 0.0), (0.0, 1.0)))
        with pytest.raises(ValueError, match="distortion"):
            LayerCalibration(distortion=((0.0,) * 5,) * 2)
        with pytest.raises(ValueError, match="range_dpt"):
            LayerCalibration(range_dpt=(3.0, 1.0))
        with pytest.raises(ValueError, match="layer"):
            Calibration.identity().layer("front")

    def test_layer(self):
        c = headset()
        assert c.layer(Layer.FRONT) is c.front and c.layer(Layer.BACK) is c.back


class TestT:
    def test_polynomial_model(self):
        w = headset().front
        d = 2.0 - w.reference_dpt
        sx, sy = 1 - 0.0045 * d + 1e-5 * d * d, 1 - 0.0044 * d
        tx, ty = 0.0021 * d, -0.0012 * d + 2e-5 * d * d
        r = np.array([[math.cos(0.004), -math.sin(0.004)], [math.sin(0.004), math.cos(0.004)]])
        lin = r @ np.diag([sx, sy]) @ np.array([[1.0, 0.001], [0.0, 1.0]])
        np.testing.assert_allclose(np.asarray(w.T(2.0)), np.hstack([lin, [[tx], [ty]]]), atol=1e-15)

    def test_reference_is_identity_without_rotation(self):
        w = dataclasses.replace(headset().front, rotation_rad=0.0, shear=0.0)
        assert np.allclose(np.asarray(w.T(5.0)), [[1, 0, 0], [0, 1, 0]], atol=1e-15)

    def test_composition_with_alignment(self):
        w = headset().back
        t = np.vstack([np.asarray(w.T(1.5)), [0, 0, 1]])
        a = np.vstack([np.asarray(w.alignment), [0, 0, 1]])
        np.testing.assert_allclose(np.asarray(reference_from_panel_affine(w, 1.5)), (a @ t)[:2], atol=1e-14)

    @pytest.mark.parametrize("bad", [-0.5, float("nan"), float("inf"), 5.5])
    def test_invalid_position(self, bad):
        with pytest.raises(ValueError, match="position_dpt"):
            headset().front.T(bad)


class TestDistort:
    def test_matches_opencv(self):
        import cv2

        k = (0.21, -0.05, 1.3e-3, -0.9e-3, 0.01)
        pts = np.random.default_rng(1).uniform(-0.5, 0.5, (50, 2))
        ref, _ = cv2.projectPoints(
            np.hstack([pts, np.ones((50, 1))]), np.zeros(3), np.zeros(3), np.eye(3), np.asarray(k)
        )
        ours = distort(torch.from_numpy(pts), k).numpy()
        np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-12)

    def test_undistort_inverts(self):
        k = (0.2, 0.03, 1e-3, -2e-3, 0.0)
        pts = torch.rand(100, 2, dtype=torch.float64) * 1.4 - 0.7
        assert torch.allclose(undistort(distort(pts, k), k, iterations=40), pts, atol=1e-10)

    def test_batch_shapes(self):
        pts = torch.rand(4, 5, 2)
        assert distort(pts, (0.1, 0, 0, 0, 0)).shape == (4, 5, 2)

    def test_invalid(self):
        with pytest.raises(ValueError, match="xy"):
            distort(torch.rand(5, 3), (0.1, 0, 0, 0, 0))
        with pytest.raises(ValueError, match="coeffs"):
            distort(torch.rand(5, 2), (0.1, 0, 0))


class TestCoordinateMaps:
    def test_round_trip(self):
        c = headset()
        pts = torch.rand(200, 2, dtype=torch.float64) * 1.8 - 0.9
        for warp, pos in ((c.front, 2.2), (c.back, 0.7)):
            for ch in range(N_CHANNELS):
                back_pts = panel_from_seen(seen_from_panel(pts, warp, pos, ch), warp, pos, ch)
                assert torch.allclose(back_pts, pts, atol=1e-10)

    def test_seen_is_distorted_reference(self):
        w = headset().back
        pts = torch.rand(10, 2, dtype=torch.float64)
        expected = distort(reference_from_panel(pts, w, 3.0), w.distortion[2])
        assert torch.equal(seen_from_panel(pts, w, 3.0, 2), expected)

    def test_invalid_channel(self):
        with pytest.raises(ValueError, match="channel"):
            seen_from_panel(torch.zeros(1, 2), headset().front, 3.0, 3)


class TestAlignPatterns:
    def test_identity_is_exact(self):
        f, b = torch.rand(3, 24, 24), torch.rand(3, 48, 48)
        fp, bp = align_patterns(f, b, 3.0, 1.0, Calibration.identity())
        assert torch.equal(fp, f) and torch.equal(bp, b)
        fu, bu = unalign_patterns(fp, bp, 3.0, 1.0, Calibration.identity())
        assert torch.equal(fu, f) and torch.equal(bu, b)

    def test_near_identity_grid_is_the_identity(self):
        # a calibration that is the identity up to 1e-12: goes through grid_sample, still within 1e-6
        tiny = LayerCalibration(shift_poly=((1e-12,), (0.0,)))
        f = torch.rand(3, 24, 24)
        fp, _ = align_patterns(f, f, 3.0, 1.0, Calibration(tiny, tiny))
        assert (fp - f).abs().max() < 1e-6

    def test_integer_pixel_shift(self):
        # seen = p + 2k/n: panel pixel i shows pattern pixel i + k (x) and j - k (y)
        n, k = 32, 3
        w = LayerCalibration(shift_poly=((2 * k / n,), (-2 * k / n,)))
        f = torch.rand(3, n, n)
        fp, _ = align_patterns(f, f, 1.0, 1.0, Calibration(w, w), fill=0.25)
        assert torch.allclose(fp[:, k:, : n - k], f[:, : n - k, k:], atol=1e-5)
        assert torch.all(fp[:, :, n - k :] == 0.25) and torch.all(fp[:, :k, :] == 0.25)

    def test_quarter_turn(self):
        # seen = R(90 deg) p, i.e. (x, y) -> (-y, x): the panel shows the pattern turned a quarter
        w = LayerCalibration(rotation_rad=math.pi / 2)
        f = torch.rand(3, 16, 16)
        fp, _ = align_patterns(f, f, 1.0, 1.0, Calibration(w, w))
        assert torch.allclose(fp, torch.rot90(f, k=1, dims=(1, 2)), atol=1e-5)

    def test_one_resampling_per_channel(self):
        c = headset()
        f, b = smooth(3, 40), smooth(3, 80)
        fp, bp = align_patterns(f, b, 2.0, 1.0, c)
        for pat, out, warp, pos in ((f, fp, c.front, 2.0), (b, bp, c.back, 1.0)):
            n = pat.shape[-1]
            for ch in range(N_CHANNELS):
                grid = seen_from_panel(pixel_grid(n, n), warp, pos, ch)
                ref = F.grid_sample(pat[ch][None, None], grid[None], align_corners=False)[0, 0]
                assert torch.allclose(out[ch], ref, atol=1e-6)

    def test_channels_differ_by_chromatic_aberration(self):
        g = smooth(1, 40)
        fp, _ = align_patterns(g, g, 2.0, 1.0, headset())
        assert fp.shape == (3, 40, 40)
        assert (fp[0] - fp[2]).abs().max() > 1e-3

    def test_batch(self):
        c = headset()
        f, b = torch.rand(2, 3, 20, 20), torch.rand(2, 3, 40, 40)
        fp, bp = align_patterns(f, b, 2.0, 1.0, c)
        assert fp.shape == f.shape and bp.shape == b.shape
        for i in range(2):
            fi, bi = align_patterns(f[i], b[i], 2.0, 1.0, c)
            assert torch.allclose(fp[i], fi) and torch.allclose(bp[i], bi)

    def test_does_not_mutate_inputs(self):
        f, b = torch.rand(3, 20, 20), torch.rand(3, 40, 40)
        f0, b0 = f.clone(), b.clone()
        align_patterns(f, b, 2.0, 1.0, headset())
        assert torch.equal(f, f0) and torch.equal(b, b0)

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
    def test_cuda_matches_cpu(self):
        c = headset()
        f, b = smooth(3, 40), smooth(3, 80)
        fc, bc = align_patterns(f.cuda(), b.cuda(), 2.0, 1.0, c)
        assert fc.is_cuda and bc.is_cuda
        fp, bp = align_patterns(f, b, 2.0, 1.0, c)
        assert torch.allclose(fc.cpu(), fp, atol=1e-5) and torch.allclose(bc.cpu(), bp, atol=1e-5)

    @pytest.mark.parametrize(
        "front, match",
        [
            (torch.rand(20, 20), "front must have shape"),
            (torch.rand(2, 20, 20), "front must have 1 or 3 channels"),
            (torch.full((3, 20, 20), float("nan")), "front contains NaN"),
            (torch.zeros(3, 20, 20, dtype=torch.int64), "floating-point"),
        ],
    )
    def test_invalid_patterns(self, front, match):
        with pytest.raises(ValueError, match=match):
            align_patterns(front, torch.rand(3, 40, 40), 2.0, 1.0, headset())

    def test_invalid_positions_and_calibration(self):
        f, b = torch.rand(3, 20, 20), torch.rand(3, 40, 40)
        with pytest.raises(ValueError, match="front_dpt"):
            align_patterns(f, b, -1.0, 1.0, headset())
        with pytest.raises(ValueError, match="back_dpt = 4.5 dpt lies outside"):
            align_patterns(f, b, 2.0, 4.5, headset())
        with pytest.raises(ValueError, match="calib"):
            align_patterns(f, b, 2.0, 1.0, None)
        with pytest.raises(ValueError, match="batch layout"):
            align_patterns(f, b[None], 2.0, 1.0, headset())


class TestUnalignPatterns:
    @pytest.mark.parametrize("positions", [(5.0, 4.0), (1.3, 2.9), (3.7, 0.0)])
    def test_round_trip_inside_valid_region(self, positions):
        c = headset()
        f, b = smooth(3, 48), smooth(3, 96)
        fp, bp = align_patterns(f, b, *positions, c)
        fu, bu = unalign_patterns(fp, bp, *positions, c)
        for orig, rt in ((f, fu), (b, bu)):
            n = orig.shape[-1]
            mask = valid_mask(c, *positions, n, n)
            assert mask.float().mean() > 0.8
            err = (rt - orig).abs()[:, mask]
            # two bilinear interpolations of content with periods >= 21 px: |error| <= 2 * |f''| / 8
            assert err.max() < 1e-2, float(err.max())

    @pytest.mark.parametrize("positions", [(5.0, 4.0), (1.3, 2.9)])
    def test_round_trip_of_a_ramp_is_exact_for_affine_warps(self, positions):
        # without distortion both warps are affine and bilinear interpolation reproduces affine
        # functions, so only float rounding remains
        h = headset()
        none = ((0.0,) * 5,) * N_CHANNELS
        c = Calibration(
            dataclasses.replace(h.front, distortion=none), dataclasses.replace(h.back, distortion=none)
        )
        ramps = []
        for n in (48, 96):
            g = pixel_grid(n, n)
            ramps.append(
                torch.stack(
                    [0.5 + 0.2 * g[..., 0] - 0.1 * g[..., 1], 0.4 + 0.3 * g[..., 1], 0.5 - 0.25 * g[..., 0]]
                )
            )
        fu, bu = unalign_patterns(*align_patterns(*ramps, *positions, c), *positions, c)
        for orig, rt in zip(ramps, (fu, bu)):
            n = orig.shape[-1]
            mask = valid_mask(c, *positions, n, n)
            assert (rt - orig).abs()[:, mask].max() < 1e-5

    def test_outside_valid_region_is_fill(self):
        w = LayerCalibration(shift_poly=((0.5,), (0.0,)))  # panel sees the pattern shifted by a quarter
        c = Calibration(w, w)
        f = torch.rand(3, 16, 16)
        fu, _ = unalign_patterns(f, f, 1.0, 1.0, c, fill=0.5)
        # seen = panel + 0.5: the panel covers seen x in [-0.5, 1.5], so the pattern's left quarter is lost
        mask = valid_mask(c, 1.0, 1.0, 16, 16, margin_px=0.0)
        assert not mask[:, :4].any() and mask[:, 4:].all()
        assert torch.all(fu[:, :, :3] == 0.5)


class TestValidMask:
    def test_identity_covers_everything(self):
        assert valid_mask(Calibration.identity(), 1.0, 1.0, 10, 12, margin_px=0.0).all()
        m = valid_mask(Calibration.identity(), 1.0, 1.0, 10, 12, margin_px=1.0)
        assert m.shape == (10, 12) and m[1:-1, 1:-1].all()
        assert not (m[0].any() or m[-1].any() or m[:, 0].any() or m[:, -1].any())

    def test_invalid(self):
        with pytest.raises(ValueError, match="calib"):
            valid_mask("x", 1.0, 1.0, 8, 8)
