"""Real Pupil Player exports (tests/fixtures/pupil, README there): the decoded direction is the
direction from the eyes to Pupil's ``gaze_point_3d`` (issue 27's target: median <= 0.3 deg,
p95 <= 1 deg on binocular data), through the replay the runtime uses."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gazelayer.tracking.decode import GazeKind, SampleStatus, decode_gaze_datum
from gazelayer.tracking.replay import ReplaySource, iter_gaze_positions
from gazelayer.tracking.sources import TrackerConfig

FIXTURES = Path(__file__).parent / "fixtures" / "pupil"
EXPORTS = sorted(FIXTURES.glob("*gaze_positions.csv"))


def angle_deg(gaze_rad, v) -> float:
    """Angle between the direction of display-frame angles ``gaze_rad`` and the vector ``v``."""
    a = np.array([math.tan(gaze_rad[0]), math.tan(gaze_rad[1]), 1.0])
    return math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, v))), float(a @ v)))


def eyes_to_gaze_point(datum) -> np.ndarray:
    """The direction from the midpoint of Pupil's eye centres to its ``gaze_point_3d``."""
    centres = datum["eye_centers_3d"]
    return np.asarray(datum["gaze_point_3d"]) - (np.asarray(centres[0]) + np.asarray(centres[1])) / 2


def test_two_exports_are_there():
    assert len(EXPORTS) == 2 and (FIXTURES / "README.md").exists()


@pytest.mark.parametrize("path", EXPORTS, ids=lambda p: p.stem)
def test_binocular_directions_from_the_eyes(path):
    """Every binocular sample the replay releases points from the eyes' midpoint to Pupil's
    ``gaze_point_3d`` (measured: 0.0000 deg median and p95 on both); the world camera's origin,
    the old reference, is 1.15 / 2.14 deg (median / p95) and 6.20 / 7.01 deg off."""
    by_ts = {d["timestamp"]: d for d in iter_gaze_positions(path) if "eye_centers_3d" in d}
    src = ReplaySource(path, TrackerConfig())
    got = []
    for i in range(4000):
        got += src.poll(i / 60)
        if src.exhausted:
            break
    assert src.exhausted and src.stats.garbage == 0 and src.stats.low_confidence > 10
    new, old = [], []
    for r in got:
        if r.kind is not GazeKind.BINOCULAR_3D:
            continue
        d = by_ts[r.sample.timestamp_s]
        new.append(angle_deg(r.sample.gaze_rad, eyes_to_gaze_point(d)))
        p = d["gaze_point_3d"]
        old.append(angle_deg((math.atan2(p[0], p[2]), math.atan2(p[1], p[2])), eyes_to_gaze_point(d)))
    assert len(new) > 200
    assert np.median(new) <= 0.3 and np.percentile(new, 95) <= 1.0
    assert max(new) < 1e-9  # exact: the fixation is Pupil's gaze point, the eye its eyes' midpoint
    assert np.median(old) > 1.0  # what seeing it from the camera's origin cost


@pytest.mark.parametrize("path", EXPORTS, ids=lambda p: p.stem)
def test_2d_and_monocular_from_the_same_rows(path):
    """Each binocular row again as Pupil's 2-D datum (``norm_pos`` only) and as either eye's
    monocular datum (its centre and normal, its gaze point at the previous row's distance, as
    Pupil's monocular mapper does), decoded with the previous row's eyes and fused distance.
    2-D: within 0.02 deg median, 0.15 deg p95 of the binocular direction (the default
    1280x720 intrinsics are these recordings'); monocular: 0.8-1.5 deg median, the angle between
    one eye's ray and the point both eyes fixate (the eyes' own disagreement, not the decoder's)."""
    cfg = TrackerConfig()
    context, last_mm = None, None
    errs = {"2d": [], "eye0": [], "eye1": []}
    for d in iter_gaze_positions(path):
        x = decode_gaze_datum(d, cfg, context)
        if not (x.status is SampleStatus.OK and x.kind is GazeKind.BINOCULAR_3D):
            continue
        truth = eyes_to_gaze_point(d)
        if context is not None:
            flat = decode_gaze_datum({k: d[k] for k in ("timestamp", "confidence", "norm_pos")}, cfg, context)
            assert flat.kind is GazeKind.NORM_POS
            errs["2d"].append(angle_deg(flat.sample.gaze_rad, truth))
            for e in (0, 1):
                c, n = np.asarray(d["eye_centers_3d"][e]), np.asarray(d["gaze_normals_3d"][e])
                mono = {
                    "timestamp": d["timestamp"],
                    "confidence": d["confidence"],
                    "topic": f"gaze.3d.{e}.",
                    "eye_center_3d": c.tolist(),
                    "gaze_normal_3d": n.tolist(),
                    "gaze_point_3d": (c + n * last_mm).tolist(),
                }
                y = decode_gaze_datum(mono, cfg, context)
                assert y.kind is GazeKind.EYE_RAY and y.eye == e
                errs[f"eye{e}"].append(angle_deg(y.sample.gaze_rad, truth))
        context, last_mm = x.context, float(np.linalg.norm(truth))
    assert np.median(errs["2d"]) < 0.02 and np.percentile(errs["2d"], 95) < 0.15
    for e in ("eye0", "eye1"):
        assert 0.5 < np.median(errs[e]) < 1.6
