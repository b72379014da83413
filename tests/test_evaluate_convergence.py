"""The bookkeeping of certified studies (:mod:`gazelayer.evaluate.convergence`): which cases are
checked, the block and its verdict, and the sweep helper that reruns the checked sample."""

import pytest

from gazelayer.certify import Solver
from gazelayer.evaluate import convergence as cv


def _cert(gap=None, objective=1.0):
    return {"objective": objective, "relative_kkt": 0.1, "gap": gap}


def test_checked_sample_is_large_enough_and_spread():
    for n in (0, 3, 5, 12, 49, 50, 348):
        got = cv.checked(n)
        assert len(got) == min(n, max(5, -(-n // 10))) and all(0 <= i < n for i in got)
    assert max(cv.checked(100)) >= 90 and min(cv.checked(100)) <= 10  # spread over the list
    with pytest.raises(ValueError, match="n must"):
        cv.checked(-1)


def test_verdict_says_not_converged_above_the_limit():
    ok = cv.summary([_cert(0.001), _cert(0.009), _cert(), None])
    assert ok["cases"] == 3 and ok["checked"] == 2 and ok["converged"] and cv.verdict(ok) is None
    bad = cv.summary([_cert(0.02), _cert(0.001)])
    assert not bad["converged"] and cv.verdict(bad).startswith("NOT CONVERGED")
    assert "2.0 %" in cv.verdict(bad) and "NOT converged" in cv.sentence(bad, "X")
    none = cv.summary([_cert()])
    assert not none["converged"] and "not certified" in cv.sentence(none, "X")


def _fake_case(case):
    """A sweep case function: one fit whose gap is reported only when checked; ``"multi"`` cases
    have two fits (``"certificates"``), ``"plane"`` ones none."""
    gap = 0.5 * case["i"] / 100 if case.get("check") else None
    if case.get("plane"):
        return {"certificate": None}
    if case.get("multi"):
        return {"certificates": [_cert(gap), _cert()]}
    return {"certificate": _cert(gap)}


@pytest.mark.parametrize("multi", [False, True])
def test_certify_sweep_reruns_the_sample_among_the_fits(multi):
    cases = [{"i": i, "plane": i % 4 == 0, "multi": multi} for i in range(40)]
    results = [_fake_case(c) for c in cases]
    out = cv.certify_sweep(_fake_case, cases, results, Solver.NTF, desc="t", progress=False)
    block = out["convergence"]
    fits = 30  # the planes carry no certificate and are never checked
    assert block["checked"] == 5 and block["cases"] == fits * (2 if multi else 1)
    assert block["max_gap"] <= 0.5 * 39 / 100 and (out["verdict"] is None) == block["converged"]
    with pytest.raises(ValueError, match="same length"):
        cv.certify_sweep(_fake_case, cases, results[:-1], Solver.NTF, desc="t", progress=False)
