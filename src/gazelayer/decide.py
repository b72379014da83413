"""The frame planner's deciding half (paper Sec. 3.1-3.2, 3.4, 5.1): from a tracker reading to a
:class:`Plan`, cheap and without pixels.

:class:`gazelayer.planner.Planner` ``(display, config)`` binds these functions to one headset
and one configuration; every name here is importable from :mod:`gazelayer.planner` too. The
steps, each taking what the one before decided, with nothing recomputed:

1. :func:`estimate`: a :class:`~gazelayer.tracking.window.Reading` on a depth map spanning the
   display's field becomes a :class:`gazelayer.fusion.Fused` -- U, V and W combined by the fusion
   strategy (Sec. 3.1), the gaze checked against the field once, and where the interval meets
   the display (clamped to its reachable range, cut to the fusion's maximum size, the focus
   moved into it: :func:`gazelayer.fusion.on_display`);
2. :meth:`Target.from_fused`: the :class:`Target` the display is handed (Sec. 3.2);
3. :func:`plan`: the :class:`Plan` -- the volume (a hand-made target, e.g. a study's, clamped to
   the display; cut to the diffraction limit of Sec. 5.1 when set, :func:`diffraction_cut`), the
   mode (:func:`gazelayer.focus.choose_mode`, or forced), the layer positions, the focal stack's
   focus distances and its slice weights (:func:`slice_weights`, Sec. 3.4). :func:`fixed` plans
   the static light field's fixed layers.

Slice weights (Sec. 3.4): U's candidate depths are spread onto the slices by linear
interpolation -- each depth's weight is split between its two neighbouring slices in proportion to
its distance from them (the adjoint of linear interpolation), which conserves U's total weight and
its mean; then normalised to one. The paper's sentence ("we perform a linear interpolation on the
weights of the two adjacent depth values") could also be read as sampling U's weight function at
each slice; that reading ignores the candidates between two slices (nine of every ten on U's
0.01 dpt grid) and spreads a surface lying between two slices over the whole stack. The split
used here is the quadrature of the expected error ``E_U ||r_hat(D) - r(D)||^2`` with the error
interpolated linearly between slices, i.e. what Eq. 3 approximates. A target without U (a study's
``Target(focus, volume)``) weighs every slice the same.

The working half -- rendering and decomposing a plan -- is :func:`gazelayer.planner.steps`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

import gazelayer
from gazelayer import render
from gazelayer.checks import real_number
from gazelayer.focus import FocusEstimate, Mode, ViewVolume, choose_mode
from gazelayer.fusion import FIELD_SLACK_ACCURACIES, Fused, FusionSettings, gaze_in_field, on_display
from gazelayer.optics import DisplaySpec
from gazelayer.scene import Scene
from gazelayer.tracking.window import Reading

__all__ = [
    "Reading",
    "Target",
    "Plan",
    "estimate",
    "plan",
    "fixed",
    "slice_weights",
    "diffraction_cut",
    "gaze_in_field",
    "check_scene",
    "check_depth",
    "FIELD_SLACK_ACCURACIES",
]


@dataclass(frozen=True, eq=False)
class Target:
    """What the focus estimation hands the display (Sec. 3.1-3.2).

    Attributes:
        focus_dpt: the inferred focus distance in dpt (>= 0).
        volume: the view volume (the layers' bounds), in dpt.
        depths_dpt: U's candidate depths ``(K,)`` in dpt, or ``None`` (uniform slice weights).
        weights: U's weights ``(K,)`` (>= 0), or ``None``.
    """

    focus_dpt: float
    volume: ViewVolume
    depths_dpt: torch.Tensor | None = None
    weights: torch.Tensor | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "focus_dpt", real_number("focus_dpt", self.focus_dpt, nonnegative=True))
        if not isinstance(self.volume, ViewVolume):
            raise ValueError(f"volume must be a ViewVolume, got {type(self.volume).__name__}")
        if (self.depths_dpt is None) != (self.weights is None):
            raise ValueError("depths_dpt and weights must be given together (or both None)")
        if self.depths_dpt is not None:
            d, w = torch.as_tensor(self.depths_dpt), torch.as_tensor(self.weights)
            if d.ndim != 1 or d.shape != w.shape or d.numel() == 0:
                raise ValueError(
                    f"depths_dpt and weights must be 1-D of equal, non-zero length, got "
                    f"{tuple(d.shape)} and {tuple(w.shape)}"
                )
            if not (torch.isfinite(d).all() and torch.isfinite(w).all()) or (w < 0).any() or not w.sum() > 0:
                raise ValueError("depths_dpt and weights must be finite, weights >= 0 with a positive sum")

    @staticmethod
    def from_estimate(estimate: FocusEstimate, display: DisplaySpec) -> Target:
        """The target for ``display`` from a :class:`gazelayer.focus.FocusEstimate` alone: its
        interval clamped to the display's reachable range, the focus moved into that volume
        (:func:`gazelayer.fusion.on_display`), U's set. (:meth:`Target.from_fused` takes what
        :func:`estimate` decided instead.)"""
        volume, focus = on_display(estimate, display)
        return Target(focus, volume, estimate.depths_dpt, estimate.weights)

    @staticmethod
    def from_fused(fused: Fused) -> Target:
        """The target :func:`gazelayer.fusion.fuse` decided: its volume (clamped to the display
        and cut to the fusion's maximum size) and focus, U's set; nothing recomputed."""
        if not isinstance(fused, Fused):
            raise ValueError(f"fused must be a fusion.Fused, got {type(fused).__name__}")
        est = fused.estimate
        return Target(fused.focus_dpt, fused.volume, est.depths_dpt, est.weights)


@dataclass(frozen=True, eq=False)
class Plan:
    """The decision for one target: everything :func:`gazelayer.planner.steps` needs besides the
    scene's pixels.

    Attributes:
        display: the headset.
        config: the planner's settings (:class:`gazelayer.planner.PlannerConfig`).
        target: the target it was made for.
        volume: the view volume clamped to the display's reachable range (dpt).
        mode: the display mode.
        focus_dpt: the inferred focus clamped into ``volume`` (dpt).
        front_dpt: the front layer's position (dpt): the volume's near end, or the focus plane
            in varifocal mode.
        back_dpt: the back layer's position (dpt): the volume's far end, or the focus plane.
        stack_dpt: ``(N,)`` focus distances of the focal stack, ascending (dpt); ``None`` in
            varifocal mode.
        weights: ``(N,)`` float64 slice weights summing to 1; ``None`` in varifocal mode.
    """

    display: DisplaySpec
    config: gazelayer.planner.PlannerConfig
    target: Target
    volume: ViewVolume
    mode: Mode
    focus_dpt: float
    front_dpt: float
    back_dpt: float
    stack_dpt: torch.Tensor | None
    weights: torch.Tensor | None


def slice_weights(
    stack_dpt: torch.Tensor, depths_dpt: torch.Tensor | None = None, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """Slice weights ``w_n`` of a focal stack from U (Sec. 3.4; the rule is argued in the module
    docstring): each candidate depth (clamped into the stack's span) gives its weight to its two
    neighbouring slices, in proportion ``1 - t`` and ``t`` of its position ``t`` between them;
    the result is normalised to sum to 1. This conserves U's weight and its mean depth.

    Args:
        stack_dpt: ``(N,)`` the slices' focus distances in dpt, strictly ascending.
        depths_dpt: U's depths ``(K,)`` in dpt, or ``None`` for uniform weights.
        weights: U's weights ``(K,)`` (>= 0, positive sum), or ``None``.

    Returns:
        ``(N,)`` float64 on the CPU, summing to 1.
    """
    f = torch.as_tensor(stack_dpt, dtype=torch.float64).reshape(-1).cpu()
    n = f.numel()
    if n == 0 or not bool(torch.isfinite(f).all()) or (n > 1 and not bool((f[1:] > f[:-1]).all())):
        raise ValueError(f"stack_dpt must be finite and strictly ascending, got {f.tolist()}")
    if (depths_dpt is None) != (weights is None):
        raise ValueError("depths_dpt and weights must be given together (or both None)")
    if depths_dpt is None:
        return torch.full((n,), 1.0 / n, dtype=torch.float64)
    if n == 1:
        return torch.ones(1, dtype=torch.float64)
    d = torch.as_tensor(depths_dpt, dtype=torch.float64).reshape(-1).cpu().clamp(float(f[0]), float(f[-1]))
    w = torch.as_tensor(weights, dtype=torch.float64).reshape(-1).cpu()
    if d.shape != w.shape:
        raise ValueError(f"depths_dpt and weights must match, got {tuple(d.shape)} and {tuple(w.shape)}")
    i = torch.searchsorted(f, d, right=True).clamp(1, n - 1)
    f0, f1 = f[i - 1], f[i]
    t = ((d - f0) / (f1 - f0)).clamp(0.0, 1.0)
    out = torch.zeros(n, dtype=torch.float64)
    out.index_add_(0, i - 1, w * (1 - t))
    out.index_add_(0, i, w * t)
    total = float(out.sum())
    if not (math.isfinite(total) and total > 0):
        raise ValueError("U's weights vanish over the whole focal stack: no slice to fit")
    return out / total


def diffraction_cut(
    volume: ViewVolume,
    focus_dpt: float,
    magnifier_f_m: float,
    max_gap_m: float,
    depths_dpt: torch.Tensor | None = None,
    weights: torch.Tensor | None = None,
    step_dpt: float = 0.005,
) -> ViewVolume:
    """``volume`` cut so that its layers' panels lie at most ``max_gap_m`` apart (Sec. 5.1).

    A layer whose virtual image is at ``D`` dpt sits ``1 / (D + 1/f)`` m behind the magnifier
    (:func:`gazelayer.optics.panel_m_from_image_dpt`), so a front layer at ``D1`` allows a back
    layer down to ``D2(D1) = 1 / (1/(D1 + 1/f) + gap) - 1/f`` dpt (not below 0). A volume that
    needs more is replaced by the window ``[D2(D1), D1]`` inside it (``D1`` on a ``step_dpt``
    grid, and the volume's near end) holding the most of U's weight -- the farthest such window
    on a tie -- or, without U, the one whose centre lies nearest ``focus_dpt``.

    Args:
        volume: the (clamped) view volume in dpt.
        focus_dpt: the inferred focus in dpt.
        magnifier_f_m: the magnifier's focal length in m.
        max_gap_m: the largest panel separation in m (> 0).
        depths_dpt, weights: U's candidate depths (dpt) and weights, or ``None``.
        step_dpt: the grid of candidate front positions in dpt.
    """
    gap = real_number("max_gap_m", max_gap_m, positive=True)
    inv_f = 1.0 / real_number("magnifier_f_m", magnifier_f_m, positive=True)

    def far_end(near: torch.Tensor) -> torch.Tensor:
        return (1.0 / (1.0 / (near + inv_f) + gap) - inv_f).clamp_min(0.0)

    near, far = volume.near_dpt, volume.far_dpt
    if float(far_end(torch.tensor(near, dtype=torch.float64))) <= far + 1e-12:
        return volume
    # the lowest front position whose window still lies inside the volume
    s_back = 1.0 / (far + inv_f)
    lowest = 1.0 / max(s_back - gap, 1e-12) - inv_f
    n = max(1, math.ceil((near - lowest) / step_dpt))
    d1 = torch.cat(
        [torch.arange(n, dtype=torch.float64) * step_dpt + lowest, torch.tensor([near], dtype=torch.float64)]
    )
    d1 = d1[d1 <= near]
    d2 = far_end(d1).clamp_min(far)
    if depths_dpt is not None:
        d = torch.as_tensor(depths_dpt, dtype=torch.float64).reshape(-1).cpu()
        w = torch.as_tensor(weights, dtype=torch.float64).reshape(-1).cpu()
        inside = (d[None, :] >= d2[:, None] - 1e-9) & (d[None, :] <= d1[:, None] + 1e-9)
        best = int(torch.argmax((inside * w[None, :]).sum(1)))
    else:
        best = int(torch.argmin(((d1 + d2) / 2 - focus_dpt).abs()))
    return ViewVolume(float(d1[best]), float(d2[best]))


def check_scene(scene: Scene, display: DisplaySpec) -> None:
    """Refuse a scene that is not sampled at the display's back pitch (its grid is the back
    layer's), naming both pitches."""
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    pitch = display.back.pitch_rad
    if not math.isclose(scene.pitch_rad, pitch, rel_tol=1e-6):
        raise ValueError(
            f"scene pitch {scene.pitch_rad:.6g} rad (fov {scene.fov_rad:.6g} rad over {scene.width} px) differs "
            f"from the display's back pitch {pitch:.6g} rad; use display.window({scene.width}) or a scene at its pitch"
        )


def check_depth(depth_dpt: torch.Tensor, display: DisplaySpec) -> None:
    """Refuse a depth map that is not an ``(H, W)`` tensor or whose width at the display's back
    pitch does not span the display's field (the planner looks the gaze up on the back grid; a
    narrower map, e.g. a window of the field, needs ``display.window(W)``, else the gaze would be
    looked up at the wrong pixels), naming ``depth_dpt``, both fields and the fix."""
    if not isinstance(depth_dpt, torch.Tensor) or depth_dpt.ndim != 2:
        raise ValueError(
            f"depth_dpt must be an (H, W) tensor in dpt, got {getattr(depth_dpt, 'shape', depth_dpt)!r}"
        )
    width = int(depth_dpt.shape[-1])
    span_rad = width * display.back.pitch_rad
    if not math.isclose(span_rad, display.fov_rad, rel_tol=1e-6):
        raise ValueError(
            f"depth_dpt is {width} px wide, {span_rad:.6g} rad at the display's back pitch, but the "
            f"display's field is {display.fov_rad:.6g} rad ({display.back.n_px} px); use "
            f"display.window({width}) or a depth map on the back grid"
        )


def estimate(
    display: DisplaySpec,
    fusion: FusionSettings,
    depth_dpt: torch.Tensor,
    reading: Reading | None,
    *,
    real_depth_dpt: torch.Tensor | None = None,
    scene_range: FocusEstimate | None = None,
) -> Fused:
    """The focus interval of Sec. 3.1 for one reading on a depth map spanning the display's
    field (``display.fov_rad`` across its width), combined by the fusion strategy, and where it
    meets the display (:func:`gazelayer.fusion.fuse`; the paper's strategy gives exactly
    :func:`gazelayer.focus.estimate_focus`): what :meth:`Target.from_fused` takes.

    The gaze is checked against the field once, by :func:`gazelayer.fusion.fuse`: moved onto
    its edge when it lies at most :data:`FIELD_SLACK_ACCURACIES` accuracies outside
    (:func:`gaze_in_field`). With no reading (``None``: nothing fresh) or a gaze farther
    outside (``Fused.outside_field``), the estimate covers the scene's whole depth range
    (:func:`gazelayer.focus.scene_range_estimate`, source ``SCENE_RANGE``).

    Args:
        display: the headset.
        fusion: the fusion settings (``PlannerConfig.fusion``).
        depth_dpt: ``(H, W)`` depth map in dpt.
        reading: the tracker reading (:class:`gazelayer.tracking.window.Reading`), or ``None``.
        real_depth_dpt: optional ``(H, W)`` real-world depth in dpt (nearer surface wins).
        scene_range: the scene's whole-range estimate when the caller holds it (the runtime's,
            computed once per scene), else ``None`` (:func:`gazelayer.fusion.fuse`).

    Returns:
        :class:`gazelayer.fusion.Fused`: ``.estimate`` (U, V, W and the interval before the
        display), ``.volume`` (clamped to the display's range and cut to the fusion's maximum
        size) and ``.focus_dpt`` (inside that volume).

    Raises:
        ValueError: naming ``depth_dpt``, when it does not span the display's field
            (:func:`check_depth`).
    """
    check_depth(depth_dpt, display)
    if not isinstance(fusion, FusionSettings):
        raise ValueError(f"fusion must be fusion.FusionSettings, got {type(fusion).__name__}")
    return fusion.fuse(
        depth_dpt, reading, display.fov_rad, display, real_depth_dpt=real_depth_dpt, scene_range=scene_range
    )


def plan(display: DisplaySpec, config: gazelayer.planner.PlannerConfig, target: Target) -> Plan:
    """The plan for ``target`` on ``display`` under ``config``: the target's volume clamped to
    the display's range (a no-op for a target from :meth:`Target.from_fused`, which
    :func:`estimate` clamped; a target made by hand, e.g. a study's, may reach beyond), cut to the
    diffraction limit when ``config.max_gap_m`` is set (:func:`diffraction_cut`); the focus moved
    into it; the mode (``config.mode`` forces one; a volume of zero width is shown varifocal), the
    layers (the volume's ends; both at the focus plane when varifocal), the focal stack (the two
    ends when panel-aligned, every ``config.spacing_dpt`` when layered) and its slice weights."""
    if not isinstance(target, Target):
        raise ValueError(f"target must be a planner.Target, got {type(target).__name__}")
    volume = target.volume.clamp(display)
    if config.max_gap_m is not None:
        volume = diffraction_cut(
            volume,
            target.focus_dpt,
            display.magnifier_f_m,
            config.max_gap_m,
            target.depths_dpt,
            target.weights,
        )
    near, far = volume.near_dpt, volume.far_dpt
    focus = volume.clip(target.focus_dpt)
    forced = config.mode is not None and (config.mode is Mode.VARIFOCAL or near > far)
    mode = config.mode if forced else choose_mode(volume, config.thresholds)
    if mode is Mode.VARIFOCAL:
        return Plan(display, config, target, volume, mode, focus, focus, focus, None, None)
    if mode is Mode.PANEL_ALIGNED:
        stack = torch.tensor([far, near], dtype=torch.float64)
    else:
        stack = render.stack_depths(near, far, config.spacing_dpt)
    weights = slice_weights(stack, target.depths_dpt, target.weights)
    return Plan(display, config, target, volume, mode, focus, near, far, stack, weights)


def fixed(
    display: DisplaySpec, config: gazelayer.planner.PlannerConfig, front_dpt: float, back_dpt: float
) -> Plan:
    """A layered plan for two layers fixed at ``front_dpt`` > ``back_dpt`` (dpt, not clamped to
    the reachable range): a stack every ``config.spacing_dpt`` over their span, uniform weights --
    the static light-field display (Sec. 5.5)."""
    front = real_number("front_dpt", front_dpt)
    back = real_number("back_dpt", back_dpt, nonnegative=True)
    if not back < front:
        raise ValueError(f"need back_dpt < front_dpt, got back {back_dpt!r}, front {front_dpt!r}")
    volume = ViewVolume(front, back)
    stack = render.stack_depths(front, back, config.spacing_dpt)
    target = Target(volume.center_dpt, volume)
    return Plan(
        display,
        config,
        target,
        volume,
        Mode.LAYERED,
        target.focus_dpt,
        front,
        back,
        stack,
        slice_weights(stack),
    )
