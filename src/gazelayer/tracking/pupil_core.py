"""Live gaze from Pupil Core (Pupil Capture / Service) over its network API (paper Sec. 4).

Protocol (Pupil Core network API): a ZeroMQ REQ socket to Pupil Remote (default
``tcp://127.0.0.1:50020``) sends ``"SUB_PORT"`` and receives the port of the IPC backbone's
publisher; a SUB socket connected to it and subscribed to ``gaze.3d.01.`` (binocular 3-D gaze)
receives multipart messages ``[topic, msgpack payload, ...]``. Payloads are decoded with
``msgpack.unpackb(raw=False, strict_map_key=False)`` (older Pupil versions send integer map keys
such as ``eye_centers_3d = {0: ..., 1: ...}``) and converted by
:func:`gazelayer.tracking.sources.decode_gaze_datum`.

Everything is non-blocking: :meth:`PupilCoreSource.poll` advances a small connection state
machine (ask -> wait for the reply at most ``request_timeout_s`` -> subscribe) and drains at most
``max_messages`` queued messages. When no data arrives for ``reconnect_after_s`` it asks Pupil
Remote again; a new port (Pupil restarted) gets a new subscription and ordering restarts.
"""

from __future__ import annotations

import enum
import math
import re

import msgpack
import zmq

from gazelayer.checks import real_number
from gazelayer.tracking.sources import DecodeConfig, Intake, Received, SourceStats

__all__ = ["PupilCoreSource", "ConnectionState", "parse_address"]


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


class PupilCoreSource:
    """Gaze samples from Pupil Capture's network API (satisfies
    :class:`~gazelayer.tracking.sources.GazeSource`).

    Args:
        remote: Pupil Remote's address, ``tcp://HOST:PORT``.
        topic: subscription topic (binocular 3-D gaze by default).
        config: decoding rules.
        request_timeout_s: how long to wait for Pupil Remote's reply (s) before retrying.
        retry_s: pause before asking again after a failed request (s).
        reconnect_after_s: silence (s) after which Pupil Remote is asked for the port again.
        max_messages: messages drained per poll at most (the rest wait for the next poll).
        rcv_hwm: ZeroMQ receive high-water mark (messages buffered at most; older ones are lost).
        context: a ``zmq.Context`` (the shared instance by default).
    """

    def __init__(
        self,
        remote: str = "tcp://127.0.0.1:50020",
        topic: str = "gaze.3d.01.",
        *,
        config: DecodeConfig = DecodeConfig(),
        request_timeout_s: float = 0.5,
        retry_s: float = 0.5,
        reconnect_after_s: float = 1.0,
        max_messages: int = 1000,
        rcv_hwm: int = 2000,
        context: zmq.Context | None = None,
    ) -> None:
        self.host, self.port = parse_address(remote)
        self.remote = f"tcp://{self.host}:{self.port}"
        if not isinstance(topic, str):
            raise ValueError(f"topic must be a str, got {topic!r}")
        self.topic = topic
        for name, v in (
            ("request_timeout_s", request_timeout_s),
            ("retry_s", retry_s),
            ("reconnect_after_s", reconnect_after_s),
        ):
            real_number(name, v, positive=True)
        if not (isinstance(max_messages, int) and max_messages > 0):
            raise ValueError(f"max_messages must be a positive int, got {max_messages!r}")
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
        self._asked_at = -math.inf
        self._retry_at = -math.inf
        self._last_data = -math.inf
        self.connections = 0
        self.errors = 0

    @property
    def stats(self) -> SourceStats:
        return self._intake.stats

    # -- connection state machine -----------------------------------------------------------
    def _close_req(self) -> None:
        if self._req is not None:
            self._req.close(linger=0)
            self._req = None

    def _ask(self, now: float) -> None:
        self._close_req()
        self._req = self._ctx.socket(zmq.REQ)
        self._req.setsockopt(zmq.LINGER, 0)
        self._req.connect(self.remote)
        try:
            self._req.send_string("SUB_PORT", zmq.NOBLOCK)
        except zmq.ZMQError:
            self._close_req()
            self._retry_at = now + self.retry_s
            return
        self._asked_at = now
        self.state = ConnectionState.ASKING

    def _subscribe(self, port: int, now: float) -> None:
        if self._sub is not None and port == self.sub_port:
            return
        if self._sub is not None:
            self._sub.close(linger=0)
        self._sub = self._ctx.socket(zmq.SUB)
        self._sub.setsockopt(zmq.LINGER, 0)
        self._sub.setsockopt(zmq.RCVHWM, self.rcv_hwm)
        self._sub.connect(f"tcp://{self.host}:{port}")
        self._sub.setsockopt_string(zmq.SUBSCRIBE, self.topic)
        if self.sub_port is not None:
            self._intake.restart()  # Pupil restarted: its clock may have too
        self.sub_port = port
        self.connections += 1
        self._last_data = now

    def _service(self, now: float) -> None:
        if self.state is ConnectionState.ASKING:
            assert self._req is not None
            if self._req.poll(0, zmq.POLLIN):
                try:
                    reply = self._req.recv_string(zmq.NOBLOCK)
                    port = int(reply)
                    if not 0 < port < 65536:
                        raise ValueError(reply)
                except (zmq.ZMQError, ValueError, UnicodeDecodeError):
                    self.errors += 1
                    self._close_req()
                    self.state = ConnectionState.SUBSCRIBED if self._sub is not None else ConnectionState.IDLE
                    self._retry_at = now + self.retry_s
                    return
                self._close_req()
                self._subscribe(port, now)
                self._last_data = now  # the port was checked just now
                self.state = ConnectionState.SUBSCRIBED
            elif now - self._asked_at > self.request_timeout_s:
                self._close_req()
                self.state = ConnectionState.SUBSCRIBED if self._sub is not None else ConnectionState.IDLE
                self._retry_at = now + self.retry_s
                self._last_data = now if self._sub is not None else self._last_data
        elif self.state is ConnectionState.IDLE:
            if now >= self._retry_at:
                self._ask(now)
        elif now - self._last_data > self.reconnect_after_s and now >= self._retry_at:
            self._ask(now)  # silent for a while: has Pupil restarted on another port?

    # -- the GazeSource interface -----------------------------------------------------------------
    def poll(self, now_s: float) -> list[Received]:
        """Advance the connection and return the samples that arrived (runtime time ``now_s``)."""
        now = float(now_s)
        self._service(now)
        out: list[Received] = []
        if self._sub is None:
            return out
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
                    msgpack.unpackb(parts[1], raw=False, strict_map_key=False) if len(parts) >= 2 else None
                )
            except Exception:
                datum = None
            r = self._intake.take(datum, now)
            if r is not None:
                out.append(r)
        return out

    def close(self) -> None:
        self._close_req()
        if self._sub is not None:
            self._sub.close(linger=0)
            self._sub = None
        self.state = ConnectionState.IDLE
