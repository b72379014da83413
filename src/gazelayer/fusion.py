"""Fusion strategies: how the vergence set V and the gaze set W become the view volume (paper Sec.
3.1-3.2, and beyond the paper: Sec. 5.3's open question).

The paper combines the two sets of candidate focus distances of one tracker reading by
``U = V * W`` per depth and, when they share no depth, keeps the set with the smaller variance
(:func:`gazelayer.focus.estimate_focus`). Sec. 5.3 finds its worst case -- the true focus outside
the view volume -- "almost exclusively" when V and W disagree and the wrong set wins, and leaves
the cure open. The strategies here are alternatives behind one interface, selected by
:class:`Fusion`:

* :attr:`Fusion.PAPER` -- exactly :func:`~gazelayer.focus.estimate_focus` (the default).
* :attr:`Fusion.COVER_GAZE` -- when V and W disagree (share no depth), discard V and cover W
  (Sec. 5.3: "by discarding the set V, one could enforce that the display covers the entire
  scene").
* :attr:`Fusion.COVER_BOTH` -- when they disagree, a volume spanning both sets' intervals; U is
  the even mixture of V and W (the slices of both get weight).
* :attr:`Fusion.TEMPORAL` -- the paper's rule on a reading fused over the current fixation (a
  :class:`FixationFilter`: the median of the samples since the last saccade, at most
  ``window_s`` old) instead of the newest samples.
* :attr:`Fusion.POSTERIOR` -- ours, from the failure cases the fixation study measured: the
  paper's sets are both cut at one standard deviation (V at ``u_v +- eps_dpt``, W's cone at
  ``eps_deg``), so the true focus lies outside V in about a third of the readings even when the
  error model is right, and outside the cone in more; U then locks onto the wrong surface (V
  overlaps it) or onto V alone (disjoint, smaller variance). POSTERIOR keeps the paper's error
  models but treats them as likelihoods instead of cutting them: W from a cone holding 95 % of a
  2-D Gaussian gaze error of standard deviation ``gaze_sigma_scale * eps_deg`` per component
  (2.45 of them), weighted by that Gaussian; times the untruncated Gaussian likelihood of the
  vergence with standard deviation ``vergence_sigma_scale * eps_dpt`` (both scales 1 by
  default: the paper's own parameters). There is no disjoint case; a vergence between two
  surfaces keeps both.

Every strategy starts and ends the same way (:func:`fuse`): the gaze is checked against the field
once (:func:`gaze_in_field`: moved onto the edge when at most :data:`FIELD_SLACK_ACCURACIES`
accuracies outside, ignored with the vergence farther out); the interval is clamped to the
display's reachable range and, when a maximum volume size is given (e.g. the diffraction limit of
Sec. 5.1), cut to the window of that size holding the most of U's weight, and the focus moved into
the result (:func:`on_display`). Missing input is handled alike by all: no gaze and no vergence ->
the whole scene's range (:func:`~gazelayer.focus.scene_range_estimate`); no vergence -> W (the
paper's rule); no gaze -> V.

Readings (:class:`gazelayer.tracking.window.Reading`, the project's one reading type) come from
the samples as the runtime forms them: its gaze window
(:class:`gazelayer.tracking.window.GazeWindow`, the median over the last 0.1 s), or for
:attr:`Fusion.TEMPORAL` the :class:`FixationFilter`; :class:`Fuser` holds that state explicitly,
is fed sample by sample and stands in for the runtime's window.
"""

from __future__ import annotations

import collections
import dataclasses
import enum
import math
import statistics
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import torch

from gazelayer.checks import positive_int, real_number
from gazelayer.focus import (
    DEPTH_QUANTUM_DPT,
    FocusEstimate,
    FocusSource,
    ViewVolume,
    estimate_focus,
    gaze_set,
    joint_depth_dpt,
    scene_range_estimate,
    set_estimate,
    vergence_set,
)
from gazelayer.optics import DisplaySpec
from gazelayer.tracking import GazeSample, uncertainty_dpt
from gazelayer.tracking.decode import GazeKind
from gazelayer.tracking.intake import Received
from gazelayer.tracking.window import GazeWindow, Reading

__all__ = [
    "Fusion",
    "DEFAULT_FUSION",
    "Reading",
    "Fused",
    "fuse",
    "on_display",
    "gaze_in_field",
    "FIELD_SLACK_ACCURACIES",
    "limit_extent",
    "PosteriorSettings",
    "TemporalSettings",
    "FusionSettings",
    "FixationFilter",
    "Fuser",
]


class Fusion(enum.Enum):
    """A fusion strategy (see the module docstring)."""

    PAPER = "paper"
    """Sec. 3.1: U = V * W; disjoint -> the set with the smaller depth variance."""
    COVER_GAZE = "cover_gaze"
    """As the paper, but disjoint -> W (discard V; Sec. 5.3)."""
    COVER_BOTH = "cover_both"
    """As the paper, but disjoint -> span both sets' intervals."""
    TEMPORAL = "temporal"
    """The paper's rule on the reading fused over the current fixation (:class:`FixationFilter`)."""
    POSTERIOR = "posterior"
    """Ours: U as a posterior with calibrated error models -- a 95 % gaze cone and an untruncated
    vergence likelihood (:class:`PosteriorSettings`)."""

    @property
    def temporal(self) -> bool:
        """Whether the reading comes from a :class:`FixationFilter` instead of the newest samples."""
        return self is Fusion.TEMPORAL

    @classmethod
    def parse(cls, name: str) -> Fusion:
        """The strategy named ``name`` (its value, e.g. ``"cover_both"``), for command lines and the
        web API; a clear error lists the names."""
        try:
            return cls(name)
        except ValueError:
            raise ValueError(f"fusion must be one of {[f.value for f in cls]}, got {name!r}") from None


DEFAULT_FUSION = Fusion.PAPER
"""The strategy the planner uses unless told otherwise (chosen by the fixation study, docs/evaluation/fixations.md)."""


@dataclass(frozen=True, eq=False)
class Fused:
    """What a strategy decided for one reading.

    Attributes:
        strategy: the strategy.
        estimate: U and its interval before clamping, with the sets V and W (for plots and slice
            weights); ``estimate.source`` says which case happened.
        volume: the view volume: the interval clamped to the display's reachable range (and to the
            maximum size, if one was given). Finite, ``near_dpt >= far_dpt``.
        focus_dpt: the inferred focus in dpt, inside ``volume`` (the varifocal plane).
        disagree: V and W were both known and shared no depth (the case Sec. 5.3 names).
        gaze_rad: the gaze W was computed at (rad): the reading's, moved onto the field's edge
            when just outside (:func:`gaze_in_field`); ``None`` when unknown or far outside.
        outside_field: the reading had a gaze, but it lay farther than
            :data:`FIELD_SLACK_ACCURACIES` accuracies outside the field, so the estimate covers
            the scene's whole depth range (its vergence unused).
    """

    strategy: Fusion
    estimate: FocusEstimate
    volume: ViewVolume
    focus_dpt: float
    disagree: bool
    gaze_rad: tuple[float, float] | None = None
    outside_field: bool = False

    def to_dict(self) -> dict:
        """Plain-Python view for JSON output."""
        return {
            "strategy": self.strategy.value,
            "near_dpt": self.volume.near_dpt,
            "far_dpt": self.volume.far_dpt,
            "focus_dpt": self.focus_dpt,
            "disagree": self.disagree,
            "gaze_rad": None if self.gaze_rad is None else list(self.gaze_rad),
            "outside_field": self.outside_field,
            "estimate": self.estimate.to_dict(),
        }


# --------------------------------------------------------------------------------------------
# one reading


@dataclass(frozen=True)
class PosteriorSettings:
    """The error models of :attr:`Fusion.POSTERIOR`.

    Attributes:
        gaze_sigma_scale: the gaze error's standard deviation per component, in units of the
            tracker accuracy ``eps_deg`` (1: the accuracy is the per-component error, as
            :func:`gazelayer.tracking.sources.synthetic_sample` draws it).
        vergence_sigma_scale: the vergence error's standard deviation in units of ``eps_dpt``
            (:func:`gazelayer.tracking.uncertainty_dpt`; 1: the paper's Gaussian of parameter
            ``eps_dpt``). Two eyes' independent errors of the accuracy each would make it ``sqrt 2``;
            the fixation study measured 1 as robust to how correlated the eyes' errors are
            (docs/evaluation/fixations.md).
        cone_coverage: the probability in (0, 1) that the true gaze lies in the cone (0.95: a
            radius of 2.45 standard deviations).
        tail: the posterior weight left outside the interval on each side, in (0, 0.45] (0.025:
            the paper's 95 % interval). If every dpt of volume costs ``k_w`` and every dpt by which
            the volume misses the true focus costs ``k_m`` (both linear), the expected cost is least
            for the central interval with tails ``k_w / k_m``: the tail is the price of width.
    """

    gaze_sigma_scale: float = 1.0
    vergence_sigma_scale: float = 1.0
    cone_coverage: float = 0.95
    tail: float = 0.025

    def __post_init__(self) -> None:
        real_number("gaze_sigma_scale", self.gaze_sigma_scale, positive=True)
        real_number("vergence_sigma_scale", self.vergence_sigma_scale, positive=True)
        c = real_number("cone_coverage", self.cone_coverage)
        if not 0 < c < 1:
            raise ValueError(f"cone_coverage must lie in (0, 1), got {self.cone_coverage!r}")
        t = real_number("tail", self.tail)
        if not 0 < t <= 0.45:
            raise ValueError(f"tail must lie in (0, 0.45], got {self.tail!r}")

    @property
    def cone_sigmas(self) -> float:
        """The cone's half-angle in gaze standard deviations: ``sqrt(-2 ln(1 - coverage))``."""
        return math.sqrt(-2.0 * math.log(1.0 - self.cone_coverage))


def _posterior(
    depth_dpt: torch.Tensor,
    gaze: tuple[float, float],
    vergence: float | None,
    accuracy_deg: float,
    fov_rad: float,
    ipd_m: float,
    real_depth_dpt: torch.Tensor | None,
    quantum_dpt: float,
    settings: PosteriorSettings,
) -> FocusEstimate:
    sigma_deg = min(90.0, settings.gaze_sigma_scale * accuracy_deg)
    w = gaze_set(
        depth_dpt,
        gaze,
        sigma_deg,
        fov_rad,
        real_depth_dpt=real_depth_dpt,
        quantum_dpt=quantum_dpt,
        cone_deg=min(90.0, settings.cone_sigmas * sigma_deg),
    )
    if vergence is None:
        return set_estimate(*w, FocusSource.GAZE_ONLY, (w[0][:0], w[1][:0]), w, tail=settings.tail)
    sigma_v = settings.vergence_sigma_scale * uncertainty_dpt(accuracy_deg, ipd_m)
    log_l = -0.5 * ((w[0] - vergence) / sigma_v) ** 2
    likelihood = torch.exp(log_l - log_l.max())  # the likeliest candidate weighs 1: never all zero
    return set_estimate(
        w[0],
        w[1] * likelihood,
        FocusSource.BOTH,
        (w[0], likelihood / likelihood.sum()),
        w,
        tail=settings.tail,
    )


def _weighted(est: FocusEstimate, which: str) -> tuple[torch.Tensor, torch.Tensor]:
    d, w = getattr(est, f"{which}_depths_dpt"), getattr(est, f"{which}_weights")
    return d.to(torch.float64), w.to(torch.float64)


def _union(est: FocusEstimate) -> FocusEstimate:
    """The estimate spanning both sets of a disjoint ``est``: the interval from the farther of V's
    and W's far ends to the nearer of their near ends (each the 95 % interval of its own set); U
    the even mixture of V and W; the focus the mixture's weighted median."""
    v, w = _weighted(est, "v"), _weighted(est, "w")
    ev = set_estimate(*v, FocusSource.VERGENCE_ONLY, v, w)
    ew = set_estimate(*w, FocusSource.GAZE_ONLY, v, w)
    depths, inverse = torch.unique(torch.cat([v[0], w[0]]), sorted=True, return_inverse=True)
    mix = torch.zeros_like(depths).index_add_(0, inverse, torch.cat([v[1] / v[1].sum(), w[1] / w[1].sum()]))
    median = set_estimate(depths, mix, FocusSource.UNION, v, w)
    return FocusEstimate(
        near_dpt=max(ev.near_dpt, ew.near_dpt),
        far_dpt=min(ev.far_dpt, ew.far_dpt),
        focus_dpt=median.focus_dpt,
        depths_dpt=median.depths_dpt,
        weights=median.weights,
        source=FocusSource.UNION,
        v_depths_dpt=median.v_depths_dpt,
        v_weights=median.v_weights,
        w_depths_dpt=median.w_depths_dpt,
        w_weights=median.w_weights,
    )


def limit_extent(volume: ViewVolume, estimate: FocusEstimate, max_extent_dpt: float) -> ViewVolume:
    """``volume`` cut to at most ``max_extent_dpt`` (dpt): of the windows of that size inside it,
    the one holding the most of U's weight (the farthest such window on a tie).

    Args:
        volume: the (clamped) view volume.
        estimate: U, whose weights decide.
        max_extent_dpt: the largest allowed ``near - far`` in dpt (>= 0).
    """
    cap = real_number("max_extent_dpt", max_extent_dpt, nonnegative=True)
    if volume.near_dpt - volume.far_dpt <= cap:
        return volume
    d = estimate.depths_dpt.to(torch.float64)
    w = estimate.weights.to(torch.float64)
    lo, hi = volume.far_dpt, volume.near_dpt - cap
    starts = torch.cat([torch.tensor([lo], dtype=torch.float64), d.clamp(lo, hi)])
    c = torch.cat([torch.zeros(1, dtype=torch.float64), torch.cumsum(w, 0)])
    # mass in [s, s + cap] for each candidate start s
    i0 = torch.searchsorted(d, starts, right=False)
    i1 = torch.searchsorted(d, starts + cap * (1 + 1e-12), right=True)
    mass = c[i1] - c[i0]
    best = float(starts[int(torch.argmax(mass))])
    return ViewVolume(min(best + cap, volume.near_dpt), best)  # (near - cap) + cap may round past near


FIELD_SLACK_ACCURACIES = 2.0
"""A measured gaze up to this many tracker accuracies outside the field is taken to look at the
field's nearest point (the noise of an eye looking near the edge); farther out it says nothing
about the scene, and the estimate covers the scene's whole depth range."""


def gaze_in_field(
    gaze_rad: tuple[float, float], fov_rad: float, shape_hw: tuple[int, int], accuracy_deg: float
) -> tuple[float, float] | None:
    """A measured gaze (rad) moved into a field ``fov_rad`` wide (rad) over ``shape_hw`` pixels,
    if it lies at most :data:`FIELD_SLACK_ACCURACIES` tracker accuracies (deg) outside; ``None``
    when farther out (nothing in the field is looked at) or not a finite direction."""
    half_x = fov_rad / 2
    half_y = half_x * shape_hw[0] / shape_hw[1]
    slack = FIELD_SLACK_ACCURACIES * math.radians(accuracy_deg)
    x, y = gaze_rad
    if not (abs(x) <= half_x + slack and abs(y) <= half_y + slack):  # NaN compares False
        return None
    return min(max(x, -half_x), half_x), min(max(y, -half_y), half_y)


def on_display(
    estimate: FocusEstimate, display: DisplaySpec, max_extent_dpt: float | None = None
) -> tuple[ViewVolume, float]:
    """Where ``estimate`` meets ``display``: ``(volume, focus_dpt)``, its interval clamped to the
    display's reachable range (:meth:`~gazelayer.focus.ViewVolume.clamp`), cut to
    ``max_extent_dpt`` (dpt) if given (:func:`limit_extent`), and its focus moved into that
    volume (:meth:`~gazelayer.focus.ViewVolume.clip`). :func:`fuse` and
    :meth:`gazelayer.planner.Target.from_estimate` both use it."""
    if not isinstance(estimate, FocusEstimate):
        raise ValueError(f"estimate must be a FocusEstimate, got {type(estimate).__name__}")
    volume = estimate.volume.clamp(display)
    if max_extent_dpt is not None:
        volume = limit_extent(volume, estimate, max_extent_dpt)
    return volume, volume.clip(estimate.focus_dpt)


def _set_of(
    strategy: Fusion,
    depth_dpt: torch.Tensor,
    gaze: tuple[float, float] | None,
    vergence: float | None,
    reading: Reading | None,
    fov_rad: float,
    real_depth_dpt: torch.Tensor | None,
    quantum_dpt: float,
    posterior: PosteriorSettings,
    scene_range: FocusEstimate | None,
) -> tuple[FocusEstimate, bool]:
    """U under ``strategy`` for the gaze (inside the field, or ``None``) and the vergence (or
    ``None``) of one reading (its accuracy and IPD; ``None`` when neither is known), and whether
    V and W disagreed."""
    if gaze is None and vergence is None:
        if scene_range is not None:
            return scene_range, False
        return scene_range_estimate(depth_dpt, real_depth_dpt, quantum_dpt=quantum_dpt), False
    accuracy_deg, ipd_m = reading.accuracy_deg, reading.ipd_m
    if gaze is not None:
        est = estimate_focus(
            depth_dpt, gaze, vergence, accuracy_deg, fov_rad, ipd_m, real_depth_dpt, quantum_dpt=quantum_dpt
        )
        disagree = vergence is not None and est.source is not FocusSource.BOTH
        if disagree and strategy is Fusion.COVER_GAZE and est.source is FocusSource.VERGENCE_ONLY:
            w = _weighted(est, "w")
            est = set_estimate(*w, FocusSource.GAZE_ONLY, _weighted(est, "v"), w)
        elif disagree and strategy is Fusion.COVER_BOTH:
            est = _union(est)
        elif strategy is Fusion.POSTERIOR:
            est = _posterior(
                depth_dpt,
                gaze,
                vergence,
                accuracy_deg,
                fov_rad,
                ipd_m,
                real_depth_dpt,
                quantum_dpt,
                posterior,
            )
        return est, disagree
    joint_depth_dpt(depth_dpt, real_depth_dpt)  # the same validation as with a gaze
    eps = uncertainty_dpt(accuracy_deg, ipd_m)
    tail = 0.025
    if strategy is Fusion.POSTERIOR:  # +- 2 sigma of its vergence error model
        eps *= 2 * posterior.vergence_sigma_scale
        tail = posterior.tail
    v = vergence_set(vergence, eps, quantum_dpt=quantum_dpt)
    empty = v[0][:0]
    return set_estimate(*v, FocusSource.VERGENCE_ONLY, v, (empty, empty), tail=tail), False


def fuse(
    strategy: Fusion,
    depth_dpt: torch.Tensor,
    reading: Reading | None,
    fov_rad: float,
    display: DisplaySpec,
    *,
    max_extent_dpt: float | None = None,
    real_depth_dpt: torch.Tensor | None = None,
    quantum_dpt: float = DEPTH_QUANTUM_DPT,
    posterior: PosteriorSettings = PosteriorSettings(),
    scene_range: FocusEstimate | None = None,
) -> Fused:
    """The view volume of one reading under ``strategy`` (see the module docstring).

    The gaze is checked against the field once, here: it is moved onto the field's edge when it
    lies at most :data:`FIELD_SLACK_ACCURACIES` tracker accuracies outside (:func:`gaze_in_field`);
    farther out the reading says nothing about the scene and the estimate covers the scene's
    whole depth range (``Fused.outside_field``). For :attr:`Fusion.TEMPORAL` the reading is
    expected from a :class:`FixationFilter` (through :class:`Fuser`); the rule applied to it is
    the paper's.

    Args:
        strategy: the fusion strategy.
        depth_dpt: ``(H, W)`` depth map in dpt spanning ``fov_rad`` across (as
            :func:`~gazelayer.focus.estimate_focus`).
        reading: the gaze and the vergence, either of them possibly unknown, with the tracker's
            accuracy (deg, in (0, 90]) and the IPD (m); ``None``: nothing fresh (the scene's range).
        fov_rad: angular width of the depth map in rad.
        display: the headset; its reachable range clamps the volume.
        max_extent_dpt: optional largest volume ``near - far`` in dpt (e.g. the diffraction
            limit, :func:`gazelayer.evaluate.diffraction.volume_dpt`); ``None``: no limit.
        real_depth_dpt: optional real-world depth map (the nearer surface per pixel wins).
        quantum_dpt: depth bin width in dpt.
        posterior: the error models of :attr:`Fusion.POSTERIOR`.
        scene_range: the scene's whole-range estimate
            (:func:`~gazelayer.focus.scene_range_estimate` of ``depth_dpt`` and ``real_depth_dpt``)
            when the caller holds it (the runtime computes it once per scene: 75 ms of CPU on a
            1440 px map); ``None``: computed here when needed.

    Returns:
        :class:`Fused`: U, and where it meets the display (:func:`on_display`). With
        ``Fusion.PAPER`` and no maximum size its estimate is exactly
        :func:`~gazelayer.focus.estimate_focus`'s and its volume that estimate's interval clamped
        to the display.
    """
    if not isinstance(strategy, Fusion):
        raise ValueError(f"strategy must be a Fusion, got {strategy!r}")
    if reading is not None and not isinstance(reading, Reading):
        raise ValueError(f"reading must be a tracking.window.Reading or None, got {type(reading).__name__}")
    if not isinstance(display, DisplaySpec):
        raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
    if scene_range is not None and not (
        isinstance(scene_range, FocusEstimate) and scene_range.source is FocusSource.SCENE_RANGE
    ):
        raise ValueError("scene_range must be a scene_range_estimate (a FocusEstimate of source SCENE_RANGE)")
    gaze = vergence = None
    outside = False
    if reading is not None:
        vergence = reading.vergence_dpt
        if reading.gaze_rad is not None:
            if not (isinstance(depth_dpt, torch.Tensor) and depth_dpt.ndim == 2):
                raise ValueError(
                    f"depth_dpt must be an (H, W) tensor in dpt, got {getattr(depth_dpt, 'shape', depth_dpt)!r}"
                )
            fov = real_number("fov_rad", fov_rad, positive=True)
            gaze = gaze_in_field(reading.gaze_rad, fov, tuple(depth_dpt.shape), reading.accuracy_deg)
            if gaze is None:  # far outside: nothing in the field is looked at
                outside, vergence = True, None
    est, disagree = _set_of(
        strategy,
        depth_dpt,
        gaze,
        vergence,
        reading,
        fov_rad,
        real_depth_dpt,
        quantum_dpt,
        posterior,
        scene_range,
    )
    volume, focus = on_display(est, display, max_extent_dpt)
    return Fused(strategy, est, volume, focus, disagree, gaze, outside)


# --------------------------------------------------------------------------------------------
# readings from samples


def _trim(q: collections.deque[GazeSample], oldest_s: float) -> None:
    """Drop samples older than ``oldest_s`` (s; with a nanosecond of slack for sums of periods)."""
    while q[0].timestamp_s < oldest_s - 1e-9:
        q.popleft()


def _median(recent: Sequence[GazeSample], newest: GazeSample) -> tuple[tuple[float, float], float | None]:
    gx = statistics.median(s.gaze_rad[0] for s in recent)
    gy = statistics.median(s.gaze_rad[1] for s in recent)
    verg = [s.vergence_dpt for s in recent if s.vergence_dpt is not None]
    v = statistics.median(verg) if (verg and newest.vergence_dpt is not None) else None
    return (gx, gy), v


@dataclass(frozen=True)
class TemporalSettings:
    """How :class:`FixationFilter` fuses samples over a fixation.

    Attributes:
        window_s: the longest history kept, in s (a fixation lasts 200-400 ms).
        saccade_deg: a new fixation starts when most of the last ``confirm_samples`` samples lie
            farther than this (degrees) from the median gaze of the samples before them; it holds
            those samples.
        confirm_samples: the samples that vote on a saccade (a few noisy samples never reset the
            window).
    """

    window_s: float = 0.3
    saccade_deg: float = 3.0
    confirm_samples: int = 10

    def __post_init__(self) -> None:
        real_number("window_s", self.window_s, positive=True)
        real_number("saccade_deg", self.saccade_deg, positive=True)
        positive_int("confirm_samples", self.confirm_samples)


@dataclass(frozen=True)
class FusionSettings:
    """Everything a consumer (the frame planner, the runtime) needs to run a strategy.

    Attributes:
        strategy: the fusion strategy (default :data:`DEFAULT_FUSION`).
        max_extent_dpt: the largest view volume ``near - far`` in dpt (e.g. the diffraction
            limit), or ``None`` for no limit.
        posterior: the error models and interval of :attr:`Fusion.POSTERIOR`.
        temporal: the fixation filter of :attr:`Fusion.TEMPORAL`.
    """

    strategy: Fusion = DEFAULT_FUSION
    max_extent_dpt: float | None = None
    posterior: PosteriorSettings = PosteriorSettings()
    temporal: TemporalSettings = TemporalSettings()

    def __post_init__(self) -> None:
        if not isinstance(self.strategy, Fusion):
            raise ValueError(f"strategy must be a Fusion, got {self.strategy!r}")
        if self.max_extent_dpt is not None:
            real_number("max_extent_dpt", self.max_extent_dpt, nonnegative=True)
        if not isinstance(self.posterior, PosteriorSettings):
            raise ValueError(f"posterior must be PosteriorSettings, got {type(self.posterior).__name__}")
        if not isinstance(self.temporal, TemporalSettings):
            raise ValueError(f"temporal must be TemporalSettings, got {type(self.temporal).__name__}")

    def fuse(
        self,
        depth_dpt: torch.Tensor,
        reading: Reading | None,
        fov_rad: float,
        display: DisplaySpec,
        *,
        real_depth_dpt: torch.Tensor | None = None,
        scene_range: FocusEstimate | None = None,
    ) -> Fused:
        """:func:`fuse` with these settings."""
        return fuse(
            self.strategy,
            depth_dpt,
            reading,
            fov_rad,
            display,
            max_extent_dpt=self.max_extent_dpt,
            real_depth_dpt=real_depth_dpt,
            posterior=self.posterior,
            scene_range=scene_range,
        )

    def fuser(self, window: GazeWindow | None = None) -> Fuser:
        """A :class:`Fuser` of this strategy around ``window`` (default: the runtime's defaults)."""
        return Fuser(self.strategy, window, self.temporal)


class FixationFilter:
    """Temporal fusion: the samples of the current fixation, fused into one reading.

    State (explicit, inspect :attr:`samples`): the samples since the last detected saccade, at
    most ``settings.window_s`` older than the newest. :meth:`push` feeds one sample (in time
    order); :meth:`median` is the per-component median gaze and median vergence of the state (the
    vergence unknown when the newest sample has none).
    """

    def __init__(self, settings: TemporalSettings = TemporalSettings()) -> None:
        if not isinstance(settings, TemporalSettings):
            raise ValueError(f"settings must be TemporalSettings, got {type(settings).__name__}")
        self.settings = settings
        self._samples: collections.deque[GazeSample] = collections.deque()
        self.saccades = 0
        """Saccades detected so far (each started a new fixation)."""

    @property
    def samples(self) -> tuple[GazeSample, ...]:
        """The current fixation's samples, oldest first."""
        return tuple(self._samples)

    def reset(self) -> None:
        """Forget every sample."""
        self._samples.clear()

    def push(self, sample: GazeSample) -> None:
        """Add one sample (not older than the newest held; an older one raises ``ValueError``)."""
        if not isinstance(sample, GazeSample):
            raise ValueError(f"sample must be a GazeSample, got {type(sample).__name__}")
        q = self._samples
        if q and sample.timestamp_s < q[-1].timestamp_s:
            raise ValueError(
                f"sample.timestamp_s {sample.timestamp_s} is older than the newest held ({q[-1].timestamp_s})"
            )
        q.append(sample)
        _trim(q, sample.timestamp_s - self.settings.window_s)
        k = self.settings.confirm_samples
        if len(q) > k:
            items = list(q)
            old, new = items[:-k], items[-k:]
            ox = statistics.median(s.gaze_rad[0] for s in old)
            oy = statistics.median(s.gaze_rad[1] for s in old)
            threshold = math.radians(self.settings.saccade_deg)
            away = [s for s in new if math.hypot(s.gaze_rad[0] - ox, s.gaze_rad[1] - oy) > threshold]
            if 2 * len(away) > k:  # most of the last samples left the fixation: they start the next
                q.clear()
                q.extend(away)
                self.saccades += 1

    def median(self) -> tuple[tuple[float, float], float | None] | None:
        """The current fixation's ``(gaze_rad, vergence_dpt)``: the per-component median gaze (rad)
        and the median vergence (dpt; ``None`` when the newest sample has none), or ``None`` when
        empty. :class:`Fuser` turns it into a :class:`Reading`."""
        if not self._samples:
            return None
        return _median(self._samples, self._samples[-1])


class Fuser:
    """The runtime's gaze window with a strategy's temporal state: :meth:`push` each released
    sample, :meth:`reading` at each frame -- a drop-in for
    :class:`gazelayer.tracking.window.GazeWindow`, which it wraps.

    State (explicit): :attr:`window`, the runtime's window (median of the last ``smoothing_s``,
    vergence only from fresh binocular samples, staleness); for :attr:`Fusion.TEMPORAL` also a
    :class:`FixationFilter` (:attr:`fixation_filter`), whose median over the current fixation
    replaces the window's median gaze and vergence (the vergence stays unknown whenever the window
    has none).

    Args:
        strategy: the fusion strategy.
        window: the gaze window (default: the runtime's defaults, 0.1 s median).
        temporal: settings of the fixation filter.
    """

    def __init__(
        self,
        strategy: Fusion,
        window: GazeWindow | None = None,
        temporal: TemporalSettings = TemporalSettings(),
    ) -> None:
        if not isinstance(strategy, Fusion):
            raise ValueError(f"strategy must be a Fusion, got {strategy!r}")
        if window is not None and not isinstance(window, GazeWindow):
            raise ValueError(f"window must be a GazeWindow, got {type(window).__name__}")
        self.strategy = strategy
        self.window = GazeWindow() if window is None else window
        self.fixation_filter = FixationFilter(temporal) if strategy.temporal else None

    def __bool__(self) -> bool:
        return bool(self.window)

    def push(self, received: Received) -> None:
        """Feed one released sample (in timestamp order; an older one restarts, as the window)."""
        if not isinstance(received, Received):
            raise ValueError(f"received must be a tracking Received, got {type(received).__name__}")
        self.window.push(received)
        f = self.fixation_filter
        if f is not None:
            if f.samples and received.sample.timestamp_s < f.samples[-1].timestamp_s:
                f.reset()  # the tracker's clock restarted
            vergence = received.sample.vergence_dpt if received.kind is GazeKind.BINOCULAR_3D else None
            f.push(dataclasses.replace(received.sample, vergence_dpt=vergence))

    def extend(self, received: Iterable[Received]) -> None:
        """:meth:`push` each of ``received``."""
        for r in received:
            self.push(r)

    def reading(self, now_s: float) -> Reading | None:
        """The reading the strategy fuses at ``now_s`` (runtime clock, s); ``None`` when nothing
        is fresh."""
        base = self.window.reading(now_s)
        if base is None or self.fixation_filter is None:
            return base
        held = self.fixation_filter.samples
        gaze, _ = self.fixation_filter.median()
        binocular = [s.vergence_dpt for s in held if s.vergence_dpt is not None]
        vergence = statistics.median(binocular) if base.vergence_dpt is not None and binocular else None
        return dataclasses.replace(
            base, gaze_rad=gaze, vergence_dpt=vergence, samples=len(held), binocular=len(binocular)
        )
