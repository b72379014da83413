"""The viewer's sizes and limits (:class:`ViewerConfig`) and the body-size limits of its POSTs."""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib

from gazelayer.planner import NTFSettings
from gazelayer.web.pipeline import Effort
from gazelayer.web.scenes import DEFAULT_MAX_STORED_BYTES, MAX_FIELD_DEG
from gazelayer.web.schemas import LIMITS

__all__ = ["ViewerConfig", "MAX_JSON_BODY_BYTES", "FORM_OVERHEAD_BYTES", "default_upload_dir"]

MAX_JSON_BODY_BYTES = 64 * 2**10
"""Body-size limit of a JSON POST (``/api/compute``) in bytes, 64 KiB: a request is under 1 KiB."""

FORM_OVERHEAD_BYTES = 2**20
"""What an upload's body may hold besides its two files (the multipart headers, the name, the
field, the depth unit), in bytes: 1 MiB."""


def default_upload_dir() -> pathlib.Path:
    """Where ``gazelayer serve`` keeps uploads by default: ``$XDG_CACHE_HOME/gazelayer/uploads``,
    or ``~/.cache/gazelayer/uploads``."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "gazelayer" / "uploads"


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
        max_upload_bytes: largest accepted file of an uploaded RGB-D pair, in bytes (16 MiB);
            an upload's whole body may hold two such files and :data:`FORM_OVERHEAD_BYTES`.
        max_uploads: uploaded scenes kept (the oldest is dropped first).
        upload_dir: the folder uploads are kept in across restarts; ``None`` (default): a
            temporary folder, so uploads last as long as the server (``gazelayer serve`` keeps
            them in :func:`default_upload_dir`).
        max_stored_upload_bytes: bound of ``upload_dir``'s contents in bytes (256 MiB; the
            oldest pairs are deleted beyond it).
        max_cached: decompositions and answers kept for reuse (each).
        effort: NTF settings and focal-stack spacing of the refinement. The defaults cap the
            NTF at 8 iterations and 5x5 pupil views (Eq. 1 asks for more on wide volumes), to
            stay interactive on a CPU; ``Effort()`` is the full computation.
        preview_effort: the same for the previews.
        metrics_settle_s: after a step's image is sent, its quality (ground truth, PSNR, SSIM,
            FLIP: 80-200 ms at 256 px) waits this long, in seconds, for a newer value of the same
            client; one that comes (a drag's next move) skips it, so the quality never holds up
            the next image (0.05 s; 0 starts it at once).
        max_request_bytes: the memory one request may take (:func:`gazelayer.web.pipeline.request_cost`,
            checked before any work; a larger request gets a 422 saying what drives its cost):
            4 GiB, stricter than the command line's 8 GiB, since ``workers`` requests run at once
            for clients the server does not know. (The static light field at 256 px, the
            heaviest request of the default viewer, is estimated at 1.21 GiB with its bounded
            effort, 15 slices and 3 x 3 cells; at 0.1 dpt and 5 x 5 cells, 43 slices, 2.84 GiB:
            the NTF keeps every pupil cell's view of both layers.)
    """

    full_px: int = 256
    preview_px: int = 64
    fov_deg: float | None = None
    workers: int = 2
    max_queue: int = 4
    # the over-relaxed updates alone (not the runtime's momentum and line search, which cost
    # 1.2-1.6x per iteration): the viewer's budgets were measured with them
    # The static light field's 0.8-5 dpt volume at 0.1 dpt is 43 slices: its stack is bounded by
    # what the eye tells apart (0.1 dpt moves the 4 mm pupil's blur by 0.72 px at this pitch, so
    # 0.3 dpt and 3 x 3 cells). Measured at 256 px (benchmarks/static_light_field.py, one thread):
    # 8.3-11 s of CPU instead of 32-44 s, PSNR within 0.5 dB of the 0.1 dpt / 5-cell result on
    # four scenes (-0.02 to +0.46 dB).
    effort: Effort = Effort(
        NTFSettings(max_iterations=8, max_views_side=5, momentum=False, line_search=False),
        spacing_dpt=0.1,
        static_lf=Effort(
            NTFSettings(max_iterations=8, max_views_side=3, momentum=False, line_search=False),
            spacing_dpt=0.3,
        ),
    )
    preview_effort: Effort = Effort(
        NTFSettings(max_iterations=3, max_views_side=3, momentum=False, line_search=False), spacing_dpt=0.25
    )
    max_upload_bytes: int = 16 * 2**20
    max_uploads: int = 8
    upload_dir: pathlib.Path | None = None
    max_stored_upload_bytes: int = DEFAULT_MAX_STORED_BYTES
    max_cached: int = 32
    max_request_bytes: int = 4 * 2**30
    metrics_settle_s: float = 0.05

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
            "max_stored_upload_bytes",
            "max_cached",
            "max_request_bytes",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and v > 0):
                raise ValueError(f"{name} must be a positive int, got {v!r}")
        settle = self.metrics_settle_s
        if isinstance(settle, bool) or not (isinstance(settle, (int, float)) and 0 <= settle <= 2):
            raise ValueError(f"metrics_settle_s must be a number of seconds in [0, 2], got {settle!r}")
        if self.upload_dir is not None and not isinstance(self.upload_dir, pathlib.Path):
            raise ValueError(f"upload_dir must be a pathlib.Path or None, got {self.upload_dir!r}")
        for name in ("effort", "preview_effort"):
            if not isinstance(getattr(self, name), Effort):
                raise ValueError(f"{name} must be a gazelayer.web.pipeline.Effort")

    @property
    def fov_rad(self) -> float | None:
        """:attr:`fov_deg` in radians."""
        return None if self.fov_deg is None else math.radians(self.fov_deg)

    @property
    def max_upload_body_bytes(self) -> int:
        """Body-size limit of an upload in bytes: its two files and :data:`FORM_OVERHEAD_BYTES`."""
        return 2 * self.max_upload_bytes + FORM_OVERHEAD_BYTES
