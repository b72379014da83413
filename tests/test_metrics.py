import math

import numpy as np
import pytest
import torch

from gazelayer import metrics


def _img(seed=0, shape=(3, 32, 32)):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(shape, generator=g)


class TestMse255:
    def test_identity_is_zero(self):
        a = _img()
        assert metrics.mse255(a, a) == 0.0

    def test_closed_form(self):
        a = torch.zeros(3, 16, 16)
        b = torch.full((3, 16, 16), 0.1)
        assert metrics.mse255(a, b) == pytest.approx(25.5**2, rel=1e-5)

    def test_mismatched_shapes(self):
        with pytest.raises(ValueError, match="same shape"):
            metrics.mse255(_img(shape=(3, 16, 16)), _img(shape=(3, 16, 17)))

    def test_invalid_input(self):
        a = _img()
        bad = a.clone()
        bad[0, 0, 0] = float("nan")
        with pytest.raises(ValueError, match="test"):
            metrics.mse255(bad, a)
        with pytest.raises(ValueError, match="reference"):
            metrics.mse255(a, a + 2)
        with pytest.raises(ValueError, match="C, H, W"):
            metrics.mse255(a[0], a[0])


class TestPsnr:
    def test_identity_is_infinite(self):
        a = _img()
        assert metrics.psnr(a, a) == math.inf

    def test_closed_form(self):
        a = torch.zeros(3, 16, 16)
        b = torch.full((3, 16, 16), 0.1)
        assert metrics.psnr(a, b) == pytest.approx(20.0, abs=1e-4)

    def test_mismatched_shapes(self):
        with pytest.raises(ValueError, match="same shape"):
            metrics.psnr(_img(shape=(3, 16, 16)), _img(shape=(1, 16, 16)))

    def test_monotone_in_noise(self):
        a = _img()
        n = _img(1) - 0.5
        vals = [metrics.psnr((a + s * n).clamp(0, 1), a) for s in (0.01, 0.05, 0.2)]
        assert vals[0] > vals[1] > vals[2]


class TestSsim:
    def test_identity_is_one(self):
        a = _img()
        assert metrics.ssim(a, a) == pytest.approx(1.0, abs=1e-9)

    def test_map_identity_and_shape(self):
        a = _img()
        m = metrics.ssim_map(a, a)
        assert m.shape == (32, 32) and m.dtype == torch.float32
        assert torch.allclose(m, torch.ones_like(m), atol=1e-6)

    def test_map_mean_matches_scalar(self):
        a, b = _img(0), _img(1)
        m = metrics.ssim_map(a, b)
        # skimage crops the window's border (5 px) before averaging
        assert float(m[5:-5, 5:-5].mean()) == pytest.approx(metrics.ssim(a, b), abs=1e-5)

    def test_degrades_with_noise(self):
        a = _img()
        n = _img(1) - 0.5
        assert metrics.ssim((a + 0.3 * n).clamp(0, 1), a) < metrics.ssim((a + 0.05 * n).clamp(0, 1), a) < 1

    def test_mismatched_and_tiny(self):
        with pytest.raises(ValueError, match="same shape"):
            metrics.ssim(_img(shape=(3, 16, 16)), _img(shape=(3, 17, 16)))
        with pytest.raises(ValueError, match="11 x 11"):
            metrics.ssim(_img(shape=(3, 8, 8)), _img(shape=(3, 8, 8)))


class TestFlip:
    def test_identity_is_zero(self):
        a = _img()
        assert metrics.flip(a, a) == 0.0
        assert float(metrics.flip_map(a, a).abs().max()) == 0.0

    def test_positive_and_ordered(self):
        a = _img()
        n = _img(1) - 0.5
        small = metrics.flip((a + 0.05 * n).clamp(0, 1), a, ppd=31.3)
        large = metrics.flip((a + 0.4 * n).clamp(0, 1), a, ppd=31.3)
        assert 0 < small < large <= 1

    def test_map_mean_matches(self):
        a, b = _img(0), _img(1)
        m = metrics.flip_map(a, b)
        assert m.shape == (32, 32)
        assert float(m.mean()) == pytest.approx(metrics.flip(a, b), rel=1e-4)

    def test_invalid(self):
        with pytest.raises(ValueError, match="same shape"):
            metrics.flip(_img(shape=(3, 16, 16)), _img(shape=(3, 16, 18)))
        with pytest.raises(ValueError, match="RGB"):
            metrics.flip(_img(shape=(1, 16, 16)), _img(shape=(1, 16, 16)))
        with pytest.raises(ValueError, match="ppd"):
            metrics.flip(_img(), _img(), ppd=-1.0)


class TestOptionalExtras:
    def test_lpips_needs_weights(self):
        with pytest.raises(ValueError, match="backbone weights"):
            metrics.lpips(_img(), _img())

    def test_cvvdp_needs_display_model(self):
        with pytest.raises(ValueError, match="optional extra"):
            metrics.cvvdp(_img(), _img())

    def test_a_missing_extra_is_named(self, tmp_path):
        import importlib.util

        if importlib.util.find_spec("lpips") is None or importlib.util.find_spec("torchvision") is None:
            with pytest.raises(ModuleNotFoundError, match=r"gazelayer\[perceptual\]"):
                metrics.lpips(_img(), _img(), backbone_weights_path=str(tmp_path / "w.pth"))
        if importlib.util.find_spec("pycvvdp") is None:
            with pytest.raises(ModuleNotFoundError, match=r"gazelayer\[perceptual\]"):
                metrics.cvvdp(_img(), _img(), display_name="standard_4k")


def test_registry_is_consistent():
    assert set(metrics.METRICS) == set(metrics.HIGHER_IS_BETTER) == {"mse", "ssim", "psnr", "flip"}
    a = _img()
    for fn in metrics.METRICS.values():
        v = fn(a, a)
        assert np.isfinite(v) or v == math.inf
