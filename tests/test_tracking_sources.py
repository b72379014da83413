"""Gaze sources: synthetic readings, the Pupil datum decoder, ordering, scripted paths, replay."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from gazelayer.tracking import GazeSample, uncertainty_dpt
from gazelayer.tracking.camera import rotation_matrix
from gazelayer.tracking.config import DisplayEye
from gazelayer.tracking.replay import GAZE_POSITIONS_COLUMNS
from gazelayer.tracking.sources import (
    Fixation,
    GazeKind,
    GazeWindow,
    Intake,
    Received,
    ReplaySource,
    SampleStatus,
    ScriptedPath,
    SyntheticSource,
    TrackerConfig,
    WorldCamera,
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
        assert d.status is SampleStatus.OK and d.kind is GazeKind.BINOCULAR_3D and d.eye is None
        assert d.sample.vergence_dpt == pytest.approx(4.0, rel=1e-12)
        assert d.sample.gaze_rad == pytest.approx((0.3, -0.2), abs=1e-12)
        assert d.sample.timestamp_s == 12.5 and d.sample.confidence == 0.95

    def test_vergence_and_direction_from_the_eyes(self):
        """Vergence: distance of the gaze point from the eyes' midpoint; direction: of the gaze
        point from the display's eye (default: that midpoint; or either eye)."""
        datum = {
            "timestamp": 1.0,
            "confidence": 1.0,
            "norm_pos": [0.5, 0.5],
            "gaze_point_3d": [30.0, 40.0, 480.0],
            "eye_centers_3d": {"0": [20.0, 0.0, -20.0], "1": [-40.0, 0.0, -20.0]},
            "gaze_normals_3d": {"0": [0, 0, 1], "1": [0, 0, 1]},
        }
        d = decode_gaze_datum(datum)
        assert d.sample.vergence_dpt == pytest.approx(1000 / np.linalg.norm([40.0, 40.0, 500.0]))
        assert d.sample.gaze_rad == pytest.approx((math.atan2(40, 500), math.atan2(40, 500)), abs=1e-12)
        for eye, (x, z) in ((DisplayEye.RIGHT, (10, 500)), (DisplayEye.LEFT, (70, 500))):
            d = decode_gaze_datum(datum, TrackerConfig(eye=eye))
            assert d.sample.vergence_dpt == pytest.approx(1000 / np.linalg.norm([40.0, 40.0, 500.0]))
            assert d.sample.gaze_rad == pytest.approx((math.atan2(x, z), math.atan2(40, z)), abs=1e-12)

    def test_rotation_of_the_world_camera(self):
        """A camera pitched up by 5 deg relative to the display (rotation vector (+5 deg, 0, 0):
        z turns towards -y): a point straight ahead of the camera lies 5 deg up (y negative) in
        the headset frame."""
        cfg = TrackerConfig(rotation=rotation_matrix([5.0, 0.0, 0.0]))
        datum = encode_gaze_datum(GazeSample(0.0, 2.0, (0.0, 0.0), 1.0))  # straight ahead of the camera
        d = decode_gaze_datum(datum, cfg)
        assert d.sample.gaze_rad == pytest.approx((0.0, math.radians(-5.0)), abs=1e-12)
        # and the encoder inverts it
        back = decode_gaze_datum(encode_gaze_datum(d.sample, cfg), cfg)
        assert back.sample.gaze_rad == pytest.approx(d.sample.gaze_rad, abs=1e-12)

    def test_norm_pos_through_a_pinhole_camera(self):
        """2-D gaze: pixel (x W, (1 - y) H), then the pinhole's closed form atan((u - cx) / fx)."""
        cam = WorldCamera((1000, 500), ((800.0, 0, 510.0), (0, 780.0, 240.0), (0, 0, 1)), (0.0,) * 5)
        cfg = TrackerConfig(camera=cam)
        d = decode_gaze_datum({"timestamp": 0.0, "confidence": 0.9, "norm_pos": [0.75, 0.25]}, cfg)
        assert d.status is SampleStatus.OK and d.kind is GazeKind.NORM_POS and d.sample.vergence_dpt is None
        assert d.sample.gaze_rad == pytest.approx(
            (math.atan((750 - 510) / 800), math.atan((375 - 240) / 780)), abs=1e-12
        )  # y down

    def test_norm_pos_needs_no_display_field(self):
        """The default camera: the image centre is near the optical axis whatever the display."""
        d = decode_gaze_datum({"timestamp": 0.0, "confidence": 0.9, "norm_pos": [0.5, 0.5]})
        cx, cy = 659.9293047259697, 373.0776462356668
        assert abs(d.sample.gaze_rad[0] - math.atan((640 - cx) / 829.35)) < 2e-4
        assert abs(d.sample.gaze_rad[1] - math.atan((360 - cy) / 799.57)) < 2e-4

    def test_monocular_eye_ray(self):
        c, n = np.array([-30.0, 10.0, -20.0]), np.array([0.1, -0.05, 1.0])
        n /= np.linalg.norm(n)
        datum = {
            "topic": "gaze.3d.1.",
            "timestamp": 3.0,
            "confidence": 0.97,
            "norm_pos": [0.1, 0.9],  # ignored: the ray is richer
            "eye_center_3d": c.tolist(),
            "gaze_normal_3d": (2 * n).tolist(),  # not unit: normalised
            "gaze_point_3d": (c + 700.0 * n).tolist(),
        }
        d = decode_gaze_datum(datum)
        assert d.status is SampleStatus.OK and d.kind is GazeKind.EYE_RAY and d.eye == 1
        assert d.sample.vergence_dpt is None

        def on_ray_at(dist):  # the point of the ray ``dist`` from the display's eye (the origin)
            b = float(n @ c)
            return c + n * (-b + math.sqrt(b * b - c @ c + dist * dist))

        p = on_ray_at(700.0)  # the datum's own (Pupil's last binocular) distance
        assert np.linalg.norm(p) == pytest.approx(700.0)
        assert d.sample.gaze_rad == pytest.approx((math.atan2(p[0], p[2]), math.atan2(p[1], p[2])), abs=1e-12)
        d = decode_gaze_datum(datum, TrackerConfig(eye=DisplayEye.LEFT))  # the display's own eye
        assert d.sample.gaze_rad == pytest.approx((math.atan2(n[0], n[2]), math.atan2(n[1], n[2])), abs=1e-12)
        del datum["gaze_point_3d"]  # no distance of its own: the configured one
        d = decode_gaze_datum(datum, TrackerConfig(monocular_distance_mm=300.0))
        p = on_ray_at(300.0)
        assert d.sample.gaze_rad == pytest.approx((math.atan2(p[0], p[2]), math.atan2(p[1], p[2])), abs=1e-12)

    def test_eye_from_base_data(self):
        datum = {"timestamp": 0.0, "confidence": 0.9, "norm_pos": [0.5, 0.5], "base_data": [{"id": 0}]}
        assert decode_gaze_datum(datum).eye == 0
        datum["base_data"] = [{"id": 0}, {"id": 1}]
        assert decode_gaze_datum(datum).eye is None

    def test_absurd_vergence_falls_back_to_the_eye_rays(self):
        datum = encode_gaze_datum(GazeSample(0.0, 2.0, (0.1, 0.0), 1.0))
        datum["gaze_point_3d"] = [0.0, 0.0, 5.0]  # 200 dpt
        d = decode_gaze_datum(datum)
        assert d.status is SampleStatus.OK and d.kind is GazeKind.EYE_RAY and d.sample.vergence_dpt is None
        assert d.sample.gaze_rad[0] == pytest.approx(0.1, abs=0.01) and "binocular_3d" in d.reason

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
            {"timestamp": 1.0, "confidence": 1.0, "eye_center_3d": [0, 0, 0], "gaze_normal_3d": [0, 0, -1]},
            {"timestamp": 1.0, "confidence": 1.0, "norm_pos": [-0.45, -0.45]},  # beyond the lens model
        ],
    )
    def test_garbage(self, datum):
        d = decode_gaze_datum(datum)
        assert d.status is SampleStatus.GARBAGE and d.sample is None and d.reason


def _datum(ts, conf=1.0, verg=1.0):
    return encode_gaze_datum(GazeSample(ts, verg, (0.0, 0.0), conf))


class TestIntake:
    def test_reordering_buffer(self):
        intake = Intake(TrackerConfig(reorder_s=0.08, restart_jump_s=1.0))
        intake.take(_datum(10.00), 0.00)
        intake.take(_datum(10.02), 0.01)
        intake.take(_datum(10.01), 0.02)  # arrives after a newer one
        assert intake.release(0.05) == []  # nothing has waited 80 ms
        assert [r.sample.timestamp_s for r in intake.release(0.085)] == [10.00]
        # 10.02 (arrived 0.01) has waited, and takes the older 10.01 with it
        assert [r.sample.timestamp_s for r in intake.release(0.10)] == [10.01, 10.02]
        assert intake.take(_datum(10.015), 0.11).status is SampleStatus.LATE
        assert intake.take(_datum(2.0), 0.12).status is SampleStatus.OK  # a restart, not late
        assert [r.sample.timestamp_s for r in intake.release(1.0)] == [2.0]
        st = intake.stats
        assert (st.received, st.accepted, st.late, st.reordered, st.restarts, st.dropped) == (
            5,
            4,
            1,
            1,
            1,
            1,
        )
        assert [d.decoded.status for d in intake.log][-2:] == [SampleStatus.LATE, SampleStatus.OK]

    def test_no_buffer(self):
        intake = Intake(TrackerConfig(reorder_s=0.0))
        intake.take(_datum(1.0), 0.0)
        assert len(intake.release(0.0)) == 1
        assert intake.take(_datum(0.99), 0.0).status is SampleStatus.LATE

    def test_tracker_delay_from_the_clock_offset(self):
        intake = Intake(TrackerConfig(reorder_s=0.0))
        intake.take(_datum(1000.0), 5.03, clock_offset_s=995.0)  # tracker clock = runtime + 995 s
        (r,) = intake.release(5.03)
        assert r.tracker_delay_s == pytest.approx(0.03) and r.kind is GazeKind.BINOCULAR_3D

    def test_restart_flushes_the_buffer(self):
        intake = Intake(TrackerConfig(reorder_s=0.5))
        intake.take(_datum(100.0), 0.0)
        intake.take(_datum(3.0), 0.01)  # the tracker restarted: the old sample leaves at once
        assert [r.sample.timestamp_s for r in intake.release(0.02)] == [100.0]
        assert intake.stats.restarts == 1 and intake.buffered == 1

    def test_counts(self):
        intake = Intake()
        intake.take({"junk": 1}, 0.0)
        intake.take(encode_gaze_datum(GazeSample(1.0, 1.0, (0.0, 0.0), 0.1)), 0.0)
        intake.take({"timestamp": 2.0, "confidence": 1.0, "norm_pos": [0.5, 0.5]}, 0.0)
        intake.release(1.0)
        st = intake.stats
        assert (st.garbage, st.low_confidence, st.accepted, st.without_vergence) == (1, 1, 1, 1)

    def test_invalid_config(self):
        with pytest.raises(ValueError, match="config"):
            Intake(config="fast")
        with pytest.raises(ValueError, match="min_confidence"):
            TrackerConfig(min_confidence=2.0)
        with pytest.raises(ValueError, match="reorder_s"):
            TrackerConfig(reorder_s=-0.1)
        with pytest.raises(ValueError, match="rotation"):
            TrackerConfig(rotation=((1, 0, 0), (0, 1, 0), (0, 0, -1)))


def _received(ts, kind=GazeKind.BINOCULAR_3D, verg=2.0, gaze=(0.0, 0.0), arrived=None):
    verg = verg if kind is GazeKind.BINOCULAR_3D else None
    return Received(GazeSample(ts, verg, gaze, 1.0), ts if arrived is None else arrived, kind)


class TestGazeWindow:
    def test_monocular_data_gives_gaze_only(self):
        w = GazeWindow(smoothing_s=0.02, vergence_fresh_s=0.1, stale_s=0.25)
        for i in range(10):
            w.push(_received(i * 0.005, verg=2.0))
        assert w.reading(0.05).vergence_dpt == 2.0
        for i in range(10, 40):  # monocular from 50 ms on, looking elsewhere
            w.push(_received(i * 0.005, GazeKind.EYE_RAY, gaze=(0.01, 0.0)))
        r = w.reading(0.2)
        assert r.vergence_dpt is None and r.binocular == 0 and r.gaze_rad == (0.01, 0.0)
        w.push(_received(0.2, verg=1.0))  # binocular again: vergence at once
        assert w.reading(0.2).vergence_dpt == 1.0
        assert w.reading(0.2 + 0.26) is None  # nothing arrived for stale_s

    def test_one_odd_sample_changes_nothing(self):
        w = GazeWindow(smoothing_s=0.02)
        for i in range(10):
            w.push(_received(i * 0.005))
        w.push(_received(0.05, GazeKind.NORM_POS, gaze=(0.2, 0.0)))
        r = w.reading(0.05)
        assert r.vergence_dpt == 2.0 and r.gaze_rad == (0.0, 0.0)  # the median ignores one outlier

    def test_restart_clears(self):
        w = GazeWindow()
        w.push(_received(100.0, verg=3.0))
        w.push(_received(1.0, verg=1.0, arrived=100.01))
        assert w.reading(100.01).vergence_dpt == 1.0 and w.restarts == 1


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
        # 10 ms back: the first one is late and raises the adaptive delay to 15 ms once, (almost)
        # all the rest are put back in order
        assert st.reordered > 30 and st.reorder_growths == 1 and st.late <= 2 and st.accepted == len(out)
        assert s.intake.reorder_s == pytest.approx(0.015)
        assert all(b.sample.timestamp_s >= a.sample.timestamp_s for a, b in zip(out, out[1:]))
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


HEADER = list(GAZE_POSITIONS_COLUMNS)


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


def monocular_row(ts, nx, ny, eye=0):
    ray = [31.5 - 63 * eye, 0, 0, 0, 0, 1]
    blank = [""] * 6
    return [ts, 4, 0.9, nx, ny, f"{ts}-{eye}", 10, 20, 500, *(ray + blank if eye == 0 else blank + ray)]


def norm_pos_row(ts, nx, ny, base="", conf=0.9):
    return [ts, 5, conf, nx, ny, base, *[""] * 15]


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
            monocular_row(100.05, 0.6, 0.4, eye=1),
            norm_pos_row(100.06, 0.55, 0.45, base="100.06-1"),
            norm_pos_row(100.07, 0.55, 0.45, conf=""),  # empty confidence cell
            norm_pos_row(100.08, "n/a", 0.45),  # unreadable cell
        ],
    )
    return p


class TestReplay:
    def test_every_row_kind(self, player_csv):
        d = read_gaze_positions(player_csv)
        ok, low, bad = SampleStatus.OK, SampleStatus.LOW_CONFIDENCE, SampleStatus.GARBAGE
        assert [x.status for x in d] == [ok, ok, ok, ok, low, ok, ok, ok, bad, bad]
        b3, ray, npos = GazeKind.BINOCULAR_3D, GazeKind.EYE_RAY, GazeKind.NORM_POS
        assert [(x.kind, x.eye) for x in d[:8]] == [
            (b3, None), (b3, None), (b3, None), (ray, 0), (b3, None), (b3, None), (ray, 1), (npos, 1)
        ]  # fmt: skip
        assert "confidence" in d[8].reason and "norm_pos" in d[9].reason
        # eye 0's ray from (31.5, 0, 0) along z, at the fused distance of the last binocular row
        # before it (|(120, -50, 1000)| from the eyes' midpoint, the origin), seen from there
        fused = math.hypot(120, 50, 1000)
        t = math.sqrt(fused**2 - 31.5**2)
        assert d[3].sample.gaze_rad == pytest.approx((math.atan2(31.5, t), 0.0), abs=1e-12)
        t1 = math.sqrt(400.0**2 - 31.5**2)  # after the row at 400 mm
        assert d[6].sample.gaze_rad == pytest.approx((math.atan2(-31.5, t1), 0.0), abs=1e-12)
        assert d[0].sample.vergence_dpt == pytest.approx(2.0)
        assert d[1].sample.vergence_dpt == pytest.approx(4.0)
        assert d[2].sample.vergence_dpt == pytest.approx(1000 / math.sqrt(120**2 + 50**2 + 1000**2))
        assert d[2].sample.gaze_rad == pytest.approx((math.atan2(120, 1000), math.atan2(-50, 1000)))
        assert d[3].sample.vergence_dpt is None and d[7].sample.vergence_dpt is None

    def test_replay_timing_and_order(self, player_csv):
        src = ReplaySource(player_csv, TrackerConfig(reorder_s=0.0))
        assert len(src.poll(5.0)) == 1  # first row arrives at the first poll
        got = src.poll(5.025)
        assert len(got) == 2
        assert got[0].sample.vergence_dpt == pytest.approx(4.0)
        assert got[1].sample.vergence_dpt == pytest.approx(1000 / math.sqrt(120**2 + 50**2 + 1000**2))
        assert got[1].received_s == pytest.approx(5.02)
        assert len(src.poll(5.035)) == 1  # the monocular row; 100.025 then arrives with 100.04: late
        rest = src.poll(6.0)
        assert [r.kind for r in rest] == [GazeKind.EYE_RAY, GazeKind.NORM_POS]
        st = src.stats
        assert (st.received, st.low_confidence, st.late, st.garbage) == (10, 1, 1, 2) and src.exhausted

    def test_reordering_buffer_rescues_the_late_row(self, player_csv):
        src = ReplaySource(player_csv, TrackerConfig(reorder_s=0.08))  # a fixed 80 ms buffer
        got = []
        for i in range(20):
            got += src.poll(5.0 + i * 0.01)
        ts = [r.sample.timestamp_s for r in got]
        assert ts == sorted(ts) and 100.025 in ts and src.stats.reordered == 1 and src.stats.late == 0

    def test_pre_v1_11_layout(self, tmp_path, player_csv):
        """Before Pupil v1.11 the columns were ``timestamp, index`` and a monocular datum's centre
        and normal sat in the eye-0 columns whatever its eye (the eye is in ``base_data``)."""
        rows = list(csv.reader(open(player_csv)))
        rows[0][:2] = ["timestamp", "index"]
        eye1 = rows[7]  # the eye-1 row: move its ray into the eye-0 columns
        eye1[9:15], eye1[15:21] = eye1[15:21], [""] * 6
        old = tmp_path / "old.csv"
        with open(old, "w", newline="") as f:
            csv.writer(f).writerows(rows)
        new_d, old_d = read_gaze_positions(player_csv), read_gaze_positions(old)
        assert [(d.status, d.kind, d.eye, d.sample) for d in old_d] == [
            (d.status, d.kind, d.eye, d.sample) for d in new_d
        ]
        assert ReplaySource(old).legacy and not ReplaySource(player_csv).legacy

    def test_missing_columns(self, tmp_path):
        p = tmp_path / "bad.csv"
        p.write_text("a,b\n1,2\n")
        with pytest.raises(ValueError, match="gaze_timestamp"):
            read_gaze_positions(p)
        p.write_text("gaze_timestamp,norm_pos_x\n1,2\n")
        with pytest.raises(ValueError, match="missing columns"):
            ReplaySource(p)
        with pytest.raises(FileNotFoundError):
            ReplaySource(tmp_path / "none.csv")
