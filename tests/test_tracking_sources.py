"""Gaze sources: synthetic readings, the Pupil datum decoder, ordering, scripted paths, replay."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from gazelayer.tracking import GazeSample, uncertainty_dpt
from gazelayer.tracking.sources import (
    DecodeConfig,
    Fixation,
    Intake,
    ReplaySource,
    SampleStatus,
    ScriptedPath,
    SyntheticSource,
    decode_gaze_datum,
    encode_gaze_datum,
    read_gaze_positions,
    scene_path,
    synthetic_sample,
)


class TestSyntheticSample:
    def test_deterministic(self):
        a = synthetic_sample((0.1, -0.05), 2.0, 1.0, seed=7, timestamp_s=3.0)
        b = synthetic_sample((0.1, -0.05), 2.0, 1.0, seed=7, timestamp_s=3.0)
        assert a == b and a.timestamp_s == 3.0
        assert synthetic_sample((0.1, -0.05), 2.0, 1.0, seed=8) != a

    def test_error_statistics(self):
        acc = 1.5
        s = [synthetic_sample((0.0, 0.0), 3.0, acc, seed=i) for i in range(4000)]
        ex = np.array([x.gaze_rad[0] for x in s])
        ey = np.array([x.gaze_rad[1] for x in s])
        ev = np.array([x.vergence_dpt for x in s]) - 3.0
        sig = math.radians(acc)
        assert abs(ex.std() / sig - 1) < 0.05 and abs(ey.std() / sig - 1) < 0.05
        assert abs(ex.mean()) < 4 * sig / math.sqrt(4000)
        assert abs(ev.std() / uncertainty_dpt(acc) - 1) < 0.05

    def test_vergence_clipped_at_infinity(self):
        s = [synthetic_sample((0.0, 0.0), 0.0, 3.0, seed=i) for i in range(50)]
        assert all(x.vergence_dpt >= 0 for x in s) and any(x.vergence_dpt == 0 for x in s)

    @pytest.mark.parametrize(
        "kw",
        [
            dict(accuracy_deg=0.0),
            dict(accuracy_deg=float("nan")),
            dict(true_focus_dpt=-1.0),
            dict(true_gaze_rad=(0.0,)),
            dict(true_gaze_rad=(float("inf"), 0.0)),
            dict(confidence=1.5),
        ],
    )
    def test_invalid(self, kw):
        args = dict(true_gaze_rad=(0.0, 0.0), true_focus_dpt=1.0, accuracy_deg=1.0)
        args.update(kw)
        with pytest.raises(ValueError):
            synthetic_sample(**args)


class TestDecode:
    @pytest.mark.parametrize("integer_keys", [False, True])
    def test_round_trip(self, integer_keys):
        s = GazeSample(12.5, 4.0, (0.3, -0.2), 0.95)
        d = decode_gaze_datum(encode_gaze_datum(s, integer_keys=integer_keys))
        assert d.status is SampleStatus.OK
        assert d.sample.vergence_dpt == pytest.approx(4.0, rel=1e-12)
        assert d.sample.gaze_rad == pytest.approx((0.3, -0.2), abs=1e-12)
        assert d.sample.timestamp_s == 12.5 and d.sample.confidence == 0.95

    def test_vergence_is_distance_from_mean_eye_centre(self):
        datum = {
            "timestamp": 1.0,
            "confidence": 1.0,
            "norm_pos": [0.5, 0.5],
            "gaze_point_3d": [30.0, 40.0, 480.0],
            "eye_centers_3d": {"0": [20.0, 0.0, -20.0], "1": [-40.0, 0.0, -20.0]},
            "gaze_normals_3d": {"0": [0, 0, 1], "1": [0, 0, 1]},
        }
        d = decode_gaze_datum(datum)
        ray = np.array([40.0, 40.0, 500.0])
        assert d.sample.vergence_dpt == pytest.approx(1000 / np.linalg.norm(ray))
        assert d.sample.gaze_rad == pytest.approx((math.atan2(40, 500), math.atan2(40, 500)))

    def test_monocular_uses_norm_pos(self):
        fov = math.radians(40)
        d = decode_gaze_datum(
            {"timestamp": 0.0, "confidence": 0.9, "norm_pos": [0.75, 0.25]}, DecodeConfig(fov_rad=fov)
        )
        assert d.status is SampleStatus.MONOCULAR and d.sample.vergence_dpt is None
        assert d.sample.gaze_rad == pytest.approx((0.25 * fov, 0.25 * fov))  # y down

    def test_absurd_vergence_falls_back_to_normals(self):
        datum = encode_gaze_datum(GazeSample(0.0, 2.0, (0.1, 0.0), 1.0))
        datum["gaze_point_3d"] = [0.0, 0.0, 5.0]  # 200 dpt
        d = decode_gaze_datum(datum)
        assert d.status is SampleStatus.MONOCULAR and d.sample.vergence_dpt is None
        assert d.sample.gaze_rad[0] == pytest.approx(0.1, abs=0.01)

    def test_low_confidence(self):
        datum = encode_gaze_datum(GazeSample(0.0, 2.0, (0.0, 0.0), 0.3))
        assert decode_gaze_datum(datum).status is SampleStatus.LOW_CONFIDENCE

    @pytest.mark.parametrize(
        "datum",
        [
            None,
            [1, 2],
            b"\x00",
            {},
            {"timestamp": 1.0},
            {"timestamp": "x", "confidence": 1.0, "norm_pos": [0.5, 0.5]},
            {"timestamp": float("nan"), "confidence": 1.0, "norm_pos": [0.5, 0.5]},
            {"timestamp": 1.0, "confidence": 2.0, "norm_pos": [0.5, 0.5]},
            {"timestamp": 1.0, "confidence": 1.0, "norm_pos": [0.5]},
            {"timestamp": 1.0, "confidence": 1.0, "norm_pos": [9.0, 0.5]},
            {"timestamp": 1.0, "confidence": 1.0, "norm_pos": "middle"},
            {"timestamp": True, "confidence": 1.0, "norm_pos": [0.5, 0.5]},
        ],
    )
    def test_garbage(self, datum):
        d = decode_gaze_datum(datum)
        assert d.status is SampleStatus.GARBAGE and d.sample is None and d.reason


class TestIntake:
    def test_out_of_order_dropped_and_restart_accepted(self):
        intake = Intake(DecodeConfig(restart_jump_s=1.0))
        mk = lambda t: encode_gaze_datum(GazeSample(t, 1.0, (0.0, 0.0), 1.0))  # noqa: E731
        got = [intake.take(mk(t), t) for t in (10.0, 10.1, 10.05, 10.1, 10.2, 2.0, 2.1)]
        assert [g is not None for g in got] == [True, True, False, False, True, True, True]
        st = intake.stats
        assert (st.received, st.accepted, st.out_of_order, st.restarts) == (7, 5, 2, 1)
        assert st.dropped == 2

    def test_counts(self):
        intake = Intake()
        intake.take({"junk": 1}, 0.0)
        intake.take(encode_gaze_datum(GazeSample(1.0, 1.0, (0.0, 0.0), 0.1)), 0.0)
        intake.take({"timestamp": 2.0, "confidence": 1.0, "norm_pos": [0.5, 0.5]}, 0.0)
        st = intake.stats
        assert (st.garbage, st.low_confidence, st.accepted, st.monocular) == (1, 1, 1, 1)

    def test_invalid_config(self):
        with pytest.raises(ValueError, match="config"):
            Intake(config="fast")
        with pytest.raises(ValueError, match="min_confidence"):
            DecodeConfig(min_confidence=2.0)


class TestScriptedPath:
    def test_fixations_and_saccades(self):
        p = ScriptedPath(
            (Fixation((0.0, 0.0), 1.0, 0.5), Fixation((0.2, 0.1), 3.0, 0.5)), saccade_s=0.04, vergence_s=0.3
        )
        assert p.at(0.3) == ((0.0, 0.0), 1.0)
        g, f = p.at(0.52)  # halfway through the saccade
        assert g == pytest.approx((0.1, 0.05)) and 1.0 < f < 2.0
        assert p.at(0.9) == ((0.2, 0.1), 3.0)
        g, f = p.at(1.3)  # looped back to the first fixation
        assert g == pytest.approx((0.0, 0.0)) and f == pytest.approx(1.0)
        assert p.period_s == 1.0

    def test_no_loop_holds_last(self):
        p = ScriptedPath((Fixation((0.0, 0.0), 1.0, 0.5), Fixation((0.2, 0.1), 3.0, 0.5)), loop=False)
        assert p.at(10.0) == ((0.2, 0.1), 3.0)

    def test_scene_path_looks_at_scene_depths(self):
        depth = np.tile(np.linspace(0.5, 3.0, 20), (20, 1))
        fov = 0.2
        p = scene_path(depth, fov, n_fixations=5, seed=3, margin=0.0)
        for f in p.fixations:
            j = int((f.gaze_rad[0] / fov + 0.5) * 20)
            assert f.focus_dpt == pytest.approx(depth[0, j])

    def test_invalid(self):
        with pytest.raises(ValueError):
            ScriptedPath(())
        with pytest.raises(ValueError):
            Fixation((0.0, 0.0), -1.0, 1.0)
        with pytest.raises(ValueError):
            scene_path(np.full((4, 4), np.nan), 0.1)


class TestSyntheticSource:
    def _path(self):
        return ScriptedPath((Fixation((0.0, 0.0), 1.0, 0.5), Fixation((0.05, 0.0), 2.0, 0.5)))

    def test_rates_and_determinism(self):
        def run():
            s = SyntheticSource(
                self._path(), 0.5, 200.0, drop_rate=0.1, garbage_rate=0.02, reorder_rate=0.02, seed=4
            )
            out = []
            for i in range(600):
                out.extend(s.poll(i / 60))
            return s, out

        s, out = run()
        ticks = int(599 / 60 * 200) + 1
        st = s.stats
        assert st.lost + st.received == ticks
        assert abs(st.lost / ticks - 0.1) < 0.02 and abs(st.garbage / ticks - 0.02) < 0.01
        assert st.out_of_order > 0 and st.accepted == len(out)
        assert all(b.sample.timestamp_s > a.sample.timestamp_s for a, b in zip(out, out[1:]))
        s2, out2 = run()
        assert [r.sample for r in out2] == [r.sample for r in out]

    def test_follows_truth(self):
        s = SyntheticSource(self._path(), 0.2, seed=1)
        s.poll(0.0)  # the source's time starts at its first poll
        r = s.poll(0.4)
        v = np.median([x.sample.vergence_dpt for x in r])
        assert v == pytest.approx(1.0, abs=0.05)
        r = s.poll(0.95)
        assert np.median([x.sample.vergence_dpt for x in r[-20:]]) == pytest.approx(2.0, abs=0.1)

    def test_backlog_bounded(self):
        s = SyntheticSource(self._path(), 0.5, 200.0, max_backlog_s=0.5)
        s.poll(0.0)
        out = s.poll(100.0)
        assert len(out) <= 101 and s.stats.lost > 19000

    def test_invalid(self):
        with pytest.raises(ValueError, match="drop_rate"):
            SyntheticSource(self._path(), 1.0, drop_rate=1.5)
        with pytest.raises(ValueError, match="path"):
            SyntheticSource("path", 1.0)


HEADER = [
    "gaze_timestamp",
    "world_index",
    "confidence",
    "norm_pos_x",
    "norm_pos_y",
    "base_data",
    "gaze_point_3d_x",
    "gaze_point_3d_y",
    "gaze_point_3d_z",
    "eye_center0_3d_x",
    "eye_center0_3d_y",
    "eye_center0_3d_z",
    "gaze_normal0_x",
    "gaze_normal0_y",
    "gaze_normal0_z",
    "eye_center1_3d_x",
    "eye_center1_3d_y",
    "eye_center1_3d_z",
    "gaze_normal1_x",
    "gaze_normal1_y",
    "gaze_normal1_z",
]


def write_csv(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HEADER)
        for r in rows:
            w.writerow(r)


def binocular_row(ts, point, conf=0.99):
    c0, c1 = (31.5, 0.0, 0.0), (-31.5, 0.0, 0.0)
    n0 = np.subtract(point, c0) / np.linalg.norm(np.subtract(point, c0))
    n1 = np.subtract(point, c1) / np.linalg.norm(np.subtract(point, c1))
    return [ts, 3, conf, 0.5, 0.5, f"{ts}-0 {ts}-1", *point, *c0, *n0, *c1, *n1]


def monocular_row(ts, nx, ny):
    return [ts, 4, 0.9, nx, ny, f"{ts}-0", 10, 20, 500, 31.5, 0, 0, 0, 0, 1, "", "", "", "", "", ""]


@pytest.fixture
def player_csv(tmp_path):
    p = tmp_path / "gaze_positions.csv"
    write_csv(
        p,
        [
            binocular_row(100.00, (0.0, 0.0, 500.0)),
            binocular_row(100.01, (0.0, 0.0, 250.0)),
            binocular_row(100.02, (120.0, -50.0, 1000.0)),
            monocular_row(100.03, 0.6, 0.4),
            binocular_row(100.04, (0.0, 0.0, 400.0), conf=0.2),
            binocular_row(100.025, (0.0, 0.0, 400.0)),
        ],
    )
    return p


class TestReplay:
    def test_expected_vergence(self, player_csv):
        d = read_gaze_positions(player_csv)
        assert [x.status for x in d] == [SampleStatus.OK] * 3 + [
            SampleStatus.MONOCULAR,
            SampleStatus.LOW_CONFIDENCE,
            SampleStatus.OK,
        ]
        assert d[0].sample.vergence_dpt == pytest.approx(2.0)
        assert d[1].sample.vergence_dpt == pytest.approx(4.0)
        assert d[2].sample.vergence_dpt == pytest.approx(1000 / math.sqrt(120**2 + 50**2 + 1000**2))
        assert d[2].sample.gaze_rad == pytest.approx((math.atan2(120, 1000), math.atan2(-50, 1000)))
        assert d[3].sample.vergence_dpt is None

    def test_replay_timing_and_order(self, player_csv):
        src = ReplaySource(player_csv)
        assert len(src.poll(5.0)) == 1  # first row arrives at the first poll
        got = src.poll(5.025)
        assert len(got) == 2
        assert got[0].sample.vergence_dpt == pytest.approx(4.0)
        assert got[1].sample.vergence_dpt == pytest.approx(1000 / math.sqrt(120**2 + 50**2 + 1000**2))
        assert got[1].received_s == pytest.approx(5.02)
        rest = src.poll(6.0)
        assert len(rest) == 1 and rest[0].sample.vergence_dpt is None
        st = src.stats
        assert (st.received, st.low_confidence, st.out_of_order) == (6, 1, 1) and src.exhausted

    def test_missing_columns(self, tmp_path):
        p = tmp_path / "bad.csv"
        p.write_text("a,b\n1,2\n")
        with pytest.raises(ValueError, match="missing columns"):
            read_gaze_positions(p)
        with pytest.raises(ValueError, match="missing columns"):
            ReplaySource(p)
        with pytest.raises(FileNotFoundError):
            ReplaySource(tmp_path / "none.csv")
