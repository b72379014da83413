"""Loopback stand-ins for Pupil Capture (127.0.0.1 only) and a model of its gaze stream.

* :class:`FakePupilCapture`: Pupil Remote (``SUB_PORT``, ``t``) and the IPC publisher on one
  thread, real time, for the end-to-end CLI test.
* :class:`LockstepPupil` + :class:`LockstepSource`: the same protocol, but the publisher is
  driven by the test from a script of ``(arrival_s, topic, datum)`` on a virtual clock, and every
  poll waits (in real time, bounded) until the source has received what was published: the
  network path is real, the run deterministic.
* :func:`pupil_stream`: datums as Pupil Capture publishes them -- two eye cameras, Pupil's
  realtime matching rules (a pupil below 0.6 confidence is mapped alone, pairs closer than two
  frame periods binocularly, a queue of more than 10 flushed monocularly) and its mappers'
  fields (monocular gaze points at the last binocular gaze distance) -- written from the rules
  in Pupil's ``matching.py`` and ``gazer_headset.py``, not from their code.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import msgpack
import numpy as np
import zmq

from gazelayer.tracking import GazeSample
from gazelayer.tracking.sources import GazeKind, TrackerConfig, encode_gaze_datum

LOOPBACK = "tcp://127.0.0.1"
PUPIL_EYES_MM = ((20.0, 15.0, -20.0), (-40.0, 15.0, -20.0))
"""Pupil's initial eye-centre guesses relative to the world camera (mm): a realistic geometry."""


def pack(datum) -> bytes:
    return datum if isinstance(datum, bytes) else msgpack.packb(datum, use_bin_type=True)


class _Remote:
    """Pupil Remote on its own thread: ``SUB_PORT`` -> the publisher's port, ``t`` -> Pupil's
    clock as ``repr(float)``, anything else -> ``Unknown command.``."""

    def __init__(self, ctx: zmq.Context, port_of: Callable[[], int], pupil_now: Callable[[], float]):
        self.rep = ctx.socket(zmq.REP)
        self.rep.setsockopt(zmq.LINGER, 0)
        self.port = self.rep.bind_to_random_port(LOOPBACK)
        self.port_of, self.pupil_now = port_of, pupil_now
        self.requests: list[str] = []
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self._stop.is_set():
            if self.rep.poll(5):
                msg = self.rep.recv_string()
                self.requests.append(msg)
                if msg == "SUB_PORT":
                    self.rep.send_string(str(self.port_of()))
                elif msg == "t":
                    self.rep.send_string(repr(self.pupil_now()))
                else:
                    self.rep.send_string("Unknown command.")
        self.rep.close(linger=0)

    def close(self):
        self._stop.set()
        self.thread.join(5)


class FakePupilCapture:
    """Real-time fake: publishes binocular ``gaze.3d.01.`` datums at ``rate_hz`` (alternately with
    integer and string per-eye keys) whose timestamps are Pupil's clock ``delay_s`` before
    sending; ``gaze()`` returns ``(gaze_rad, vergence_dpt)``. ``restart()`` rebinds the publisher
    on a new port with a clock that starts afresh, as a restarted Pupil Capture does."""

    def __init__(self, gaze, rate_hz=200.0, delay_s=0.01):
        self.ctx = zmq.Context()
        self.gaze, self.rate_hz, self.delay_s = gaze, rate_hz, delay_s
        self.clock_offset_s = 1000.0 - time.monotonic()  # Pupil's clock minus ours
        self.sent = 0
        self._lock = threading.Lock()
        self._restart = threading.Event()
        self._stop = threading.Event()
        self._bind_pub()
        self.remote = _Remote(self.ctx, lambda: self.pub_port, self.pupil_now)
        self.remote_port = self.remote.port
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def pupil_now(self) -> float:
        with self._lock:
            return time.monotonic() + self.clock_offset_s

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
        t_next = time.monotonic()
        while not self._stop.is_set():
            if self._restart.is_set():
                self.pub.close(linger=0)
                with self._lock:
                    self.clock_offset_s = 5.0 - time.monotonic()  # the new process's clock
                self._bind_pub()
                self._restart.clear()
            now = time.monotonic()
            while now >= t_next:
                gaze, verg = self.gaze()
                s = GazeSample(self.pupil_now() - self.delay_s, verg, gaze, 0.99)
                datum = encode_gaze_datum(s, integer_keys=self.sent % 2 == 0)
                self.pub.send_multipart([b"gaze.3d.01.", pack(datum)])
                self.sent += 1
                t_next += 1.0 / self.rate_hz
            time.sleep(0.001)
        self.pub.close(linger=0)

    def close(self):
        self._stop.set()
        self.thread.join(5)
        self.remote.close()
        self.ctx.term()


class LockstepPupil:
    """Pupil Remote (own thread) and an XPUB publisher driven by the caller. Pupil's clock is
    ``clock.now() + offset``; :meth:`restart` rebinds the publisher and sets a new offset."""

    def __init__(self, clock, offset_s=1000.0):
        self.ctx = zmq.Context()
        self.clock, self.offset_s = clock, offset_s
        self._bind()
        self.remote = _Remote(self.ctx, lambda: self.pub_port, lambda: self.clock.now() + self.offset_s)
        self.remote_port = self.remote.port
        self.sent = 0  # on the current publisher
        self.dropped_while_down = 0

    def _bind(self):
        self.pub = self.ctx.socket(zmq.XPUB)
        self.pub.setsockopt(zmq.LINGER, 0)
        self.pub_port = self.pub.bind_to_random_port(LOOPBACK)
        self.subscribed = False

    def check_subscribed(self) -> bool:
        while self.pub.poll(0):
            msg = self.pub.recv()
            self.subscribed = msg[:1] == b"\x01"
        return self.subscribed

    def publish(self, topic: str, datum) -> None:
        if not self.check_subscribed():
            self.dropped_while_down += 1
            return
        self.pub.send_multipart([topic.encode(), pack(datum)])
        self.sent += 1

    def restart(self, offset_s: float) -> None:
        self.pub.close(linger=0)
        self.offset_s = offset_s
        self._bind()
        self.sent = 0

    def close(self):
        self.remote.close()
        self.pub.close(linger=0)
        self.ctx.term()


class LockstepSource:
    """A :class:`~gazelayer.tracking.intake.GazeSource` wrapping a real ``PupilCoreSource``: at
    each poll it publishes the script's datums due by then (and performs its restarts), then
    polls the source (same ``now``) until it has received all of them (at most 5 s real time)."""

    def __init__(self, source, fake: LockstepPupil, script, restarts=()):
        self.source, self.fake = source, fake
        self.script = sorted(script, key=lambda e: e[0])
        self.restarts = sorted(restarts)  # (time_s, new offset)
        self._i = 0
        self.published = 0
        self.received = []  # every sample handed to the runtime
        self.stats = source.stats

    def poll(self, now_s):
        out = self._poll(now_s)
        self.received.extend(out)
        return out

    def _poll(self, now_s):
        out = self.source.poll(now_s)
        while self.restarts and self.restarts[0][0] <= now_s:
            self.fake.restart(self.restarts.pop(0)[1])
        deadline = time.monotonic() + 5.0
        while (
            self._i == 0
            and time.monotonic() < deadline
            and not (self.fake.check_subscribed() and self.source.clock_offset_s is not None)
        ):
            out += self.source.poll(now_s)  # first connection: wait for the subscription and the sync
            time.sleep(0.0005)
        while self._i < len(self.script) and self.script[self._i][0] <= now_s:
            _, topic, datum = self.script[self._i]
            sent = self.fake.sent
            self.fake.publish(topic, datum)
            self.published += self.fake.sent - sent
            self._i += 1
        while self.source.stats.received < self.published and time.monotonic() < deadline:
            time.sleep(0.0002)
            out += self.source.poll(now_s)
        return out

    def close(self):
        self.source.close()


def _match(caches, rate_hz):
    """One step of Pupil's realtime matching; returns the group to map, or None."""
    if caches[0] and caches[0][0][2] < 0.6:
        return [caches[0].pop(0)]
    if caches[1] and caches[1][0][2] < 0.6:
        return [caches[1].pop(0)]
    if caches[0] and caches[1]:
        if caches[0][0][1] < caches[1][0][1]:
            p0, p1 = caches[0].pop(0), caches[1][0]
            older = p0
        else:
            p0, p1 = caches[0][0], caches[1].pop(0)
            older = p1
        return [p0, p1] if abs(p0[1] - p1[1]) < 2.0 / rate_hz else [older]
    for c in caches:
        if len(c) > 10:
            return [c.pop(0)]
    return None


def pupil_stream(t0, t1, truth, confidence, *, offset_s, rate_hz=200.0, delay_s=0.012, config=None):
    """Gaze datums published by Pupil Capture between ``t0`` and ``t1`` (runtime clock, s).

    Args:
        truth: ``t -> (gaze_rad, vergence_dpt)`` of the user (headset frame).
        confidence: ``t -> (confidence of eye 0, of eye 1)``.
        offset_s: Pupil's clock minus the runtime's (the datums' timestamps are Pupil's).
        rate_hz: each eye camera's rate; eye 1 captures half a period after eye 0.
        delay_s: from the capture completing a datum to its publication.

    Returns:
        ``[(arrival_s, topic, datum)]`` in publication order.
    """
    config = TrackerConfig() if config is None else config
    config = TrackerConfig() if config is None else config
    caches = ([], [])
    out = []
    last_distance = None
    n = int(round((t1 - t0) * rate_hz))
    events = sorted((t0 + (k + 0.5 * e) / rate_hz, e) for k in range(n) for e in (0, 1))
    cyclop = np.mean(PUPIL_EYES_MM, axis=0)
    for t, e in events:
        caches[e].append((e, t, confidence(t)[e]))
        group = _match(caches, rate_hz)
        if group is None:
            continue
        ts = float(np.mean([p[1] for p in group]))
        conf = float(np.mean([p[2] for p in group]))
        gaze, verg = truth(ts)
        s = GazeSample(ts + offset_s, verg, gaze, conf)
        if len(group) == 2:
            datum = encode_gaze_datum(s, config, eye_centers_mm=PUPIL_EYES_MM)
            last_distance = float(np.linalg.norm(np.subtract(datum["gaze_point_3d"], cyclop)))
        else:
            eye = group[0][0]
            datum = encode_gaze_datum(s, config, kind=GazeKind.EYE_RAY, eye=eye, eye_centers_mm=PUPIL_EYES_MM)
            if last_distance is not None:  # Pupil: the last binocular gaze distance along the ray
                g = np.add(datum["eye_center_3d"], np.multiply(datum["gaze_normal_3d"], last_distance))
                datum["gaze_point_3d"] = g.tolist()
                datum["norm_pos"] = list(config.camera.project(g))
        out.append((t + delay_s, datum["topic"], datum))
    return out
