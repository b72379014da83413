"""Where the eye looks in a study's scene: focus distances and gaze windows (paper Sec. 5.3).

Reduced-size studies keep the prototype's angular pitch by cropping the field (docs/design.md), but a
small centred crop is nearly flat in depth, so the front, centre and back focus distances of
Table 1 would all see the same patch. Instead, as the paper does on its full images:

1. the scene is rendered over the display's **whole field** at its back pitch
   (:func:`full_field_scene`: 1440 px for the built-ins on the prototype; the Middlebury miniature
   at its own 741 x 500 pixels);
2. the three true focus distances come from the **whole scene's** depth (:func:`focus_distances`:
   95th and 5th percentiles in dpt and their midpoint);
3. for each focus the gaze is put on a surface at that depth (:func:`pick_window`): among the
   ``n_px``-pixel windows of the field whose central patch lies on one surface within
   ``tol_dpt`` of the target depth, the one with the most texture, preferring a depth edge;
   the true focus is then the depth of that surface (the distance the eye accommodates to).

Everything is deterministic; :func:`crop` cuts the window out as a :class:`gazelayer.scene.Scene`
at the same pitch.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch

from gazelayer import scene as scene_mod
from gazelayer.optics import DisplaySpec
from gazelayer.scene import Scene

__all__ = [
    "MIDDLEBURY_SCALE",
    "FocusWindow",
    "full_field_scene",
    "focus_distances",
    "pick_window",
    "focus_windows",
    "volume_window",
    "crop",
]

#: Geometric scale of the Middlebury miniature (0.8-1.9 dpt instead of 0.20-0.47 dpt as captured).
MIDDLEBURY_SCALE = scene_mod.MIDDLEBURY_SCALE


@dataclass(frozen=True)
class FocusWindow:
    """A window of a full-field scene and the gaze at its centre.

    Attributes:
        row_px, col_px: the window's top-left pixel in the full-field scene.
        n_px: the window's side in pixels.
        target_dpt: the depth that was asked for, in dpt.
        focus_dpt: the depth of the surface under the gaze (mean of the central patch), in dpt:
            the true focus distance.
        gaze_rad: ``(x, y)`` visual angle of the window's centre from the field's centre, in rad.
    """

    row_px: int
    col_px: int
    n_px: int
    target_dpt: float
    focus_dpt: float
    gaze_rad: tuple[float, float]

    def to_dict(self) -> dict:
        return {
            "row_px": self.row_px,
            "col_px": self.col_px,
            "n_px": self.n_px,
            "target_dpt": self.target_dpt,
            "focus_dpt": self.focus_dpt,
            "gaze_deg": [math.degrees(a) for a in self.gaze_rad],
        }


@functools.lru_cache(maxsize=8)
def full_field_scene(
    name: str, field_px: int, pitch_rad: float, middlebury_scale: float = MIDDLEBURY_SCALE
) -> Scene:
    """Scene ``name`` over a whole field at ``pitch_rad`` (rad per back pixel), cached per process.

    Built-ins (:func:`gazelayer.scene.builtin`) are ``field_px`` square (the display's back
    panel, 1440 px on the prototype; a few seconds to render); ``"middlebury"`` is the Middlebury
    miniature (scale ``middlebury_scale``, default :data:`MIDDLEBURY_SCALE`: 0.8-1.9 dpt) at its own
    741 x 500 pixels, one image pixel per display pixel (``field_px`` unused). Callers must not
    modify the tensors.
    """
    if not (isinstance(field_px, int) and field_px > 0):
        raise ValueError(f"field_px must be a positive int, got {field_px!r}")
    if not (math.isfinite(pitch_rad) and pitch_rad > 0):
        raise ValueError(f"pitch_rad must be > 0, got {pitch_rad!r}")
    if name == "middlebury":
        m = scene_mod.middlebury(middlebury_scale)
        return Scene(m.color, m.depth_dpt, m.width * pitch_rad, m.name)
    return scene_mod.builtin(name, field_px, field_px * pitch_rad)


def focus_distances(depth_dpt: torch.Tensor, display: DisplaySpec) -> dict[str, float]:
    """Table 1's three true focus distances of a scene in dpt: front (95th percentile of its depth
    in dpt), back (5th percentile) and centre (their midpoint), clamped to the display's reachable
    range. Pass the **whole** scene's depth ``(H, W)`` (dpt)."""
    if not (isinstance(depth_dpt, torch.Tensor) and depth_dpt.ndim == 2 and depth_dpt.numel() > 0):
        raise ValueError(
            f"depth_dpt must be a non-empty (H, W) tensor, got {getattr(depth_dpt, 'shape', depth_dpt)}"
        )
    flat = depth_dpt.flatten().double()
    if flat.numel() > 1 << 20:  # torch.quantile's input limit; a regular subsample is as good
        flat = flat[:: math.ceil(flat.numel() / (1 << 20))]
    q = torch.quantile(flat, torch.tensor([0.05, 0.95], dtype=torch.float64))
    back, front = (min(max(float(v), display.far_limit_dpt), display.near_limit_dpt) for v in q)
    return {"front": front, "center": (front + back) / 2, "back": back}


def _integral(x: torch.Tensor) -> torch.Tensor:
    """The integral image of ``x`` ``(H, W)``: ``(H + 1, W + 1)`` float64 with a zero first row and column."""
    s = torch.zeros(x.shape[0] + 1, x.shape[1] + 1, dtype=torch.float64, device=x.device)
    s[1:, 1:] = x.double().cumsum(0).cumsum(1)
    return s


def _box_means(s: torch.Tensor, k: int, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """Means over the ``k x k`` boxes with top-left corners ``rows x cols`` from the integral image ``s``."""
    r, c = rows[:, None], cols[None, :]
    return (s[r + k, c + k] - s[r, c + k] - s[r + k, c] + s[r, c]) / (k * k)


def _gradient(scene: Scene) -> torch.Tensor:
    """The luminance-gradient magnitude ``(H, W)`` (float64) of ``scene``: |d/dx| + |d/dy|."""
    lum = scene.color.double().mean(0)
    grad = torch.zeros_like(lum)
    grad[:, :-1] += (lum[:, 1:] - lum[:, :-1]).abs()
    grad[:-1, :] += (lum[1:, :] - lum[:-1, :]).abs()
    return grad


def _gaze_rad(scene: Scene, row_px: int, col_px: int, n_px: int) -> tuple[float, float]:
    """The visual angle ``(x, y)`` in rad of the centre of a window from the field's centre."""
    pitch, h, w = scene.pitch_rad, scene.height, scene.width
    return ((col_px + n_px / 2 - w / 2) * pitch, (row_px + n_px / 2 - h / 2) * pitch)


def pick_window(
    scene: Scene,
    n_px: int,
    target_dpt: float,
    *,
    tol_dpt: float = 0.05,
    edge_dpt: float = 0.5,
    stride_px: int | None = None,
) -> FocusWindow:
    """The ``n_px``-pixel window of ``scene`` to look at for a focus at ``target_dpt`` (dpt).

    Candidates are the windows (top-left corners every ``stride_px``, default ``n_px // 8``) whose
    central patch (``max(3, n_px // 8)`` px) lies on one surface at the target depth: patch mean
    within ``tol_dpt`` of ``target_dpt`` and patch standard deviation below ``tol_dpt / 2`` (dpt).
    Among them, the largest ``texture * (1 + min(depth_std / edge_dpt, 1))``, where ``texture``
    is the geometric mean of the mean luminance-gradient magnitude over the window and over its
    central half, and ``depth_std`` the standard deviation of the window's depth (dpt): detail to
    see, and up to twice the score for a depth edge. Where no surface lies within ``tol_dpt`` of
    the target, the nearest one is taken (``FocusWindow.focus_dpt`` records its depth).

    Args:
        scene: the full-field scene.
        n_px: window side in pixels (at most the scene's height and width).
        target_dpt: the depth to look at, in dpt (>= 0).
        tol_dpt: depth tolerance of the gazed surface, in dpt (> 0).
        edge_dpt: depth standard deviation (dpt) that counts as a full depth edge (> 0).
        stride_px: spacing of the candidate windows in pixels (>= 1).
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    h, w = scene.height, scene.width
    if not (isinstance(n_px, int) and 3 <= n_px <= min(h, w)):
        raise ValueError(f"n_px must be an int in [3, {min(h, w)}] (the scene's size), got {n_px!r}")
    if not (math.isfinite(target_dpt) and target_dpt >= 0):
        raise ValueError(f"target_dpt must be finite and >= 0 dpt, got {target_dpt!r}")
    for name, v in (("tol_dpt", tol_dpt), ("edge_dpt", edge_dpt)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be > 0 dpt, got {v!r}")
    stride = max(1, n_px // 8) if stride_px is None else stride_px
    if not (isinstance(stride, int) and stride >= 1):
        raise ValueError(f"stride_px must be an int >= 1, got {stride_px!r}")

    depth = scene.depth_dpt.double()
    grad = _gradient(scene)
    s_grad, s_d, s_d2 = _integral(grad), _integral(depth), _integral(depth * depth)
    rows = torch.arange(0, h - n_px + 1, stride, device=depth.device)
    cols = torch.arange(0, w - n_px + 1, stride, device=depth.device)
    half, k = max(1, n_px // 2), max(3, n_px // 8)
    texture = _box_means(s_grad, n_px, rows, cols)
    texture_c = _box_means(s_grad, half, rows + (n_px - half) // 2, cols + (n_px - half) // 2)
    mean_d = _box_means(s_d, n_px, rows, cols)
    std_d = (_box_means(s_d2, n_px, rows, cols) - mean_d**2).clamp_min(0).sqrt()
    r_c, c_c = rows + (n_px - k) // 2, cols + (n_px - k) // 2
    patch = _box_means(s_d, k, r_c, c_c)
    patch_std = (_box_means(s_d2, k, r_c, c_c) - patch**2).clamp_min(0).sqrt()

    score = (texture * texture_c).clamp_min(0).sqrt() * (
        1 + (std_d / edge_dpt).clamp(max=1)
    )  # clamp: rounding
    miss = (patch - target_dpt).abs()
    on_surface = patch_std < tol_dpt / 2
    if not bool(on_surface.any()):
        on_surface = torch.ones_like(on_surface)
    miss = torch.where(on_surface, miss, torch.full_like(miss, math.inf))
    ok = miss <= max(tol_dpt, float(miss.min()) + 1e-9)  # nearest surface where none lies within tol
    flat = torch.where(ok, score, torch.full_like(score, -1.0)).flatten()
    best = int(torch.argmax(flat))  # first maximum: deterministic
    i, j = divmod(best, cols.numel())
    r0, c0 = int(rows[i]), int(cols[j])
    return FocusWindow(r0, c0, n_px, float(target_dpt), float(patch[i, j]), _gaze_rad(scene, r0, c0, n_px))


def focus_windows(scene: Scene, n_px: int, display: DisplaySpec) -> dict[str, FocusWindow]:
    """One window per Table 1 focus (``"front"``, ``"center"``, ``"back"``) of the full-field
    ``scene``: :func:`focus_distances` of its whole depth, each looked at by :func:`pick_window`."""
    targets = focus_distances(scene.depth_dpt, display)
    return {f: pick_window(scene, n_px, d) for f, d in targets.items()}


def volume_window(
    scene: Scene,
    n_px: int,
    near_dpt: float,
    far_dpt: float,
    *,
    min_inside: float = 0.99,
    stride_px: int | None = None,
) -> FocusWindow:
    """The ``n_px``-pixel window of ``scene`` whose content lies inside the volume
    ``[far_dpt, near_dpt]`` (dpt), for a study of that volume (Fig. 13): among the windows (top-left
    corners every ``stride_px``, default ``n_px // 8``) with at least ``min_inside`` of their
    pixels inside, the largest ``texture * (1 + min(depth_std / (0.25 * (near - far)), 1))``
    (mean luminance-gradient magnitude; up to twice for depth spread across the volume).

    Returns:
        The window; its ``focus_dpt`` is the window's mean depth and ``target_dpt`` the volume's
        centre.

    Raises:
        ValueError: when no window has ``min_inside`` of its pixels inside (the largest fraction
            found is named).
    """
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    h, w = scene.height, scene.width
    if not (isinstance(n_px, int) and 3 <= n_px <= min(h, w)):
        raise ValueError(f"n_px must be an int in [3, {min(h, w)}] (the scene's size), got {n_px!r}")
    if not (math.isfinite(near_dpt) and math.isfinite(far_dpt) and 0 <= far_dpt < near_dpt):
        raise ValueError(f"need 0 <= far_dpt < near_dpt, got far {far_dpt!r}, near {near_dpt!r}")
    if not 0 < min_inside <= 1:
        raise ValueError(f"min_inside must lie in (0, 1], got {min_inside!r}")
    stride = max(1, n_px // 8) if stride_px is None else stride_px
    depth = scene.depth_dpt.double()
    grad = _gradient(scene)
    inside = ((depth >= far_dpt - 1e-6) & (depth <= near_dpt + 1e-6)).double()
    rows = torch.arange(0, h - n_px + 1, stride, device=depth.device)
    cols = torch.arange(0, w - n_px + 1, stride, device=depth.device)
    frac = _box_means(_integral(inside), n_px, rows, cols)
    texture = _box_means(_integral(grad), n_px, rows, cols)
    mean_d = _box_means(_integral(depth), n_px, rows, cols)
    std_d = (_box_means(_integral(depth * depth), n_px, rows, cols) - mean_d**2).clamp_min(0).sqrt()
    ok = frac >= min_inside - 1e-12
    if not bool(ok.any()):
        raise ValueError(
            f"no {n_px}-px window has {min_inside:.0%} of its pixels in [{far_dpt}, {near_dpt}] dpt "
            f"(at most {float(frac.max()):.0%})"
        )
    score = texture * (1 + (std_d / (0.25 * (near_dpt - far_dpt))).clamp(max=1))
    best = int(torch.argmax(torch.where(ok, score, torch.full_like(score, -1.0))))
    i, j = divmod(best, cols.numel())
    r0, c0 = int(rows[i]), int(cols[j])
    centre = (near_dpt + far_dpt) / 2
    return FocusWindow(r0, c0, n_px, centre, float(mean_d[i, j]), _gaze_rad(scene, r0, c0, n_px))


def crop(scene: Scene, row_px: int, col_px: int, n_px: int) -> Scene:
    """The ``n_px``-square window of ``scene`` with top-left pixel ``(row_px, col_px)``, as a scene of
    its own at the same pitch (e.g. ``crop(scene, w.row_px, w.col_px, w.n_px)`` for a :class:`FocusWindow`)."""
    r, c, n = row_px, col_px, n_px
    if not all(isinstance(v, int) for v in (r, c, n)) or not (
        n >= 1 and 0 <= r and 0 <= c and r + n <= scene.height and c + n <= scene.width
    ):
        raise ValueError(
            f"window (row_px, col_px, n_px) = {(r, c, n)} does not fit in the scene's "
            f"{scene.height} x {scene.width} pixels"
        )
    return Scene(
        scene.color[:, r : r + n, c : c + n].contiguous(),
        scene.depth_dpt[r : r + n, c : c + n].contiguous(),
        n * scene.pitch_rad,
        scene.name,
    )
