"""One shared check for every linear operator (deepinv style).

Each topic registers example operators in a module ``tests/operator_cases_<topic>.py`` that
defines ``CASES: dict[str, Callable[[], LinearOperator]]``. Every case is run through
adjointness, linearity and composition checks here.
"""

from __future__ import annotations

import importlib
import pathlib

import pytest
import torch

from gazelayer.linop import LinearOperator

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
