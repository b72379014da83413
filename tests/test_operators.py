"""One shared check for every linear operator (deepinv style).

Each topic registers example operators in a module ``tests/operator_cases_<topic>.py`` that
defines ``CASES: dict[str, Callable[[], LinearOperator]]``. Every case is run through
adjointness, linearity, batch and composition checks here.
"""

from __future__ import annotations

import importlib
import pathlib

import pytest
import torch

from gazelayer.linop import Adjoint, Composition, LinearOperator

_HERE = pathlib.Path(__file__).parent


def _collect():
    cases = {}
    for path in sorted(_HERE.glob("operator_cases_*.py")):
        mod = importlib.import_module(path.stem)
        for name, factory in mod.CASES.items():
            cases[f"{path.stem[len('operator_cases_') :]}:{name}"] = factory
    return cases


CASES = _collect()


def _inner(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.double() * b.double()).sum())


@pytest.fixture(params=sorted(CASES), ids=str)
def op(request) -> LinearOperator:
    torch.manual_seed(0)
    return CASES[request.param]()


def test_there_are_operators():
    assert len(CASES) >= 1


def test_protocol_and_shapes(op):
    assert isinstance(op, LinearOperator)
    x = torch.rand(op.in_shape)
    y = op.forward(x)
    assert tuple(y.shape) == tuple(op.out_shape)
    assert tuple(op.adjoint(torch.rand(op.out_shape)).shape) == tuple(op.in_shape)


def test_adjoint_identity(op):
    g = torch.Generator().manual_seed(1)
    x = torch.randn(op.in_shape, generator=g)
    y = torch.randn(op.out_shape, generator=g)
    lhs = _inner(op.forward(x), y)
    rhs = _inner(x, op.adjoint(y))
    assert abs(lhs - rhs) <= 1e-4 * max(abs(lhs), abs(rhs), 1e-12)


def test_linearity(op):
    g = torch.Generator().manual_seed(2)
    x1 = torch.randn(op.in_shape, generator=g)
    x2 = torch.randn(op.in_shape, generator=g)
    lhs = op.forward(2.0 * x1 - 0.5 * x2)
    rhs = 2.0 * op.forward(x1) - 0.5 * op.forward(x2)
    assert torch.allclose(lhs, rhs, atol=1e-4 * float(rhs.abs().max() + 1))


def test_normal_operator_is_self_adjoint_and_psd(op):
    g = torch.Generator().manual_seed(3)
    x = torch.randn(op.in_shape, generator=g)
    z = torch.randn(op.in_shape, generator=g)
    ata = lambda v: op.adjoint(op.forward(v))  # noqa: E731
    a, b = _inner(ata(x), z), _inner(x, ata(z))
    assert abs(a - b) <= 1e-4 * max(abs(a), abs(b), 1e-12)
    assert _inner(ata(x), x) >= -1e-6 * _inner(x, x)


def test_batch_dimension(op):
    g = torch.Generator().manual_seed(4)
    x = torch.randn(2, *op.in_shape, generator=g)
    y = torch.randn(3, 1, *op.out_shape, generator=g)
    fx, ay = op.forward(x), op.adjoint(y)
    assert tuple(fx.shape) == (2, *op.out_shape) and tuple(ay.shape) == (3, 1, *op.in_shape)
    for i in range(2):
        assert torch.allclose(fx[i], op.forward(x[i]), atol=1e-5 * float(fx.abs().max() + 1))
    for i in range(3):
        assert torch.allclose(ay[i, 0], op.adjoint(y[i, 0]), atol=1e-5 * float(ay.abs().max() + 1))


def test_composition_and_adjoint_operators(op):
    g = torch.Generator().manual_seed(5)
    x = torch.randn(op.in_shape, generator=g)
    normal = op.T @ op
    assert isinstance(normal, Composition) and isinstance(op.T, Adjoint)
    assert tuple(normal.in_shape) == tuple(normal.out_shape) == tuple(op.in_shape)
    ref = op.normal(x)
    assert torch.allclose(normal(x), ref, atol=1e-5 * float(ref.abs().max() + 1))
    assert torch.allclose(op.T.T.forward(x), op.forward(x))


def test_shape_errors_name_the_shape(op):
    with pytest.raises(ValueError, match="shape"):
        op.forward(torch.zeros(*op.in_shape[:-1], op.in_shape[-1] + 1))
    with pytest.raises(ValueError, match="shape"):
        op.adjoint(torch.zeros(*op.out_shape[:-1], op.out_shape[-1] + 1))


def test_composition_refuses_mismatched_shapes():
    from gazelayer.panel_aligned import AreaUpsample, DiscBlur

    up, blur = AreaUpsample((2, 6, 5), (2, 12, 10)), DiscBlur((2, 12, 10), 2.0)
    assert tuple((blur @ up).in_shape) == (2, 6, 5)
    with pytest.raises(ValueError, match="compose"):
        up @ blur
    with pytest.raises(ValueError, match="LinearOperator"):
        Composition(blur, "not an operator")
