"""Scheduling the viewer's computations: one bounded queue per client, a small worker pool,
newest-request-wins, cancellation, progress, and a thread-safe LRU cache.

* Each client (``client_id``) runs at most one computation at a time; its other requests wait in
  its own queue of at most ``max_queue`` entries (more are refused). A waiting request is answered
  as superseded as soon as a newer request of the same client arrives, so a burst of slider moves
  costs one computation.
* The computations of different clients share ``workers`` threads. Since a client holds at most
  one of them, one slow client (a static light field) cannot starve another.
* A running computation is cancelled at its next step (:meth:`Ticket.check`) when its client has
  gone (the HTTP connection closed) or when a newer request of the client wants other work (a
  different ``key``); a newer request with the same key (the same decomposition, another focus)
  lets it finish, since it needs the result.
* A client's record is dropped when it has nothing queued or running, so request ids only
  compare between requests that overlap in time: a huge id cannot make later requests stale.
* :class:`Claims`: a result being computed for one request is not computed again for another
  (of any client) meanwhile; the later request waits, without a worker, and then finds it cached.
"""

from __future__ import annotations

import asyncio
import dataclasses
import threading
from collections import OrderedDict
from collections.abc import Awaitable, Callable, Hashable
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Generic, TypeVar

__all__ = ["Cancelled", "Busy", "Ticket", "Scheduler", "Claims", "LRUCache", "none_if_cancelled"]

K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class Cancelled(Exception):
    """The computation is no longer wanted (superseded by other work, or its client has gone)."""


async def none_if_cancelled(work: Awaitable[V]) -> V | None:
    """``await work``, ``None`` when it raised :class:`Cancelled`: a task whose reader left
    (the browser aborted the request) then ends without an exception that nobody retrieves
    (asyncio would log "Task exception was never retrieved" for every cancelled scrub step)."""
    try:
        return await work
    except Cancelled:
        return None


class Busy(Exception):
    """A client's queue, or the number of active clients, is full."""


@dataclasses.dataclass
class Progress:
    """What a running computation is doing: ``stage`` and ``done`` of ``total`` steps."""

    stage: str = "queued"
    done: int = 0
    total: int = 0


class _Client:
    def __init__(self) -> None:
        self.newest: tuple[int, Hashable] = (-1, None)  # (request id, key), swapped atomically
        self.waiting: set[Ticket] = set()
        self.running: Ticket | None = None
        self.cond = asyncio.Condition()


class Ticket:
    """One request's place in its client's queue; the computation polls :meth:`check`."""

    def __init__(self, client: _Client, request_id: int, key: Hashable) -> None:
        self._client = client
        self.request_id = request_id
        self.key = key
        self.gone = threading.Event()
        self.progress = Progress()

    def superseded(self) -> bool:
        """Whether a newer request of the same client has arrived."""
        return self._client.newest[0] > self.request_id

    def unwanted(self) -> bool:
        """Whether the client has gone, or a newer request of it wants a different computation."""
        newest_id, newest_key = self._client.newest
        return self.gone.is_set() or (newest_id > self.request_id and newest_key != self.key)

    def check(self) -> None:
        """Raise :class:`Cancelled` if the computation is no longer wanted."""
        if self.unwanted():
            raise Cancelled

    def report(self, stage: str, done: int = 0, total: int = 0) -> None:
        """Record progress (read by ``/api/progress``) and check for cancellation."""
        self.progress = Progress(stage, done, total)
        self.check()


class Scheduler:
    """Per-client bounded queues in front of a pool of ``workers`` threads (see the module
    docstring). Use from the event loop: ``await scheduler.run(client_id, request_id, key, job)``.

    Args:
        workers: worker threads (computations of different clients run in parallel).
        max_queue: requests a client may have waiting besides the running one.
        max_clients: clients with queued or running work at once.
        poll_s: how often, in s, a waiting or running request checks that its client is there.
    """

    def __init__(self, workers: int = 2, *, max_queue: int = 4, max_clients: int = 64, poll_s: float = 0.1):
        for name, v in (("workers", workers), ("max_queue", max_queue), ("max_clients", max_clients)):
            if isinstance(v, bool) or not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if not (isinstance(poll_s, (int, float)) and poll_s > 0):
            raise ValueError(f"poll_s must be a positive number of seconds, got {poll_s!r}")
        self.max_queue = max_queue
        self.max_clients = max_clients
        self.poll_s = float(poll_s)
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="gazelayer-web")
        self._clients: dict[str, _Client] = {}

    def progress(self, client_id: str) -> dict[str, Any] | None:
        """The running computation of ``client_id``: request id and progress, or ``None``."""
        client = self._clients.get(client_id)
        ticket = client.running if client is not None else None
        if ticket is None:
            return None
        p = ticket.progress
        return {"request_id": ticket.request_id, "stage": p.stage, "done": p.done, "total": p.total}

    def active_clients(self) -> int:
        """Clients with queued or running work."""
        return len(self._clients)

    async def run(
        self,
        client_id: str,
        request_id: int,
        key: Hashable,
        job: Callable[[Ticket], V],
        is_disconnected: Callable[[], Any] | None = None,
    ) -> V | None:
        """Queue ``job(ticket)`` for ``client_id`` and run it on a worker; ``None`` when a newer
        request superseded it while it waited.

        Args:
            client_id, request_id: the client and its request counter.
            key: what the job computes; a newer request with another key cancels it.
            job: the computation; it calls ``ticket.check()``/``ticket.report()`` between steps.
            is_disconnected: ``async () -> bool``, polled every ``poll_s`` while waiting and
                running; true cancels the request.

        Raises:
            Busy: the client's queue or the client table is full.
            Cancelled: the job was cancelled (it raised :class:`Cancelled`), or the client left
                while waiting.
        """
        client = self._clients.get(client_id)
        if client is None:
            if len(self._clients) >= self.max_clients:
                raise Busy(f"too many clients at once (at most {self.max_clients}); try again shortly")
            client = self._clients[client_id] = _Client()
        if request_id < client.newest[0]:
            return None  # a newer request of this client is already queued or running
        same = sum(t.request_id == request_id for t in client.waiting)  # older ones are superseded
        if same >= self.max_queue:
            raise Busy(f"client {client_id!r} has {same} requests waiting (at most {self.max_queue})")
        client.newest = (request_id, key)
        ticket = Ticket(client, request_id, key)
        client.waiting.add(ticket)
        try:
            async with client.cond:
                client.cond.notify_all()  # older waiters see that they are superseded
                while client.running is not None and not ticket.superseded():
                    try:
                        await asyncio.wait_for(client.cond.wait(), self.poll_s)
                    except TimeoutError:
                        pass
                    if is_disconnected is not None and await is_disconnected():
                        raise Cancelled
                if ticket.superseded():
                    return None
                client.running = ticket
        finally:
            client.waiting.discard(ticket)
            if client.running is not ticket:
                self._forget_if_idle(client_id, client)
        try:
            future = asyncio.get_running_loop().run_in_executor(self._pool, job, ticket)
            while True:
                done, _ = await asyncio.wait({future}, timeout=self.poll_s)
                if done:
                    return future.result()
                if is_disconnected is not None and not ticket.gone.is_set() and await is_disconnected():
                    ticket.gone.set()  # the job stops at its next check; wait for the worker
        finally:
            async with client.cond:
                client.running = None
                client.cond.notify_all()
            self._forget_if_idle(client_id, client)

    def _forget_if_idle(self, client_id: str, client: _Client) -> None:
        if client.running is None and not client.waiting and self._clients.get(client_id) is client:
            del self._clients[client_id]

    def shutdown(self) -> None:
        """Stop the workers (queued jobs are dropped, running ones finish)."""
        self._pool.shutdown(wait=False, cancel_futures=True)


class Claims:
    """Which results are being computed, by key (used on the event loop only): the first request
    that needs a key claims it; later requests wait until it is released, then look again (in the
    cache, or claim it themselves when the first one was cancelled)."""

    def __init__(self, poll_s: float = 0.1) -> None:
        self.poll_s = poll_s
        self._events: dict[Hashable, asyncio.Event] = {}

    def claim(self, key: Hashable) -> bool:
        """Claim ``key``; ``False`` if another request holds it."""
        if key in self._events:
            return False
        self._events[key] = asyncio.Event()
        return True

    def release(self, key: Hashable) -> None:
        """Release ``key`` (idempotent): its waiters wake up."""
        event = self._events.pop(key, None)
        if event is not None:
            event.set()

    async def wait(self, key: Hashable, is_disconnected: Callable[[], Any] | None = None) -> None:
        """Until ``key`` is released; :class:`Cancelled` if ``is_disconnected()`` says the client
        has gone meanwhile (polled every ``poll_s``)."""
        event = self._events.get(key)
        while event is not None and not event.is_set():
            try:
                await asyncio.wait_for(event.wait(), self.poll_s)
            except TimeoutError:
                if is_disconnected is not None and await is_disconnected():
                    raise Cancelled from None

    def __contains__(self, key: object) -> bool:
        return key in self._events


class LRUCache(Generic[K, V]):
    """A thread-safe mapping of at most ``max_entries`` items, least recently used dropped first."""

    def __init__(self, max_entries: int) -> None:
        if isinstance(max_entries, bool) or not (isinstance(max_entries, int) and max_entries >= 1):
            raise ValueError(f"max_entries must be an int >= 1, got {max_entries!r}")
        self._max = max_entries
        self._items: OrderedDict[K, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: K) -> V | None:
        with self._lock:
            if key not in self._items:
                return None
            self._items.move_to_end(key)
            return self._items[key]

    def put(self, key: K, value: V) -> None:
        with self._lock:
            self._items[key] = value
            self._items.move_to_end(key)
            while len(self._items) > self._max:
                self._items.popitem(last=False)

    def drop(self, predicate: Callable[[K], bool]) -> None:
        """Remove every entry whose key satisfies ``predicate``."""
        with self._lock:
            for key in [k for k in self._items if predicate(k)]:
                del self._items[key]

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
