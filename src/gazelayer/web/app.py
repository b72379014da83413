"""The web viewer's ASGI app: one page and a JSON/PNG API (FastAPI).

Endpoints:

* ``GET /`` the page; ``GET /viewer.js``, ``GET /strip.js`` (the depth strip), ``GET /viewer.css``
  its scripts and style;
* ``GET /api/config``: input ranges, defaults, the displays, the preview and full sizes, the
  upload limits (in bytes, and in MiB for the page);
* ``GET /api/health``: ``{"ok": true, "instance": ID}``, cheap: the page's heartbeat (``instance``
  is new at every start, so a restart between two beats is noticed too);
* ``GET /api/scenes``: the scenes (built-in, from the command line, uploaded);
* ``GET /api/scenes/{name}/image.png``: a scene's all-in-focus image (sRGB PNG); 404 if unknown;
* ``GET /api/scenes/{name}/depth.png``: its depth map through a colour map (far dark, near bright);
* ``POST /api/scenes/upload``: the user's own RGB-D pair (multipart ``color``, ``depth``,
  optional ``name``, ``fov_deg`` and ``depth_unit``: ``dpt``, ``m`` or ``mm``, default the
  file's convention), each file size-limited (413); kept in the upload folder
  (:class:`~gazelayer.web.config.ViewerConfig` ``upload_dir``) or only for the server's life;
  the answer says the unit its depth was read in (``depth_unit``, ``depth_read_as``);
* ``POST /api/compute``: one simulation (:class:`~gazelayer.web.schemas.ComputeRequest`), see
  :mod:`gazelayer.web.compute`: the tracker reading, V/W/U, the display's mode, view volume,
  layers, notices (what the display cannot do), PSNR/SSIM/FLIP and the images as PNG data URLs;
  with ``compare_with`` also a second display's and both SSIM maps; with ``stream`` in two parts,
  the image first. ``decomposed`` says whether the display's patterns were computed anew
  (``false``: the request only changed the eye's focus, or repeated one, and the cached patterns
  were perceived again), ``cached`` whether the whole answer was a repeat;
* ``GET /api/progress?client_id=...``: what that client's running computation is doing
  (stage, NTF iterations done of total).

Computations run on a small worker pool off the event loop, one per client at a time, behind one
bounded queue per client (:class:`~gazelayer.web.jobs.Scheduler`): a request overtaken by a
newer one of the same client is skipped if it has not started, or stopped at its next step, and
answered ``{"stale": true}``; so is a request whose client has gone. A decomposition another
request is computing is waited for, not started again (:class:`~gazelayer.web.jobs.Claims`).
Out-of-range, non-finite or malformed inputs, unknown JSON keys and unknown form fields are
answered 422 naming the field (never echoing uploaded bytes); unknown scenes 404 (with
``scene_gone`` naming it); a full queue 429; a POST body over its limit 413 (64 KiB for JSON, two
files and 1 MiB for an upload), before the body is parsed.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import uuid
from importlib import resources

from fastapi import FastAPI, File, Form, HTTPException, Request, UploadFile
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, Response

from gazelayer.displays import COMPARED, DisplayKind
from gazelayer.fusion import DEFAULT_FUSION, Fusion
from gazelayer.scene import DepthUnit
from gazelayer.web import pipeline
from gazelayer.web.compute import Computer, UnknownScene
from gazelayer.web.config import MAX_JSON_BODY_BYTES, ViewerConfig
from gazelayer.web.encode import SSIM_COLORMAP, colormap_stops
from gazelayer.web.jobs import Scheduler
from gazelayer.web.scenes import MAX_FIELD_DEG, SceneStore, UploadTooLarge, mib
from gazelayer.web.schemas import LIMITS, ComputeRequest

__all__ = ["ViewerConfig", "create_app", "BodyLimit", "UPLOAD_FIELDS"]

_STATIC = {
    "viewer.js": "text/javascript",
    "strip.js": "text/javascript",
    "viewer.css": "text/css",
    "index.html": "text/html",
}

OFFERED = COMPARED + tuple(k for k in DisplayKind if k not in COMPARED)
"""The displays the page offers: the paper's four, then ours forced into each mode."""

UPLOAD_FIELDS = ("color", "depth", "name", "fov_deg", "depth_unit")
"""The upload form's fields; any other is answered 422 naming it."""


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


_DRAIN_BYTES = 64 * 2**20
"""How much of a refused body is read (and dropped) before the 413 goes out: a client still
sending when the answer comes and the connection closes sees a network error instead of it."""


class BodyLimit:
    """ASGI middleware: every request body has a size limit; a larger one is answered 413 (JSON
    ``detail`` in MiB) before the app parses any of it. The body is read up to the limit and
    handed on whole; a larger one (by ``Content-Length`` or by what arrives) is read on and
    dropped, up to :data:`_DRAIN_BYTES`, and then refused.

    Args:
        app: the ASGI app.
        limits: ``{path: bytes}`` for the paths with their own limit.
        default_bytes: the limit of every other path.
    """

    def __init__(self, app, limits: dict[str, int], default_bytes: int) -> None:
        self.app, self.limits, self.default_bytes = app, dict(limits), default_bytes

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or scope["method"] in ("GET", "HEAD", "OPTIONS"):
            await self.app(scope, receive, send)
            return
        limit = self.limits.get(scope["path"], self.default_bytes)
        declared = dict(scope.get("headers") or ()).get(b"content-length")
        over = declared is not None and declared.isdigit() and int(declared) > limit
        chunks, total, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            chunk = message.get("body", b"")
            total += len(chunk)
            more = message.get("more_body", False)
            over = over or total > limit
            if over and (not more or total > _DRAIN_BYTES):
                await self._refuse(send, limit)
                return
            if not over:
                chunks.append(chunk)
        body, replayed = b"".join(chunks), False

        async def replay():
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()  # after the body: the disconnect

        await self.app(scope, replay, send)

    @staticmethod
    async def _refuse(send, limit: int) -> None:
        body = json.dumps(
            {"detail": f"the request body is larger than this endpoint's limit of {mib(limit)}"}
        )
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"connection", b"close")],
            }
        )
        await send({"type": "http.response.body", "body": body.encode()})


_DEFAULT = ViewerConfig()


def create_app(
    config: ViewerConfig = _DEFAULT,
    *,
    store: SceneStore | None = None,
    default_scene: str | None = None,
) -> FastAPI:
    """The viewer app.

    Args:
        config: sizes and limits.
        store: the scenes to offer (default: the built-in scenes at ``config.full_px`` and the
            uploads of ``config.upload_dir``).
        default_scene: the scene the page opens with (default: the store's first).
    """
    if not isinstance(config, ViewerConfig):
        raise ValueError(f"config must be a ViewerConfig, got {type(config).__name__}")
    if store is None:
        store = SceneStore(
            config.full_px,
            config.fov_rad,
            max_uploads=config.max_uploads,
            upload_dir=config.upload_dir,
            max_stored_bytes=config.max_stored_upload_bytes,
        )
    if default_scene is not None and default_scene not in store:
        raise ValueError(f"default_scene {default_scene!r} is not one of {store.names()}")
    scheduler = Scheduler(config.workers, max_queue=config.max_queue)
    computer = Computer(config, store, scheduler)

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
    app.state.decompositions = computer.decompositions
    app.add_middleware(
        BodyLimit,
        limits={"/api/scenes/upload": config.max_upload_body_bytes},
        default_bytes=MAX_JSON_BODY_BYTES,
    )

    @app.exception_handler(RequestValidationError)
    async def invalid_request(_request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_details(exc.errors())}, status_code=422)

    @app.exception_handler(UnknownScene)
    async def unknown_scene(_request: Request, exc: UnknownScene) -> JSONResponse:
        return JSONResponse({"detail": str(exc), "scene_gone": exc.name}, status_code=404)

    _page_routes(app, config, store, default_scene)
    _scene_routes(app, config, store, computer)

    @app.post("/api/compute")
    async def compute(req: ComputeRequest, request: Request) -> Response:
        return await computer.handle(req, request)

    @app.get("/api/progress")
    def progress(client_id: str) -> dict:
        running = scheduler.progress(client_id)
        return {"running": running is not None, **(running or {})}

    return app


def _page_routes(app: FastAPI, config: ViewerConfig, store: SceneStore, default_scene: str | None) -> None:
    """The page, its assets, its configuration and the heartbeat."""

    @app.get("/", response_class=HTMLResponse)
    def index() -> HTMLResponse:
        return HTMLResponse(_static("index.html"))

    @app.get("/viewer.js")
    def script() -> Response:
        return Response(_static("viewer.js"), media_type=_STATIC["viewer.js"])

    @app.get("/strip.js")
    def strip_script() -> Response:
        return Response(_static("strip.js"), media_type=_STATIC["strip.js"])

    @app.get("/viewer.css")
    def style() -> Response:
        return Response(_static("viewer.css"), media_type=_STATIC["viewer.css"])

    instance = uuid.uuid4().hex  # a new one for every start: the page notices a restart

    @app.get("/api/health")
    def health() -> dict:
        return {"ok": True, "instance": instance}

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
            "max_upload_mib": config.max_upload_bytes / 2**20,
            "depth_units": [u.value for u in DepthUnit],
            "uploads_kept": store.upload_dir is not None,
            "max_field_deg": MAX_FIELD_DEG,
            "ssim_colormap": colormap_stops(SSIM_COLORMAP),
            "default_scene": default_scene or (names[0] if names else None),
        }


def _scene_routes(app: FastAPI, config: ViewerConfig, store: SceneStore, computer: Computer) -> None:
    """The scene list, their images and the upload."""

    @app.get("/api/scenes")
    def list_scenes() -> list[dict]:
        return store.describe()

    @app.get("/api/scenes/{name}/image.png")
    async def scene_image(name: str) -> Response:
        computer.token(name)
        png = await asyncio.to_thread(store.image_png, name)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})

    @app.get("/api/scenes/{name}/depth.png")
    async def scene_depth(name: str) -> Response:
        computer.token(name)
        png = await asyncio.to_thread(store.depth_png, name)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})

    @app.post("/api/scenes/upload")
    async def upload(
        request: Request,
        color: UploadFile = File(..., description="your colour image"),
        depth: UploadFile = File(..., description="your depth map"),
        name: str | None = Form(None, max_length=64),
        fov_deg: float | None = Form(None, gt=0, le=MAX_FIELD_DEG),
        depth_unit: DepthUnit | None = Form(None, description="unit of the depth values"),  # noqa: B008 (a FastAPI marker)
    ) -> dict:
        unknown = [k for k in dict.fromkeys((await request.form()).keys()) if k not in UPLOAD_FIELDS]
        if unknown:
            detail = [
                {
                    "loc": ["body", k[:64]],
                    "msg": f"unknown field; the upload form has {', '.join(UPLOAD_FIELDS)}",
                    "type": "extra_forbidden",
                }
                for k in unknown
            ]
            return JSONResponse({"detail": detail}, status_code=422)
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
                depth_unit,
            )
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        computer.forget_dropped_scenes()  # uploads dropped to make room
        return store.describe_one(added)


async def _read_limited(upload: UploadFile, limit: int, what: str) -> bytes:
    """The whole upload, refusing more than ``limit`` bytes without reading them all."""
    chunks, total = [], 0
    while chunk := await upload.read(1 << 16):
        total += len(chunk)
        if total > limit:
            raise UploadTooLarge(f"{what} is larger than the limit of {mib(limit)}")
        chunks.append(chunk)
    return b"".join(chunks)
