"""The web viewer's ASGI app: one page and a JSON/PNG API (FastAPI).

Endpoints:

* ``GET /`` the page; ``GET /viewer.js``, ``GET /viewer.css`` its script and style;
* ``GET /api/config``: input ranges, defaults, the preview and full sizes;
* ``GET /api/scenes``: the scenes (built-in, from the command line, uploaded);
* ``GET /api/scenes/{name}/image.png``: a scene's all-in-focus image (sRGB PNG); 404 if unknown;
* ``POST /api/scenes/upload``: the user's own RGB-D pair (multipart ``color``, ``depth``),
  size-limited (413), kept only in a temporary folder;
* ``POST /api/compute``: one simulation (:class:`~gazelayer.web.schemas.ComputeRequest`) ->
  mode, view volume, V/W/U, layer positions, PSNR/SSIM/FLIP and the images as PNG data URLs.

Simulations run on a one-thread pool, off the event loop (scene images and uploads on the
default pool, so they never wait behind a simulation). A request overtaken by a newer one of
the same client is skipped if it has not started, or stopped at its next NTF iteration, and
answered ``{"stale": true}``.
Out-of-range inputs are answered 422 with a message, unknown scenes 404.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor
from importlib import resources

from fastapi import FastAPI, File, Form, HTTPException, UploadFile
from fastapi.responses import HTMLResponse, JSONResponse, Response

from gazelayer.displays import COMPARED, NTFSettings
from gazelayer.web import pipeline
from gazelayer.web.jobs import LatestRequests
from gazelayer.web.pipeline import Effort
from gazelayer.web.scenes import SceneStore, UploadTooLarge
from gazelayer.web.schemas import LIMITS, ComputeRequest

__all__ = ["ViewerConfig", "create_app"]


@dataclasses.dataclass(frozen=True)
class ViewerConfig:
    """Sizes and limits of one viewer.

    Attributes:
        full_px: simulation size in pixels across once the user stops (the refinement).
        preview_px: reduced size while a slider moves (same field, coarser pitch).
        fov_deg: field across of the built-in scenes in degrees, a centred window of the
            headset's 46 deg; ``None``: ``full_px`` pixels at the prototype's pitch (46/1440 deg).
            The default, 6 deg on 64 pixels, is 2.9 times the prototype's pitch: a window wide
            enough to hold several depths of each scene, with blur of several pixels, small
            enough to compute on a CPU.
        max_upload_bytes: largest accepted file of an uploaded RGB-D pair, in bytes.
        max_uploads: uploaded scenes kept in memory (the oldest is dropped first).
        effort: NTF settings and focal-stack spacing of the refinement. The defaults cap the
            NTF at 8 iterations and 5x5 pupil views (Eq. 1 asks for more on wide volumes), to
            stay interactive on a CPU; ``Effort()`` is the full computation.
        preview_effort: the same for the previews while a slider moves.
    """

    full_px: int = 64
    preview_px: int = 32
    fov_deg: float | None = 6.0
    effort: Effort = Effort(NTFSettings(max_iterations=8, max_views_side=5), spacing_dpt=0.1)
    preview_effort: Effort = Effort(NTFSettings(max_iterations=3, max_views_side=3), spacing_dpt=0.25)
    max_upload_bytes: int = 16 * 2**20
    max_uploads: int = 8

    def __post_init__(self) -> None:
        lo, hi = LIMITS.size_px
        for name in ("full_px", "preview_px"):
            v = getattr(self, name)
            if not (isinstance(v, int) and lo <= v <= hi):
                raise ValueError(f"{name} must be an int in [{lo}, {hi}], got {v!r}")
        if self.fov_deg is not None and not (
            isinstance(self.fov_deg, (int, float)) and 0 < self.fov_deg <= 90
        ):
            raise ValueError(f"fov_deg must lie in (0, 90] or be None, got {self.fov_deg!r}")
        if self.preview_px > self.full_px:
            raise ValueError(f"preview_px ({self.preview_px}) must not exceed full_px ({self.full_px})")
        if not (isinstance(self.max_upload_bytes, int) and self.max_upload_bytes > 0):
            raise ValueError(f"max_upload_bytes must be a positive int, got {self.max_upload_bytes!r}")
        if not (isinstance(self.max_uploads, int) and self.max_uploads > 0):
            raise ValueError(f"max_uploads must be a positive int, got {self.max_uploads!r}")
        for name in ("effort", "preview_effort"):
            if not isinstance(getattr(self, name), Effort):
                raise ValueError(f"{name} must be a gazelayer.web.pipeline.Effort")

    @property
    def fov_rad(self) -> float | None:
        """:attr:`fov_deg` in radians."""
        return None if self.fov_deg is None else math.radians(self.fov_deg)


_STATIC = {"viewer.js": "text/javascript", "viewer.css": "text/css", "index.html": "text/html"}


def _static(name: str) -> str:
    return resources.files("gazelayer.web").joinpath(name).read_text(encoding="utf-8")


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
    executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gazelayer-web")
    latest = LatestRequests()

    @contextlib.asynccontextmanager
    async def lifespan(_app: FastAPI):
        try:
            yield
        finally:
            executor.shutdown(wait=False, cancel_futures=True)
            store.close()

    app = FastAPI(
        title="gazelayer viewer",
        lifespan=lifespan,
        description="Look through the simulated gaze-contingent layered headset.",
    )
    app.state.store = store
    app.state.config = config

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
        return {
            "limits": LIMITS.model_dump(),
            "defaults": {
                k: v.default
                for k, v in ComputeRequest.model_fields.items()
                if k in ("accuracy_deg", "vergence_error_dpt", "seed")
            },
            "architectures": [k.value for k in COMPARED],
            "full_px": config.full_px,
            "preview_px": config.preview_px,
            "max_upload_bytes": config.max_upload_bytes,
            "default_scene": default_scene or (names[0] if names else None),
        }

    @app.get("/api/scenes")
    def list_scenes() -> list[dict]:
        return store.describe()

    def _known(name: str) -> None:
        if name not in store:
            raise HTTPException(404, f"unknown scene {name!r}; known: {store.names()}")

    @app.get("/api/scenes/{name}/image.png")
    async def scene_image(name: str) -> Response:
        _known(name)
        png = await asyncio.to_thread(store.image_png, name)
        return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})

    @app.post("/api/scenes/upload")
    async def upload(
        color: UploadFile = File(...),
        depth: UploadFile = File(...),
        name: str | None = Form(None, max_length=64),
        fov_deg: float | None = Form(None, gt=0, le=90),
    ) -> dict:
        try:
            color_bytes = await _read_limited(color, config.max_upload_bytes, "color")
            depth_bytes = await _read_limited(depth, config.max_upload_bytes, "depth")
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
        return store.describe_one(added)

    @app.post("/api/compute")
    async def compute(req: ComputeRequest):
        _known(req.scene)
        latest.arrived(req.client_id, req.request_id)
        size_px = req.size_px or config.full_px
        preview = size_px < config.full_px

        def stale() -> bool:
            return latest.is_stale(req.client_id, req.request_id)

        def job():
            if stale():
                return None
            scene = store.at_size(req.scene, size_px)
            effort = config.preview_effort if preview else config.effort

            def truth(focus_dpt, eye):
                return store.ground_truth(req.scene, size_px, focus_dpt, eye)

            try:
                return pipeline.simulate(
                    scene, req, effort=effort, preview=preview, is_stale=stale, ground_truth=truth
                )
            except pipeline.Superseded:
                return None

        loop = asyncio.get_running_loop()
        try:
            result = await loop.run_in_executor(executor, job)
        except ValueError as exc:
            raise HTTPException(422, str(exc)) from None
        if result is None:
            return {"stale": True, "request_id": req.request_id}
        return JSONResponse(_finite(result))

    return app


async def _read_limited(upload: UploadFile, limit: int, what: str) -> bytes:
    """The whole upload, refusing more than ``limit`` bytes without reading them all."""
    chunks, total = [], 0
    while chunk := await upload.read(1 << 16):
        total += len(chunk)
        if total > limit:
            raise UploadTooLarge(f"{what} file is larger than the limit of {limit} bytes")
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
