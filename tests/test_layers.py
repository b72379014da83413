"""The two-layer forward model (gazelayer.layers; paper Sec. 3.4, Eq. 1-2)."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from gazelayer import bench, layers, optics, render
from mtf_helpers import MTF_COC_PX, MTF_RHO_CPP, fundamental, grating

FOV = optics.prototype().window(32).fov_rad  # 32 back pixels at the prototype's pitch
PITCH_BACK = FOV / 32
PITCH_FRONT = FOV / 16


def _rand(*shape, seed=0, lo=0.0):
    g = torch.Generator().manual_seed(seed)
    return lo + (1 - lo) * torch.rand(*shape, generator=g)


def _up(front: torch.Tensor, hw=(32, 32)) -> torch.Tensor:
    """The front seen on the retina in focus: bilinear, clamped edges (the forward model's ``U``)."""
    return F.interpolate(front[None], size=hw, mode="bilinear", align_corners=False)[0]


def _geometry_of(args: dict) -> layers.LayerGeometry:
    """The geometry of a test's loose arguments (popped from ``args``), built inside the caller's
    ``pytest.raises``: its own checks name the bad value."""
    eye = optics.EyeModel(args.pop("pupil_m")) if "pupil_m" in args else optics.EyeModel()
    return layers.LayerGeometry(args.pop("front_dpt"), args.pop("back_dpt"), args.pop("fov_rad"), eye)


def _nearly_ones(*shape) -> torch.Tensor:
    """All ones but one pixel 1e-6 darker: not constant, so the model takes its cells' path."""
    x = torch.ones(*shape)
    x[0, 0, 0] = 1 - 1e-6
    return x


class TestPerceive:
    def test_shape_and_range(self):
        r = layers.perceive(
            _rand(3, 16, 16), _rand(3, 32, 32, seed=1), layers.LayerGeometry(1.5, 0.9, FOV), 1.2
        )
        assert r.shape == (3, 32, 32) and r.dtype == torch.float32
        assert float(r.min()) >= -1e-3 and float(r.max()) <= 1 + 1e-3  # the true disc rings a little

    def test_special_case_focus_on_front(self):
        # D_f = D_1: the front is seen sharp (resampled to the back grid), the back disc-blurred
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        d1, d2 = 1.6, 0.8
        r = layers.perceive(front, back, layers.LayerGeometry(d1, d2, FOV), d1)
        coc = optics.coc_px(d2, d1, PITCH_BACK)
        assert coc > 5  # a real blur
        assert torch.allclose(r, _up(front) * render.disc_blur(back, coc), atol=1e-4)

    def test_special_case_focus_on_back_equal_resolution(self):
        # D_f = D_2 with equal grids: the back is sharp, the front disc-blurred on the same grid
        front, back = _rand(3, 32, 32), _rand(3, 32, 32, seed=1)
        d1, d2 = 1.6, 0.8
        r = layers.perceive(front, back, layers.LayerGeometry(d1, d2, FOV), d2)
        coc = optics.coc_px(d1, d2, PITCH_BACK)
        assert torch.allclose(r, render.disc_blur(front, coc) * back, atol=1e-4)

    @pytest.mark.parametrize("n_side", [None, 1, 2, 5])
    def test_transparent_front_is_disc_blur_of_back(self, n_side):
        back = _rand(3, 32, 32, seed=2)
        d1, d2, df = 1.5, 0.5, 1.1
        coc_b = optics.coc_px(d2, df, PITCH_BACK)
        ref = render.disc_blur(back, coc_b)
        for front in (torch.ones(3, 16, 16), _nearly_ones(3, 16, 16)):  # constant and cells' path
            r = layers.perceive(front, back, layers.LayerGeometry(d1, d2, FOV), df, n_side=n_side)
            assert torch.allclose(r, ref, atol=1e-4)

    @pytest.mark.parametrize("n_side", [None, 1, 3])
    def test_transparent_back_is_disc_blur_of_front(self, n_side):
        # the mirror case: the front's pattern blurred by its disc (in retinal pixels, twice its own)
        front = _rand(3, 16, 16, seed=4)
        d1, d2, df = 1.5, 0.5, 0.9
        coc = optics.coc_px(d1, df, PITCH_BACK)
        ref = render.disc_blur(_up(front), coc)
        for back in (torch.ones(3, 32, 32), _nearly_ones(3, 32, 32)):
            r = layers.perceive(front, back, layers.LayerGeometry(d1, d2, FOV), df, n_side=n_side)
            assert torch.allclose(r, ref, atol=1e-4)

    def test_symmetric_under_swapping_layers(self):
        a, b = _rand(3, 24, 24), _rand(3, 24, 24, seed=1)
        r1 = layers.perceive(a, b, layers.LayerGeometry(1.4, 0.7, FOV), 1.0)
        r2 = layers.perceive(b, a, layers.LayerGeometry(0.7, 1.4, FOV), 1.0)
        assert torch.allclose(r1, r2, atol=1e-6)

    @pytest.mark.parametrize("focus", [0.0, 0.9, 1.3, 3.0])
    def test_constant_patterns_give_constant_image(self, focus):
        r = layers.perceive(
            torch.full((3, 16, 16), 0.5),
            torch.full((3, 32, 32), 0.6),
            layers.LayerGeometry(1.5, 0.8, FOV),
            focus,
        )
        assert torch.allclose(r, torch.full_like(r, 0.3), atol=1e-6)
        r = layers.perceive(
            0.5 * _nearly_ones(3, 16, 16),
            0.6 * _nearly_ones(3, 32, 32),
            layers.LayerGeometry(1.5, 0.8, FOV),
            focus,
        )
        assert torch.allclose(r, torch.full_like(r, 0.3), atol=1e-5)  # the residual views kill constants

    def test_views_follow_eq1(self):
        # the largest CoC, in pixels of its own layer, sets the pupil grid
        c = layers.max_coc_px((16, 16), (32, 32), layers.LayerGeometry(1.5, 0.5, FOV), 1.5)
        assert math.isclose(c, 4e-3 * 1.0 / PITCH_BACK, rel_tol=1e-9)
        assert layers.view_side(
            (16, 16), (32, 32), layers.LayerGeometry(1.5, 0.5, FOV), 1.5
        ) == optics.pupil_side(c)

    def test_cells_follow_the_cocs(self):
        focus = torch.tensor([0.5, 0.8, 1.0, 1.5])
        model = layers.StackModel.create(layers.LayerGeometry(1.5, 0.5, FOV), (16, 16), (32, 32), focus)
        expected = [
            layers.cell_side(optics.coc_px(1.5, f, PITCH_FRONT), optics.coc_px(0.5, f, PITCH_BACK))
            for f in focus.tolist()
        ]
        assert list(model.sides) == expected and expected[0] == expected[-1] == 1
        assert model.n_views[0] == model.n_views[-1] == 1  # a layer in focus: one exact view
        assert model.n_views[1] == len(optics.pupil_cells(expected[1])) + 2  # cells + residual views
        assert layers.cell_side(0.0, 3.0) == 1
        assert layers.cell_side(100.0, 100.0) == layers.cell_side(layers.CELL_COC_CAP_PX, 50.0)

    def test_two_layers_converge_to_fine_cells(self):
        # second-order accurate in the cell size: the default is within 55 dB (PSNR) of 24 cells
        # per side even on uniform noise, and halving the cells gains about 12 dB
        front, back = _rand(3, 16, 16).double(), _rand(3, 32, 32, seed=1).double()
        args = (front, back, layers.LayerGeometry(1.4, 0.8, FOV), 1.1)
        ref = layers.perceive(*args, n_side=24)

        def psnr(n_side):
            return -10 * math.log10(float(((layers.perceive(*args, n_side=n_side) - ref) ** 2).mean()))

        assert psnr(None) > 55
        assert psnr(4) - psnr(2) > 9

    def test_follows_input_dtype(self):
        r = layers.perceive(
            _rand(1, 8, 8).double(), _rand(1, 16, 16).double(), layers.LayerGeometry(1.0, 0.5, FOV), 0.7
        )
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
            layers.perceive(geometry=_geometry_of(args), **args)

    def test_geometry_must_be_a_layer_geometry(self):
        with pytest.raises(ValueError, match="geometry"):
            layers.perceive(torch.ones(3, 16, 16), torch.ones(3, 32, 32), (1.5, 0.8, FOV), 1.0)


class TestPerceiveStack:
    def test_matches_single_calls(self):
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        focus = torch.tensor([0.7, 1.0, 1.6])
        st = layers.perceive_stack(front, back, layers.LayerGeometry(1.5, 0.8, FOV), focus)
        assert st.shape == (3, 3, 32, 32)
        for n, f in enumerate(focus.tolist()):  # (a stack's FFT margin is its largest blur's)
            assert torch.allclose(
                st[n], layers.perceive(front, back, layers.LayerGeometry(1.5, 0.8, FOV), f), atol=1e-4
            )

    def test_views_per_slice_eq1(self):
        model = layers.StackModel.create(
            layers.LayerGeometry(1.5, 0.8, FOV),
            (16, 16),
            (32, 32),
            torch.tensor([0.8, 1.15, 1.5]),
            sampling=layers.PupilSampling.EQ1,
        )
        m = model.n_views
        assert m[1] <= m[0] and m[1] < m[2]  # the middle slice sees the smallest blur

    def test_invalid_focus(self):
        with pytest.raises(ValueError, match="focus_dpt"):
            layers.perceive_stack(
                torch.ones(3, 8, 8),
                torch.ones(3, 16, 16),
                layers.LayerGeometry(1.0, 0.5, FOV),
                torch.ones(2, 2),
            )
        with pytest.raises(ValueError, match="focus_dpt"):
            layers.perceive_stack(
                torch.ones(3, 8, 8),
                torch.ones(3, 16, 16),
                layers.LayerGeometry(1.0, 0.5, FOV),
                torch.tensor([-0.5]),
            )


class TestOperators:
    @pytest.mark.parametrize("which", ["front", "back"])
    def test_adjoint_identity(self, which):
        g = torch.Generator().manual_seed(5)
        focus = torch.tensor([0.6, 1.0, 1.5])
        if which == "front":
            op = layers.front_operator(
                _rand(3, 32, 32), (3, 16, 16), layers.LayerGeometry(1.5, 0.8, FOV), focus
            )
        else:
            op = layers.back_operator(
                _rand(3, 16, 16), (3, 32, 32), layers.LayerGeometry(1.5, 0.8, FOV), focus
            )
        x, y = torch.randn(op.in_shape, generator=g), torch.randn(op.out_shape, generator=g)
        lhs = float((op.forward(x).double() * y.double()).sum())
        rhs = float((x.double() * op.adjoint(y).double()).sum())
        assert abs(lhs - rhs) < 1e-4 * abs(lhs)

    def test_forward_matches_perceive(self):
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        focus = torch.tensor([0.9, 1.2])
        ref = layers.perceive_stack(front, back, layers.LayerGeometry(1.5, 0.8, FOV), focus)
        assert torch.allclose(
            layers.front_operator(back, front.shape, layers.LayerGeometry(1.5, 0.8, FOV), focus).forward(
                front
            ),
            ref,
        )
        assert torch.allclose(
            layers.back_operator(front, back.shape, layers.LayerGeometry(1.5, 0.8, FOV), focus).forward(back),
            ref,
        )

    def test_adjoint_of_ones_is_nonnegative_and_mass_preserving(self):
        # A^T 1 with an all-ones fixed layer: each retinal pixel's unit weight lands on the pattern
        op = layers.back_operator(
            torch.ones(1, 16, 16), (1, 32, 32), layers.LayerGeometry(1.5, 0.8, FOV), 1.1
        )
        a = op.adjoint(torch.ones(op.out_shape))
        assert float(a.min()) >= 0
        assert math.isclose(float(a.sum()), 32 * 32, rel_tol=1e-5)

    def test_invalid(self):
        with pytest.raises(ValueError, match="channels"):
            layers.front_operator(
                torch.ones(3, 32, 32), (1, 16, 16), layers.LayerGeometry(1.5, 0.8, FOV), 1.0
            )
        op = layers.front_operator(
            torch.ones(3, 32, 32), (3, 16, 16), layers.LayerGeometry(1.5, 0.8, FOV), 1.0
        )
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
        for name in ("CPU_CHUNK_ELEMENTS", "CPU_FFT_CHUNK_ELEMENTS"):  # Eq. 1's and the accurate eye's
            monkeypatch.setattr(layers.cost, name, 1 << 30)  # one call per slice
        ref = self._model()
        r_ref, a_ref = ref.perceive(front, back), ref.adjoint(layers.Layer.BACK, front, y)
        for name in ("CPU_CHUNK_ELEMENTS", "CPU_FFT_CHUNK_ELEMENTS"):
            monkeypatch.setattr(layers.cost, name, 6 * 32 * 32 * 5)  # 5 views per call
        assert torch.allclose(ref.perceive(front, back), r_ref, atol=1e-6)
        assert torch.allclose(ref.adjoint(layers.Layer.BACK, front, y), a_ref, atol=1e-5)
        assert layers.chunk_elements("cpu") == layers.fft_chunk_elements("cpu") == 6 * 32 * 32 * 5

    def test_lerp_views_are_the_views_of_the_lerp(self):
        """Views are linear in the pattern: :meth:`StackModel.lerp_views` of two patterns' views
        are the views of their combination (any weight), through the perceive and the adjoint."""
        model = self._model()
        front, back = _rand(3, 16, 16), _rand(3, 32, 32, seed=1)
        y = torch.randn(1, 3, 3, 32, 32, generator=torch.Generator().manual_seed(5))
        for layer, (p0, p1) in (
            (layers.Layer.BACK, (back, _rand(3, 32, 32, seed=2))),
            (layers.Layer.FRONT, (front, _rand(3, 16, 16, seed=3))),
        ):
            v0, v1 = model.layer_views(layer, p0), model.layer_views(layer, p1)
            for weight in (0.3, 1.7, -0.4):
                got = model.lerp_views(v0, v1, weight)
                want = model.layer_views(layer, torch.lerp(p0, p1, weight))
                torch.testing.assert_close(got.pattern, want.pattern)
                other = model.layer_views(layers.Layer.FRONT if layer is layers.Layer.BACK else layers.Layer.BACK, front if layer is layers.Layer.BACK else back)  # fmt: skip
                pair = (other, got) if layer is layers.Layer.BACK else (got, other)
                ref = (other, want) if layer is layers.Layer.BACK else (want, other)
                torch.testing.assert_close(
                    model.perceive_views(*pair), model.perceive_views(*ref), atol=1e-6, rtol=0
                )
                fixed = model.adjoint_views(layers.Layer.FRONT if layer is layers.Layer.BACK else layers.Layer.BACK, got, y)  # fmt: skip
                fixed_ref = model.adjoint_views(layers.Layer.FRONT if layer is layers.Layer.BACK else layers.Layer.BACK, want, y)  # fmt: skip
                torch.testing.assert_close(fixed, fixed_ref, atol=1e-5, rtol=0)

    def test_lerp_views_refuses_what_it_cannot_combine(self):
        model = self._model()
        ones, back = torch.ones(3, 32, 32), _rand(3, 32, 32, seed=1)
        flat, views = model.layer_views(layers.Layer.BACK, ones), model.layer_views(layers.Layer.BACK, back)
        assert model.lerp_views(flat, views, 0.5) is None  # a constant pattern keeps no views
        front = model.layer_views(layers.Layer.FRONT, _rand(3, 16, 16))
        assert model.lerp_views(front, views, 0.5) is None
        eq1 = self._model(sampling=layers.PupilSampling.EQ1)
        v = eq1.layer_views(layers.Layer.BACK, back)
        assert eq1.lerp_views(v, v, 0.5) is None

    def test_max_views_side_caps_eq1(self):
        eq1 = layers.PupilSampling.EQ1
        full, capped = self._model(sampling=eq1), self._model(max_views_side=3, sampling=eq1)
        assert max(full.n_views) > 9 and capped.n_views == (9, 9, 9)
        with pytest.raises(ValueError, match="max_views_side"):
            self._model(max_views_side=0)

    def test_max_views_side_caps_cells(self):
        geo = layers.LayerGeometry(3.0, 0.5, FOV)
        full = layers.StackModel.create(geo, (16, 16), (32, 32), torch.tensor([1.7]))
        capped = layers.StackModel.create(geo, (16, 16), (32, 32), torch.tensor([1.7]), max_views_side=2)
        assert full.sides[0] > 2 and capped.sides == (2,)

    def test_sampling_must_be_the_enum(self):
        with pytest.raises(ValueError, match="sampling"):
            self._model(sampling="accurate")


class TestAccurateEyeMTF:
    """Issue 13 "Must hold": through one transparent and one patterned layer, a grating loses
    contrast by the disc's MTF at every circle of confusion 0-3 px (in that layer's pixels)."""

    N = 96  # retina (back) pixels; the front has 48

    def _contrast(
        self, layer: str, rho: float, coc_px: float, sampling=layers.PupilSampling.ACCURATE
    ) -> float:
        n, fov = self.N, self.N * PITCH_BACK
        d_front, d_back = 3.0, 0.5
        if layer == "back":  # grating on the back grid, front transparent
            front, back = _nearly_ones(1, n // 2, n // 2), grating(n, n, rho)
            d_layer, pitch, rho_retina = d_back, PITCH_BACK, rho
        else:  # the mirror case: grating on the front grid, back transparent
            front, back = grating(n // 2, n // 2, rho), _nearly_ones(1, n, n)
            d_layer, pitch, rho_retina = d_front, PITCH_FRONT, rho / 2
        focus = d_layer + (coc_px if layer == "back" else -coc_px) * pitch / 4e-3

        def seen(f):
            return fundamental(
                layers.perceive(
                    front, back, layers.LayerGeometry(d_front, d_back, fov), f, sampling=sampling
                ),
                rho_retina,
            )

        return seen(focus) / seen(d_layer)  # relative to the same layer seen in focus

    @pytest.mark.parametrize("layer", ["back", "front"])
    @pytest.mark.parametrize("rho", MTF_RHO_CPP)
    def test_grating_contrast_is_the_disc_mtf(self, layer, rho):
        for c in MTF_COC_PX:
            assert abs(self._contrast(layer, rho, c) - optics.disc_mtf(rho, c)) < 0.03, (layer, rho, c)

    @pytest.mark.parametrize("layer", ["back", "front"])
    def test_no_dead_zone(self, layer):
        contrast = [self._contrast(layer, 0.3, c) for c in (0.1, 0.2, 0.35, 0.5)]
        assert all(v < 1 - 1e-4 for v in contrast) and all(a > b for a, b in zip(contrast, contrast[1:]))


# ----------------------------------------------------------------------------------------------
# the accurate eye's passes against a straightforward reference (issue 19)


def _reference_images(
    model: layers.StackModel, front: torch.Tensor, back: torch.Tensor, only=None
) -> torch.Tensor:
    """Eq. 2 under the accurate eye written out as printed (docs of ``gazelayer.layers``, "the
    accurate model"): per slice, every cell view of both layers through its own 2-D transfer, the
    two residual views, ``r = sum_v a_v (B_v,1 U p1)(B_v,2 p2) + (E_1 U p1)(K_2 p2) + (K_1 U p1)(E_2 p2)``;
    float64, differentiable (its gradient is the reference adjoint). ``only``: just that slice."""
    g = model.geometry
    grid = model.sampler.grid  # the Fourier grid's size and padding (tested by test_cost)
    (h, w), p, (fh, fw) = grid.hw, grid.pad, grid.fft_hw
    x = (_up(front, (h, w)).double(), back.double())

    def see(img, transfer):  # (C, H, W) through (Fh, Fw // 2 + 1)
        padded = F.pad(img[None], (p, fw - w - p, p, fh - h - p), mode="replicate")[0]
        return torch.fft.irfft2(torch.fft.rfft2(padded) * transfer, s=(fh, fw))[..., p : p + h, p : p + w]

    out = []
    for n, (f, side) in enumerate(zip(model.focus_dpt, model.sides)):
        if only is not None and n != only:
            continue
        cocs = [layers.accurate._signed_coc(g, (h, w), (h, w), d, f) for d in (g.front_dpt, g.back_dpt)]
        moving = [max(abs(v) for v in c) >= optics.IN_FOCUS_PX for c in cocs]
        discs = [optics.disc_transfer_at(*grid.even, tuple(abs(v) for v in c)) for c in cocs]
        if not all(moving):
            out.append(math.prod(see(x[i], discs[i]) if moving[i] else x[i] for i in range(2)))
            continue
        cells = optics.pupil_cells(side)
        factors = [grid.cell_factors(cells, c) for c in cocs]
        views = [[see(x[i], ty[:, None] * tx[None, :]) for ty, tx in zip(*factors[i])] for i in range(2)]
        kx = [see(x[i], discs[i]) for i in range(2)]
        ex = [kx[i] - sum(a * v for a, v in zip(cells.area, views[i])) for i in range(2)]
        cells_part = sum(a * v1 * v2 for a, v1, v2 in zip(cells.area, *views))
        out.append(cells_part + ex[0] * kx[1] + kx[0] * ex[1])
    return torch.stack(out)


class TestAccuratePassesMatchReference:
    """The accurate eye's perceive and adjoint (computed with ``V + 1`` filtered views per layer,
    kept filters, batched chunks and constant-layer shortcuts) equal the printed formula and its
    autograd adjoint."""

    GEOMETRY = layers.LayerGeometry(1.6, 0.7, FOV)
    FOCUS = torch.tensor([0.7, 1.0, 1.3, 1.6, 1.9])  # on the back, 2 between (cells), on the front, beyond

    def _model(self, **kw):
        return layers.StackModel.create(
            self.GEOMETRY, (16, 16), (32, 32), self.FOCUS, dtype=torch.float64, **kw
        )

    def _patterns(self):
        return _rand(3, 16, 16, seed=7).double(), _rand(3, 32, 32, seed=8).double()

    @pytest.mark.parametrize("small_chunks", [False, True], ids=["one call", "2 filters per call"])
    @pytest.mark.parametrize("flat", [None, "front", "back"])
    def test_perceive_and_adjoints(self, monkeypatch, small_chunks, flat):
        model = self._model()
        chunk = 2 * 3 * model.sampler.grid.plane if small_chunks else 1 << 30
        monkeypatch.setattr(layers.cost, "CPU_FFT_CHUNK_ELEMENTS", chunk)
        assert max(model.sides) >= 2 and model.n_views[0] == 1  # several cells, one-view slices
        assert model.sampler._step(3, "cpu") == (2 if small_chunks else max(model.n_views) - 1)
        front, back = self._patterns()
        if flat == "front":
            front = torch.full_like(front, 0.7)
        elif flat == "back":
            back = torch.full_like(back, 0.4)
        ref = _reference_images(model, front, back)
        scale = float(ref.abs().max())
        vf, vb = model.layer_views(layers.Layer.FRONT, front), model.layer_views(layers.Layer.BACK, back)
        for got in (model.perceive(front, back), model.perceive_views(vf, vb)):
            assert (got - ref).abs().max() < 1e-12 * scale
        y = torch.randn(2, *ref.shape, generator=torch.Generator().manual_seed(9), dtype=torch.float64)
        for layer, fixed, views in ((layers.Layer.FRONT, back, vb), (layers.Layer.BACK, front, vf)):
            per_ref = []
            for n in range(len(self.FOCUS)):
                for gi in range(2):
                    x = (front if layer is layers.Layer.FRONT else back).clone().requires_grad_(True)
                    pair = (x, back) if layer is layers.Layer.FRONT else (front, x)
                    (grad,) = torch.autograd.grad((_reference_images(model, *pair, n)[0] * y[gi, n]).sum(), x)
                    per_ref.append(grad)
            per_ref = torch.stack(per_ref).reshape(len(self.FOCUS), 2, *per_ref[0].shape).transpose(0, 1)
            tol = 1e-11 * float(per_ref.abs().max())
            assert (model.adjoint(layer, fixed, y) - per_ref.sum(1)).abs().max() < tol
            assert (model.adjoint_views(layer, views, y) - per_ref.sum(1)).abs().max() < tol
            assert (model.adjoint_views(layer, views, y, per_slice=True) - per_ref).abs().max() < tol

    def test_filters_built_per_call_beyond_the_cache(self, monkeypatch):
        front, back = self._patterns()
        kept = self._model()
        assert kept.sampler.filters[0] is not None and kept.sampler.adjoint_filters[1] is not None
        monkeypatch.setattr(layers.cost, "TRANSFER_CACHE_BYTES", 0)
        built = self._model()
        assert built.sampler.filters == built.sampler.adjoint_filters == (None, None)
        assert torch.allclose(built.perceive(front, back), kept.perceive(front, back), rtol=0, atol=1e-13)
        y = torch.randn(1, len(self.FOCUS), 3, 32, 32, dtype=torch.float64)
        vb = built.layer_views(layers.Layer.BACK, back)
        assert torch.allclose(
            built.adjoint_views(layers.Layer.FRONT, vb, y),
            kept.adjoint(layers.Layer.FRONT, back, y),
            rtol=0,
            atol=1e-12,
        )

    def test_passes_do_not_depend_on_the_thread_count(self):
        """Large enough for parallel kernels (issue 19): 1 and 2 torch threads agree to rounding
        (float64: float32's sums over the folded padding differ by a few 1e-6 either way)."""
        geometry = layers.LayerGeometry(1.3, 1.0, optics.prototype().window(96).fov_rad)
        focus = torch.tensor([1.0, 1.1, 1.2, 1.3])
        model = layers.StackModel.create(geometry, (48, 48), (96, 96), focus, dtype=torch.float64)
        front, back = _rand(3, 48, 48, seed=3).double(), _rand(3, 96, 96, seed=4).double()
        y = torch.rand(2, 4, 3, 96, 96, generator=torch.Generator().manual_seed(5), dtype=torch.float64)
        before, out = torch.get_num_threads(), []
        try:
            for threads in (1, 2):
                torch.set_num_threads(threads)
                vf, vb = (
                    model.layer_views(layers.Layer.FRONT, front),
                    model.layer_views(layers.Layer.BACK, back),
                )
                out.append(
                    (
                        model.perceive_views(vf, vb),
                        model.adjoint_views(layers.Layer.FRONT, vb, y),
                        model.adjoint_views(layers.Layer.BACK, vf, y, per_slice=True),
                    )
                )
        finally:
            torch.set_num_threads(before)
        for one, two in zip(*out):
            torch.testing.assert_close(one, two, atol=1e-12 * float(one.abs().max()), rtol=0)


class TestCellRows:
    """The cells' views taken row by row (one column pass per group of cells that share their
    factor along y): the groups are right, and the passes give what the 2-D filters give."""

    @pytest.mark.parametrize("side", [1, 2, 3, 5, 8])
    def test_rows_partition_the_cells_and_share_ty(self, side):
        cells = optics.pupil_cells(side)
        rows = layers.fourier.cell_rows(cells)
        assert sorted(v for row in rows for v in row) == list(range(len(cells)))
        grid = layers.fourier.FourierGrid.create((32, 32), 6.0, "cpu")
        for coc in ((3.7, -2.2), (-0.4, 5.9)):
            ty, tx = grid.cell_factors(cells, coc)
            for row in rows:
                assert (ty[list(row)] - ty[row[0]]).abs().max() < 1e-12  # mirror cells, to rounding
        if side >= 3:  # mirror images share a row: fewer passes than cells
            assert len(rows) < len(cells)

    @pytest.mark.parametrize("dtype, tol", [(torch.float64, 1e-12), (torch.float32, 2e-6)])
    @pytest.mark.parametrize(
        "layers_dpt, focus, frame",
        [((1.9, 0.7), (0.7, 1.1, 1.4), "present"), ((1.6, 1.3), (0.2, 2.6, 4.0), "relative")],
        ids=["present frame", "relative frame"],
    )
    def test_equal_to_the_two_dimensional_filters(self, dtype, tol, layers_dpt, focus, frame):
        geometry = layers.LayerGeometry(*layers_dpt, FOV)
        focus = torch.tensor(focus)  # present: on the back (one view) and two between the layers
        rows = layers.StackModel.create(geometry, (16, 16), (32, 32), focus, dtype=dtype)
        plain = bench.two_dimensional_filters(rows)  # a copy on the 2-D filters' path
        assert all(not s.rows and (s.relative is None or not s.relative.rows) for s in plain.sampler.slices)
        with_cells = [s for s in rows.sampler.slices if s.area is not None]
        assert with_cells
        for s in with_cells:  # every slice with cells takes them row by row, rows shared
            assert (s.relative is None) == (frame == "present")
            assert 1 < len(s.rows if s.relative is None else s.relative.rows) < len(s.area)
        front, back = _rand(3, 16, 16, seed=11).to(dtype), _rand(3, 32, 32, seed=12).to(dtype)
        ref = plain.perceive(front, back)
        scale = float(ref.abs().max())
        assert (rows.perceive(front, back) - ref).abs().max() < tol * scale
        views = [m.layer_views(layers.Layer.BACK, back) for m in (rows, plain)]
        fv = [m.layer_views(layers.Layer.FRONT, front) for m in (rows, plain)]
        assert (rows.perceive_views(fv[0], views[0]) - ref).abs().max() < tol * scale
        y = _rand(1, len(focus), 3, 32, 32, seed=13).to(dtype)
        a, b = (m.adjoint_views(layers.Layer.FRONT, v, y) for m, v in zip((rows, plain), views))
        assert (a - b).abs().max() < tol * float(b.abs().max())


# ----------------------------------------------------------------------------------------------
# the accurate eye in the frame that moves with one layer (layers/relative.py)


def _relative_reference(model: layers.StackModel, front, back, n: int) -> torch.Tensor:
    """Slice ``n`` of a model in the relative frame written out as printed (docstring of
    ``gazelayer.layers.relative``): ``sum_v a_v A_v[(P_v x_O) x_R] + E_R[(K_d x_O) x_R] + (E' x_O)(K_R x_R)``,
    every cell's filter built from its own shift and box, one view at a time; float64,
    differentiable."""
    g, grid = model.geometry, model.sampler.grid
    (h, w), p, (fh, fw) = grid.hw, grid.pad, grid.fft_hw
    x = (_up(front, (h, w)).double(), back.double())
    ref = model.sampler.slices[n].relative.ref
    f = model.focus_dpt[n]
    cc = [layers.accurate._signed_coc(g, (h, w), (h, w), d, f) for d in (g.front_dpt, g.back_dpt)]
    c_r, c_o = cc[ref], cc[1 - ref]
    d = (c_o[0] - c_r[0], c_o[1] - c_r[1])

    def pad(img):
        return F.pad(img[None], (p, fw - w - p, p, fh - h - p), mode="replicate")[0]

    def conv(full, transfer):  # a real convolution on the padded grid
        return torch.fft.irfft2(torch.fft.rfft2(full) * transfer, s=(fh, fw))

    def crop(full):
        return full[..., p : p + h, p : p + w]

    def disc(c):
        return optics.disc_transfer_at(*grid.even, (abs(c[0]), abs(c[1])))

    cells = optics.pupil_cells(model.sides[n])
    box = lambda c: [ty[:, None] * tx[None, :] for ty, tx in zip(*grid.cell_factors(cells, c))]  # noqa: E731
    a_views, p_views = box(c_r), box(d)
    x_o, x_r = pad(x[1 - ref]), pad(x[ref])
    k_r, k_o, k_d = disc(c_r), disc(c_o), disc(d)
    e_r = k_r - sum(a * t for a, t in zip(cells.area, a_views))
    e_prime = k_o - sum(a * ta * tp for a, ta, tp in zip(cells.area, a_views, p_views)) - e_r * k_d
    out = sum(a * conv(conv(x_o, tp) * x_r, ta) for a, ta, tp in zip(cells.area, a_views, p_views))
    out = out + conv(conv(x_o, k_d) * x_r, e_r)
    return crop(out) + crop(conv(x_o, e_prime)) * crop(conv(x_r, k_r))


class TestRelativeFrame:
    """Far from both layers the accurate eye works in the frame that moves with one of them, with
    fewer cells (``gazelayer.layers.relative``)."""

    GEOMETRY = layers.LayerGeometry(1.6, 1.3, FOV)  # 0.3 dpt apart: 4.2 retinal px of difference
    FOCUS = torch.tensor([0.2, 1.45, 2.6, 4.0])  # beyond the back, between, nearer than the front

    def _model(self, front_hw=(16, 16), **kw):
        return layers.StackModel.create(
            self.GEOMETRY, front_hw, (32, 32), self.FOCUS, dtype=torch.float64, **kw
        )

    def test_frame_and_cells_per_slice(self):
        model = self._model()
        refs = [s.relative.ref if s.relative is not None else None for s in model.sampler.slices]
        assert refs[1] is None and all(
            r is not None for r in refs[::2]
        )  # between the layers: the present frame
        g, scales = self.GEOMETRY, layers.accurate._scales((16, 16), (32, 32))
        for n, f in enumerate(self.FOCUS.tolist()):
            cc = [layers.accurate._signed_coc(g, (32, 32), (32, 32), d, f) for d in (g.front_dpt, g.back_dpt)]
            present, rel = layers.relative.relative_measures(cc, scales)
            own = [optics.coc_px(1.6, f, PITCH_FRONT), optics.coc_px(1.3, f, PITCH_BACK)]
            assert present == pytest.approx(own, rel=1e-9)  # each circle in its own layer's pixels
            want = layers.cell_side(*(present if rel is None else rel[1]))
            assert model.sides[n] == want
            if rel is not None:  # the relative frame needs fewer cells than the present frame would
                assert want <= layers.cell_side(*present) and want < 8

    @pytest.mark.parametrize("front_hw", [(16, 16), (32, 32)], ids=["front half res", "equal grids"])
    @pytest.mark.parametrize("small_chunks", [False, True], ids=["one call", "1 filter per call"])
    def test_perceive_and_adjoints_match_the_printed_formula(self, monkeypatch, front_hw, small_chunks):
        model = self._model(front_hw)
        if small_chunks:
            monkeypatch.setattr(layers.cost, "CPU_FFT_CHUNK_ELEMENTS", 1)
        refs = {s.relative.ref for s in model.sampler.slices if s.relative is not None}
        assert refs == ({1} if front_hw == (16, 16) else {0, 1})  # both references are exercised
        front, back = _rand(2, *front_hw, seed=3).double(), _rand(2, 32, 32, seed=4).double()
        rel = [n for n, s in enumerate(model.sampler.slices) if s.relative is not None]
        got = model.perceive(front, back)
        vf, vb = model.layer_views(layers.Layer.FRONT, front), model.layer_views(layers.Layer.BACK, back)
        kept = model.perceive_views(vf, vb)
        for n in rel:
            want = _relative_reference(model, front, back, n)
            assert (got[n] - want).abs().max() < 1e-12 and (kept[n] - want).abs().max() < 1e-12
        y = torch.randn(
            2, len(self.FOCUS), 2, 32, 32, generator=torch.Generator().manual_seed(5), dtype=torch.float64
        )
        for layer, fixed, views in ((layers.Layer.FRONT, back, vb), (layers.Layer.BACK, front, vf)):
            per_slice = model.adjoint_views(layer, views, y, per_slice=True)
            assert torch.allclose(model.adjoint(layer, fixed, y), per_slice.sum(1), rtol=0, atol=1e-12)
            for n in rel:
                for gi in range(2):
                    x = (front if layer is layers.Layer.FRONT else back).clone().requires_grad_(True)
                    pair = (x, back) if layer is layers.Layer.FRONT else (front, x)
                    (grad,) = torch.autograd.grad((_relative_reference(model, *pair, n) * y[gi, n]).sum(), x)
                    assert (per_slice[gi, n] - grad).abs().max() < 1e-11 * float(grad.abs().max())

    @pytest.mark.parametrize("constant", ["front", "back"])
    def test_exact_through_a_constant_layer(self, constant):
        # the residuals make it the true disc blur of the other layer, as in the present frame
        model = self._model()
        front, back = _rand(3, 16, 16, seed=6), _rand(3, 32, 32, seed=7)
        for n, f in enumerate(self.FOCUS.tolist()):
            if model.sampler.slices[n].relative is None:
                continue
            if constant == "front":
                got = model.perceive(torch.full_like(front, 0.7), back)[n]
                want = 0.7 * render.disc_blur(back, optics.coc_px(1.3, f, PITCH_BACK))
            else:
                got = model.perceive(front, torch.full_like(back, 0.4))[n]
                want = 0.4 * render.disc_blur(_up(front), optics.coc_px(1.6, f, PITCH_BACK))
            assert torch.allclose(got, want, atol=1e-5)
            nearly = _nearly_ones(3, 16, 16) if constant == "front" else _nearly_ones(3, 32, 32)
            args = (0.7 * nearly, back) if constant == "front" else (front, 0.4 * nearly)
            assert torch.allclose(model.perceive(*args)[n], want, atol=1e-5)

    def test_converges_to_the_present_frames_limit(self):
        # smooth patterns (the band where both frames' transfer functions are exact): more cells
        # in either frame approach the same image; the relative frame's default is nearer that
        # limit than the present frame's default would be
        n = 64
        fov = optics.prototype().window(n).fov_rad
        geometry = layers.LayerGeometry(1.57, 1.40, fov)  # the web viewer's layers
        y, x = torch.meshgrid(torch.linspace(0, 1, n), torch.linspace(0, 1, n), indexing="ij")
        front = 0.5 + 0.3 * torch.sin(2 * math.pi * 3 * x[::2, ::2]) * torch.cos(
            2 * math.pi * 2 * y[::2, ::2]
        )
        back = 0.5 + 0.3 * torch.cos(2 * math.pi * 4 * x + 1.0) * torch.sin(2 * math.pi * 3 * y)
        front, back = front[None].double(), back[None].double()

        def model(focus, **kw):
            return layers.StackModel.create(
                geometry, (n // 2, n // 2), (n, n), [focus], dtype=torch.float64, **kw
            )

        def psnr(a, b):
            return -10 * math.log10(float(((a - b) ** 2).mean()))

        for focus in (0.2, 3.5):
            default = model(focus)
            assert default.sampler.slices[0].relative is not None
            limit_present = self._present(geometry, (n // 2, n // 2), (n, n), focus, front, back, 32)
            relative_fine = model(focus, n_side=16).perceive(front, back)[0]
            assert psnr(relative_fine, limit_present) > 80
            present_default = self._present(geometry, (n // 2, n // 2), (n, n), focus, front, back, None)
            assert (
                psnr(default.perceive(front, back)[0], limit_present)
                > psnr(present_default, limit_present) - 3
            )

    @staticmethod
    def _present(geometry, front_hw, back_hw, focus, front, back, n_side):
        """The same slice in the present frame, with ``n_side`` cells or its own rule's."""
        if n_side is None:
            n_side = layers.accurate.present_frame_side(geometry, front_hw, back_hw, focus)
        m = layers.StackModel.create(geometry, front_hw, back_hw, [focus], n_side=n_side, dtype=torch.float64)
        return layers.accurate.AccurateSampler.for_model(m, relative_frame=False).perceive(front, back)[0]
