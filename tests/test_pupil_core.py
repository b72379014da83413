"""Pupil Core's network API against loopback stand-ins for Pupil Capture (127.0.0.1 only).

The real-time tests check the connection (both map-key styles, never blocking, reconnection,
garbage, time sync, ``gazelayer run``). The lockstep tests run the frame loop on a virtual clock
against a modelled Pupil Capture stream (:func:`pupil_fakes.pupil_stream`), over real sockets:
binocular gaze, one eye below 0.6 for 2.5 s, both eyes low, out-of-order arrivals, malformed
datums, a restart -- and compare the replay of a ``gaze_positions.csv`` with the live decisions.
"""

from __future__ import annotations

import csv
import json
import math
import threading
import time
from types import SimpleNamespace

import msgpack
import numpy as np
import pytest
import torch
import zmq

from gazelayer.focus import FocusSource, estimate_focus, scene_range_estimate
from gazelayer.hardware import DriveSpec, SimulatedDrive, VirtualClock
from gazelayer.optics import prototype
from gazelayer.runtime import Patterns, Runtime, RuntimeConfig
from gazelayer.scene import builtin
from gazelayer.tracking import GazeSample
from gazelayer.tracking.pupil_core import ConnectionState, PupilCoreSource, parse_address
from gazelayer.tracking.replay import GAZE_POSITIONS_COLUMNS
from gazelayer.tracking.sources import (
    GazeKind,
    Intake,
    ReplaySource,
    SampleStatus,
    TrackerConfig,
    decode_gaze_datum,
    encode_gaze_datum,
)
from pupil_fakes import (
    LOOPBACK,
    PUPIL_EYES_MM,
    FakePupilCapture,
    LockstepPupil,
    LockstepSource,
    pupil_stream,
)


@pytest.fixture
def fake_pupil():
    state = {"gaze": ((0.0, 0.0), 2.0)}
    fake = FakePupilCapture(lambda: state["gaze"])
    fake.state = state
    yield fake
    fake.close()


def poll_for(src, seconds, until=None):
    out = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        out.extend(src.poll(time.monotonic()))
        if until is not None and until(out):
            break
        time.sleep(0.005)
    return out


class TestParseAddress:
    def test_forms(self):
        assert parse_address("tcp://127.0.0.1:50020") == ("127.0.0.1", 50020)
        assert parse_address("pupil://localhost:1234") == ("localhost", 1234)
        for bad in ("127.0.0.1", "tcp://host:0", "tcp://host:99999", "http://x:1/y"):
            with pytest.raises(ValueError):
                parse_address(bad)


class TestPupilCoreSource:
    def test_receives_both_key_styles(self, fake_pupil):
        src = PupilCoreSource(f"{LOOPBACK}:{fake_pupil.remote_port}")
        try:
            got = poll_for(src, 5.0, until=lambda o: len(o) >= 40)
        finally:
            src.close()
        assert len(got) >= 40 and src.state is ConnectionState.IDLE
        assert src.stats.garbage == 0 and src.stats.received >= 40
        assert all(r.sample.vergence_dpt == pytest.approx(2.0) for r in got)
        assert all(b.sample.timestamp_s > a.sample.timestamp_s for a, b in zip(got, got[1:]))

    def test_time_sync(self, fake_pupil):
        """The offset to Pupil's clock from Pupil Remote's ``t``: wrong by at most half the kept
        round trip; each sample's tracker delay follows."""
        src = PupilCoreSource(f"{LOOPBACK}:{fake_pupil.remote_port}")
        try:
            got = poll_for(src, 5.0, until=lambda o: src.clock_offset_s is not None and len(o) >= 20)
        finally:
            src.close()
        assert src.syncs >= 1 and src.sync_rtt_s is not None
        assert abs(src.clock_offset_s - fake_pupil.clock_offset_s) <= src.sync_rtt_s / 2 + 1e-6
        delays = [r.tracker_delay_s for r in got if r.tracker_delay_s is not None]
        # 10 ms before sending plus our polling (the exact split is checked in lockstep below)
        assert delays and all(0.005 < d < 1.0 for d in delays)

    def test_never_blocks_without_pupil(self):
        ctx = zmq.Context()
        rep = ctx.socket(zmq.REP)  # bound but never answering: a hung Pupil Remote
        port = rep.bind_to_random_port(LOOPBACK)
        src = PupilCoreSource(f"{LOOPBACK}:{port}", request_timeout_s=0.05, retry_s=0.05, context=ctx)
        try:
            worst = 0.0
            t_end = time.monotonic() + 0.5
            while time.monotonic() < t_end:
                t0 = time.perf_counter()
                assert src.poll(time.monotonic()) == []
                worst = max(worst, time.perf_counter() - t0)
                time.sleep(0.005)
            assert worst < 0.01 and src.sub_port is None
        finally:
            src.close()
            rep.close(linger=0)
            ctx.term()

    def test_reconnects_after_restart(self, fake_pupil):
        src = PupilCoreSource(f"{LOOPBACK}:{fake_pupil.remote_port}", reconnect_after_s=0.2, retry_s=0.05)
        try:
            assert poll_for(src, 5.0, until=lambda o: len(o) >= 10 and src.clock_offset_s is not None)
            first_port, first_syncs = src.sub_port, src.syncs
            fake_pupil.restart()  # the old publisher is gone before the new vergence is sent
            fake_pupil.state["gaze"] = ((0.0, 0.0), 3.0)
            got = poll_for(
                src,
                5.0,
                until=lambda o: (
                    any(r.sample.vergence_dpt == pytest.approx(3.0) for r in o) and src.syncs > first_syncs
                ),
            )
        finally:
            src.close()
        assert src.sub_port == fake_pupil.pub_port != first_port and src.connections == 2
        assert any(r.sample.vergence_dpt == pytest.approx(3.0) for r in got)
        assert src.stats.restarts >= 1  # ordering restarted with Pupil's clock
        # synchronised again with the restarted clock
        assert abs(src.clock_offset_s - fake_pupil.clock_offset_s) <= src.sync_rtt_s / 2 + 1e-6

    def test_garbage_payload_counted(self, fake_pupil):
        src = PupilCoreSource(f"{LOOPBACK}:{fake_pupil.remote_port}")
        try:
            poll_for(src, 5.0, until=lambda o: len(o) >= 5)
            ctx = zmq.Context.instance()
            # a second publisher on the same SUB: inject undecodable and absurd payloads
            pub = ctx.socket(zmq.PUB)
            port = pub.bind_to_random_port(LOOPBACK)
            src._sub.connect(f"{LOOPBACK}:{port}")
            time.sleep(0.3)
            for payload in (b"\xc1\xc1", msgpack.packb({"timestamp": "soon"}), msgpack.packb([1, 2])):
                pub.send_multipart([b"gaze.3d.01.", payload])
            poll_for(src, 2.0, until=lambda o: src.stats.garbage >= 3)
            pub.close(linger=0)
        finally:
            src.close()
        assert src.stats.garbage == 3


# ---------------------------------------------------------------------------------------------
# the frame loop against a modelled Pupil Capture, in lockstep on a virtual clock

N_PX = 96
ACC_DEG = 0.3
SCENE = builtin("candle", n_px=N_PX)
DISPLAY = prototype().window(N_PX)
PITCH = DISPLAY.fov_rad / N_PX


def pix(i, j):
    """Headset direction (rad) of pixel (row i, column j) of the 96 px candle window."""
    return ((j + 0.5 - N_PX / 2) * PITCH, (i + 0.5 - N_PX / 2) * PITCH)


WALL, WALL_EDGE, CANDLE = pix(16, 10), pix(22, 10), pix(70, 48)  # 0.4, 0.4 (candle in the cone), 3.1 dpt
DEPTH = SCENE.depth_dpt


def depth_at(gaze):
    j = int(gaze[0] / PITCH + N_PX / 2)
    i = int(gaze[1] / PITCH + N_PX / 2)
    return float(DEPTH[i, j])


def gaze_only_volume(gaze):
    est = estimate_focus(DEPTH, gaze, None, ACC_DEG, DISPLAY.fov_rad)
    v = est.volume.clamp(DISPLAY)
    return v.near_dpt, v.far_dpt


def cheap_decomposer(job):
    f, b = DISPLAY.front.n_px, DISPLAY.back.n_px
    yield Patterns(
        job.job_id,
        1,
        torch.full((3, f, f), 0.5),
        torch.full((3, b, b), 0.5),
        job.front_dpt,
        job.back_dpt,
        job.mode,
        True,
    )


def run_lockstep(script, restarts, frames, *, offset_s=1000.0):
    clock = VirtualClock()
    fake = LockstepPupil(clock, offset_s)
    src = PupilCoreSource(
        f"{LOOPBACK}:{fake.remote_port}",
        clock=clock.now,
        reconnect_after_s=1.0,
    )
    spec = DriveSpec.from_display(DISPLAY)
    front, back = SimulatedDrive(spec, clock, name="front"), SimulatedDrive(spec, clock, name="back")
    source = LockstepSource(src, fake, script, restarts)
    rt = Runtime(
        DISPLAY,
        DEPTH,
        source,
        front,
        back,
        cheap_decomposer,
        clock,
        config=RuntimeConfig(accuracy_deg=ACC_DEG),
    )
    offsets = []
    try:
        for _ in range(frames):
            rt.step()
            offsets.append((src.clock_offset_s, src.sync_rtt_s))
        report = rt.report()
        return SimpleNamespace(
            rt=rt,
            report=report,
            src=src,
            source=source,
            fake=fake,
            offsets=offsets,
            sources=rt.focus_sources(),
        )
    finally:
        rt.close()
        fake.close()


def _segments(t, segs):
    for t_end, value in segs:
        if t < t_end:
            return value
    return segs[-1][1]


@pytest.fixture(scope="module")
def pupil_session():
    """8.5 s of a Pupil Core session (runtime clock; Pupil's clock = ours + 1000 s, then, after
    the restart at 6.5 s, ours - 1.5 s):

    ====== ==========================================================================
     0-1   binocular, on the wall (0.4 dpt)
     1-3.5 eye 1 at confidence 0.3: monocular eye-0 data only; the gaze moves at 2.2 s to a
           wall point whose accuracy cone reaches the candle
     3.5-5 binocular there; at 4.5 s onto the candle (3.1 dpt)
     5-5.5 both eyes at 0.3: nothing trustworthy
     5.5-6.5 binocular on the candle, arrivals shuffled by up to 60 ms, 4 datums 250 ms late,
           6 malformed payloads and 3 binocular datums with an absurd gaze point
     6.5   Pupil restarts (new port, new clock); binocular on the wall until 8.5 s
    ====== ==========================================================================
    """
    wall, candle = depth_at(WALL), depth_at(CANDLE)
    truth = lambda t: _segments(  # noqa: E731
        t, [(2.2, (WALL, wall)), (4.5, (WALL_EDGE, wall)), (6.5, (CANDLE, candle)), (99, (WALL, wall))]
    )
    conf = lambda t: _segments(  # noqa: E731
        t,
        [(1.0, (0.95, 0.95)), (3.5, (0.97, 0.3)), (5.0, (0.95, 0.95)), (5.5, (0.3, 0.3)), (99, (0.95, 0.95))],
    )
    script = pupil_stream(0.0, 5.5, truth, conf, offset_s=1000.0)
    rng = np.random.default_rng(7)
    shuffled = pupil_stream(5.5, 6.5, truth, conf, offset_s=1000.0)
    late = set(rng.choice(len(shuffled) // 2, 4, replace=False).tolist())  # all before the restart
    for k, (a, topic, d) in enumerate(shuffled):
        jitter = 0.25 if k in late else float(rng.uniform(0.0, 0.06))
        if k % 40 == 5 and d["topic"] == "gaze.3d.01." and k not in late:
            d = dict(d, gaze_point_3d=[0.0, 0.0, 4.0])  # 250 dpt: absurd, its rays still count
        script.append((a + jitter, topic, d))
    garbage = [b"\xc1\xc1", msgpack.packb({"timestamp": "soon"}), msgpack.packb([1, 2])] * 2
    script += [(5.6 + 0.1 * k, "gaze.3d.01.", g) for k, g in enumerate(garbage)]
    script += pupil_stream(6.5, 8.5, truth, conf, offset_s=-1.5)
    n_absurd = sum(
        1
        for k, (_, _, d) in enumerate(shuffled)
        if k % 40 == 5 and d["topic"] == "gaze.3d.01." and k not in late
    )
    s = run_lockstep(script, [(6.5, -1.5)], 510)
    s.late_sent, s.n_absurd, s.n_garbage = len(late), n_absurd, len(garbage)
    s.wall, s.candle = wall, candle
    return s


def frames_between(t0, t1):
    return range(int(math.ceil(t0 * 60)), int(t1 * 60))


class TestPupilSession:
    def test_monocular_stretch_is_gaze_only(self, pupil_session):
        r, src = pupil_session.report, pupil_session.sources
        verg, vols = r["vergence_dpt"], r["volumes_dpt"]
        # never the scene range while one eye still delivers (nor just after, while it is fresh)
        assert all(src[i] is not FocusSource.SCENE_RANGE for i in frames_between(1.0, 3.7))
        # 0.35 s after the stretch starts: the binocular vergence is gone (fresh 0.1 s after the
        # last pair, which leaves the 80 ms buffer ~0.1 s after its capture); gaze alone
        for t0, t1, gaze in ((1.35, 2.2, WALL), (2.55, 3.5, WALL_EDGE)):
            expect = gaze_only_volume(gaze)
            for i in frames_between(t0, t1):
                assert verg[i] is None and src[i] is FocusSource.GAZE_ONLY, i
                assert vols[i] == pytest.approx(list(expect), abs=1e-6), i
        # the two gaze-only volumes differ (the second cone reaches the candle): the volume follows
        assert gaze_only_volume(WALL_EDGE)[0] > gaze_only_volume(WALL)[0] + 2.0

    def test_binocular_vergence_returns_within_a_few_frames(self, pupil_session):
        verg = pupil_session.report["vergence_dpt"]
        first = next(i for i in range(int(3.5 * 60), 300) if verg[i] is not None)
        pupil_session.vergence_back_frames = first - int(3.5 * 60)
        assert first - int(3.5 * 60) <= 10  # backlog flush + 12 ms + 80 ms buffer + one frame
        assert all(v == pytest.approx(pupil_session.wall, abs=1e-9) for v in verg[first : int(4.5 * 60)])

    def test_both_eyes_low_is_the_scene_range(self, pupil_session):
        src, verg = pupil_session.sources, pupil_session.report["vergence_dpt"]
        # fresh for 0.25 s after the last sample arrived (captured ~5.0 s, released ~5.1 s)
        for i in frames_between(5.4, 5.5):
            assert src[i] is FocusSource.SCENE_RANGE and verg[i] is None
        whole = scene_range_estimate(DEPTH).volume.clamp(DISPLAY)
        assert pupil_session.report["volumes_dpt"][int(5.45 * 60)] == [whole.near_dpt, whole.far_dpt]

    def test_shuffled_arrivals_and_malformed_datums(self, pupil_session):
        s = pupil_session
        st = s.src.stats
        # no delay until the first late sample; the adaptive buffer then grows (twice here) to
        # what the shuffle needs, and puts the rest back in order. The 4 datums sent 250 ms late
        # are beyond its 80 ms cap: late, and they do not grow it.
        assert s.late_sent < st.late <= s.late_sent + 6 and st.reordered > 100
        assert 1 <= st.reorder_growths <= 3 and 0.04 < s.src.intake.reorder_s <= 0.065 + 1e-9
        assert st.garbage == s.n_garbage and s.n_absurd >= 2
        verg = s.report["vergence_dpt"]
        # an absurd gaze point or a late datum never costs the vergence of a frame
        assert all(
            v == pytest.approx(s.candle, abs=1e-6) for v in (verg[i] for i in frames_between(5.8, 6.5))
        )

    def test_restart_and_time_sync(self, pupil_session):
        s = pupil_session
        assert s.src.connections == 2 and s.src.syncs >= 2 and s.src.stats.restarts >= 1
        (before, rtt0), (after, rtt1) = s.offsets[int(6.4 * 60)], s.offsets[-1]
        assert abs(before - 1000.0) <= rtt0 / 2 + 1e-9 and abs(after + 1.5) <= rtt1 / 2 + 1e-9
        verg, src = s.report["vergence_dpt"], s.sources
        assert all(src[i] is FocusSource.SCENE_RANGE for i in frames_between(6.9, 7.4))  # Pupil is down
        assert all(v == pytest.approx(s.wall, abs=1e-6) for v in verg[int(8.0 * 60) :])  # and back

    def test_latency_split(self, pupil_session):
        """The tracker's own delay of every binocular sample of the first second, from the synced
        clocks: 12 ms publication delay, plus the pairing (the pair's mean timestamp is 1.25 ms
        before its later pupil), plus up to one frame until our poll. The runtime's latency is
        the frame it waits for (no reordering delay by default); the totals add the tracker's
        part."""
        got = [r for r in pupil_session.source.received if r.sample.timestamp_s < 1001.0]
        delays = [r.tracker_delay_s for r in got if r.kind is GazeKind.BINOCULAR_3D and r.tracker_delay_s]
        assert len(delays) > 300
        assert 0.012 + 0.00125 - 1e-9 <= min(delays) and max(delays) <= 0.012 + 0.00125 + 1 / 60 + 1e-9
        lat = pupil_session.report["latency_ms"]
        assert lat["tracker_median"] >= 12 and lat["median"] <= 1000 / 60 + 1e-6
        assert lat["total_median"] >= lat["median"] + 12 - 1e-6


# ---------------------------------------------------------------------------------------------
# one fixation, three decoders, two window sizes


@pytest.mark.parametrize("size", [96, 1440])
def test_the_same_fixation_from_3d_monocular_and_norm_pos(size):
    """A fixation at 0.5 m seen by Pupil's default eye geometry (eyes 15 mm below and 20 mm
    behind the world camera, 60 mm apart) decodes to the same direction from the eyes' midpoint
    (to 1e-9 deg) from the binocular datum, from either eye's monocular datum and from
    ``norm_pos`` alone -- through the source ``gazelayer run`` builds, whatever ``--size``: after
    a binocular datum (the intake's context: its eyes and fused distance), and without one when
    the pose's translation puts the display's eye at Pupil's cyclopean eye."""
    from gazelayer.cli.run import _make_source

    args = SimpleNamespace(tracker="pupil://127.0.0.1:50020", tracker_config=None)
    src = _make_source(args, builtin("candle", n_px=min(size, 96)), VirtualClock())
    cfg = src.intake.config
    src.close()
    placed = TrackerConfig(translation_mm=tuple(-np.mean(PUPIL_EYES_MM, axis=0)))
    half = prototype().window(size).fov_rad / 2
    worst = {"context": 0.0, "pose": 0.0}
    for gx, gy in ((0.0, 0.0), (0.9 * half, -0.5 * half), (-0.7 * half, 0.8 * half)):
        truth = GazeSample(1.0, 2.0, (gx, gy), 0.95)
        datums = [
            encode_gaze_datum(truth, cfg, eye_centers_mm=PUPIL_EYES_MM),
            encode_gaze_datum(truth, cfg, kind=GazeKind.EYE_RAY, eye=0, eye_centers_mm=PUPIL_EYES_MM),
            encode_gaze_datum(truth, cfg, kind=GazeKind.EYE_RAY, eye=1, eye_centers_mm=PUPIL_EYES_MM),
            encode_gaze_datum(truth, cfg, kind=GazeKind.NORM_POS, eye_centers_mm=PUPIL_EYES_MM),
        ]
        intake = Intake(cfg)
        with_context = [intake.take(d, 0.0) for d in datums]
        without = [decode_gaze_datum(d, placed) for d in datums]
        for name, decoded in (("context", with_context), ("pose", without)):
            kinds = [d.kind for d in decoded]
            assert kinds == [GazeKind.BINOCULAR_3D, GazeKind.EYE_RAY, GazeKind.EYE_RAY, GazeKind.NORM_POS]
            for d in decoded:
                err = math.degrees(math.hypot(d.sample.gaze_rad[0] - gx, d.sample.gaze_rad[1] - gy))
                worst[name] = max(worst[name], err)
    assert worst["context"] < 1e-9 and worst["pose"] < 1e-9


# ---------------------------------------------------------------------------------------------
# replay == live


def export_gaze_positions(path, datums):
    """Write datums as Pupil Player's Raw Data Exporter (>= v1.11) does (its rules, our code)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=GAZE_POSITIONS_COLUMNS)
        w.writeheader()
        for k, g in enumerate(datums):
            row = dict.fromkeys(GAZE_POSITIONS_COLUMNS, None)
            row.update(gaze_timestamp=str(g["timestamp"]), world_index=k // 8, confidence=g.get("confidence"))
            row["norm_pos_x"], row["norm_pos_y"] = g["norm_pos"]
            if g.get("base_data") is not None:
                row["base_data"] = " ".join(f"{b['timestamp']}-{b['id']}" for b in g["base_data"])
            cols = {}
            if g.get("gaze_point_3d") is not None:
                cols["gaze_point_3d"] = g["gaze_point_3d"]
                if g.get("eye_centers_3d") is not None:
                    for e in (0, 1):
                        cols[f"eye_center{e}_3d"] = g["eye_centers_3d"][str(e)]
                        cols[f"gaze_normal{e}"] = g["gaze_normals_3d"][str(e)]
                elif g.get("eye_center_3d") is not None:
                    e = g["base_data"][0]["id"]
                    cols[f"eye_center{e}_3d"], cols[f"gaze_normal{e}"] = (
                        g["eye_center_3d"],
                        g["gaze_normal_3d"],
                    )
            for prefix, v in cols.items():
                for a, x in zip("xyz", v):
                    row[f"{prefix}_{a}"] = x
            w.writerow(row)


def test_replay_gives_the_live_decisions(tmp_path):
    """Every row kind -- binocular, eye 0 only, eye 1 only, 2-D (binocular and monocular), low
    confidence, an absurd binocular gaze point -- decided the same from the CSV as live."""
    cfg = TrackerConfig()
    rng = np.random.default_rng(3)
    datums = []
    for k in range(64):
        s = GazeSample(
            500.0 + k / 200,
            float(rng.uniform(0.3, 4.0)),
            tuple(rng.uniform(-0.3, 0.3, 2)),
            float(rng.uniform(0.4, 1.0)),
        )
        kind = k % 4
        if kind == 0:
            d = encode_gaze_datum(s, cfg, eye_centers_mm=PUPIL_EYES_MM)
            if k % 16 == 0:
                d["gaze_point_3d"] = [1.0, 2.0, 3.0]
        elif kind in (1, 2):
            d = encode_gaze_datum(s, cfg, kind=GazeKind.EYE_RAY, eye=kind - 1, eye_centers_mm=PUPIL_EYES_MM)
        else:
            d = encode_gaze_datum(s, cfg, kind=GazeKind.NORM_POS)
            if k % 8 == 7:
                d.update(topic="gaze.2d.1.", base_data=d["base_data"][1:])
        datums.append(d)
    live = run_lockstep([(k / 200, d["topic"], d) for k, d in enumerate(datums)], [], 90)
    live_log = list(live.src.intake.log)
    path = tmp_path / "gaze_positions.csv"
    export_gaze_positions(path, datums)
    replay = ReplaySource(path, cfg)
    for i in range(90):
        replay.poll(i / 60)
    replay_log = list(replay.intake.log)

    def key(dec):
        d = dec.decoded
        s = d.sample
        return (d.status, d.kind, d.eye, s.timestamp_s, s.gaze_rad, s.vergence_dpt, s.confidence)

    assert len(live_log) == len(replay_log) == 64
    assert [key(d) for d in replay_log] == [key(d) for d in live_log]
    kinds = {(d.decoded.status, d.decoded.kind, d.decoded.eye) for d in live_log}
    assert (SampleStatus.OK, GazeKind.EYE_RAY, 1) in kinds and (
        SampleStatus.OK,
        GazeKind.NORM_POS,
        1,
    ) in kinds
    assert any(d.decoded.status is SampleStatus.LOW_CONFIDENCE for d in live_log)
    assert sum(d.decoded.kind is GazeKind.EYE_RAY and d.decoded.eye is None for d in live_log) == 4  # absurd


def test_gazelayer_run_follows_vergence(fake_pupil, tmp_path, capsys):
    """``gazelayer run`` on the fake Pupil Capture: the view volume follows the vergence it sends."""
    from gazelayer.cli import main

    n = 96  # the candle scene's window at the prototype's pitch: the candle (3.1 dpt) and the wall (0.4 dpt)
    depth = SCENE.depth_dpt.numpy()
    # two fixation targets: the nearest and the farthest pixel away from the border
    inner = depth[16:-16, 16:-16]
    (i1, j1), (i2, j2) = (np.unravel_index(f(inner), inner.shape) for f in (np.argmax, np.argmin))
    near = (pix(i1 + 16, j1 + 16), float(inner[i1, j1]))
    far = (pix(i2 + 16, j2 + 16), float(inner[i2, j2]))
    assert near[1] - far[1] > 1.0
    fake_pupil.state["gaze"] = near
    timer = threading.Timer(2.0, lambda: fake_pupil.state.update(gaze=far))
    timer.start()
    out = tmp_path / "run.json"
    try:
        rc = main(
            [
                "run",
                "--tracker",
                f"pupil://127.0.0.1:{fake_pupil.remote_port}",
                "--drives",
                "simulated",
                "--scene",
                "candle",
                "--size",
                str(n),
                "--frames",
                "240",
                "--accuracy-deg",
                "0.3",
                "--iterations",
                "2",
                "--json",
                str(out),
                "--quiet",
            ]
        )
    finally:
        timer.cancel()
    assert rc == 0
    r = json.loads(out.read_text())
    assert r["frames"] == 240 and r["samples"]["received"] > 300 and r["samples"]["garbage"] == 0
    vols, verg = r["volumes_dpt"], r["vergence_dpt"]
    assert len(vols) == len(verg) == 240
    # first second on the near target, last second on the far one (the switch comes at ~2 s)
    early = [i for i in range(30, 90) if verg[i] is not None]
    late = [i for i in range(180, 240) if verg[i] is not None]
    assert early and late
    for i in early:
        assert (
            verg[i] == pytest.approx(near[1], abs=1e-4)
            and vols[i][1] - 0.006 <= near[1] <= vols[i][0] + 0.006
        )
    for i in late:
        assert (
            verg[i] == pytest.approx(far[1], abs=1e-4) and vols[i][1] - 0.006 <= far[1] <= vols[i][0] + 0.006
        )
    assert r["decompositions"] >= 2 and r["latency_ms"]["median"] > 0
    assert r["latency_ms"]["tracker_median"] is not None  # Pupil Remote's clock was synchronised
    out_text = capsys.readouterr().out
    assert "frames presented: 240" in out_text and "(tracker)" in out_text
