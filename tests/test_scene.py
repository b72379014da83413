"""RGB-D scenes: validation, built-in scenes, the Middlebury scene and user files (issue 3)."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
import pytest
import torch

os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")
import cv2

from gazelayer import scene
from gazelayer.optics import prototype
from gazelayer.scene import DepthUnit, Scene, builtin, builtin_names, load_rgbd, middlebury

PITCH = prototype().back.pitch_rad
FULL_FOV = prototype().back.fov_rad


def _ok(h=4, w=5):
    return torch.full((3, h, w), 0.5), torch.ones(h, w)


class TestScene:
    def test_valid(self):
        c, d = _ok()
        s = Scene(c, d, 0.01, "x")
        assert (s.height, s.width) == (4, 5) and s.pitch_rad == pytest.approx(0.002)
        assert s.depth_range_dpt == (1.0, 1.0)
        with pytest.raises(dataclasses.FrozenInstanceError):
            s.name = "y"  # frozen

    @pytest.mark.parametrize(
        "color, depth, fov, match",
        [
            (torch.full((4, 5), 0.5), torch.ones(4, 5), 0.01, "color"),
            (torch.full((3, 4, 5), 0.5, dtype=torch.float64), torch.ones(4, 5), 0.01, "color"),
            (torch.full((3, 4, 5), 1.5), torch.ones(4, 5), 0.01, "color"),
            (torch.full((3, 4, 5), math.nan), torch.ones(4, 5), 0.01, "color"),
            (torch.full((3, 4, 5), 0.5), torch.ones(5, 4), 0.01, "depth_dpt"),
            (torch.full((3, 4, 5), 0.5), torch.full((4, 5), -0.1), 0.01, "depth_dpt"),
            (torch.full((3, 4, 5), 0.5), torch.full((4, 5), math.inf), 0.01, "depth_dpt"),
            (torch.full((3, 4, 5), 0.5), torch.ones(4, 5), 0.0, "fov_rad"),
            (torch.full((3, 4, 5), 0.5), torch.ones(4, 5), math.nan, "fov_rad"),
        ],
    )
    def test_invalid(self, color, depth, fov, match):
        with pytest.raises(ValueError, match=match):
            Scene(color, depth, fov)

    def test_to_device(self):
        s = Scene(*_ok(), 0.01).to("cpu")
        assert s.color.device.type == "cpu"


class TestBuiltin:
    def test_names(self):
        assert builtin_names() == ("hall", "shelf", "candle")

    @pytest.mark.parametrize("name", builtin_names())
    def test_shape_range_and_default_pitch(self, name):
        s = builtin(name, 48)
        assert s.color.shape == (3, 48, 48) and s.depth_dpt.shape == (48, 48)
        assert s.color.dtype == torch.float32 and s.name == name
        assert s.pitch_rad == pytest.approx(PITCH)
        far, near = s.depth_range_dpt
        assert 0.09 < far < near < 6.7

    @pytest.mark.parametrize("name", builtin_names())
    def test_deterministic_bit_identical(self, name):
        a, b = builtin(name, 40), builtin(name, 40)
        assert torch.equal(a.color, b.color) and torch.equal(a.depth_dpt, b.depth_dpt)

    @pytest.mark.parametrize("name", builtin_names())
    def test_small_default_field_is_the_centre_crop_of_a_larger_one(self, name):
        small, large = builtin(name, 24), builtin(name, 72)
        torch.testing.assert_close(large.color[:, 24:48, 24:48], small.color, atol=1e-6, rtol=0)
        torch.testing.assert_close(large.depth_dpt[24:48, 24:48], small.depth_dpt, atol=1e-6, rtol=1e-6)

    def test_depth_complexity_over_the_full_field(self):
        scenes = {n: builtin(n, 96, FULL_FOV) for n in builtin_names()}
        lo = min(s.depth_range_dpt[0] for s in scenes.values())
        hi = max(s.depth_range_dpt[1] for s in scenes.values())
        assert lo == pytest.approx(0.1, abs=0.02) and hi == pytest.approx(6.6, abs=0.3)
        for s in scenes.values():
            d = s.depth_dpt
            edges = torch.maximum((d[1:, :] - d[:-1, :]).abs().max(), (d[:, 1:] - d[:, :-1]).abs().max())
            assert float(edges) > 1.0  # depth edges
            assert s.depth_range_dpt[1] - s.depth_range_dpt[0] > 2.0
            # slanted surfaces: many distinct depths, not a few planes
            assert torch.unique(torch.round(d * 100)).numel() > 50

    def test_candle_is_a_small_near_object_at_3_dpt_before_a_far_background(self):
        s = builtin("candle", 256)
        candle = (s.depth_dpt > 2.9) & (s.depth_dpt < 3.2)
        assert 0.05 < float(candle.float().mean()) < 0.5
        assert float(candle[:, 128].float().mean()) > 0.3  # on the line of sight
        assert float((s.depth_dpt < 0.6).float().mean()) > 0.3  # background

    def test_full_field_at_1440_pitch(self):
        s = builtin("hall", 64, FULL_FOV)
        assert s.fov_rad == pytest.approx(math.radians(46))

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            ({"name": "moon"}, "name"),
            ({"n_px": 0}, "n_px"),
            ({"n_px": 2.5}, "n_px"),
            ({"fov_rad": -1.0}, "fov_rad"),
            ({"fov_rad": math.inf}, "fov_rad"),
        ],
    )
    def test_invalid(self, kwargs, match):
        args = {"name": "hall", "n_px": 8} | kwargs
        with pytest.raises(ValueError, match=match):
            builtin(**args)


class TestMiddlebury:
    def test_offline_finite_and_metric_range(self):
        s = middlebury()
        assert s.color.shape == (3, 500, 741)
        assert bool(torch.isfinite(s.depth_dpt).all())
        far, near = s.depth_range_dpt
        assert far == pytest.approx(0.20, abs=0.02) and near == pytest.approx(0.47, abs=0.02)
        assert s.fov_rad == pytest.approx(741 / scene.MIDDLEBURY_FOCAL_PX)

    def test_scale_is_a_miniature(self):
        full, mini = middlebury(), middlebury(0.25)
        torch.testing.assert_close(mini.depth_dpt, full.depth_dpt * 4, rtol=1e-6, atol=0)
        assert mini.depth_range_dpt[0] == pytest.approx(0.8, abs=0.05)
        assert mini.depth_range_dpt[1] == pytest.approx(1.9, abs=0.05)
        assert torch.equal(mini.color, full.color)

    def test_square_resized(self):
        s = middlebury(n_px=64)
        assert s.color.shape == (3, 64, 64) and s.fov_rad == pytest.approx(500 / scene.MIDDLEBURY_FOCAL_PX)
        assert 0.18 < s.depth_range_dpt[0] < s.depth_range_dpt[1] < 0.5

    @pytest.mark.parametrize(
        "kwargs, match", [({"scale": 0}, "scale"), ({"scale": math.nan}, "scale"), ({"n_px": 0}, "n_px")]
    )
    def test_invalid(self, kwargs, match):
        with pytest.raises(ValueError, match=match):
            middlebury(**kwargs)


def _write_png(path, rgb8):
    assert cv2.imwrite(str(path), np.ascontiguousarray(rgb8[..., ::-1]))


class TestLoadRgbd:
    def _color(self, tmp_path, h=6, w=7):
        rgb = np.zeros((h, w, 3), np.uint8)
        rgb[..., 0], rgb[..., 1], rgb[..., 2] = 255, 128, 0
        _write_png(tmp_path / "c.png", rgb)
        return tmp_path / "c.png"

    def test_png_and_npy_diopters(self, tmp_path):
        c = self._color(tmp_path)
        np.save(tmp_path / "d.npy", np.full((6, 7), 1.5, np.float32))
        s = load_rgbd(c, tmp_path / "d.npy")
        assert s.name == "c" and s.color.shape == (3, 6, 7)
        assert float(s.color[0, 0, 0]) == pytest.approx(1.0)
        assert float(s.color[1, 0, 0]) == pytest.approx(((128 / 255 + 0.055) / 1.055) ** 2.4, rel=1e-5)
        assert float(s.color[2, 0, 0]) == 0.0
        assert torch.equal(s.depth_dpt, torch.full((6, 7), 1.5))
        assert s.pitch_rad == pytest.approx(PITCH)

    def test_npy_metres_and_png_millimetres(self, tmp_path):
        c = self._color(tmp_path)
        np.save(tmp_path / "m.npy", np.full((6, 7), 0.5))
        assert float(load_rgbd(c, tmp_path / "m.npy", DepthUnit.METRES).depth_dpt[0, 0]) == pytest.approx(2.0)
        mm = np.full((6, 7), 250, np.uint16)
        assert cv2.imwrite(str(tmp_path / "d.png"), mm)
        s = load_rgbd(c, tmp_path / "d.png", fov_rad=0.1)
        assert float(s.depth_dpt[0, 0]) == pytest.approx(4.0) and s.fov_rad == 0.1

    def test_exr_colour_is_linear_or_a_clear_error(self, tmp_path):
        lin = np.full((6, 7, 3), 0.25, np.float32)
        np.save(tmp_path / "d.npy", np.ones((6, 7), np.float32))
        try:
            written = cv2.imwrite(str(tmp_path / "c.exr"), lin)
        except cv2.error:
            written = False
        if not written:  # an OpenCV build without OpenEXR (as pip's opencv-python-headless 5.1)
            (tmp_path / "c.exr").write_bytes(b"v/1\x01" + bytes(64))
            with pytest.raises(ValueError, match="c.exr.*OpenEXR"):
                load_rgbd(tmp_path / "c.exr", tmp_path / "d.npy")
            return
        s = load_rgbd(tmp_path / "c.exr", tmp_path / "d.npy")
        torch.testing.assert_close(s.color, torch.full((3, 6, 7), 0.25))

    def test_16_bit_tiff_colour_and_float_tiff_depth(self, tmp_path):
        rgb = np.full((6, 7, 3), 65535, np.uint16)
        assert cv2.imwrite(str(tmp_path / "c.tif"), rgb)
        assert cv2.imwrite(str(tmp_path / "d.tif"), np.full((6, 7), 2.5, np.float32))
        s = load_rgbd(tmp_path / "c.tif", tmp_path / "d.tif")
        assert torch.equal(s.color, torch.ones(3, 6, 7)) and torch.equal(s.depth_dpt, torch.full((6, 7), 2.5))

    def test_mismatched_sizes_name_the_file(self, tmp_path):
        c = self._color(tmp_path)
        np.save(tmp_path / "d.npy", np.ones((5, 7), np.float32))
        with pytest.raises(ValueError, match="d.npy"):
            load_rgbd(c, tmp_path / "d.npy")

    @pytest.mark.parametrize(
        "values, unit",
        [
            (math.nan, DepthUnit.DIOPTERS),
            (-1.0, DepthUnit.DIOPTERS),
            (0.0, DepthUnit.METRES),
            (-2.0, DepthUnit.METRES),
        ],
    )
    def test_bad_depth_values_name_the_file(self, tmp_path, values, unit):
        c = self._color(tmp_path)
        d = np.ones((6, 7), np.float32)
        d[2, 3] = values
        np.save(tmp_path / "bad.npy", d)
        with pytest.raises(ValueError, match="bad.npy"):
            load_rgbd(c, tmp_path / "bad.npy", unit)

    def test_zero_millimetres(self, tmp_path):
        c = self._color(tmp_path)
        assert cv2.imwrite(str(tmp_path / "z.png"), np.zeros((6, 7), np.uint16))
        with pytest.raises(ValueError, match="z.png"):
            load_rgbd(c, tmp_path / "z.png")

    def test_unreadable_and_missing(self, tmp_path):
        (tmp_path / "junk.png").write_bytes(b"not an image")
        np.save(tmp_path / "d.npy", np.ones((6, 7), np.float32))
        with pytest.raises(ValueError, match="junk.png"):
            load_rgbd(tmp_path / "junk.png", tmp_path / "d.npy")
        with pytest.raises(FileNotFoundError, match="nope.png"):
            load_rgbd(tmp_path / "nope.png", tmp_path / "d.npy")
        with pytest.raises(ValueError, match="depth_unit"):
            load_rgbd(self._color(tmp_path), tmp_path / "d.npy", depth_unit="m")


class TestSrgb:
    def test_round_trip(self):
        x = torch.linspace(0, 1, 101)
        torch.testing.assert_close(scene.srgb_to_linear(scene.linear_to_srgb(x)), x, atol=1e-6, rtol=0)
        assert float(scene.linear_to_srgb(torch.tensor(0.5))) == pytest.approx(0.7354, abs=1e-4)
