"""Pupil Core network API against a loopback fake Pupil Capture (127.0.0.1 only)."""

from __future__ import annotations

import json
import threading
import time

import msgpack
import numpy as np
import pytest
import zmq

from gazelayer.tracking import GazeSample
from gazelayer.tracking.pupil_core import ConnectionState, PupilCoreSource, parse_address
from gazelayer.tracking.sources import encode_gaze_datum

LOOPBACK = "tcp://127.0.0.1"


class FakePupilCapture:
    """Pupil Remote (REP answering ``SUB_PORT``) and the IPC publisher (PUB sending msgpack gaze
    datums, alternately with integer and string per-eye keys), on one thread, loopback only.
    ``gaze()`` returns the ``(gaze_rad, vergence_dpt)`` to send; ``restart()`` rebinds the
    publisher on a new port, as a restarted Pupil Capture does."""

    def __init__(self, gaze, rate_hz=200.0):
        self.ctx = zmq.Context()
        self.rep = self.ctx.socket(zmq.REP)
        self.rep.setsockopt(zmq.LINGER, 0)
        self.remote_port = self.rep.bind_to_random_port(LOOPBACK)
        self.gaze = gaze
        self.rate_hz = rate_hz
        self.sent = 0
        self.requests = 0
        self._restart = threading.Event()
        self._stop = threading.Event()
        self._bind_pub()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _bind_pub(self):
        self.pub = self.ctx.socket(zmq.PUB)
        self.pub.setsockopt(zmq.LINGER, 0)
        self.pub_port = self.pub.bind_to_random_port(LOOPBACK)

    def restart(self):
        old = self.pub_port
        self._restart.set()
        t0 = time.monotonic()
        while self.pub_port == old and time.monotonic() - t0 < 5:
            time.sleep(0.01)

    def _run(self):
        poller = zmq.Poller()
        poller.register(self.rep, zmq.POLLIN)
        t_next = time.monotonic()
        ts = 1000.0
        while not self._stop.is_set():
            if self._restart.is_set():
                self.pub.close(linger=0)
                self._bind_pub()
                ts = 5.0  # the new process's clock starts afresh
                self._restart.clear()
            for sock, _ in poller.poll(timeout=2):
                msg = sock.recv_string()
                self.requests += 1
                sock.send_string(str(self.pub_port) if msg == "SUB_PORT" else "unknown")
            now = time.monotonic()
            while now >= t_next:
                gaze, verg = self.gaze()
                ts += 1.0 / self.rate_hz
                datum = encode_gaze_datum(GazeSample(ts, verg, gaze, 0.99), integer_keys=self.sent % 2 == 0)
                payload = msgpack.packb(datum, use_bin_type=True, strict_types=False)
                self.pub.send_multipart([b"gaze.3d.01.", payload])
                self.sent += 1
                t_next += 1.0 / self.rate_hz
        self.pub.close(linger=0)
        self.rep.close(linger=0)

    def close(self):
        self._stop.set()
        self.thread.join(5)
        self.ctx.term()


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
            assert poll_for(src, 5.0, until=lambda o: len(o) >= 10)
            first_port = src.sub_port
            fake_pupil.restart()  # the old publisher is gone before the new vergence is sent
            fake_pupil.state["gaze"] = ((0.0, 0.0), 3.0)
            got = poll_for(
                src, 5.0, until=lambda o: any(r.sample.vergence_dpt == pytest.approx(3.0) for r in o)
            )
        finally:
            src.close()
        assert src.sub_port == fake_pupil.pub_port != first_port and src.connections == 2
        assert any(r.sample.vergence_dpt == pytest.approx(3.0) for r in got)
        assert src.stats.restarts >= 1  # ordering restarted with Pupil's clock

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


def test_gazelayer_run_follows_vergence(fake_pupil, tmp_path, capsys):
    """``gazelayer run`` on the fake Pupil Capture: the view volume follows the vergence it sends."""
    from gazelayer.cli import main
    from gazelayer.optics import prototype
    from gazelayer.scene import builtin

    n = 96  # the candle scene's window at the prototype's pitch: the candle (3.1 dpt) and the wall (0.4 dpt)
    scene = builtin("candle", n_px=n)
    depth = scene.depth_dpt.numpy()
    fov = prototype().window(n).fov_rad
    # two fixation targets: the nearest and the farthest pixel away from the border
    inner = depth[16:-16, 16:-16]
    (i1, j1), (i2, j2) = (np.unravel_index(f(inner), inner.shape) for f in (np.argmax, np.argmin))
    pix = lambda i, j: (((j + 16 + 0.5) / n - 0.5) * fov, ((i + 16 + 0.5) / n - 0.5) * fov)  # noqa: E731
    near = (pix(i1, j1), float(inner[i1, j1]))
    far = (pix(i2, j2), float(inner[i2, j2]))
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
    assert "frames presented: 240" in capsys.readouterr().out
