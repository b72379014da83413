"""Depth-of-field rendering and focal stacks (paper Sec. 3.3; issue 3 "Must hold")."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hypothesis import given, settings
from hypothesis import strategies as st

from gazelayer import render
from gazelayer.optics import FFT_MARGIN_PX, EyeModel, disc_mtf, prototype
from gazelayer.render import disc_blur, dof_image, focal_stack, stack_depths
from gazelayer.scene import Scene
from mtf_helpers import MTF_COC_PX, MTF_RHO_CPP, fundamental, grating

PITCH = prototype().back.pitch_rad
PUPIL = 4e-3


def _plane(texture: torch.Tensor, depth_dpt: float) -> Scene:
    h, w = texture.shape[1:]
    return Scene(texture, torch.full((h, w), float(depth_dpt)), w * PITCH, "plane")


def _texture(h=40, w=48, seed=0) -> torch.Tensor:
    return torch.rand(3, h, w, generator=torch.Generator().manual_seed(seed))


def _diameter(depth, focus, pupil=PUPIL):
    return pupil * abs(depth - focus) / PITCH


def _moment_diameter(img: torch.Tensor, radius: float | None = None) -> float:
    """The area-equivalent diameter of a point's blur: the diameter of the uniform disc with the
    same second moment about the centroid, ``sqrt(8 E[r^2])`` (for the sampled disc, the only
    measure of its size that stays meaningful below a pixel). ``radius``: only pixels that near
    the image's centre count (float32 rounding far away would dominate a sub-pixel moment)."""
    h, w = img.shape
    y, x = torch.meshgrid(
        torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64), indexing="ij"
    )
    m = img.double()
    if radius is not None:
        m = m * ((y - (h - 1) / 2) ** 2 + (x - (w - 1) / 2) ** 2 <= radius**2)
    m = m / m.sum()
    cy, cx = (m * y).sum(), (m * x).sum()
    return math.sqrt(8 * float((m * ((y - cy) ** 2 + (x - cx) ** 2)).sum()))


class TestDiscBlur:
    def test_zero_diameter_is_identity(self):
        img = _texture()
        assert torch.equal(disc_blur(img, 0.0), img)

    @pytest.mark.parametrize("rho", MTF_RHO_CPP)
    def test_grating_contrast_is_the_disc_mtf(self, rho):
        g = grating(48, 96, rho)
        for c in MTF_COC_PX:
            contrast = fundamental(disc_blur(g, c), rho) / 0.4
            assert abs(contrast - disc_mtf(rho, c)) < 0.03, (rho, c, contrast)
            assert abs(contrast - disc_mtf(rho, c)) < 2e-3  # measured: exact to rounding up to 0.3

    def test_contrast_falls_continuously_from_one(self):
        g = grating(48, 96, 0.3)
        cs = [0.0, 0.05, 0.1, 0.2, 0.3, 0.45, 0.5, 0.55, 0.7, 1.0, 1.5]
        contrast = [fundamental(disc_blur(g, c), 0.3) / 0.4 for c in cs]
        assert contrast[0] == pytest.approx(1.0, abs=1e-6)
        assert all(a > b for a, b in zip(contrast, contrast[1:]))  # no step, no plateau
        assert all(v < 1 - 1e-4 for v, c in zip(contrast, cs) if c >= 0.1)  # no dead zone

    @pytest.mark.parametrize("diameter", [0.3, 0.7, 1.0, 1.5, 2.0, 3.3, 7.7, 12.0, 20.0])
    def test_diameter_and_energy_of_a_point(self, diameter):
        img = torch.zeros(1, 121, 121, dtype=torch.float64)
        img[0, 60, 60] = 1.0
        out = disc_blur(img, diameter)[0]
        assert abs(float(out.sum()) - 1.0) < 1e-5  # energy conserved
        assert abs(_moment_diameter(out) - diameter) < 0.25  # the disc's area-equivalent diameter
        y, x = torch.meshgrid(torch.arange(121.0), torch.arange(121.0), indexing="ij")
        r = torch.sqrt((y - 60) ** 2 + (x - 60) ** 2).double()
        total = float(out.abs().sum())
        assert float(out[r > diameter / 2 + 3].abs().sum()) < 0.03 * total  # the ring stays at the edge
        assert float(out[r > diameter / 2 + FFT_MARGIN_PX].abs().max()) < 1e-4

    @pytest.mark.parametrize("diameter", [0.6, 2.5, 6.0, 15.0, 26.0])
    def test_edges_are_clamped(self, diameter):
        # the blur of the image equals the interior of the blur of the image extended by
        # replicating its border (far beyond the disc and its tails)
        img = _texture(30, 37)
        wide = F.pad(img[None], (60, 60, 60, 60), mode="replicate")[0]
        ref = disc_blur(wide, diameter)[:, 60:-60, 60:-60]
        torch.testing.assert_close(disc_blur(img, diameter), ref, atol=2e-5, rtol=0)

    def test_constant_image_stays_constant_at_edges(self):
        img = torch.full((3, 20, 25), 0.3)
        torch.testing.assert_close(disc_blur(img, 17.0), img, atol=1e-6, rtol=0)

    def test_batch_equals_single(self):
        imgs = torch.stack([_texture(seed=s) for s in range(3)])
        out = disc_blur(imgs, 11.0)
        assert out.shape == imgs.shape
        for i in range(3):
            torch.testing.assert_close(out[i], disc_blur(imgs[i], 11.0), atol=1e-6, rtol=0)

    @pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf, "3", True])
    def test_bad_diameter(self, bad):
        with pytest.raises(ValueError, match="diameter_px"):
            disc_blur(_texture(), bad)

    def test_bad_image(self):
        with pytest.raises(ValueError, match="image"):
            disc_blur(torch.zeros(5, 5), 1.0)
        with pytest.raises(ValueError, match="image"):
            disc_blur(torch.full((1, 5, 5), math.nan), 1.0)
        with pytest.raises(ValueError, match="image"):
            disc_blur(torch.zeros(1, 5, 5, dtype=torch.long), 1.0)


class TestDofImage:
    def test_plane_in_focus_is_its_texture_exactly(self):
        tex = _texture()
        assert torch.equal(dof_image(_plane(tex, 1.3), 1.3), tex)

    @pytest.mark.parametrize("focus", [0.0, 0.9, 1.6, 4.5])  # small (direct) and large (FFT) discs
    def test_plane_out_of_focus_is_disc_blur(self, focus):
        tex = _texture()
        out = dof_image(_plane(tex, 1.3), focus)
        ref = disc_blur(tex, _diameter(1.3, focus))
        assert float((out - ref).abs().max()) < 2e-6

    def test_pupil_sets_the_blur(self):
        tex = _texture()
        eye = EyeModel(pupil_m=2e-3)
        out = dof_image(_plane(tex, 2.0), 0.5, eye)
        assert float((out - disc_blur(tex, _diameter(2.0, 0.5, 2e-3))).abs().max()) < 2e-6

    @pytest.mark.parametrize("depth, focus", [(2.0, 0.5), (0.3, 3.5), (1.0, 1.05), (1.0, 1.2)])
    def test_bright_point_becomes_a_disc(self, depth, focus):
        # on a grey background, so that the disc's ring is not clipped at 0
        color = torch.full((3, 65, 65), 0.25)
        color[:, 32, 32] = 0.75
        out = dof_image(_plane(color, depth), focus)[0] - 0.25
        d = _diameter(depth, focus)
        assert abs(float(out.double().sum()) - 0.5) < 1e-4  # float32 rounding over 4225 pixels
        assert abs(_moment_diameter(out, d / 2 + FFT_MARGIN_PX) - d) < 0.25

    @pytest.mark.parametrize("rho", MTF_RHO_CPP)
    def test_grating_plane_contrast_is_the_disc_mtf(self, rho):
        tex = grating(48, 96, rho, channels=3)
        for c in MTF_COC_PX:
            out = dof_image(_plane(tex, 1.0), 1.0 + c * PITCH / PUPIL)
            assert abs(fundamental(out, rho) / 0.4 - disc_mtf(rho, c)) < 0.03, (rho, c)
        out = dof_image(_plane(tex, 1.0), 1.0 + 0.1 * PITCH / PUPIL)
        assert rho < 0.3 or fundamental(out, rho) / 0.4 < 1 - 1e-4

    def test_focus_as_tensor_or_numpy_scalar(self):
        sc = _plane(_texture(), 1.0)
        ref = dof_image(sc, 2.0)
        assert torch.equal(dof_image(sc, torch.tensor(2.0)), ref)
        assert torch.equal(dof_image(sc, np.float32(2.0)), ref)

    def test_bad_focus(self):
        with pytest.raises(ValueError, match="focus_dpt"):
            dof_image(_plane(_texture(), 1.0), -0.5)
        with pytest.raises(ValueError, match="focus_dpt"):
            dof_image(_plane(_texture(), 1.0), "1")


def _occlusion_scene():
    """A near (4 dpt) white square in front of a far (0.5 dpt) dark textured plane."""
    n = 64
    color = 0.4 * _texture(n, n, seed=3)
    depth = torch.full((n, n), 0.5)
    color[:, 20:44, 20:44] = 1.0
    depth[20:44, 20:44] = 4.0
    return Scene(color, depth, n * PITCH, "occlusion")


class TestFocalStack:
    def test_far_focus_texture_does_not_show_through_the_square(self):
        sc = _occlusion_scene()
        out = dof_image(sc, 0.5)  # the square is blurred by a disc of ~25 px
        assert _diameter(4.0, 0.5) > 20
        inside = out[:, 20:44, 20:44]
        torch.testing.assert_close(inside, torch.ones_like(inside), atol=1e-5, rtol=0)
        # far from the square the far plane is sharp
        torch.testing.assert_close(out[:, :4, :4], sc.color[:, :4, :4], atol=1e-6, rtol=0)
        # its blurred edge spills over the background
        assert float(out[:, 17, 32].mean()) > float(sc.color[:, 17, 32].mean()) + 0.2

    def test_near_focus_keeps_the_square_edges_sharp(self):
        sc = _occlusion_scene()
        out = dof_image(sc, 4.0)
        torch.testing.assert_close(out[:, 20:44, 20:44], sc.color[:, 20:44, 20:44], atol=0, rtol=0)
        # just outside: the blurred far plane only (never lighter than its brightest texel)
        for ring in (out[:, 19, 20:44], out[:, 44, 20:44], out[:, 20:44, 19], out[:, 20:44, 44]):
            assert float(ring.max()) <= 0.4 + 1e-6

    def test_uniform_colour_stays_uniform_over_any_depth(self):
        depth = torch.linspace(0.2, 6.0, 50)[:, None].expand(50, 40).contiguous()
        depth[10:20, 5:15] = 3.0
        sc = Scene(torch.full((3, 50, 40), 0.6), depth, 40 * PITCH, "ramp")
        out = focal_stack(sc, [0.2, 2.0, 6.0])
        torch.testing.assert_close(out, torch.full_like(out, 0.6), atol=1e-5, rtol=0)

    def test_stack_equals_single_images(self):
        sc = _occlusion_scene()
        focus = [0.5, 1.0, 4.0]
        stack = focal_stack(sc, torch.tensor(focus))
        assert stack.shape == (3, 3, 64, 64) and stack.dtype == torch.float32
        for i, f in enumerate(focus):  # to the tails beyond each disc's own FFT margin
            torch.testing.assert_close(stack[i], dof_image(sc, f), atol=2e-5, rtol=0)

    def test_in_focus_slice_exact_within_a_stack(self):
        tex = _texture()
        stack = focal_stack(_plane(tex, 1.3), [0.1, 1.3, 5.0])
        assert torch.equal(stack[1], tex)

    def test_progress_bar_writes_to_stderr(self, capsys):
        focal_stack(_occlusion_scene(), [1.0], progress=True)
        assert "focal stack" in capsys.readouterr().err

    @pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
    def test_cuda_matches_cpu(self):
        sc = _occlusion_scene()
        out = focal_stack(sc.to("cuda"), [0.5, 4.0])
        assert out.device.type == "cuda"
        torch.testing.assert_close(out.cpu(), focal_stack(sc, [0.5, 4.0]), atol=1e-5, rtol=0)

    @pytest.mark.parametrize("focus", [[], [math.nan], [-1.0], [[1.0]], "near"])
    def test_bad_focus(self, focus):
        with pytest.raises(ValueError, match="focus_dpt"):
            focal_stack(_occlusion_scene(), focus)

    def test_bad_arguments(self):
        with pytest.raises(ValueError, match="scene"):
            focal_stack(torch.zeros(3, 4, 4), [1.0])
        with pytest.raises(ValueError, match="eye"):
            focal_stack(_occlusion_scene(), [1.0], eye=4e-3)
        with pytest.raises(ValueError, match="layer_px"):
            focal_stack(_occlusion_scene(), [1.0], layer_px=0)

    @settings(max_examples=25, deadline=None)
    @given(
        h=st.integers(1, 12),
        w=st.integers(1, 12),
        seed=st.integers(0, 2**31 - 1),
        focus=st.lists(st.floats(0, 8), min_size=1, max_size=3),
        fov_scale=st.floats(0.2, 30),
    )
    def test_property_any_valid_scene_gives_finite_output_in_unit_range(self, h, w, seed, focus, fov_scale):
        g = torch.Generator().manual_seed(seed)
        color = torch.rand(3, h, w, generator=g)
        depth = torch.rand(h, w, generator=g) * 7
        depth[torch.rand(h, w, generator=g) < 0.3] = 0.0
        sc = Scene(color, depth, w * PITCH * fov_scale, "random")
        out = focal_stack(sc, focus)
        assert out.shape == (len(focus), 3, h, w)
        assert bool(torch.isfinite(out).all()) and float(out.min()) >= 0 and float(out.max()) <= 1


class TestStackDepths:
    def test_ends_and_spacing(self):
        d = stack_depths(1.0, 0.5)
        torch.testing.assert_close(d, torch.tensor([0.5, 0.6, 0.7, 0.8, 0.9, 1.0]))
        d = stack_depths(2.05, 0.3, 0.1)
        assert float(d[0]) == pytest.approx(0.3) and float(d[-1]) == pytest.approx(2.05)
        assert float(torch.diff(d).max()) <= 0.1 + 1e-6 and bool((torch.diff(d) > 0).all())

    def test_single(self):
        assert stack_depths(1.5, 1.5).tolist() == [1.5]

    def test_ends_float32_cannot_separate_are_one_slice(self):
        # 1e-9 dpt apart: two float64 ends, one float32 value; never a repeated slice
        assert stack_depths(1.5 + 1e-9, 1.5).tolist() == [1.5]
        d = stack_depths(1.5 + 1e-6, 1.5)
        assert len(d) == 2 and bool((torch.diff(d) > 0).all())

    @pytest.mark.parametrize(
        "args, name",
        [
            ((0.5, 1.0), "near_dpt"),
            ((1.0, -0.1), "far_dpt"),
            ((1.0, 0.5, 0.0), "spacing_dpt"),
            ((math.nan, 0.5), "near_dpt"),
        ],
    )
    def test_bad(self, args, name):
        with pytest.raises(ValueError, match=name):
            stack_depths(*args)


def test_module_exports():
    assert set(render.__all__) == {"disc_blur", "dof_image", "focal_stack", "stack_depths"}
