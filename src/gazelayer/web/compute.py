"""``POST /api/compute``: one simulation of the viewer, on the scheduler, in one or two parts.

A request runs on the client's place in the :class:`~gazelayer.web.jobs.Scheduler` (one at a
time per client, the newest wins). Its work, in order: the tracker reading, the displays'
decompositions (cached, and computed once for all the requests that want one:
:class:`~gazelayer.web.jobs.Claims`), the perceived image (Eq. 2) and its PNG, then the ground
truth (cached per focus by the store), PSNR/SSIM, FLIP and, with ``compare_with``, the second
display and both SSIM maps. Between these steps a request that a newer one of the same client
has overtaken stops (answered ``{"stale": true}``): the newer one is for another eye focus or
gaze, and its decomposition, if it is the same, is cached by then.

With ``"stream": true`` the answer is NDJSON (``application/x-ndjson``), one JSON object a line,
each with a ``part``: ``"image"`` (everything but the quality: the page shows the perceived image
at once), then ``"metrics"`` (the quality, the ground truth, the comparison, the timings), or
``"end"`` with ``"stale": true`` when a newer request overtook it in between; a repeat of a
cached answer is one line, ``"full"``. Without it the answer is one JSON object, both parts
merged. Failures before the first part are HTTP errors (404 unknown scene, 422, 429).
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from collections.abc import Callable

from fastapi import HTTPException, Request
from fastapi.responses import JSONResponse, Response, StreamingResponse

from gazelayer import cost
from gazelayer.displays import DisplayKind
from gazelayer.web import pipeline
from gazelayer.web.config import ViewerConfig
from gazelayer.web.encode import png_data_url
from gazelayer.web.jobs import Busy, Cancelled, Claims, LRUCache, Scheduler, Ticket, none_if_cancelled
from gazelayer.web.scenes import SceneStore
from gazelayer.web.schemas import ComputeRequest

__all__ = ["Computer", "UnknownScene", "NDJSON"]

NDJSON = "application/x-ndjson"


class UnknownScene(KeyError):
    """The request names a scene the server does not hold (never had, or dropped, or lost in a
    restart): answered 404 with ``scene_gone`` naming it."""

    def __init__(self, name: str, known: list[str]) -> None:
        super().__init__(name)
        self.name, self.known = name, known

    def __str__(self) -> str:
        return f"unknown scene {self.name!r}; known: {self.known}"


class Computer:
    """The compute endpoint's state: the caches of decompositions and answers, the claims.

    Args:
        config: the viewer's sizes and efforts.
        store: the scenes.
        scheduler: the per-client queues and the worker pool.
    """

    def __init__(self, config: ViewerConfig, store: SceneStore, scheduler: Scheduler) -> None:
        self.config, self.store, self.scheduler = config, store, scheduler
        self.decompositions: LRUCache[tuple, pipeline.Decomposition] = LRUCache(config.max_cached)
        self.answers: LRUCache[tuple, dict] = LRUCache(config.max_cached)
        self.claims = Claims()  # decompositions being computed: not started twice (one static LF for all)

    def token(self, name: str) -> int:
        """The scene's cache token; :class:`UnknownScene` if the store does not hold it."""
        try:
            return self.store.token(name)
        except KeyError:
            raise UnknownScene(name, self.store.names()) from None

    def forget_dropped_scenes(self) -> None:
        """Drop the cached results of scenes the store no longer holds."""
        live = {self.store.token(n) for n in self.store.names()}
        self.decompositions.drop(lambda key: key[0] not in live)
        self.answers.drop(lambda key: key[0][0][0] not in live)

    async def handle(self, req: ComputeRequest, request: Request) -> Response:
        """Answer one compute request (see the module docstring)."""
        token = self.token(req.scene)
        size_px = req.size_px or self.config.full_px
        if size_px > self.config.full_px:
            raise HTTPException(
                422,
                f"size_px={size_px} exceeds this server's full size {self.config.full_px} px (the largest allowed)",
            )
        preview = size_px < self.config.full_px
        kinds = [req.architecture]
        if req.compare_with is not None and req.compare_with is not req.architecture:
            kinds.append(req.compare_with)
        keys = tuple(pipeline.decomposition_key(token, size_px, preview, req, k) for k in kinds)
        answer_key = (keys, req.true_focus_dpt)
        if (repeat := self.answers.get(answer_key)) is not None:
            out = repeat | {
                "request_id": req.request_id,
                "cached": True,
                "decomposed": False,
                "decomposed_for": [],
            }
            return _ndjson([out | {"part": "full"}]) if req.stream else JSONResponse(out)

        loop = asyncio.get_running_loop()
        first: asyncio.Future[dict] = loop.create_future()
        gone = asyncio.Event()  # the stream's reader left

        def publish(part: dict) -> None:  # from the worker thread
            loop.call_soon_threadsafe(lambda: first.done() or first.set_result(part))

        async def disconnected() -> bool:
            return gone.is_set() or await request.is_disconnected()

        def job(ticket: Ticket) -> dict:
            return self._simulate(req, ticket, kinds, keys, size_px, preview, publish if req.stream else None)

        owned: list = []
        try:
            for key in keys:  # a decomposition another request is computing: wait for it
                while self.decompositions.get(key) is None:
                    if self.claims.claim(key):
                        owned.append(key)
                        break
                    await self.claims.wait(key, disconnected)
            task = asyncio.ensure_future(
                none_if_cancelled(self.scheduler.run(req.client_id, req.request_id, keys, job, disconnected))
            )
            await asyncio.wait({first, task}, return_when=asyncio.FIRST_COMPLETED)
        except Cancelled:
            return self._release(owned, JSONResponse({"stale": True, "request_id": req.request_id}))
        except BaseException:
            self._release(owned, None)
            raise
        if not task.done():  # the image is out, the quality follows: the decompositions are cached
            self._release(owned, None)
            return StreamingResponse(self._rest(first.result(), task, answer_key, gone), media_type=NDJSON)
        self._release(owned, None)
        out = self._outcome(task, req)
        if out is None:
            return JSONResponse({"stale": True, "request_id": req.request_id})
        self.answers.put(answer_key, out)
        if not req.stream:
            return JSONResponse(out)
        if first.done():
            return _ndjson([first.result(), _metrics_part(out)])
        return _ndjson([out | {"part": "full"}])

    def _release(self, owned: list, response: Response | None) -> Response | None:
        for key in owned:
            self.claims.release(key)
        owned.clear()
        return response

    def _outcome(self, task: asyncio.Future, req: ComputeRequest) -> dict | None:
        """The finished computation's answer (JSON-safe), ``None`` if superseded; the HTTP error
        of a failure."""
        try:
            out = task.result()
        except Busy as exc:
            raise HTTPException(429, str(exc)) from None
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        except KeyError:  # the scene was dropped (uploads make room) while the request waited
            self.token(req.scene)
            raise
        return None if out is None else _finite(out)

    async def _rest(self, image_part: dict, task: asyncio.Future, answer_key: tuple, gone: asyncio.Event):
        """The stream after its first part: the quality, or the reason it is not coming."""
        try:
            yield _line(image_part)
            try:
                out = await asyncio.shield(task)
            except Exception as exc:  # the status line is sent: say it in the stream
                yield _line({"part": "end", "stale": False, "error": str(exc) or type(exc).__name__})
                return
            if out is None:
                yield _line({"part": "end", "stale": True, "request_id": image_part["request_id"]})
                return
            out = _finite(out)
            self.answers.put(answer_key, out)
            yield _line(_metrics_part(out))
        finally:
            gone.set()  # the reader has all, or left: a computation still running stops at its next step

    def _simulate(
        self,
        req: ComputeRequest,
        ticket: Ticket,
        kinds: list[DisplayKind],
        keys: tuple,
        size_px: int,
        preview: bool,
        publish: Callable[[dict], None] | None,
    ) -> dict:
        """The computation of one request on a worker thread (module docstring); ``publish``
        receives the image part as soon as it is ready."""
        t0 = time.perf_counter()
        ticket.report("tracker")
        store = self.store
        scene = store.at_size(req.scene, size_px)
        reading = pipeline.read_tracker(scene, req, req.scene)
        effort = self.config.preview_effort if preview else self.config.effort
        focus = reading.fixation_dpt if req.true_focus_dpt is None else float(req.true_focus_dpt)
        decs, fresh = self._decompositions(scene, kinds, keys, reading, focus, effort, ticket)
        t1 = time.perf_counter()
        _drop_if_overtaken(ticket)
        ticket.report("perceiving")
        image = pipeline.perceived_image(decs[0].shown, focus).clamp(0, 1)
        t2 = time.perf_counter()
        url = png_data_url(image)
        t3 = time.perf_counter()
        view = {
            "stale": False,
            "cached": False,
            "request_id": req.request_id,
            "scene": req.scene,
            "size_px": scene.width,
            "height_px": scene.height,
            "fov_deg": math.degrees(scene.fov_rad),
            "pitch_deg": math.degrees(scene.pitch_rad),
            "preview": preview,
            "decomposed": bool(fresh),
            "decomposed_for": fresh,
            "true_focus_dpt": focus,
            "focus_follows_gaze": req.true_focus_dpt is None,
            **pipeline.describe_reading(reading),
            "histogram": pipeline.depth_histogram(scene),
            **pipeline.pack_view(scene, decs[0], focus, url),
            "image_seconds": t3 - t0,
        }
        if publish is not None:
            publish(_finite(view | {"part": "image"}))
        _settle(ticket, self.config.metrics_settle_s)
        ticket.report("judging")
        eye = decs[0].display.eye

        def truth(f: float):
            return store.ground_truth(req.scene, size_px, f, eye)

        seen = [
            pipeline.judge(scene, decs[0], image, focus, truth, t2 - t1, lambda: _drop_if_overtaken(ticket))
        ]
        t4 = time.perf_counter()
        view["images"]["ground_truth"] = png_data_url(seen[0].truth)
        encode_s = (t3 - t2) + (time.perf_counter() - t4)
        view["metrics"] = seen[0].quality
        if len(decs) > 1:
            seen.append(pipeline.perceive(scene, decs[1], focus, truth))
            other = pipeline.pack(scene, decs[1], seen[1])
            (view["images"]["ssim_map"], other["images"]["ssim_map"]), lo = pipeline.ssim_map_urls(seen)
            view["ssim_map_range"] = [lo, 1.0]
            view["comparison"] = other
        else:
            view["comparison"] = None
        now = time.perf_counter()
        view["seconds"] = now - t0
        view["perceive_seconds"] = now - t1
        view["stage_seconds"] = {"decompose": t1 - t0, **seen[0].stage_seconds, "encode": encode_s}
        return view

    def _decompositions(self, scene, kinds, keys, reading, focus, effort, ticket: Ticket):
        """The displays' decompositions, cached or computed (after the memory check: a
        ValueError, 422); ``(decompositions, the displays computed anew)``."""
        cached = {k: d for k, key in zip(kinds, keys) if (d := self.decompositions.get(key)) is not None}
        # the per-request limit, stricter than the command line's
        cost.check(
            pipeline.request_cost(scene, kinds, reading, focus, effort=effort, cached=cached),
            self.config.max_request_bytes,
        )
        decs, fresh = [], []
        for kind, key in zip(kinds, keys):
            dec = self.decompositions.get(key)
            if dec is None:
                dec = pipeline.decompose(scene, kind, reading, effort=effort, report=ticket.report)
                self.decompositions.put(key, dec)
                fresh.append(kind.value)
            decs.append(dec)
        return decs, fresh


def _settle(ticket: Ticket, seconds: float) -> None:
    """Wait ``seconds`` for a newer request of the client, stopping this one (:class:`Cancelled`)
    as soon as one comes (:attr:`ViewerConfig.metrics_settle_s`)."""
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        _drop_if_overtaken(ticket)
        time.sleep(min(0.005, left))
    _drop_if_overtaken(ticket)


def _drop_if_overtaken(ticket: Ticket) -> None:
    """Stop a request a newer one of its client has overtaken (or whose client has gone)."""
    if ticket.superseded():
        raise Cancelled
    ticket.check()


_METRICS_KEYS = ("metrics", "comparison", "ssim_map_range", "seconds", "perceive_seconds", "stage_seconds")


def _metrics_part(out: dict) -> dict:
    """The second part of a streamed answer: the quality and what was computed with it."""
    part = {k: out[k] for k in _METRICS_KEYS if k in out}
    images = {k: v for k, v in out["images"].items() if k in ("ground_truth", "ssim_map")}
    return {"part": "metrics", "request_id": out["request_id"], "images": images, **part}


def _line(obj: dict) -> bytes:
    return (json.dumps(obj, allow_nan=False, separators=(",", ":")) + "\n").encode()


def _ndjson(parts: list[dict]) -> Response:
    return Response(b"".join(_line(p) for p in parts), media_type=NDJSON)


def _finite(obj):
    """JSON has no inf/NaN: map them to None (e.g. PSNR of identical images)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj
