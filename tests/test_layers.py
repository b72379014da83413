"""The two-layer forward model (gazelayer.layers; paper Sec. 3.4, Eq. 1-2)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from gazelayer import layers, optics, render

FOV = optics.prototype().window(32).fov_rad  # 32 back pixels at the prototype's pitch
PITCH_BACK = FOV / 32
PITCH_FRONT = FOV / 16


def _rand(*shape, seed=0, lo=0.0):
    g = torch.Generator().manual_seed(seed)
    return lo + (1 - lo) * torch.rand(*shape, generator=g)


def _disc_blur(img, diameter_px, n_side):
    """Reference: replicate-padded convolution with optics.disc_kernel (what render.disc_blur does)."""
    k = optics.disc_kernel(diameter_px, n_side)
    p = k.shape[0] // 2
    x = F.pad(img[None], (p, p, p, p), mode="replicate")
    c = img.shape[0]
    return F.conv2d(x, k.flip(0, 1)[None, None].expand(c, 1, -1, -1), groups=c)[0]


class TestPerceive:
    def test_shape_and_range(self):
        r = layers.perceive(_rand(3, 16, 16), _rand(3, 32, 32, seed=1), 1.5, 0.9, 1.2, FOV)
        assert r.shape == (3, 32, 32) and r.dtype == torch.float32
        assert float(r.min()) >= 0 and float(r.max()) <= 1

    def test_special_case_focus_on_front(self):
        # D_f = D_1: the front is seen sharp (resampled to the back grid), the back disc-blurred
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        d1, d2 = 1.6, 0.8
        r = layers.perceive(front, back, d1, d2, d1, FOV)
        coc = optics.coc_px(d2, d1, PITCH_BACK)
        assert coc > 5  # a real blur
        up = F.interpolate(front[None], size=(32, 32), mode="bilinear", align_corners=False)[0]
        expected = up * _disc_blur(back, coc, optics.pupil_side(coc))
        assert torch.allclose(r, expected, atol=1e-4)

    def test_special_case_focus_on_back_equal_resolution(self):
        # D_f = D_2 with equal grids: the back is sharp, the front disc-blurred on the same grid
        front, back = _rand(3, 32, 32), _rand(3, 32, 32, seed=1)
        d1, d2 = 1.6, 0.8
        r = layers.perceive(front, back, d1, d2, d2, FOV)
        coc = optics.coc_px(d1, d2, PITCH_BACK)
        assert torch.allclose(r, _disc_blur(front, coc, optics.pupil_side(coc)) * back, atol=1e-4)

    def test_transparent_front_is_disc_blur_of_back(self):
        back = _rand(3, 32, 32, seed=2)
        d1, d2, df = 1.5, 0.5, 1.1
        coc_b, coc_f = optics.coc_px(d2, df, PITCH_BACK), optics.coc_px(d1, df, PITCH_FRONT)
        n_side = optics.pupil_side(max(coc_b, coc_f))
        r = layers.perceive(torch.ones(3, 16, 16), back, d1, d2, df, FOV)
        assert torch.allclose(r, _disc_blur(back, coc_b, n_side), atol=1e-5)

    def test_transparent_front_equals_render_disc_blur(self):
        back = _rand(3, 32, 32, seed=3)
        d1, d2, df = 1.5, 0.5, 0.9
        coc_b = optics.coc_px(d2, df, PITCH_BACK)
        n_side = layers.view_side((16, 16), (32, 32), d1, d2, df, FOV)
        r = layers.perceive(torch.ones(3, 16, 16), back, d1, d2, df, FOV, n_side=n_side)
        assert torch.allclose(r, render.disc_blur(back, coc_b, n_side=n_side), atol=1e-4)
        # with its own Eq. 1 views when the back's blur is the larger one
        assert n_side == optics.pupil_side(coc_b)
        assert torch.allclose(
            layers.perceive(torch.ones(3, 16, 16), back, d1, d2, df, FOV),
            render.disc_blur(back, coc_b),
            atol=1e-4,
        )

    def test_symmetric_under_swapping_layers(self):
        a, b = _rand(3, 24, 24), _rand(3, 24, 24, seed=1)
        r1 = layers.perceive(a, b, 1.4, 0.7, 1.0, FOV)
        r2 = layers.perceive(b, a, 0.7, 1.4, 1.0, FOV)
        assert torch.allclose(r1, r2, atol=1e-6)

    @pytest.mark.parametrize("focus", [0.0, 0.9, 1.3, 3.0])
    def test_constant_patterns_give_constant_image(self, focus):
        r = layers.perceive(torch.full((3, 16, 16), 0.5), torch.full((3, 32, 32), 0.6), 1.5, 0.8, focus, FOV)
        assert torch.allclose(r, torch.full_like(r, 0.3), atol=1e-6)

    def test_views_follow_eq1(self):
        # the largest CoC, in pixels of its own layer, sets the pupil grid
        c = layers.max_coc_px((16, 16), (32, 32), 1.5, 0.5, 1.5, FOV)
        assert math.isclose(c, 4e-3 * 1.0 / PITCH_BACK, rel_tol=1e-9)
        assert layers.view_side((16, 16), (32, 32), 1.5, 0.5, 1.5, FOV) == optics.pupil_side(c)

    def test_follows_input_dtype(self):
        r = layers.perceive(_rand(1, 8, 8).double(), _rand(1, 16, 16).double(), 1.0, 0.5, 0.7, FOV)
        assert r.dtype == torch.float64

    @pytest.mark.parametrize(
        "kwargs, match",
        [
            (dict(front=torch.ones(1, 16, 16)), "channels"),
            (dict(fov_rad=0.0), "fov_rad"),
            (dict(fov_rad=-0.1), "fov_rad"),
            (dict(front=torch.full((3, 16, 16), float("nan"))), "front"),
            (dict(back=torch.full((3, 32, 32), float("inf"))), "back"),
            (dict(back=torch.full((3, 32, 32), 2.0)), r"\[0, 1\]"),
            (dict(back=torch.ones(32, 32)), "back"),
            (dict(front_dpt=-1.0), "front_dpt"),
            (dict(focus_dpt=float("nan")), "focus_dpt"),
            (dict(pupil_m=0.0), "pupil_m"),
            (dict(n_side=0), "n_side"),
        ],
    )
    def test_invalid_input(self, kwargs, match):
        args = dict(
            front=torch.ones(3, 16, 16),
            back=torch.ones(3, 32, 32),
            front_dpt=1.5,
            back_dpt=0.8,
            focus_dpt=1.0,
            fov_rad=FOV,
        )
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            layers.perceive(**args)


class TestPerceiveStack:
    def test_matches_single_calls(self):
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        focus = torch.tensor([0.7, 1.0, 1.6])
        st = layers.perceive_stack(front, back, 1.5, 0.8, focus, FOV)
        assert st.shape == (3, 3, 32, 32)
        for n, f in enumerate(focus.tolist()):
            assert torch.allclose(st[n], layers.perceive(front, back, 1.5, 0.8, f, FOV), atol=1e-6)

    def test_views_per_slice(self):
        model = layers.StackModel.create(
            layers.LayerGeometry(1.5, 0.8, FOV), (16, 16), (32, 32), torch.tensor([0.8, 1.15, 1.5])
        )
        m = model.n_views
        assert m[1] <= m[0] and m[1] < m[2]  # the middle slice sees the smallest blur

    def test_invalid_focus(self):
        with pytest.raises(ValueError, match="focus_dpt"):
            layers.perceive_stack(torch.ones(3, 8, 8), torch.ones(3, 16, 16), 1.0, 0.5, torch.ones(2, 2), FOV)
        with pytest.raises(ValueError, match="focus_dpt"):
            layers.perceive_stack(
                torch.ones(3, 8, 8), torch.ones(3, 16, 16), 1.0, 0.5, torch.tensor([-0.5]), FOV
            )


class TestOperators:
    @pytest.mark.parametrize("which", ["front", "back"])
    def test_adjoint_identity(self, which):
        g = torch.Generator().manual_seed(5)
        focus = torch.tensor([0.6, 1.0, 1.5])
        if which == "front":
            op = layers.front_operator(_rand(3, 32, 32), (3, 16, 16), 1.5, 0.8, focus, FOV)
        else:
            op = layers.back_operator(_rand(3, 16, 16), (3, 32, 32), 1.5, 0.8, focus, FOV)
        x, y = torch.randn(op.in_shape, generator=g), torch.randn(op.out_shape, generator=g)
        lhs = float((op.forward(x).double() * y.double()).sum())
        rhs = float((x.double() * op.adjoint(y).double()).sum())
        assert abs(lhs - rhs) < 1e-4 * abs(lhs)

    def test_forward_matches_perceive(self):
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        focus = torch.tensor([0.9, 1.2])
        ref = layers.perceive_stack(front, back, 1.5, 0.8, focus, FOV)
        assert torch.allclose(
            layers.front_operator(back, front.shape, 1.5, 0.8, focus, FOV).forward(front), ref
        )
        assert torch.allclose(
            layers.back_operator(front, back.shape, 1.5, 0.8, focus, FOV).forward(back), ref
        )

    def test_adjoint_of_ones_is_nonnegative_and_mass_preserving(self):
        # A^T 1 with an all-ones fixed layer: each retinal pixel's unit weight lands on the pattern
        op = layers.back_operator(torch.ones(1, 16, 16), (1, 32, 32), 1.5, 0.8, 1.1, FOV)
        a = op.adjoint(torch.ones(op.out_shape))
        assert float(a.min()) >= 0
        assert math.isclose(float(a.sum()), 32 * 32, rel_tol=1e-5)

    def test_invalid(self):
        with pytest.raises(ValueError, match="channels"):
            layers.front_operator(torch.ones(3, 32, 32), (1, 16, 16), 1.5, 0.8, 1.0, FOV)
        op = layers.front_operator(torch.ones(3, 32, 32), (3, 16, 16), 1.5, 0.8, 1.0, FOV)
        with pytest.raises(ValueError, match="shape"):
            op.forward(torch.ones(3, 8, 8))
        with pytest.raises(ValueError, match="shape"):
            op.adjoint(torch.ones(3, 32, 32))


class TestLayerGeometry:
    def test_invalid(self):
        with pytest.raises(ValueError, match="fov_rad"):
            layers.LayerGeometry(1.0, 0.5, float("inf"))
        with pytest.raises(ValueError, match="back_dpt"):
            layers.LayerGeometry(1.0, -0.5, 0.1)

    def test_depth(self):
        g = layers.LayerGeometry(1.0, 0.5, 0.1)
        assert g.depth_dpt(layers.Layer.FRONT) == 1.0 and g.depth_dpt(layers.Layer.BACK) == 0.5


class TestStackModel:
    def _model(self, **kw):
        return layers.StackModel.create(
            layers.LayerGeometry(1.5, 0.8, FOV), (16, 16), (32, 32), torch.tensor([0.8, 1.1, 1.5]), **kw
        )

    def test_per_slice_adjoint_sums_to_stacked_and_batches(self):
        model = self._model()
        fixed = _rand(3, 32, 32)
        y = torch.randn(2, 3, 3, 32, 32, generator=torch.Generator().manual_seed(3))
        per = model.adjoint(layers.Layer.FRONT, fixed, y, per_slice=True)
        assert per.shape == (2, 3, 3, 16, 16)
        total = model.adjoint(layers.Layer.FRONT, fixed, y)
        assert torch.allclose(per.sum(1), total, atol=1e-5)
        assert torch.allclose(model.adjoint(layers.Layer.FRONT, fixed, y[1:]), total[1:], atol=1e-6)

    def test_chunking_gives_the_same_result(self, monkeypatch):
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        y = torch.randn(1, 3, 3, 32, 32, generator=torch.Generator().manual_seed(4))
        monkeypatch.setattr(layers, "CPU_CHUNK_ELEMENTS", 1 << 30)  # one call per slice
        ref = self._model()
        r_ref, a_ref = ref.perceive(front, back), ref.adjoint(layers.Layer.BACK, front, y)
        monkeypatch.setattr(layers, "CPU_CHUNK_ELEMENTS", 6 * 32 * 32 * 5)  # 5 views per call
        assert torch.allclose(ref.perceive(front, back), r_ref, atol=1e-6)
        assert torch.allclose(ref.adjoint(layers.Layer.BACK, front, y), a_ref, atol=1e-5)
        assert layers.chunk_elements("cpu") == 6 * 32 * 32 * 5

    def test_max_views_side_caps_eq1(self):
        full, capped = self._model(), self._model(max_views_side=3)
        assert max(full.n_views) > 9 and capped.n_views == (9, 9, 9)
        with pytest.raises(ValueError, match="max_views_side"):
            self._model(max_views_side=0)
