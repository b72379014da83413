"""Shared input validation (gazelayer.checks)."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
import torch

from gazelayer.checks import image_tensor, positive_int, real_number


class TestRealNumber:
    @pytest.mark.parametrize(
        "value, expected",
        [
            (2, 2.0),
            (-1.5, -1.5),
            (0, 0.0),
            (np.float32(0.25), 0.25),
            (np.int64(3), 3.0),
            (Fraction(1, 4), 0.25),
            (torch.tensor(1.5), 1.5),
            (torch.tensor(2, dtype=torch.int64), 2.0),
        ],
    )
    def test_valid(self, value, expected):
        out = real_number("x_dpt", value)
        assert type(out) is float and out == expected

    @pytest.mark.parametrize("value", [True, False, np.bool_(True), torch.tensor(True)])
    def test_bool_refused(self, value):
        with pytest.raises(ValueError, match="x_dpt must be a finite number"):
            real_number("x_dpt", value)

    @pytest.mark.parametrize(
        "value", [math.nan, math.inf, -math.inf, np.float64("nan"), torch.tensor(math.inf), 10**400]
    )
    def test_non_finite_refused(self, value):
        with pytest.raises(ValueError, match="x_dpt"):
            real_number("x_dpt", value)

    @pytest.mark.parametrize(
        "value",
        ["1.5", None, [1.0], (1.0,), 1 + 0j, torch.tensor([1.0]), np.array([1.0]), torch.tensor(1 + 1j)],
    )
    def test_wrong_type_refused(self, value):
        with pytest.raises(ValueError, match="x_dpt must be a finite number, got"):
            real_number("x_dpt", value)

    def test_positive(self):
        assert real_number("pupil_m", 4e-3, positive=True) == 4e-3
        for bad in (0, 0.0, -1e-9):
            with pytest.raises(ValueError, match="pupil_m must be a finite number > 0"):
                real_number("pupil_m", bad, positive=True)

    def test_nonnegative(self):
        assert real_number("far_dpt", 0.0, nonnegative=True) == 0.0
        assert real_number("far_dpt", 2, nonnegative=True) == 2.0
        with pytest.raises(ValueError, match="far_dpt must be a finite number >= 0"):
            real_number("far_dpt", -0.1, nonnegative=True)
        with pytest.raises(ValueError, match="far_dpt"):
            real_number("far_dpt", math.nan, nonnegative=True)


class TestPositiveInt:
    @pytest.mark.parametrize("value", [1, 720, np.int64(8)])
    def test_valid(self, value):
        out = positive_int("n_px", value)
        assert type(out) is int and out == int(value)

    @pytest.mark.parametrize("value", [True, np.bool_(True)])
    def test_bool_refused(self, value):
        with pytest.raises(ValueError, match="n_px must be a positive int"):
            positive_int("n_px", value)

    @pytest.mark.parametrize("value", [2.0, 2.5, math.nan, math.inf, "8", None, torch.tensor(8)])
    def test_wrong_type_and_non_finite_refused(self, value):
        with pytest.raises(ValueError, match="n_px must be a positive int"):
            positive_int("n_px", value)

    @pytest.mark.parametrize("value", [0, -3])
    def test_positive(self, value):
        with pytest.raises(ValueError, match="n_px"):
            positive_int("n_px", value)


class TestImageTensor:
    def test_valid_returns_the_same_tensor(self):
        x = torch.rand(3, 4, 5)
        assert image_tensor("front", x) is x
        stack = torch.rand(2, 3, 4, 4, dtype=torch.float64)
        assert image_tensor("stack", stack, ndim=4, unit_range=True) is stack
        assert image_tensor("p", torch.rand(1, 2, 2), ndim=(3, 4)).shape == (1, 2, 2)
        assert image_tensor("p", torch.full((1, 2, 2), -3.0)) is not None  # no range asked for

    @pytest.mark.parametrize(
        "x", [torch.ones(3, 2, 2, dtype=torch.bool), torch.ones(3, 2, 2, dtype=torch.int64)]
    )
    def test_bool_and_integer_refused(self, x):
        with pytest.raises(ValueError, match="front must be a floating-point tensor"):
            image_tensor("front", x)

    @pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
    def test_non_finite_refused(self, bad):
        x = torch.rand(3, 4, 4)
        x[1, 2, 3] = bad
        with pytest.raises(ValueError, match="front contains NaN or inf"):
            image_tensor("front", x)

    @pytest.mark.parametrize("x", [np.ones((3, 2, 2)), [[[1.0]]], None])
    def test_wrong_type_refused(self, x):
        with pytest.raises(ValueError, match=r"front must be a torch.Tensor of shape \(C, H, W\)"):
            image_tensor("front", x)

    @pytest.mark.parametrize(
        "x, ndim",
        [
            (torch.rand(4, 4), 3),
            (torch.rand(1, 3, 4, 4), 3),
            (torch.rand(3, 4, 4), 4),
            (torch.rand(3, 0, 4), 3),
            (torch.rand(4, 4), (3, 4)),
        ],
    )
    def test_wrong_shape_refused(self, x, ndim):
        with pytest.raises(ValueError, match="image must have shape"):
            image_tensor("image", x, ndim=ndim)

    def test_unit_range(self):
        ok = torch.tensor([[[0.0, 1.0]]])
        assert image_tensor("back", ok, unit_range=True) is ok
        for bad in (1.0 + 1e-3, -1e-3):
            with pytest.raises(ValueError, match=r"back must hold values in \[0, 1\]"):
                image_tensor("back", torch.tensor([[[0.5, bad]]]), unit_range=True)
        # the slack admits rounding of a computed image, and no more
        assert (
            image_tensor("r", torch.tensor([[[-5e-5, 1 + 5e-5]]]), unit_range=True, range_tol=1e-4)
            is not None
        )
        with pytest.raises(ValueError, match="r must hold"):
            image_tensor("r", torch.tensor([[[0.0, 1 + 2e-4]]]), unit_range=True, range_tol=1e-4)


class TestDtypeAndDevice:
    """Issue 30: float16 and bfloat16 refused by name, meta tensors refused by name, at every public
    entry point that takes an image (through ``image_tensor``) or a scene."""

    @pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
    def test_half_precision_is_refused_by_name(self, dtype):
        from gazelayer.checks import tensor_kind

        name = str(dtype).removeprefix("torch.")
        with pytest.raises(ValueError, match=f"back is {name}, which is not supported.*pass back.float"):
            tensor_kind("back", torch.ones(2, dtype=dtype))
        with pytest.raises(ValueError, match=f"image is {name}"):
            image_tensor("image", torch.ones(3, 4, 4, dtype=dtype))

    def test_meta_tensors_are_refused_by_name(self):
        with pytest.raises(ValueError, match="front is a meta tensor"):
            image_tensor("front", torch.ones(3, 4, 4, device="meta"))

    def test_the_public_entry_points(self):
        from gazelayer import layers, render
        from gazelayer.scene import Scene

        g = layers.LayerGeometry(2.0, 0.5, 0.05)
        for dtype in (torch.float16, torch.bfloat16):
            with pytest.raises(ValueError, match="front is"):
                layers.perceive(torch.ones(3, 8, 8, dtype=dtype), torch.ones(3, 16, 16, dtype=dtype), g, 1.0)
            with pytest.raises(ValueError, match="image is"):
                render.disc_blur(torch.ones(3, 8, 8, dtype=dtype), 2.0)
            with pytest.raises(ValueError, match="color is"):
                Scene(torch.ones(3, 8, 8, dtype=dtype), torch.ones(8, 8), 0.05)
        with pytest.raises(ValueError, match="front is a meta tensor"):
            layers.perceive(torch.ones(3, 8, 8, device="meta"), torch.ones(3, 16, 16, device="meta"), g, 1.0)
        with pytest.raises(ValueError, match="color is a meta tensor"):
            Scene(torch.ones(3, 8, 8, device="meta"), torch.ones(8, 8, device="meta"), 0.05)
        assert (
            layers.perceive(torch.ones(3, 8, 8).double(), torch.rand(3, 16, 16).double(), g, 1.0).dtype
            == torch.float64
        )
