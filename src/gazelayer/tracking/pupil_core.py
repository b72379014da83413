"""Live gaze from Pupil Core (Pupil Capture / Service) over its network API (paper Sec. 4).

Protocol (Pupil Core network API, Pupil Remote in ``pupil_remote.py``): a ZeroMQ REQ socket to
Pupil Remote (default ``tcp://127.0.0.1:50020``) sends ``"SUB_PORT"`` and receives the port of the
IPC backbone's publisher; a SUB socket connected to it and subscribed to ``gaze.`` receives every
gaze topic Pupil publishes -- ``gaze.3d.01.`` (binocular), ``gaze.3d.0.`` / ``gaze.3d.1.``
(monocular: Pupil maps a pupil below 0.6 confidence, and its partner, one eye at a time) and
``gaze.2d.*`` (when the 2-D mapper runs) -- as multipart messages ``[topic, msgpack payload,
...]``. Payloads are decoded with ``msgpack.unpackb(raw=False, strict_map_key=False)`` (older
Pupil versions send integer map keys) and go through one decoder
(:func:`~gazelayer.tracking.decode.decode_gaze_datum`) and the shared intake (reordering
buffer, counts).

**Time sync.** Pupil Remote's ``"t"`` command answers Pupil's current clock (``repr`` of a
float, s). After every (re)subscription, after a detected clock restart and every ``resync_s``,
a thread of the source's own (with its own REQ socket, so the frame loop never waits) asks it
``sync_rounds`` times and keeps the answer with the shortest round trip: offset = Pupil time -
(sent + received) / 2 on the runtime's clock, uncertain by half that round trip
(sub-millisecond on one machine). With it each sample's
:attr:`~gazelayer.tracking.intake.Received.tracker_delay_s` -- from the eye camera's timestamp
to the sample's arrival -- can be reported beside the runtime's own latency. The source never
sets Pupil's clock (``"T"`` would disturb other clients).

Everything is non-blocking: :meth:`PupilCoreSource.poll` advances a small connection state
machine and drains at most
``max_messages`` queued messages. When no data arrives for ``reconnect_after_s`` it asks Pupil
Remote again; a new port (Pupil restarted) gets a new subscription, ordering restarts and the
clock is synchronised again.
"""

from __future__ import annotations

import enum
import math
import re
import threading
import time
from collections.abc import Callable, Sequence

import msgpack
import zmq

from gazelayer.checks import real_number
from gazelayer.tracking.config import TrackerConfig
from gazelayer.tracking.intake import Intake, IntakeSource, Received

__all__ = ["PupilCoreSource", "ConnectionState", "parse_address", "GAZE_TOPICS"]

GAZE_TOPICS = ("gaze.",)
"""Subscription prefixes: every gaze topic (3-D binocular and monocular, 2-D)."""


class ConnectionState(enum.Enum):
    """Where :class:`PupilCoreSource` stands with Pupil Remote."""

    IDLE = "idle"
    ASKING = "asking"
    SUBSCRIBED = "subscribed"


def parse_address(address: str) -> tuple[str, int]:
    """``"tcp://HOST:PORT"`` or ``"pupil://HOST:PORT"`` (or ``"HOST:PORT"``) -> ``(host, port)``."""
    m = re.fullmatch(r"(?:(?:tcp|pupil)://)?([^:/\s]+):(\d{1,5})/?", str(address))
    if not m or not 0 < int(m.group(2)) < 65536:
        raise ValueError(f"address must look like tcp://HOST:PORT, got {address!r}")
    return m.group(1), int(m.group(2))


class PupilCoreSource(IntakeSource):
    """Gaze samples from Pupil Capture's network API (satisfies
    :class:`~gazelayer.tracking.intake.GazeSource`).

    Args:
        remote: Pupil Remote's address, ``tcp://HOST:PORT``.
        topics: subscription prefixes (default :data:`GAZE_TOPICS`, every gaze topic).
        config: decoding rules, world camera, pose, reordering delay.
        clock: the runtime's clock (s); must be the one ``poll``'s ``now_s`` comes from
            (default ``time.monotonic``, as :class:`gazelayer.hardware.RealClock`).
        request_timeout_s: how long to wait for Pupil Remote's reply to ``SUB_PORT`` (s).
        retry_s: pause before asking again after a failed request (s).
        reconnect_after_s: silence (s) after which Pupil Remote is asked for the port again.
        sync_rounds: ``"t"`` round trips per synchronisation (the shortest is kept).
        sync_timeout_s: how long the sync thread waits for one ``"t"`` reply (s).
        resync_s: period of re-synchronisation (s).
        max_messages: messages drained per poll at most (the rest wait for the next poll).
        rcv_hwm: ZeroMQ receive high-water mark (messages buffered at most; older ones are lost).
        context: a ``zmq.Context`` (the shared instance by default).
    """

    def __init__(
        self,
        remote: str = "tcp://127.0.0.1:50020",
        topics: Sequence[str] = GAZE_TOPICS,
        *,
        config: TrackerConfig = TrackerConfig(),
        clock: Callable[[], float] = time.monotonic,
        request_timeout_s: float = 0.5,
        retry_s: float = 0.5,
        reconnect_after_s: float = 1.0,
        sync_rounds: int = 5,
        sync_timeout_s: float = 0.5,
        resync_s: float = 10.0,
        max_messages: int = 1000,
        rcv_hwm: int = 2000,
        context: zmq.Context | None = None,
    ) -> None:
        self.host, self.port = parse_address(remote)
        self.remote = f"tcp://{self.host}:{self.port}"
        if isinstance(topics, str) or not all(isinstance(t, str) for t in topics) or not topics:
            raise ValueError(f"topics must be a non-empty sequence of str, got {topics!r}")
        self.topics = tuple(topics)
        if not callable(clock):
            raise ValueError(f"clock must be a callable returning seconds, got {clock!r}")
        self.clock = clock
        for name, v in (
            ("request_timeout_s", request_timeout_s),
            ("retry_s", retry_s),
            ("reconnect_after_s", reconnect_after_s),
            ("sync_timeout_s", sync_timeout_s),
            ("resync_s", resync_s),
        ):
            real_number(name, v, positive=True)
        for name, v in (("sync_rounds", sync_rounds), ("max_messages", max_messages)):
            if not (isinstance(v, int) and not isinstance(v, bool) and v > 0):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        self.request_timeout_s = float(request_timeout_s)
        self.retry_s = float(retry_s)
        self.reconnect_after_s = float(reconnect_after_s)
        self.max_messages = max_messages
        self.rcv_hwm = int(rcv_hwm)
        self._ctx = context or zmq.Context.instance()
        self._intake = Intake(config)
        self._req: zmq.Socket | None = None
        self._sub: zmq.Socket | None = None
        self.sub_port: int | None = None
        self.state = ConnectionState.IDLE
        self._asking = False  # a SUB_PORT request is out
        self._asked_at = -math.inf
        self._retry_at = -math.inf
        self._last_data = -math.inf
        self._sync = _ClockSync(
            self._ctx, self.remote, clock, sync_rounds, float(sync_timeout_s), float(resync_s), self.retry_s
        )
        self.connections = 0
        self.errors = 0

    # -- requests to Pupil Remote --------------------------------------------------------------
    def _close_req(self) -> None:
        if self._req is not None:
            self._req.close(linger=0)
            self._req = None
        self._asking = False

    def _ask_port(self, now: float) -> bool:
        if self._req is None:
            self._req = self._ctx.socket(zmq.REQ)
            self._req.setsockopt(zmq.LINGER, 0)
            self._req.connect(self.remote)
        try:
            self._req.send_string("SUB_PORT", zmq.NOBLOCK)
        except zmq.ZMQError:
            self._close_req()
            self._retry_at = now + self.retry_s
            return False
        self._asking, self._asked_at = True, now
        return True

    def _fail_request(self, now: float, *, error: bool = True) -> None:
        self.errors += int(error)
        self._close_req()  # a REQ socket without its reply is stuck: start a new one
        self._retry_at = now + self.retry_s
        self.state = ConnectionState.SUBSCRIBED if self._sub is not None else ConnectionState.IDLE

    def _subscribe(self, port: int, now: float) -> None:
        if self._sub is not None and port == self.sub_port:
            return
        if self._sub is not None:
            self._sub.close(linger=0)
        self._sub = self._ctx.socket(zmq.SUB)
        self._sub.setsockopt(zmq.LINGER, 0)
        self._sub.setsockopt(zmq.RCVHWM, self.rcv_hwm)
        self._sub.connect(f"tcp://{self.host}:{port}")
        for t in self.topics:
            self._sub.setsockopt_string(zmq.SUBSCRIBE, t)
        if self.sub_port is not None:
            self._intake.restart()  # Pupil restarted: its clock may have too
        self.sub_port = port
        self.connections += 1
        self._last_data = now
        self._sync.invalidate()  # (first) connection, or Pupil restarted: measure the offset

    def _service(self, now: float) -> None:
        if self._asking:
            assert self._req is not None
            if self._req.poll(0, zmq.POLLIN):
                try:
                    reply = self._req.recv_string(zmq.NOBLOCK)
                    port = int(reply)
                    if not 0 < port < 65536:
                        raise ValueError(reply)
                except (zmq.ZMQError, ValueError, UnicodeDecodeError):
                    self._fail_request(now)
                    return
                self._asking = False
                self._subscribe(port, now)
                self._last_data = now  # the port was checked just now
                self.state = ConnectionState.SUBSCRIBED
            elif now - self._asked_at > self.request_timeout_s:
                self._fail_request(now, error=False)  # silent, not wrong
                self._last_data = now if self._sub is not None else self._last_data
            return
        if now < self._retry_at:
            return
        if self.state is ConnectionState.IDLE:
            if self._ask_port(now):
                self.state = ConnectionState.ASKING
        elif now - self._last_data > self.reconnect_after_s:
            self._ask_port(now)  # silent for a while: has Pupil restarted on another port?

    # -- the GazeSource interface ----------------------------------------------------------------
    def poll(self, now_s: float) -> list[Received]:
        """Advance the connection and return the samples released at ``now_s`` (runtime time)."""
        now = float(now_s)
        self._service(now)
        offset = self.clock_offset_s
        if self._sub is not None:
            restarts = self._intake.stats.restarts
            for _ in range(self.max_messages):
                try:
                    parts = self._sub.recv_multipart(zmq.NOBLOCK)
                except zmq.Again:
                    break
                except zmq.ZMQError:
                    self.errors += 1
                    break
                self._last_data = now
                try:
                    datum = (
                        msgpack.unpackb(parts[1], raw=False, strict_map_key=False)
                        if len(parts) >= 2
                        else None
                    )
                except Exception:
                    datum = None
                self._intake.take(datum, now, offset)
            if self._intake.stats.restarts != restarts:
                self._sync.invalidate()  # Pupil's clock jumped: the offset is stale
        return self._intake.release(now)

    @property
    def clock_offset_s(self) -> float | None:
        """Pupil's clock minus the runtime's (s), once synchronised (``None`` before, and after a
        restart until measured again)."""
        return self._sync.result()[0]

    @property
    def sync_rtt_s(self) -> float | None:
        """Round trip of the kept ``"t"`` exchange (s): the offset is uncertain by half of it."""
        return self._sync.result()[1]

    @property
    def syncs(self) -> int:
        """Completed synchronisations."""
        return self._sync.syncs

    def close(self) -> None:
        self._sync.close()
        self._close_req()
        if self._sub is not None:
            self._sub.close(linger=0)
            self._sub = None
        self.state = ConnectionState.IDLE


class _ClockSync:
    """Pupil Remote's ``"t"``, asked from a thread with its own REQ socket (see the module
    docstring). :meth:`invalidate` forgets the offset and asks at once; a result measured across
    an invalidation is discarded. The thread starts at the first :meth:`invalidate` and stops at
    :meth:`close`."""

    def __init__(self, ctx, remote, clock, rounds, timeout_s, period_s, retry_s) -> None:
        self._ctx, self._remote, self._clock = ctx, remote, clock
        self._rounds, self._timeout_ms = rounds, max(1, int(math.ceil(timeout_s * 1000)))
        self._period_s, self._retry_s = period_s, retry_s
        self._lock = threading.Lock()
        self._wake, self._stop = threading.Event(), threading.Event()
        self._generation = 0
        self._result: tuple[float | None, float | None] = (None, None)
        self.syncs = 0
        self.errors = 0
        self._thread: threading.Thread | None = None

    def result(self) -> tuple[float | None, float | None]:
        """``(offset_s, round_trip_s)``, ``(None, None)`` while unknown."""
        with self._lock:
            return self._result

    def invalidate(self) -> None:
        with self._lock:
            self._generation += 1
            self._result = (None, None)
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="pupil-clock-sync", daemon=True)
            self._thread.start()
        self._wake.set()

    def _exchange(self, sock: zmq.Socket) -> tuple[float, float] | None:
        """One round trip: ``(round_trip_s, offset_s)``, or ``None`` (no or a bad reply)."""
        t_send = self._clock()
        sock.send_string("t")
        if not sock.poll(self._timeout_ms, zmq.POLLIN):
            return None
        reply = sock.recv_string()
        t_recv = self._clock()
        try:
            pupil_t = float(reply)
        except ValueError:
            return (math.inf, math.nan)  # answered, but not a time: the socket is still usable
        if not math.isfinite(pupil_t):
            return (math.inf, math.nan)
        return t_recv - t_send, pupil_t - (t_send + t_recv) / 2

    def _run(self) -> None:
        sock: zmq.Socket | None = None
        wait = 0.0
        while not self._stop.is_set():
            self._wake.wait(wait)
            self._wake.clear()
            if self._stop.is_set():
                break
            with self._lock:
                generation = self._generation
            best: tuple[float, float] | None = None
            for _ in range(self._rounds):
                if sock is None:
                    sock = self._ctx.socket(zmq.REQ)
                    sock.setsockopt(zmq.LINGER, 0)
                    sock.connect(self._remote)
                got = self._exchange(sock)
                if got is None:  # a REQ socket without its reply is stuck: start a new one
                    sock.close(linger=0)
                    sock = None
                    break
                if math.isfinite(got[0]) and (best is None or got[0] < best[0]):
                    best = got
            with self._lock:
                if best is not None and generation == self._generation:
                    self._result = (best[1], best[0])
                    self.syncs += 1
                    wait = self._period_s
                else:
                    self.errors += int(best is None)
                    wait = self._retry_s
        if sock is not None:
            sock.close(linger=0)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(5)
