import math

import pytest
import torch

from gazelayer import scene as scene_mod
from gazelayer.evaluate import windows as w
from gazelayer.optics import prototype
from gazelayer.scene import Scene


def _two_surfaces(n=64):
    """Left half: a textured plane at 1 dpt; right half: a flat grey plane at 2 dpt; a textured
    3 dpt block inside the left half's lower part (a depth edge)."""
    g = torch.Generator().manual_seed(0)
    color = torch.full((3, n, n), 0.5)
    color[:, :, : n // 2] = torch.rand(1, n, n // 2, generator=g).expand(3, -1, -1)
    depth = torch.full((n, n), 2.0)
    depth[:, : n // 2] = 1.0
    depth[3 * n // 4 :, : n // 4] = 3.0
    pitch = prototype().back.pitch_rad
    return Scene(color.contiguous(), depth, n * pitch, "two")


class TestFocusDistances:
    def test_ordered_and_clamped(self):
        disp = prototype()
        f = w.focus_distances(torch.tensor([[0.5, 1.0], [2.0, 9.0]]), disp)
        assert f["front"] >= f["center"] >= f["back"]
        assert f["front"] <= disp.near_limit_dpt and f["center"] == pytest.approx(
            (f["front"] + f["back"]) / 2
        )

    def test_percentiles(self):
        depth = torch.linspace(0, 4, 101).reshape(1, -1).expand(101, -1)
        f = w.focus_distances(depth, prototype())
        assert f["back"] == pytest.approx(0.2, abs=1e-6) and f["front"] == pytest.approx(3.8, abs=1e-6)

    def test_invalid(self):
        with pytest.raises(ValueError, match="depth_dpt"):
            w.focus_distances(torch.ones(4), prototype())


class TestPickWindow:
    def test_gaze_on_the_target_surface(self):
        sc = _two_surfaces()
        for target in (1.0, 2.0, 3.0):
            win = w.pick_window(sc, 16, target)
            assert win.focus_dpt == pytest.approx(target, abs=1e-6)
            c = w.crop(sc, win.row_px, win.col_px, 16)
            assert float(c.depth_dpt[8, 8]) == pytest.approx(target)

    def test_prefers_texture_and_a_depth_edge(self):
        sc = _two_surfaces()
        win = w.pick_window(sc, 16, 1.0)
        c = w.crop(sc, win.row_px, win.col_px, 16)
        assert win.col_px + 16 <= 32  # on the textured half, not straddling the flat one
        assert bool((c.depth_dpt == 3.0).any())  # beside the 3 dpt block's edge

    def test_nearest_surface_when_none_at_the_target(self):
        win = w.pick_window(_two_surfaces(), 16, 1.4)
        assert win.focus_dpt == pytest.approx(1.0) and win.target_dpt == 1.4

    def test_gaze_angle(self):
        sc = _two_surfaces()
        win = w.pick_window(sc, 16, 2.0)
        x = (win.col_px + 8 - 32) * sc.pitch_rad
        assert win.gaze_rad[0] == pytest.approx(x) and win.to_dict()["gaze_deg"][0] == pytest.approx(
            math.degrees(x)
        )

    def test_deterministic(self):
        assert w.pick_window(_two_surfaces(), 16, 1.0) == w.pick_window(_two_surfaces(), 16, 1.0)

    def test_invalid(self):
        sc = _two_surfaces()
        with pytest.raises(ValueError, match="n_px"):
            w.pick_window(sc, 65, 1.0)
        with pytest.raises(ValueError, match="target_dpt"):
            w.pick_window(sc, 16, -1.0)
        with pytest.raises(ValueError, match="tol_dpt"):
            w.pick_window(sc, 16, 1.0, tol_dpt=0.0)
        with pytest.raises(ValueError, match="stride_px"):
            w.pick_window(sc, 16, 1.0, stride_px=0)
        with pytest.raises(ValueError, match="scene"):
            w.pick_window(torch.zeros(3, 8, 8), 4, 1.0)


class TestCrop:
    def test_centre_crop_of_the_full_field_is_the_builtin_window(self):
        disp = prototype()
        full = w.full_field_scene("candle", disp.back.n_px, disp.back.pitch_rad)
        n = 32
        r = (disp.back.n_px - n) // 2
        c = w.crop(full, r, r, n)
        ref = scene_mod.builtin("candle", n)
        assert c.pitch_rad == pytest.approx(disp.back.pitch_rad)
        assert torch.allclose(c.color, ref.color, atol=1e-5) and torch.allclose(
            c.depth_dpt, ref.depth_dpt, atol=1e-5
        )

    def test_invalid(self):
        with pytest.raises(ValueError, match="does not fit"):
            w.crop(_two_surfaces(), 60, 0, 16)


class TestFocusWindows:
    def test_three_distinct_foci_on_the_candle_scene(self):
        disp = prototype()
        full = w.full_field_scene("candle", disp.back.n_px, disp.back.pitch_rad)
        wins = w.focus_windows(full, 32, disp)
        f = {k: v.focus_dpt for k, v in wins.items()}
        assert (
            f["front"] > f["center"] + 0.5 > f["back"] + 1.0
        )  # the whole scene's depth range, not one patch
        targets = w.focus_distances(full.depth_dpt, disp)
        for k, win in wins.items():
            assert abs(win.focus_dpt - targets[k]) <= 0.05
            c = w.crop(full, win.row_px, win.col_px, 32)
            assert float(c.depth_dpt[14:18, 14:18].mean()) == pytest.approx(win.focus_dpt, abs=1e-4)

    def test_middlebury_at_the_display_pitch(self):
        pitch = prototype().back.pitch_rad
        m = w.full_field_scene("middlebury", 1440, pitch)
        assert m.pitch_rad == pytest.approx(pitch) and m.width > m.height
        lo, hi = m.depth_range_dpt
        assert 0.7 < lo < hi < 2.0  # the 0.25-scale miniature
