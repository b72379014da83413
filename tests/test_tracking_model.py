"""gazelayer.tracking.model: the binocular tracker model (per-eye error -> gaze and vergence)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gazelayer.tracking import uncertainty_dpt
from gazelayer.tracking.model import EyeError, NoiseModel, TrackerModel, reading_from_eyes

IPD = 0.063
ZERO = EyeError(np.zeros((2, 2)))


@settings(max_examples=50, deadline=None)
@given(gx=st.floats(-0.6, 0.6), gy=st.floats(-0.4, 0.4), focus=st.one_of(st.just(0.0), st.floats(0.05, 10.0)))
def test_exact_eyes_read_the_truth(gx, gy, focus):
    m = TrackerModel(1.0, noise=NoiseModel.PER_FIXATION, precision_deg=0.0)
    s = m.measure((gx, gy), focus, ZERO, np.random.default_rng(0))
    assert s.gaze_rad == pytest.approx((gx, gy), abs=1e-12)
    assert s.vergence_dpt == pytest.approx(focus, rel=1e-9, abs=1e-9)


def test_closed_form_straight_ahead():
    # a point 0.5 m ahead: each eye turned inward by atan(ipd / 2 / 0.5)
    a = math.atan(IPD / 2 / 0.5)
    gaze, v = reading_from_eyes((-a, a), (0.0, 0.0), IPD)
    assert gaze == (0.0, 0.0) and v == pytest.approx(2.0, rel=1e-12)
    # diverging rays read optical infinity
    assert reading_from_eyes((a, -a), (0.0, 0.0), IPD)[1] == 0.0


def test_vergence_bias_reads_nearer_by_its_angle():
    bias_deg = 0.5
    m = TrackerModel(1.0, precision_deg=0.0, vergence_bias_deg=bias_deg)
    s = m.measure((0.0, 0.0), 1.0, ZERO, np.random.default_rng(0))
    # paraxial: the vergence angle grows by the bias, the distance by bias / ipd dpt
    assert s.vergence_dpt - 1.0 == pytest.approx(math.radians(bias_deg) / IPD, rel=2e-3)
    g = TrackerModel(1.0, precision_deg=0.0, gaze_bias_deg=(1.0, -2.0)).measure(
        (0.0, 0.0), 1.0, ZERO, np.random.default_rng(0)
    )
    assert g.gaze_rad == pytest.approx((math.radians(1.0), math.radians(-2.0)), rel=1e-3)


def test_white_noise_statistics():
    """Per-eye error sigma per component: cyclopean gaze sigma / sqrt 2, vergence sqrt 2 eps_dpt."""
    acc = 1.0
    m = TrackerModel(acc, noise=NoiseModel.PER_SAMPLE)
    rng = np.random.default_rng(1)
    s = [m.measure((0.0, 0.0), 1.0, m.fixation_error(rng), rng) for _ in range(4000)]
    gx = np.array([x.gaze_rad[0] for x in s])
    gy = np.array([x.gaze_rad[1] for x in s])
    v = np.array([x.vergence_dpt for x in s])
    sigma = math.radians(acc)
    assert gx.std() == pytest.approx(sigma / math.sqrt(2), rel=0.05)
    assert gy.std() == pytest.approx(sigma / math.sqrt(2), rel=0.05)
    assert v.std() == pytest.approx(math.sqrt(2) * uncertainty_dpt(acc, IPD), rel=0.06)
    assert abs(v.mean() - 1.0) < 0.03


def test_correlated_eyes_trade_gaze_error_for_vergence_error():
    acc, rho = 1.0, 0.6
    m = TrackerModel(acc, noise=NoiseModel.PER_SAMPLE, eye_correlation=rho)
    rng = np.random.default_rng(4)
    s = [m.measure((0.0, 0.0), 1.0, m.fixation_error(rng), rng) for _ in range(4000)]
    gx = np.array([x.gaze_rad[0] for x in s])
    v = np.array([x.vergence_dpt for x in s])
    assert gx.std() == pytest.approx(math.radians(acc) * math.sqrt((1 + rho) / 2), rel=0.05)
    assert v.std() == pytest.approx(math.sqrt(2 * (1 - rho)) * uncertainty_dpt(acc, IPD), rel=0.06)


def test_per_fixation_error_is_held():
    m = TrackerModel(2.0, noise=NoiseModel.PER_FIXATION, precision_deg=0.05)
    rng = np.random.default_rng(2)
    within, means = [], []
    for _ in range(400):
        fx = m.fixation((0.0, 0.0), 1.0, 0.2, rng)
        g = np.array([x.gaze_rad[0] for x in fx])
        within.append(g.std())
        means.append(g.mean())
    sigma = math.radians(2.0)
    # jitter within a fixation follows the precision, the offset between fixations the accuracy
    assert np.mean(within) == pytest.approx(math.radians(0.05) / math.sqrt(2), rel=0.1)
    assert np.std(means) == pytest.approx(sigma / math.sqrt(2), rel=0.12)


def test_losses_and_rates():
    m = TrackerModel(1.0, blink_rate=0.2, monocular_rate=0.25, rate_hz=100.0)
    rng = np.random.default_rng(3)
    fx = m.fixation((0.0, 0.0), 2.0, 20.0, rng)  # 2000 ticks
    assert len(fx) / 2000 == pytest.approx(0.8, abs=0.03)
    mono = sum(s.vergence_dpt is None for s in fx) / len(fx)
    assert mono == pytest.approx(0.25, abs=0.03)
    ts = [s.timestamp_s for s in fx]
    assert ts == sorted(ts) and all(abs(t * 100 - round(t * 100)) < 1e-6 for t in ts)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"accuracy_deg": 0.0}, "accuracy_deg"),
        ({"accuracy_deg": 1.0, "noise": "white"}, "noise"),
        ({"accuracy_deg": 1.0, "blink_rate": 1.5}, "blink_rate"),
        ({"accuracy_deg": 1.0, "gaze_bias_deg": (1.0,)}, "gaze_bias_deg"),
        ({"accuracy_deg": 1.0, "precision_deg": -1.0}, "precision_deg"),
        ({"accuracy_deg": 1.0, "rate_hz": 0.0}, "rate_hz"),
        ({"accuracy_deg": 1.0, "eye_correlation": 1.0}, "eye_correlation"),
    ],
)
def test_bad_settings_named(kwargs, name):
    with pytest.raises(ValueError, match=name):
        TrackerModel(**kwargs)
