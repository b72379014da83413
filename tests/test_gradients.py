"""The differentiable display model (issue 29): the forward model, the layer operators and the
renderer's blur accept tensors that require grad, and their backward passes are the exact
adjoints (``torch.autograd.gradcheck`` in float64, against finite differences)."""

from __future__ import annotations

import pytest
import torch

from gazelayer import decompose, layers, optics, render

FOV = optics.prototype().window(8).fov_rad
GEO = layers.LayerGeometry(1.3, 1.0, FOV)
FOCUS = torch.tensor([1.0, 1.15, 1.3, 2.0], dtype=torch.float64)  # on each layer, between, beyond


def _patterns(front_hw=(4, 4), back_hw=(8, 8), seed=0):
    g = torch.Generator().manual_seed(seed)
    front = 0.1 + 0.8 * torch.rand(1, *front_hw, generator=g, dtype=torch.float64)
    back = 0.1 + 0.8 * torch.rand(1, *back_hw, generator=g, dtype=torch.float64)
    return front.requires_grad_(True), back.requires_grad_(True)


@pytest.mark.parametrize("sampling", list(layers.PupilSampling))
@pytest.mark.parametrize("front_hw", [(4, 4), (8, 8), (3, 5)], ids=["2:1", "1:1", "non-integer"])
def test_stack_model_gradcheck(sampling, front_hw):
    front, back = _patterns(front_hw)
    model = layers.StackModel.create(GEO, front_hw, (8, 8), FOCUS, sampling=sampling, dtype=torch.float64)
    assert torch.autograd.gradcheck(model.perceive, (front, back))


def test_perceive_gradcheck_and_values():
    front, back = _patterns()

    def seen(f, b):
        return layers.perceive(f, b, GEO, 1.15)

    assert torch.autograd.gradcheck(seen, (front, back))
    with torch.no_grad():
        plain = seen(front, back)
    out = seen(front, back)
    assert out.requires_grad and torch.equal(out.detach(), plain)  # the same values as without grad


def test_gradient_is_the_adjoint_of_each_layer():
    """The gradient of ``<r(p1, p2), y>`` in each layer is that layer's adjoint applied to ``y``."""
    front, back = _patterns()
    model = layers.StackModel.create(GEO, (4, 4), (8, 8), FOCUS, dtype=torch.float64)
    y = torch.randn(len(FOCUS), 1, 8, 8, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    (model.perceive(front, back) * y).sum().backward()
    with torch.no_grad():
        d_front = model.adjoint(layers.Layer.FRONT, back.detach(), y[None])[0]
        d_back = model.adjoint(layers.Layer.BACK, front.detach(), y[None])[0]
    assert torch.equal(front.grad, d_front) and torch.equal(back.grad, d_back)


@pytest.mark.parametrize("layer", list(layers.Layer))
def test_layer_operator_gradcheck(layer):
    front, back = _patterns()
    fixed = (back if layer is layers.Layer.FRONT else front).detach()
    make = layers.front_operator if layer is layers.Layer.FRONT else layers.back_operator
    shape = (1, 4, 4) if layer is layers.Layer.FRONT else (1, 8, 8)
    op = make(fixed, shape, GEO, FOCUS)
    x = torch.rand(shape, dtype=torch.float64).requires_grad_(True)
    y = torch.rand(op.out_shape, dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(op.forward, (x,))
    assert torch.autograd.gradcheck(op.adjoint, (y,))


@pytest.mark.parametrize("diameter_px", [0.0, 0.7, 3.2])
@pytest.mark.parametrize("shape", [(2, 9, 7), (3, 1, 6, 6)])
def test_disc_blur_gradcheck_and_adjoint(diameter_px, shape):
    g = torch.Generator().manual_seed(5)
    x = torch.randn(shape, dtype=torch.float64, generator=g)
    y = torch.randn(shape, dtype=torch.float64, generator=g)
    lhs = float((render.disc_blur(x, diameter_px) * y).sum())
    rhs = float((x * render.disc_blur_adjoint(y, diameter_px)).sum())
    assert abs(lhs - rhs) <= 1e-12 * max(abs(lhs), 1.0)
    xg = x.clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda t: render.disc_blur(t, diameter_px), (xg,))
    assert torch.equal(render.disc_blur(xg, diameter_px).detach(), render.disc_blur(x, diameter_px))


def test_adam_lowers_the_ntf_objective():
    """The layers fitted with ``torch.optim.Adam`` through the differentiable model: the weighted
    objective of Eq. 3 falls from the transparent start (what docs/examples show, in float32)."""
    fov = optics.prototype().window(16).fov_rad
    geometry = layers.LayerGeometry(1.3, 1.0, fov)
    focus = torch.tensor([1.0, 1.15, 1.3], dtype=torch.float64)
    weights = torch.full((3,), 1 / 3, dtype=torch.float64)
    truth = layers.perceive_stack(
        torch.rand(3, 8, 8) * 0.8 + 0.1, torch.rand(3, 16, 16) * 0.8 + 0.1, geometry, focus
    )
    model = layers.StackModel.create(geometry, (8, 8), (16, 16), focus, cell_px=decompose.FIT_CELL_PX)
    logits = [
        torch.full((3, 8, 8), 3.0, requires_grad=True),
        torch.full((3, 16, 16), 3.0, requires_grad=True),
    ]
    opt = torch.optim.Adam(logits, lr=0.1)
    losses = []
    for _ in range(40):
        opt.zero_grad()
        loss = decompose.weighted_objective(truth, model.perceive(*(t.sigmoid() for t in logits)), weights)
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.1 * losses[0]
