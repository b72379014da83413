"""The confidence-driven focus interval, the view volume and the display mode (paper Sec. 3.1-3.2).

Sec. 3.1 builds three weighted sets of candidate focus distances:

* **V** (vergence): the depths ``d`` in ``u_v +- eps_dpt`` around the measured vergence ``u_v``,
  weighted by a Gaussian centred on ``u_v`` with parameter (standard deviation) ``eps_dpt``, zero
  outside, normalised. ``eps_dpt`` is the tracker's focus uncertainty
  (:func:`gazelayer.tracking.uncertainty_dpt`, Dunn's eq. 8).
* **W** (gaze): the joint depth map (virtual scene and real world, the nearer surface per pixel)
  intersected with a cone around the gaze direction whose half-opening angle is the tracker
  accuracy ``eps_deg``; each pixel inside gets a 2-D Gaussian weight of its angular distance from
  the gaze point with standard deviation ``eps_deg``, equal depths add up, normalised. The pixel
  the gaze ray hits is always in the cone, even when the cone is narrower than a pixel.
* **U** = V * W per depth value, normalised. When V and W share no depth value, U is whichever
  set has the smaller depth variance (W on a tie); :attr:`FocusEstimate.source` records which
  case happened.

Depth quantum: candidate depths live on a grid of :data:`DEPTH_QUANTUM_DPT` = 0.01 dpt (depth
``d`` falls into bin ``round(d / 0.01)``, reported at the bin centre). "Equal depths" are those in
the same bin, and V is sampled at the bin centres, so V and W meet on a common support. Rounding
moves a depth by at most 0.005 dpt, a circle of confusion of 0.02 mrad for a 4 mm pupil, under a
twentieth of the prototype's back-panel pitch (0.56 mrad).

The interval (Sec. 3.2, "the depth range that encompasses the 95th percentile"): with U's depths
sorted from far to near and cumulative weight ``C``, ``far_dpt`` is the first depth where ``C``
exceeds 2.5 % and ``near_dpt`` the first where it reaches 97.5 %. Everything before ``far_dpt``
holds at most 2.5 % and everything up to ``near_dpt`` at least 97.5 %, so ``[far_dpt, near_dpt]``
holds at least 95 % of the weight. ``focus_dpt`` is U's weighted median (first depth where ``C``
reaches 50 %), which lies in the interval by the same argument and minimises the expected
dioptric error ``E|D - D_f|``, i.e. the expected circle of confusion (linear in ``|D - D_f|``).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import torch

from gazelayer.checks import real_number
from gazelayer.optics import IPD_M, DisplaySpec
from gazelayer.tracking import uncertainty_dpt

__all__ = [
    "DEPTH_QUANTUM_DPT",
    "FocusSource",
    "FocusEstimate",
    "estimate_focus",
    "set_estimate",
    "scene_range_estimate",
    "joint_depth_dpt",
    "vergence_set",
    "gaze_set",
    "ViewVolume",
    "Mode",
    "ModeThresholds",
    "choose_mode",
]

DEPTH_QUANTUM_DPT = 0.01
"""Bin width (dpt) on which candidate focus depths are collected and equal depths accumulate."""

_LO_TAIL = 0.025
_MAX_TAIL = 0.45  # a tail of 0.5 could put the far end past the median
_MAX_DPT = 1e4  # 0.1 mm: anything nearer is a unit error (and float32 could not hold 0.01 dpt bins)
_MAX_ACCURACY_DEG = 90.0  # a cone wider than a hemisphere means nothing


class FocusSource(enum.Enum):
    """Which candidate set the focus interval came from (Sec. 3.1)."""

    BOTH = "both"
    """V and W overlap: U = V * W per depth value."""
    VERGENCE_ONLY = "vergence_only"
    """V and W are disjoint and V has the smaller depth variance."""
    GAZE_ONLY = "gaze_only"
    """W alone: the vergence is unknown, or V and W are disjoint and W has the smaller variance."""
    SCENE_RANGE = "scene_range"
    """Nothing trustworthy: the whole depth range of the scene (:func:`scene_range_estimate`)."""
    UNION = "union"
    """V and W are disjoint and the interval spans both (a strategy of :mod:`gazelayer.fusion`,
    beyond the paper)."""


# --------------------------------------------------------------------------------------------
# validation helpers


def _check_depth_map(name: str, depth: Any) -> torch.Tensor:
    if not isinstance(depth, torch.Tensor):
        try:
            depth = torch.as_tensor(depth)
        except (TypeError, ValueError, RuntimeError):
            raise ValueError(
                f"{name} must be a 2-D tensor of depths in dpt, got {type(depth).__name__}"
            ) from None
    if depth.ndim != 2:
        raise ValueError(f"{name} must be a 2-D (H, W) depth map in dpt, got shape {tuple(depth.shape)}")
    if depth.numel() == 0:
        raise ValueError(f"{name} must not be empty, got shape {tuple(depth.shape)}")
    if depth.dtype == torch.bool or depth.is_complex():
        raise ValueError(f"{name} must hold real depths in dpt, got dtype {depth.dtype}")
    if not depth.is_floating_point():
        depth = depth.to(torch.float32)
    lo, hi = torch.aminmax(depth)  # one pass; NaN propagates into both
    lo, hi = float(lo), float(hi)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite everywhere (NaN or inf found)")
    if lo < 0:
        raise ValueError(f"{name} must be >= 0 dpt everywhere (0 dpt is optical infinity); found {lo}")
    if hi > _MAX_DPT:
        raise ValueError(f"{name} must be <= {_MAX_DPT:g} dpt (a depth in dpt, not m or mm?); found {hi:g}")
    return depth


def _check_quantum(quantum_dpt: float) -> float:
    return real_number("quantum_dpt", quantum_dpt, positive=True)


def joint_depth_dpt(depth_dpt: torch.Tensor, real_depth_dpt: torch.Tensor | None = None) -> torch.Tensor:
    """The joint depth map of Fig. 3a: the nearer surface (larger dpt) of the virtual scene and the
    real world per pixel.

    Args:
        depth_dpt: ``(H, W)`` depth of the rendered scene in dpt (>= 0, finite).
        real_depth_dpt: optional ``(H, W)`` depth of the real world in dpt, same shape.

    Returns:
        ``(H, W)`` floating-point tensor in dpt (``depth_dpt`` itself when there is no real map).
    """
    depth = _check_depth_map("depth_dpt", depth_dpt)
    if real_depth_dpt is None:
        return depth
    real = _check_depth_map("real_depth_dpt", real_depth_dpt)
    if real.shape != depth.shape:
        raise ValueError(
            f"real_depth_dpt must have the shape of depth_dpt {tuple(depth.shape)}, got {tuple(real.shape)}"
        )
    return torch.maximum(depth, real.to(device=depth.device, dtype=depth.dtype))


# --------------------------------------------------------------------------------------------
# the weighted sets


def _bins(depth: torch.Tensor, quantum_dpt: float) -> torch.Tensor:
    """Bin index ``round(d / q)`` of each depth (int64)."""
    return torch.round(depth.to(torch.float64) / quantum_dpt).to(torch.int64)


def _centres(ks: torch.Tensor, quantum_dpt: float) -> torch.Tensor:
    """Bin centres in dpt (float64); ``k / (1/q)`` so that 0.01 dpt bins give 2.26, not 2.2600000000000002."""
    return ks.to(torch.float64) / (1.0 / quantum_dpt)


def vergence_set(
    vergence_dpt: float, eps_dpt: float, *, quantum_dpt: float = DEPTH_QUANTUM_DPT, device=None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Set V of Sec. 3.1: the depth bins in ``vergence_dpt +- eps_dpt`` (and >= 0 dpt) with Gaussian
    weights ``exp(-(d - u_v)^2 / (2 eps^2))``, normalised.

    When the range holds no bin centre (``eps_dpt`` below half a quantum) it is the bin nearest
    ``vergence_dpt``.

    Args:
        vergence_dpt: measured vergence distance ``u_v`` in dpt (>= 0).
        eps_dpt: the tracker's focus uncertainty in dpt (> 0).
        quantum_dpt: depth bin width in dpt.
        device: where the returned tensors live.

    Returns:
        ``(depths_dpt, weights)``: float64 tensors ``(K,)``, depths ascending, weights summing to 1.
    """
    u = _check_vergence(vergence_dpt)
    eps = real_number("eps_dpt", eps_dpt, positive=True)
    q = _check_quantum(quantum_dpt)
    _, _, depths, w = _vergence_bins(u, eps, q, device)
    return depths, w


def _vergence_bins(u: float, eps: float, q: float, device) -> tuple[int, int, torch.Tensor, torch.Tensor]:
    """V over its contiguous bin range: (first bin, last bin, depths, weights summing to 1)."""
    tol = 1e-9
    k_lo = max(0, math.ceil((u - eps) / q - tol))
    k_hi = math.floor((u + eps) / q + tol)
    if k_hi < k_lo:
        k_lo = k_hi = max(0, round(u / q))
    depths = _centres(torch.arange(k_lo, k_hi + 1, device=device), q)
    w = torch.exp(-0.5 * ((depths - u) / eps) ** 2)
    return k_lo, k_hi, depths, w / w.sum()


def _gaze_bins(
    depth: torch.Tensor,
    gaze_xy: tuple[float, float],
    sigma_rad: float,
    fov_rad: float,
    quantum_dpt: float,
    cone_rad: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """W as (bin indices ascending int64, weights float64 summing to 1), on depth's device; the
    cone's half-angle is ``cone_rad`` (default ``sigma_rad``, the paper's)."""
    cone = sigma_rad if cone_rad is None else cone_rad
    h, w = depth.shape
    pitch = fov_rad / w
    gx, gy = gaze_xy
    # pixel the gaze ray hits (centres at (i + 0.5 - n/2) * pitch)
    cg = min(w - 1, max(0, math.floor(gx / pitch + w / 2)))
    rg = min(h - 1, max(0, math.floor(gy / pitch + h / 2)))
    # bounding box of the cone (half-angle cone), always containing the gaze pixel
    r_px = cone / pitch
    c0 = max(0, min(cg, math.ceil(gx / pitch + w / 2 - 0.5 - r_px)))
    c1 = min(w - 1, max(cg, math.floor(gx / pitch + w / 2 - 0.5 + r_px)))
    r0 = max(0, min(rg, math.ceil(gy / pitch + h / 2 - 0.5 - r_px)))
    r1 = min(h - 1, max(rg, math.floor(gy / pitch + h / 2 - 0.5 + r_px)))
    box = depth[r0 : r1 + 1, c0 : c1 + 1]
    dev = depth.device
    xs = (torch.arange(c0, c1 + 1, device=dev, dtype=torch.float64) + 0.5 - w / 2) * pitch - gx
    ys = (torch.arange(r0, r1 + 1, device=dev, dtype=torch.float64) + 0.5 - h / 2) * pitch - gy
    dist2 = ys[:, None] ** 2 + xs[None, :] ** 2
    inside = dist2 <= cone**2 * (1 + 1e-12)
    inside[rg - r0, cg - c0] = True
    # Gaussian of the angular distance; shifted by the nearest pixel's distance (a common factor
    # that normalisation removes) so that the gaze pixel never underflows to 0 in a narrow cone
    d2 = dist2[inside]
    weight = torch.exp(-0.5 * (d2 - d2.min()) / sigma_rad**2)
    ks, inverse = torch.unique(_bins(box[inside], quantum_dpt), sorted=True, return_inverse=True)
    acc = torch.zeros(ks.shape[0], device=dev, dtype=torch.float64).index_add_(0, inverse, weight)
    return ks, acc / acc.sum()


def gaze_set(
    depth_dpt: torch.Tensor,
    gaze_rad: tuple[float, float],
    accuracy_deg: float,
    fov_rad: float,
    *,
    real_depth_dpt: torch.Tensor | None = None,
    quantum_dpt: float = DEPTH_QUANTUM_DPT,
    cone_deg: float | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Set W of Sec. 3.1: depths of the joint depth map inside the gaze cone, 2-D Gaussian weights.

    Args:
        depth_dpt: ``(H, W)`` depth map in dpt; pixels are square, ``fov_rad`` across the width.
        gaze_rad: gaze direction ``(x, y)`` in rad, x right, y down, 0 at the field centre; must lie
            inside the field.
        accuracy_deg: tracker accuracy in degrees, in (0, 90]: the cone's half-opening angle and
            the Gaussian's standard deviation.
        fov_rad: angular width of the depth map in rad.
        real_depth_dpt: optional real-world depth map, combined by :func:`joint_depth_dpt`.
        quantum_dpt: depth bin width in dpt.
        cone_deg: the cone's half-opening angle in degrees, in (0, 90], when it should differ
            from ``accuracy_deg`` (the paper's choice; beyond the paper, :mod:`gazelayer.fusion`).

    Returns:
        ``(depths_dpt, weights)``: float64 tensors ``(K,)`` on the depth map's device, depths
        ascending (bin centres), weights summing to 1.
    """
    depth = joint_depth_dpt(depth_dpt, real_depth_dpt)
    q = _check_quantum(quantum_dpt)
    gaze, fov = _check_gaze(gaze_rad, fov_rad, depth.shape)
    sigma = math.radians(_check_accuracy(accuracy_deg))
    cone = None if cone_deg is None else math.radians(_check_accuracy(cone_deg, "cone_deg"))
    ks, w = _gaze_bins(depth, gaze, sigma, fov, q, cone)
    return _centres(ks, q), w


def _check_accuracy(accuracy_deg: float, name: str = "accuracy_deg") -> float:
    a = real_number(name, accuracy_deg)
    if not 0 < a <= _MAX_ACCURACY_DEG:
        raise ValueError(f"{name} must lie in (0, {_MAX_ACCURACY_DEG:g}] deg, got {accuracy_deg!r}")
    return a


def _check_vergence(vergence_dpt: float) -> float:
    u = real_number("vergence_dpt", vergence_dpt)
    if not 0 <= u <= _MAX_DPT:
        raise ValueError(
            f"vergence_dpt must lie in [0, {_MAX_DPT:g}] dpt (or be None when unknown), got {vergence_dpt!r}"
        )
    return u


def _check_gaze(gaze_rad: Any, fov_rad: float, shape: torch.Size) -> tuple[tuple[float, float], float]:
    fov = real_number("fov_rad", fov_rad)
    if not 0 < fov < math.pi:
        raise ValueError(f"fov_rad must lie in (0, pi), got {fov_rad!r}")
    try:
        values = [float(v) for v in (gaze_rad.tolist() if isinstance(gaze_rad, torch.Tensor) else gaze_rad)]
    except (TypeError, ValueError):
        raise ValueError(f"gaze_rad must be two angles (x, y) in rad, got {gaze_rad!r}") from None
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"gaze_rad must be two finite angles (x, y) in rad, got {gaze_rad!r}")
    h, w = shape
    half_x, half_y = fov / 2, fov * h / w / 2
    gx, gy = values
    if abs(gx) > half_x * (1 + 1e-9) or abs(gy) > half_y * (1 + 1e-9):
        raise ValueError(
            f"gaze_rad ({gx:.6g}, {gy:.6g}) rad = ({math.degrees(gx):.4g}, {math.degrees(gy):.4g}) deg lies "
            f"outside the field of the depth map: |x| <= {half_x:.6g} rad ({math.degrees(half_x):.4g} deg), "
            f"|y| <= {half_y:.6g} rad ({math.degrees(half_y):.4g} deg)"
        )
    return (gx, gy), fov


def _variance(depths: torch.Tensor, weights: torch.Tensor) -> float:
    mean = (weights * depths).sum()
    return float((weights * (depths - mean) ** 2).sum())


# --------------------------------------------------------------------------------------------
# the estimate


@dataclass(frozen=True, eq=False)
class FocusEstimate:
    """The focus interval of Sec. 3.1-3.2.

    Attributes:
        near_dpt: near end (larger dpt) of the central interval holding >= 95 % of U's weight.
        far_dpt: far end (smaller dpt) of that interval.
        focus_dpt: the inferred focus distance in dpt, U's weighted median.
        depths_dpt: ``(K,)`` float32, U's candidate depths in dpt, ascending (far to near).
        weights: ``(K,)`` float32, U's weights, non-negative, summing to 1.
        source: which set U came from.
        v_depths_dpt, v_weights: the vergence set V (empty when the vergence is unknown or for
            :attr:`FocusSource.SCENE_RANGE`), for plotting.
        w_depths_dpt, w_weights: the gaze set W (for SCENE_RANGE: the whole map's histogram).
    """

    near_dpt: float
    far_dpt: float
    focus_dpt: float
    depths_dpt: torch.Tensor
    weights: torch.Tensor
    source: FocusSource
    v_depths_dpt: torch.Tensor
    v_weights: torch.Tensor
    w_depths_dpt: torch.Tensor
    w_weights: torch.Tensor

    def __post_init__(self) -> None:
        if not (self.far_dpt <= self.focus_dpt <= self.near_dpt):
            raise ValueError(
                f"need far_dpt <= focus_dpt <= near_dpt, got {self.far_dpt}, {self.focus_dpt}, {self.near_dpt}"
            )
        for d, w, name in (
            (self.depths_dpt, self.weights, "depths_dpt/weights"),
            (self.v_depths_dpt, self.v_weights, "v_depths_dpt/v_weights"),
            (self.w_depths_dpt, self.w_weights, "w_depths_dpt/w_weights"),
        ):
            if d.ndim != 1 or d.shape != w.shape:
                raise ValueError(
                    f"{name} must be 1-D tensors of equal length, got {tuple(d.shape)}, {tuple(w.shape)}"
                )

    @property
    def half_width_dpt(self) -> float:
        """Half the interval's extent in dpt."""
        return (self.near_dpt - self.far_dpt) / 2

    @property
    def volume(self) -> ViewVolume:
        """The interval as a :class:`ViewVolume` (not yet clamped to a display)."""
        return ViewVolume(self.near_dpt, self.far_dpt)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python view (floats and lists, tensors at float32's 7 significant digits) for JSON
        output and the web viewer."""

        def plain(t: torch.Tensor) -> list[float]:
            return [float(f"{v:.7g}") for v in t.tolist()]

        return {
            "near_dpt": self.near_dpt,
            "far_dpt": self.far_dpt,
            "focus_dpt": self.focus_dpt,
            "half_width_dpt": self.half_width_dpt,
            "source": self.source.value,
            "u": {"depths_dpt": plain(self.depths_dpt), "weights": plain(self.weights)},
            "v": {"depths_dpt": plain(self.v_depths_dpt), "weights": plain(self.v_weights)},
            "w": {"depths_dpt": plain(self.w_depths_dpt), "weights": plain(self.w_weights)},
        }


def _summarise(
    depths: torch.Tensor,
    weights: torch.Tensor,
    source: FocusSource,
    v: tuple[torch.Tensor, torch.Tensor],
    w: tuple[torch.Tensor, torch.Tensor],
    *,
    full_range: bool = False,
    tail: float = _LO_TAIL,
) -> FocusEstimate:
    """Interval and median of an ascending weighted set (see the module docstring; ``tail`` is
    the weight left out on each side, 2.5 % in the paper). The quantiles are taken on exactly the
    float32 weights that are reported, cumulated in float64."""
    w32 = (weights / weights.sum()).to(torch.float32)
    c = torch.cumsum(w32.to(torch.float64), 0)
    total = c[-1]
    last = c.shape[0] - 1
    i_far = torch.searchsorted(c, total * tail, right=True)  # first C > 2.5 %
    i_mid = torch.searchsorted(c, total * 0.5)  # first C >= 50 %
    i_near = torch.searchsorted(c, total * (1.0 - tail))  # first C >= 97.5 %
    if full_range:
        i_far, i_near = torch.zeros_like(i_far), torch.full_like(i_near, last)
    idx = torch.stack([i_far, i_mid, i_near]).clamp(max=last)
    far, focus, near = depths.to(torch.float64)[idx].tolist()
    f32 = lambda t: t.to(torch.float32)  # noqa: E731
    return FocusEstimate(
        near_dpt=near,
        far_dpt=far,
        focus_dpt=focus,
        depths_dpt=f32(depths),
        weights=w32,
        source=source,
        v_depths_dpt=f32(v[0]),
        v_weights=f32(v[1]),
        w_depths_dpt=f32(w[0]),
        w_weights=f32(w[1]),
    )


def set_estimate(
    depths_dpt: torch.Tensor,
    weights: torch.Tensor,
    source: FocusSource,
    v: tuple[torch.Tensor, torch.Tensor],
    w: tuple[torch.Tensor, torch.Tensor],
    *,
    tail: float = _LO_TAIL,
) -> FocusEstimate:
    """The estimate of one weighted set of candidate depths, with the interval and median rules of
    :func:`estimate_focus` (see the module docstring), for strategies that build U otherwise
    (:mod:`gazelayer.fusion`).

    Args:
        depths_dpt: ``(K,)`` candidate depths in dpt, ascending, K >= 1.
        weights: ``(K,)`` non-negative weights with a positive sum (normalised here).
        source: which case produced the set.
        v: the vergence set ``(depths_dpt, weights)`` (may be empty), for plotting.
        w: the gaze set ``(depths_dpt, weights)`` (may be empty), for plotting.
        tail: the weight in (0, 0.45] left outside the interval on each side (the paper's 2.5 %:
            the interval holds 95 %).
    """
    t = real_number("tail", tail)
    if not 0 < t <= _MAX_TAIL:
        raise ValueError(f"tail must lie in (0, {_MAX_TAIL}], got {tail!r}")
    if depths_dpt.ndim != 1 or depths_dpt.shape != weights.shape or depths_dpt.numel() == 0:
        raise ValueError(
            f"depths_dpt and weights must be 1-D of equal, non-zero length, got {tuple(depths_dpt.shape)} "
            f"and {tuple(weights.shape)}"
        )
    if not (bool((weights >= 0).all()) and float(weights.sum()) > 0):
        raise ValueError("weights must be >= 0 with a positive sum")
    if not isinstance(source, FocusSource):
        raise ValueError(f"source must be a FocusSource, got {source!r}")
    return _summarise(depths_dpt.to(torch.float64), weights.to(torch.float64), source, v, w, tail=t)


def estimate_focus(
    depth_dpt: torch.Tensor,
    gaze_rad: tuple[float, float],
    vergence_dpt: float | None,
    accuracy_deg: float,
    fov_rad: float,
    ipd_m: float = IPD_M,
    real_depth_dpt: torch.Tensor | None = None,
    *,
    quantum_dpt: float = DEPTH_QUANTUM_DPT,
) -> FocusEstimate:
    """The focus interval of Sec. 3.1 (Fig. 3) from one eye-tracker reading.

    Args:
        depth_dpt: ``(H, W)`` depth map of the rendered scene in dpt (finite, >= 0); pixels are
            square and the map spans ``fov_rad`` across its width, centred on the view axis.
        gaze_rad: gaze direction ``(x, y)`` in rad (x right, y down, 0 at the field centre),
            inside the field.
        vergence_dpt: measured vergence distance ``u_v`` in dpt (>= 0), or ``None`` when unknown
            (then U = W, source :attr:`FocusSource.GAZE_ONLY`).
        accuracy_deg: the tracker's angular accuracy ``eps_deg`` in degrees, in (0, 90].
        fov_rad: angular width of the depth map in rad, in (0, pi).
        ipd_m: inter-pupillary distance in metres (> 0), for ``eps_dpt``.
        real_depth_dpt: optional ``(H, W)`` real-world depth in dpt; the joint map takes the nearer
            surface per pixel (Fig. 3a).
        quantum_dpt: depth bin width in dpt (default :data:`DEPTH_QUANTUM_DPT`).

    Returns:
        :class:`FocusEstimate`; its tensors live on ``depth_dpt``'s device.

    Raises:
        ValueError: naming the argument, for NaN/inf/negative depths (or above 1e4 dpt, a unit
            error), a map that is not 2-D, mismatched maps, ``accuracy_deg`` outside (0, 90],
            ``ipd_m <= 0``, a gaze outside the field, a negative or non-finite vergence.
    """
    depth = joint_depth_dpt(depth_dpt, real_depth_dpt)
    q = _check_quantum(quantum_dpt)
    acc = _check_accuracy(accuracy_deg)
    eps_dpt = uncertainty_dpt(acc, real_number("ipd_m", ipd_m))
    gaze, fov = _check_gaze(gaze_rad, fov_rad, depth.shape)
    if vergence_dpt is not None:
        u = _check_vergence(vergence_dpt)
    dev = depth.device
    w_ks, w_w = _gaze_bins(depth, gaze, math.radians(acc), fov, q)
    w_depths = _centres(w_ks, q)
    if vergence_dpt is None:
        empty = torch.zeros(0, device=dev, dtype=torch.float64)
        return _summarise(w_depths, w_w, FocusSource.GAZE_ONLY, (empty, empty), (w_depths, w_w))
    k_lo, k_hi, v_depths, v_w = _vergence_bins(u, eps_dpt, q, dev)
    common = (w_ks >= k_lo) & (w_ks <= k_hi)
    if bool(common.any()):
        u_w = w_w[common] * v_w[w_ks[common] - k_lo]
        return _summarise(w_depths[common], u_w, FocusSource.BOTH, (v_depths, v_w), (w_depths, w_w))
    if _variance(v_depths, v_w) < _variance(w_depths, w_w):
        return _summarise(v_depths, v_w, FocusSource.VERGENCE_ONLY, (v_depths, v_w), (w_depths, w_w))
    return _summarise(w_depths, w_w, FocusSource.GAZE_ONLY, (v_depths, v_w), (w_depths, w_w))


def scene_range_estimate(
    depth_dpt: torch.Tensor,
    real_depth_dpt: torch.Tensor | None = None,
    *,
    quantum_dpt: float = DEPTH_QUANTUM_DPT,
) -> FocusEstimate:
    """Fallback when no tracker reading is trustworthy: cover the scene's whole depth range.

    U is the histogram of the joint depth map (every pixel weighs the same, equal depths
    accumulate on the :data:`DEPTH_QUANTUM_DPT` grid); unlike :func:`estimate_focus` the interval
    is the full range, ``near_dpt`` = nearest and ``far_dpt`` = farthest depth of the map, so every
    surface stays inside the view volume. ``focus_dpt`` is the weighted median.

    Args:
        depth_dpt: ``(H, W)`` depth map in dpt (finite, >= 0).
        real_depth_dpt: optional real-world depth map (nearer surface per pixel wins).
        quantum_dpt: depth bin width in dpt.

    Returns:
        :class:`FocusEstimate` with source :attr:`FocusSource.SCENE_RANGE`; V is empty, W is U.
    """
    depth = joint_depth_dpt(depth_dpt, real_depth_dpt)
    q = _check_quantum(quantum_dpt)
    ks, counts = torch.unique(_bins(depth.reshape(-1), q), sorted=True, return_counts=True)
    depths = _centres(ks, q)
    w = counts.to(torch.float64) / depth.numel()
    return _summarise(depths, w, FocusSource.SCENE_RANGE, (depths[:0], w[:0]), (depths, w), full_range=True)


# --------------------------------------------------------------------------------------------
# view volume and mode (Sec. 3.2)


@dataclass(frozen=True)
class ViewVolume:
    """The depth range the two layers enclose (Sec. 3.2).

    Attributes:
        near_dpt: near end in dpt (the front layer's position), finite, >= far_dpt.
        far_dpt: far end in dpt (the back layer's position), finite, >= 0.
    """

    near_dpt: float
    far_dpt: float

    def __post_init__(self) -> None:
        near = real_number("near_dpt", self.near_dpt)
        far = real_number("far_dpt", self.far_dpt)
        if far < 0:
            raise ValueError(f"far_dpt must be >= 0 dpt, got {self.far_dpt!r}")
        if near < far:
            raise ValueError(f"near_dpt must be >= far_dpt, got near={self.near_dpt!r}, far={self.far_dpt!r}")
        object.__setattr__(self, "near_dpt", near)
        object.__setattr__(self, "far_dpt", far)

    @property
    def half_width_dpt(self) -> float:
        """Half the volume's extent, ``(near - far) / 2`` in dpt."""
        return (self.near_dpt - self.far_dpt) / 2

    @property
    def center_dpt(self) -> float:
        """The volume's centre, ``(near + far) / 2`` in dpt."""
        return (self.near_dpt + self.far_dpt) / 2

    @classmethod
    def around(cls, center_dpt: float, half_width_dpt: float) -> ViewVolume:
        """``[center - half_width, center + half_width]`` in dpt; the far end stops at 0 dpt
        (nothing lies beyond optical infinity), so near the far end the volume is shorter.

        Args:
            center_dpt: centre in dpt (finite, >= 0).
            half_width_dpt: half-width in dpt (finite, >= 0).
        """
        c = real_number("center_dpt", center_dpt, nonnegative=True)
        h = real_number("half_width_dpt", half_width_dpt, nonnegative=True)
        return cls(c + h, max(0.0, c - h))

    @classmethod
    def reachable(cls, display: DisplaySpec) -> ViewVolume:
        """The display's reachable range ``[display.far_limit_dpt, display.near_limit_dpt]`` (dpt)."""
        if not isinstance(display, DisplaySpec):
            raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
        return cls(display.near_limit_dpt, display.far_limit_dpt)

    def clip(self, focus_dpt: float) -> float:
        """``focus_dpt`` (dpt) moved into this volume: the nearest point of ``[far_dpt, near_dpt]``
        (the focus plane a varifocal display shows, Sec. 3.2)."""
        return min(max(real_number("focus_dpt", focus_dpt), self.far_dpt), self.near_dpt)

    def clamp(self, display: DisplaySpec) -> ViewVolume:
        """This volume with both ends clipped to the display's reachable range
        ``[display.far_limit_dpt, display.near_limit_dpt]`` (a volume wholly outside collapses onto
        the nearest limit). The one clamp of a volume to a display."""
        reach = ViewVolume.reachable(display)
        return ViewVolume(reach.clip(self.near_dpt), reach.clip(self.far_dpt))


class Mode(enum.Enum):
    """Display mode (Sec. 3.2, 3.5, 5.2)."""

    VARIFOCAL = "varifocal"
    """One layer at the focus distance, the other transparent."""
    PANEL_ALIGNED = "panel_aligned"
    """Both layers, the panel-aligned decomposition of Sec. 3.5."""
    LAYERED = "layered"
    """Both layers, the full focal-stack decomposition of Sec. 3.4."""


@dataclass(frozen=True)
class ModeThresholds:
    """Half-width thresholds (dpt) between the modes; defaults from the paper's contrast study
    (Sec. 5.2, Fig. 8): varifocal up to 0.08 dpt, panel-aligned up to 0.125 dpt.

    Attributes:
        varifocal_below_dpt: half-widths below this (dpt) use :attr:`Mode.VARIFOCAL`.
        panel_aligned_below_dpt: half-widths below this (and not varifocal) use
            :attr:`Mode.PANEL_ALIGNED`; at or above it, :attr:`Mode.LAYERED`.
    """

    varifocal_below_dpt: float = 0.08
    panel_aligned_below_dpt: float = 0.125

    def __post_init__(self) -> None:
        v = real_number("varifocal_below_dpt", self.varifocal_below_dpt)
        p = real_number("panel_aligned_below_dpt", self.panel_aligned_below_dpt)
        if not 0 < v < p:
            raise ValueError(
                f"need 0 < varifocal_below_dpt < panel_aligned_below_dpt, got {self.varifocal_below_dpt!r}, "
                f"{self.panel_aligned_below_dpt!r}"
            )
        object.__setattr__(self, "varifocal_below_dpt", v)
        object.__setattr__(self, "panel_aligned_below_dpt", p)


def choose_mode(volume: ViewVolume, thresholds: ModeThresholds = ModeThresholds()) -> Mode:
    """The display mode for a view volume by its half-width (Sec. 3.2, thresholds of Sec. 5.2).

    Args:
        volume: the (usually clamped) view volume.
        thresholds: the half-width thresholds in dpt.
    """
    if not isinstance(volume, ViewVolume):
        raise ValueError(f"volume must be a ViewVolume, got {type(volume).__name__}")
    if not isinstance(thresholds, ModeThresholds):
        raise ValueError(f"thresholds must be ModeThresholds, got {type(thresholds).__name__}")
    hw = volume.half_width_dpt
    if hw < thresholds.varifocal_below_dpt:
        return Mode.VARIFOCAL
    if hw < thresholds.panel_aligned_below_dpt:
        return Mode.PANEL_ALIGNED
    return Mode.LAYERED
