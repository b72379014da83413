"""Request and response models of the web viewer's JSON API (validated by pydantic).

Every number carries its unit in its name (docs/design.md) and its allowed range in its ``Field``;
a value outside it, NaN, an infinity or a number too large for a float (``1e400``) is answered
with HTTP 422 and a message naming the field.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from gazelayer.displays import DisplayKind
from gazelayer.fusion import DEFAULT_FUSION, Fusion

__all__ = [
    "ComputeRequest",
    "Limits",
    "LIMITS",
    "MAX_REQUEST_ID",
]

MAX_REQUEST_ID = 2**53 - 1
"""Largest request id (JavaScript's largest exact integer, ``Number.MAX_SAFE_INTEGER``)."""


class Limits(BaseModel):
    """Allowed ranges of the viewer's inputs (the page's sliders read them from ``/api/config``).

    ``true_focus_dpt`` ends at 10 dpt (10 cm), about a young adult's near point: nearer
    accommodation is not a viewing condition, and the blur it implies would only cost time.
    """

    model_config = ConfigDict(frozen=True)

    accuracy_deg: tuple[float, float] = (0.05, 4.0)
    vergence_error_dpt: tuple[float, float] = (-2.0, 2.0)
    true_focus_dpt: tuple[float, float] = (0.0, 10.0)
    gaze_deg: tuple[float, float] = (-60.0, 60.0)
    size_px: tuple[int, int] = (16, 512)


LIMITS = Limits()


class ComputeRequest(BaseModel):
    """One simulation of the headset: where the eye looks and focuses, how good the tracker is.

    The eye looks at ``gaze_deg`` (visual angle from the field centre, x right, y down): both
    eyes verge on the scene point under the gaze. A synthetic tracker of accuracy
    ``accuracy_deg`` measures gaze and vergence with noise of that size
    (``gazelayer.tracking.sources.synthetic_sample``, seeded by ``seed``); ``vergence_error_dpt``
    is added to the measured vergence as a systematic error. The display computes its patterns
    from that reading. The eye then *accommodates* at ``true_focus_dpt`` (``None``: at the scene
    depth under the gaze, where it verges): the perceived image and the ground truth are for that
    focus. Changing only ``true_focus_dpt`` re-perceives the same patterns (no new decomposition).
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    scene: str = Field(min_length=1, max_length=64, description="scene name from /api/scenes")
    gaze_x_deg: float = Field(
        0.0,
        ge=LIMITS.gaze_deg[0],
        le=LIMITS.gaze_deg[1],
        description="true gaze, horizontal angle in degrees (right > 0)",
    )
    gaze_y_deg: float = Field(
        0.0,
        ge=LIMITS.gaze_deg[0],
        le=LIMITS.gaze_deg[1],
        description="true gaze, vertical angle in degrees (down > 0)",
    )
    accuracy_deg: float = Field(
        1.0,
        ge=LIMITS.accuracy_deg[0],
        le=LIMITS.accuracy_deg[1],
        description="eye-tracker accuracy in degrees",
    )
    vergence_error_dpt: float = Field(
        0.0,
        ge=LIMITS.vergence_error_dpt[0],
        le=LIMITS.vergence_error_dpt[1],
        description="systematic error of the measured vergence, dpt",
    )
    true_focus_dpt: float | None = Field(
        None,
        ge=LIMITS.true_focus_dpt[0],
        le=LIMITS.true_focus_dpt[1],
        description="where the eye accommodates, dpt; null: the scene depth at the gaze point",
    )
    architecture: DisplayKind = Field(
        DisplayKind.OURS, description="display architecture, a name of gazelayer.displays.DisplayKind"
    )
    fusion: Fusion = Field(
        DEFAULT_FUSION,
        description="how vergence and gaze become the view volume, a name of gazelayer.fusion.Fusion",
    )
    compare_with: DisplayKind | None = Field(
        None,
        description="a second display (a DisplayKind name) on the same gaze and focus, shown beside the first",
    )
    size_px: int | None = Field(
        None,
        ge=LIMITS.size_px[0],
        le=LIMITS.size_px[1],
        description="simulation size in pixels across (null: the server's full size, also "
        "the largest allowed); the field stays the scene's",
    )
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seed of the tracker noise")
    request_id: int = Field(0, ge=0, le=MAX_REQUEST_ID, description="client's increasing request counter")
    client_id: str = Field(
        "default",
        min_length=1,
        max_length=64,
        pattern=r"^[A-Za-z0-9_-]+$",
        description="client's id; the newest request of a client wins",
    )
    stream: bool = Field(
        False,
        description="answer in two NDJSON parts, the perceived image first and its quality after it "
        "(false: one JSON object)",
    )
