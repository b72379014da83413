"""The web viewer's ASGI app: one page and a JSON/PNG API (FastAPI).

Endpoints:

* ``GET /`` the page; ``GET /viewer.js``, ``GET /viewer.css`` its script and style;
* ``GET /api/config``: input ranges, defaults, the displays, the preview and full sizes;
* ``GET /api/scenes``: the scenes (built-in, from the command line, uploaded);
* ``GET /api/scenes/{name}/image.png``: a scene's all-in-focus image (sRGB PNG); 404 if unknown;
* ``GET /api/scenes/{name}/depth.png``: its depth map through a colour map (far dark, near bright);
* ``POST /api/scenes/upload``: the user's own RGB-D pair (multipart ``color``, ``depth``,
  optional ``name`` and ``fov_deg``), size-limited (413), kept only in a temporary folder;
* ``POST /api/compute``: one simulation (:class:`~gazelayer.web.schemas.ComputeRequest`) ->
  the tracker reading, V/W/U, the display's mode, view volume, layers, notices (what the display
  cannot do), PSNR/SSIM/FLIP and the images as PNG data URLs; with ``compare_with`` also a second
  display's and both SSIM maps. ``decomposed`` says whether the display's patterns were computed
  anew (``false``: the request only changed the eye's focus, or repeated one, and the cached
  patterns were perceived again), ``cached`` whether the whole answer was a repeat;
* ``GET /api/progress?client_id=...``: what that client's running computation is doing
  (stage, NTF iterations done of total).

Computations run on a small worker pool off the event loop, one per client at a time, behind one
bounded queue per client (:class:`~gazelayer.web.jobs.Scheduler`): a request overtaken by a
newer one of the same client is skipped if it has not started, or stopped at its next step if
the newer one wants other patterns, and answered ``{"stale": true}``; so is a request whose client
has gone. A decomposition another request is computing is waited for, not started again
(:class:`~gazelayer.web.jobs.Claims`). Out-of-range, non-finite or malformed inputs are answered 422 naming the field (never
echoing uploaded bytes), unknown scenes 404, a full queue 429.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
import time
from importlib import resources

from fastapi import FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response

from gazelayer import cost
from gazelayer.displays import COMPARED, DisplayKind
from gazelayer.fusion import DEFAULT_FUSION, Fusion
from gazelayer.planner import NTFSettings
from gazelayer.web import pipeline
from gazelayer.web.encode import SSIM_COLORMAP, colormap_stops, png_data_url
from gazelayer.web.jobs import Busy, Cancelled, Claims, LRUCache, Scheduler, Ticket
from gazelayer.web.pipeline import Effort
from gazelayer.web.scenes import MAX_FIELD_DEG, SceneStore, UploadTooLarge
from gazelayer.web.schemas import LIMITS, ComputeRequest

__all__ = ["ViewerConfig", "create_app"]


@dataclasses.dataclass(frozen=True)
class ViewerConfig:
    """Sizes and limits of one viewer.

    Attributes:
        full_px: simulation size in pixels across once the user stops (the refinement); also
            the largest size a request may ask for.
        preview_px: reduced size of the preview computed first after the gaze, the tracker or
            the display changed (same field, coarser pitch).
        fov_deg: field across of the built-in scenes in degrees, a centred window of the
            headset's 46 deg; ``None`` (default): ``full_px`` pixels at the prototype's pitch
            (46/1440 deg, 8.2 deg on 256 px).
        workers: computations run in parallel (of different clients; one per client).
        max_queue: requests one client may have waiting (429 beyond).
        max_upload_bytes: largest accepted file of an uploaded RGB-D pair, in bytes.
        max_uploads: uploaded scenes kept in memory (the oldest is dropped first).
        max_cached: decompositions and answers kept for reuse (each).
        effort: NTF settings and focal-stack spacing of the refinement. The defaults cap the
            NTF at 8 iterations and 5x5 pupil views (Eq. 1 asks for more on wide volumes), to
            stay interactive on a CPU; ``Effort()`` is the full computation.
        preview_effort: the same for the previews.
        max_request_bytes: the memory one request may take (:func:`gazelayer.web.pipeline.request_cost`,
            checked before any work; a larger request gets a 422 saying what drives its cost):
            4 GiB, stricter than the command line's 8 GiB, since ``workers`` requests run at once
            for clients the server does not know. (The static light field at 256 px, the
            heaviest request of the default viewer, takes 2.3 GB: its 43-slice NTF keeps every
            pupil cell's view of both layers.)
    """

    full_px: int = 256
    preview_px: int = 64
    fov_deg: float | None = None
    workers: int = 2
    max_queue: int = 4
    # the over-relaxed updates alone (not the runtime's momentum and line search, which cost
    # 1.2-1.6x per iteration): the viewer's budgets were measured with them
    effort: Effort = Effort(
        NTFSettings(max_iterations=8, max_views_side=5, momentum=False, line_search=False), spacing_dpt=0.1
    )
    preview_effort: Effort = Effort(
        NTFSettings(max_iterations=3, max_views_side=3, momentum=False, line_search=False), spacing_dpt=0.25
    )
    max_upload_bytes: int = 16 * 2**20
    max_uploads: int = 8
    max_cached: int = 32
    max_request_bytes: int = 4 * 2**30

    def __post_init__(self) -> None:
        lo, hi = LIMITS.size_px
        for name in ("full_px", "preview_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and lo <= v <= hi):
                raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {v!r}")
        if self.fov_deg is not None and not (
            isinstance(self.fov_deg, (int, float)) and 0 < self.fov_deg <= MAX_FIELD_DEG
        ):
            raise ValueError(f"fov_deg must lie in (0, {MAX_FIELD_DEG:g}] or be None, got {self.fov_deg!r}")
        if self.preview_px > self.full_px:
            raise ValueError(f"preview_px ({self.preview_px}) must not exceed full_px ({self.full_px})")
        for name in (
            "workers",
            "max_queue",
            "max_upload_bytes",
            "max_uploads",
            "max_cached",
            "max_request_bytes",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and v > 0):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        for name in ("effort", "preview_effort"):
            if not isinstance(getattr(self, name), Effort):
                raise ValueError(f"{name} must be a gazelayer.web.pipeline.Effort")

    @property
    def fov_rad(self) -> float | None:
        """:attr:`fov_deg` in radians."""
        return None if self.fov_deg is None else math.radians(self.fov_deg)


_STATIC = {"viewer.js": "text/javascript", "viewer.css": "text/css", "index.html": "text/html"}

OFFERED = COMPARED + tuple(k for k in DisplayKind if k not in COMPARED)
"""The displays the page offers: the paper's four, then ours forced into each mode."""


def _static(name: str) -> str:
    return resources.files("gazelayer.web").joinpath(name).read_text(encoding="utf-8")


def _plain_input(value):
    """A validation error's offending input, if short and JSON-safe; else ``None`` (no NaN, no
    uploaded bytes, no megabyte strings in a 422)."""
    if isinstance(value, bool) or value is None:
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else str(value)
    if isinstance(value, int):
        return value if abs(value) < 2**63 else "a very large integer"
    if isinstance(value, str):
        return value if len(value) <= 64 else None
    return None


def _validation_details(errors) -> list[dict]:
    out = []
    for e in errors:
        item = {
            "loc": [str(x) for x in e.get("loc", ())],
            "msg": str(e.get("msg", "invalid value")),
            "type": str(e.get("type", "")),
        }
        if "input" in e and (shown := _plain_input(e["input"])) is not None:
            item["input"] = shown
        out.append(item)
    return out


def create_app(
    config: ViewerConfig = ViewerConfig(),
    *,
    store: SceneStore | None = None,
    default_scene: str | None = None,
) -> FastAPI:
    """The viewer app.

    Args:
        config: sizes and limits.
        store: the scenes to offer (default: the built-in scenes at ``config.full_px``).
        default_scene: the scene the page opens with (default: the store's first).
    """
    if not isinstance(config, ViewerConfig):
        raise ValueError(f"config must be a ViewerConfig, got {type(config).__name__}")
    if store is None:
        store = SceneStore(config.full_px, config.fov_rad, max_uploads=config.max_uploads)
    if default_scene is not None and default_scene not in store:
        raise ValueError(f"default_scene {default_scene!r} is not one of {store.names()}")
    scheduler = Scheduler(config.workers, max_queue=config.max_queue)
    decompositions: LRUCache[tuple, pipeline.Decomposition] = LRUCache(config.max_cached)
    answers: LRUCache[tuple, dict] = LRUCache(config.max_cached)
    claims = Claims()  # decompositions being computed: not started twice (e.g. one static LF for all)

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI):
        try:
            yield
        finally:
            scheduler.shutdown()
            store.close()

    app = FastAPI(
        title="gazelayer viewer",
        lifespan=lifespan,
        description="Look through the simulated gaze-contingent layered headset.",
    )
    app.state.store = store
    app.state.config = config
    app.state.scheduler = scheduler
    app.state.decompositions = decompositions

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_details(exc.errors())}, status_code=422)

    @app.get("/", response_class=HTMLResponse)
    def index() -> HTMLResponse:
        return HTMLResponse(_static("index.html"))

    @app.get("/viewer.js")
    def script() -> Response:
        return Response(_static("viewer.js"), media_type=_STATIC["viewer.js"])

    @app.get("/viewer.css")
    def style() -> Response:
        return Response(_static("viewer.css"), media_type=_STATIC["viewer.css"])

    @app.get("/api/config")
    def get_config() -> dict:
        names = store.names()
        limits = LIMITS.model_dump()
        limits["size_px"] = (LIMITS.size_px[0], config.full_px)
        return {
            "limits": limits,
            "defaults": {
                k: v.default
                for k, v in ComputeRequest.model_fields.items()
                if k in ("accuracy_deg", "vergence_error_dpt", "seed")
            },
            "architectures": [k.value for k in OFFERED],
            "fusions": [f.value for f in Fusion],
            "fusion": DEFAULT_FUSION.value,
            "architecture_labels": {k.value: k.label for k in OFFERED},
            "uses_tracker": {k.value: pipeline.uses_tracker(k) for k in OFFERED},
            "full_px": config.full_px,
            "preview_px": config.preview_px,
            "max_upload_bytes": config.max_upload_bytes,
            "max_field_deg": MAX_FIELD_DEG,
            "ssim_colormap": colormap_stops(SSIM_COLORMAP),
            "default_scene": default_scene or (names[0] if names else None),
        }

    @app.get("/api/scenes")
    def list_scenes() -> list[dict]:
        return store.describe()

    def _known(name: str) -> None:
        if name not in store:
            raise HTTPException(404, f"unknown scene {name!r}; known: {store.names()}")

    def _token(name: str) -> int:
        try:
            return store.token(name)
        except KeyError:
            raise HTTPException(404, f"unknown scene {name!r}; known: {store.names()}") from None

    @app.get("/api/scenes/{name}/image.png")
    async def scene_image(name: str) -> Response:
        _known(name)
        png = await asyncio.to_thread(store.image_png, name)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})

    @app.get("/api/scenes/{name}/depth.png")
    async def scene_depth(name: str) -> Response:
        _known(name)
        png = await asyncio.to_thread(store.depth_png, name)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})

    @app.post("/api/scenes/upload")
    async def upload(
        color: UploadFile = File(..., description="your colour image"),
        depth: UploadFile = File(..., description="your depth map"),
        name: str | None = Form(None, max_length=64),
        fov_deg: float | None = Form(None, gt=0, le=MAX_FIELD_DEG),
    ) -> dict:
        try:
            color_bytes = await _read_limited(color, config.max_upload_bytes, "your colour image")
            depth_bytes = await _read_limited(depth, config.max_upload_bytes, "your depth map")
        except UploadTooLarge as exc:
            raise HTTPException(413, str(exc)) from None
        try:
            added = await asyncio.to_thread(
                store.add_upload,
                color_bytes,
                color.filename or "",
                depth_bytes,
                depth.filename or "",
                name,
                None if fov_deg is None else math.radians(fov_deg),
            )
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        live = {store.token(n) for n in store.names()}  # uploads dropped to make room: forget them
        decompositions.drop(lambda key: key[0] not in live)
        answers.drop(lambda key: key[0][0][0] not in live)
        return store.describe_one(added)

    @app.get("/api/progress")
    def progress(client_id: str) -> dict:
        running = scheduler.progress(client_id)
        return {"running": running is not None, **(running or {})}

    @app.post("/api/compute")
    async def compute(req: ComputeRequest, request: Request):
        token = _token(req.scene)
        size_px = req.size_px or config.full_px
        if size_px > config.full_px:
            raise HTTPException(
                422,
                f"size_px={size_px} exceeds this server's full size {config.full_px} px (the largest allowed)",
            )
        preview = size_px < config.full_px
        kinds = [req.architecture]
        if req.compare_with is not None and req.compare_with is not req.architecture:
            kinds.append(req.compare_with)
        keys = tuple(pipeline.decomposition_key(token, size_px, preview, req, k) for k in kinds)
        answer_key = (keys, req.true_focus_dpt)
        if (repeat := answers.get(answer_key)) is not None:
            return JSONResponse(
                repeat
                | {"request_id": req.request_id, "cached": True, "decomposed": False, "decomposed_for": []}
            )

        def job(ticket: Ticket) -> dict:
            return _simulate(req, ticket, kinds, keys, size_px, preview)

        owned = []
        try:
            for key in keys:  # a decomposition another request is computing: wait for it
                while decompositions.get(key) is None:
                    if claims.claim(key):
                        owned.append(key)
                        break
                    await claims.wait(key, request.is_disconnected)
            out = await scheduler.run(req.client_id, req.request_id, keys, job, request.is_disconnected)
        except Busy as exc:
            raise HTTPException(429, str(exc)) from None
        except Cancelled:
            out = None
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        except KeyError:  # the scene was dropped (uploads make room) while the request waited
            _known(req.scene)
            raise
        finally:
            for key in owned:
                claims.release(key)
        if out is None:
            return {"stale": True, "request_id": req.request_id}
        out = _finite(out)
        answers.put(answer_key, out)
        return JSONResponse(out)

    def _simulate(
        req: ComputeRequest,
        ticket: Ticket,
        kinds: list[DisplayKind],
        keys: tuple,
        size_px: int,
        preview: bool,
    ) -> dict:
        t0 = time.perf_counter()
        ticket.report("tracker")
        scene = store.at_size(req.scene, size_px)
        reading = pipeline.read_tracker(scene, req, req.scene)
        effort = config.preview_effort if preview else config.effort
        focus = reading.fixation_dpt if req.true_focus_dpt is None else float(req.true_focus_dpt)
        cached = {k: d for k, key in zip(kinds, keys) if (d := decompositions.get(key)) is not None}
        # the per-request limit, stricter than the command line's (a ValueError: 422)
        cost.check(
            pipeline.request_cost(scene, kinds, reading, focus, effort=effort, cached=cached),
            config.max_request_bytes,
        )
        decs, fresh = [], []
        for kind, key in zip(kinds, keys):
            dec = decompositions.get(key)
            if dec is None:
                dec = pipeline.decompose(scene, kind, reading, effort=effort, report=ticket.report)
                decompositions.put(key, dec)
                fresh.append(kind.value)
            decs.append(dec)
        ticket.report("perceiving")
        t1 = time.perf_counter()
        eye = decs[0].display.eye

        def truth(f: float):
            return store.ground_truth(req.scene, size_px, f, eye)

        seen = [pipeline.perceive(scene, d, focus, truth) for d in decs]
        main = pipeline.pack(scene, decs[0], seen[0])
        out = {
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
            **main,
        }
        out["images"]["ground_truth"] = png_data_url(seen[0].truth)
        if len(decs) > 1:
            other = pipeline.pack(scene, decs[1], seen[1])
            (out["images"]["ssim_map"], other["images"]["ssim_map"]), lo = pipeline.ssim_map_urls(seen)
            out["ssim_map_range"] = [lo, 1.0]
            out["comparison"] = other
        else:
            out["comparison"] = None
        now = time.perf_counter()
        out["seconds"] = now - t0
        out["perceive_seconds"] = now - t1
        return out

    return app


async def _read_limited(upload: UploadFile, limit: int, what: str) -> bytes:
    """The whole upload, refusing more than ``limit`` bytes without reading them all."""
    chunks, total = [], 0
    while chunk := await upload.read(1 << 16):
        total += len(chunk)
        if total > limit:
            raise UploadTooLarge(f"{what} is larger than the limit of {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


def _finite(obj):
    """JSON has no inf/NaN: map them to None (e.g. PSNR of identical images)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj
