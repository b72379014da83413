"""The compared display architectures behind one interface (paper Sec. 3.2-3.5, 5.2-5.5).

Every architecture is a small frozen dataclass with ``show(scene, target) -> Shown``: it places its
layers, renders what it needs from the RGB-D scene (:mod:`gazelayer.render`) and computes the two
attenuation patterns; ``Shown.perceive(focus_dpt)`` is then what an eye focused at any true
distance sees (Eq. 2, :mod:`gazelayer.layers`). A transparent layer is all ones.

* :class:`Conventional`: one fixed plane at 0.5 dpt showing the all-in-focus image (Sec. 5.3).
* :class:`Varifocal`: one plane moved to the inferred focus, showing the depth-of-field image for
  that focus.
* :class:`StaticLightField`: two fixed layers (5 and 0.8 dpt as in Sec. 5.5, after Huang et al.),
  NTF of a focal stack over their span with uniform weights.
* :class:`Ours`: the confidence-driven display: layers at the bounds of the view volume (the
  focus interval clamped to the display's range), the mode chosen by the volume's half-width
  (:func:`gazelayer.focus.choose_mode`): varifocal (front transparent, back at the inferred focus
  with its depth-of-field image), panel-aligned (Sec. 3.5 closed form, refined by a few NTF
  iterations on the two bound slices) or layered (a 0.1 dpt focal stack over the volume, weights
  from U interpolated linearly, Sec. 3.4, NTF from transparent layers).

Patterns live on the display's grids: the back panel's resolution is the scene's (the retina), the
front's follows the display's front/back ratio. The scene must be sampled at the display's back
pitch (``DisplaySpec.window(W)`` for a ``W``-pixel scene at the prototype's pitch).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import torch

from gazelayer import decompose, layers, render
from gazelayer.checks import real_number
from gazelayer.focus import FocusEstimate, Mode, ModeThresholds, ViewVolume, choose_mode
from gazelayer.optics import DisplaySpec, prototype
from gazelayer.panel_aligned import panel_aligned_closed_form
from gazelayer.scene import Scene

__all__ = [
    "Target",
    "Shown",
    "Architecture",
    "Conventional",
    "Varifocal",
    "StaticLightField",
    "Ours",
    "NTFSettings",
    "interpolate_weights",
    "front_hw",
]

Callback = Callable[[int, torch.Tensor, torch.Tensor], None]


# ----------------------------------------------------------------------------------------------
# what goes in and what comes out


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
        """The target for ``display`` from a :class:`gazelayer.focus.FocusEstimate`: its interval
        clamped to the display's reachable range, the focus clamped into that volume, U's set."""
        if not isinstance(estimate, FocusEstimate):
            raise ValueError(f"estimate must be a FocusEstimate, got {type(estimate).__name__}")
        volume = estimate.volume.clamp(display)
        focus = min(max(estimate.focus_dpt, volume.far_dpt), volume.near_dpt)
        return Target(focus, volume, estimate.depths_dpt, estimate.weights)


@dataclass(frozen=True, eq=False)
class Shown:
    """Two attenuation patterns on their layers: what a display shows.

    Attributes:
        front: front pattern ``(C, h, w)`` in [0, 1] (all ones = transparent).
        back: back pattern ``(C, H, W)`` in [0, 1]; the retina is sampled on its grid.
        front_dpt: the front layer's virtual-image distance in dpt.
        back_dpt: the back layer's virtual-image distance in dpt.
        mode: how the layers are used: :attr:`Mode.VARIFOCAL` for one plane (front transparent;
            also the conventional display), else the decomposition that produced the patterns.
        fov_rad: field of both layers across the width in rad.
        pupil_m: pupil diameter in m the patterns were computed for.
        iterations: NTF iterations spent (0 without NTF).
        seconds: wall time of :meth:`Architecture.show` (rendering and decomposition), in s.
        objective: NTF objective per iteration (``None`` without NTF).
    """

    front: torch.Tensor
    back: torch.Tensor
    front_dpt: float
    back_dpt: float
    mode: Mode
    fov_rad: float
    pupil_m: float
    iterations: int = 0
    seconds: float = 0.0
    objective: torch.Tensor | None = None

    def perceive(self, focus_dpt: float) -> torch.Tensor:
        """What an eye focused at ``focus_dpt`` (dpt) sees: ``(C, H, W)`` (Eq. 2)."""
        return layers.perceive(
            self.front, self.back, self.front_dpt, self.back_dpt, focus_dpt, self.fov_rad, self.pupil_m
        )

    def perceive_stack(self, focus_dpt: torch.Tensor) -> torch.Tensor:
        """:meth:`perceive` for each of ``focus_dpt`` ``(N,)`` (dpt): ``(N, C, H, W)``."""
        return layers.perceive_stack(
            self.front, self.back, self.front_dpt, self.back_dpt, focus_dpt, self.fov_rad, self.pupil_m
        )


@runtime_checkable
class Architecture(Protocol):
    """A display architecture: ``show(scene, target) -> Shown``."""

    display: DisplaySpec

    def show(self, scene: Scene, target: Target, *, callback: Callback | None = None) -> Shown: ...


@dataclass(frozen=True)
class NTFSettings:
    """How the NTF of Eq. 4 is run (:func:`gazelayer.decompose.ntf`).

    Attributes:
        max_iterations: cap on iterations.
        tol: relative change of the objective at which it stops.
        update: the form of Eq. 4.
        max_views_side: cap on the pupil grid's side per slice (``None``: Eq. 1 exactly).
    """

    max_iterations: int = 30
    tol: float = 5e-3
    update: decompose.Update = decompose.Update.RATIO_OF_SUMS
    max_views_side: int | None = None

    def __post_init__(self) -> None:
        if isinstance(self.max_iterations, bool) or not (
            isinstance(self.max_iterations, int) and self.max_iterations >= 0
        ):
            raise ValueError(f"max_iterations must be an int >= 0, got {self.max_iterations!r}")
        real_number("tol", self.tol, nonnegative=True)


# ----------------------------------------------------------------------------------------------
# helpers


def front_hw(display: DisplaySpec, back_hw: tuple[int, int]) -> tuple[int, int]:
    """Front pattern ``(h, w)`` for a back grid ``back_hw``: the display's front/back ratio."""
    ratio = display.front.n_px / display.back.n_px
    return max(1, round(back_hw[0] * ratio)), max(1, round(back_hw[1] * ratio))


def interpolate_weights(
    stack_dpt: torch.Tensor, depths_dpt: torch.Tensor | None, weights: torch.Tensor | None
) -> torch.Tensor:
    """Slice weights ``w_n`` (Sec. 3.4): U's weights interpolated linearly between its two depth
    values adjacent to each slice's focus distance (held constant beyond U's ends), normalised to
    sum to 1. ``None`` gives uniform weights. All depths in dpt; returns ``(N,)`` float64."""
    f = torch.as_tensor(stack_dpt, dtype=torch.float64).reshape(-1).cpu()
    if depths_dpt is None:
        return torch.full(f.shape, 1.0 / f.numel(), dtype=torch.float64)
    d = torch.as_tensor(depths_dpt, dtype=torch.float64).cpu()
    w = torch.as_tensor(weights, dtype=torch.float64).cpu()
    order = torch.argsort(d)
    d, w = d[order], w[order]
    if d.numel() == 1:
        out = torch.ones_like(f)
    else:
        i = torch.searchsorted(d, f).clamp(1, d.numel() - 1)
        d0, d1, w0, w1 = d[i - 1], d[i], w[i - 1], w[i]
        t = ((f - d0) / (d1 - d0)).clamp(0, 1)
        out = w0 + t * (w1 - w0)
    if not out.sum() > 0:
        raise ValueError("U's weights vanish over the whole focal stack: no slice to fit")
    return out / out.sum()


def _check_scene(scene: Scene, display: DisplaySpec) -> None:
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a gazelayer.scene.Scene, got {type(scene).__name__}")
    pitch = display.back.pitch_rad
    if not math.isclose(scene.pitch_rad, pitch, rel_tol=1e-6):
        raise ValueError(
            f"scene pitch {scene.pitch_rad:.6g} rad (fov {scene.fov_rad:.6g} rad over {scene.width} px) differs "
            f"from the display's back pitch {pitch:.6g} rad; use display.window({scene.width}) or a scene at its pitch"
        )


def _check_target(target: Target) -> None:
    if not isinstance(target, Target):
        raise ValueError(f"target must be a displays.Target, got {type(target).__name__}")


def _single_plane(
    scene: Scene, display: DisplaySpec, plane_dpt: float, image: torch.Tensor, start: float
) -> Shown:
    front = torch.ones((image.shape[0], *front_hw(display, tuple(image.shape[1:]))), device=image.device)
    return Shown(
        front,
        image,
        plane_dpt,
        plane_dpt,
        Mode.VARIFOCAL,
        scene.fov_rad,
        display.eye.pupil_m,
        seconds=time.perf_counter() - start,
    )


def _layered(
    scene: Scene,
    display: DisplaySpec,
    near_dpt: float,
    far_dpt: float,
    stack_dpt: torch.Tensor,
    stack: torch.Tensor,
    weights: torch.Tensor,
    settings: NTFSettings,
    mode: Mode,
    start: float,
    callback: Callback | None,
    init=None,
) -> Shown:
    res = decompose.ntf(
        stack,
        stack_dpt,
        weights,
        near_dpt,
        far_dpt,
        front_hw(display, tuple(stack.shape[-2:])),
        scene.fov_rad,
        display.eye.pupil_m,
        max_iterations=settings.max_iterations,
        tol=settings.tol,
        init=init,
        update=settings.update,
        max_views_side=settings.max_views_side,
        callback=callback,
    )
    return Shown(
        res.front,
        res.back,
        near_dpt,
        far_dpt,
        mode,
        scene.fov_rad,
        display.eye.pupil_m,
        res.iterations,
        time.perf_counter() - start,
        res.objective,
    )


# ----------------------------------------------------------------------------------------------
# the architectures


@dataclass(frozen=True)
class Conventional:
    """A conventional HMD: one fixed plane at ``plane_dpt`` (0.5 dpt, Sec. 5.3) showing the
    all-in-focus image (the scene's colour); the front layer is transparent; the target is ignored.

    Attributes:
        display: the headset (its back grid and eye).
        plane_dpt: the plane's virtual-image distance in dpt.
    """

    display: DisplaySpec = field(default_factory=prototype)
    plane_dpt: float = 0.5

    def show(self, scene: Scene, target: Target | None = None, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` (``target`` is not used)."""
        start = time.perf_counter()
        _check_scene(scene, self.display)
        return _single_plane(scene, self.display, self.plane_dpt, scene.color, start)


@dataclass(frozen=True)
class Varifocal:
    """A varifocal HMD: one plane moved to the inferred focus (clamped to the display's range),
    showing the depth-of-field image for that focus; the front layer is transparent.

    Attributes:
        display: the headset.
    """

    display: DisplaySpec = field(default_factory=prototype)

    def show(self, scene: Scene, target: Target, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` at ``target.focus_dpt``."""
        start = time.perf_counter()
        _check_scene(scene, self.display)
        _check_target(target)
        focus = min(max(target.focus_dpt, self.display.far_limit_dpt), self.display.near_limit_dpt)
        return _single_plane(
            scene, self.display, focus, render.dof_image(scene, focus, self.display.eye), start
        )


@dataclass(frozen=True)
class StaticLightField:
    """A static two-layer light-field display (Huang et al.'s stereoscope; layers at 5 and 0.8 dpt
    as in Sec. 5.5): NTF of a focal stack every ``spacing_dpt`` over the layers' span, uniform
    weights; the target is ignored.

    Attributes:
        display: the headset.
        front_dpt: the front layer's fixed distance in dpt.
        back_dpt: the back layer's fixed distance in dpt.
        spacing_dpt: focal-stack spacing in dpt.
        ntf: NTF settings (large blurs: consider ``max_views_side``).
    """

    display: DisplaySpec = field(default_factory=prototype)
    front_dpt: float = 5.0
    back_dpt: float = 0.8
    spacing_dpt: float = 0.1
    ntf: NTFSettings = field(default_factory=NTFSettings)

    def __post_init__(self) -> None:
        if not (
            math.isfinite(self.back_dpt)
            and 0 <= self.back_dpt < self.front_dpt
            and math.isfinite(self.front_dpt)
        ):
            raise ValueError(
                f"need 0 <= back_dpt < front_dpt, got back {self.back_dpt!r}, front {self.front_dpt!r}"
            )

    def show(self, scene: Scene, target: Target | None = None, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` (``target`` is not used)."""
        start = time.perf_counter()
        _check_scene(scene, self.display)
        depths = render.stack_depths(self.front_dpt, self.back_dpt, self.spacing_dpt)
        stack = render.focal_stack(scene, depths, self.display.eye)
        weights = interpolate_weights(depths, None, None)
        return _layered(
            scene,
            self.display,
            self.front_dpt,
            self.back_dpt,
            depths,
            stack,
            weights,
            self.ntf,
            Mode.LAYERED,
            start,
            callback,
        )


@dataclass(frozen=True)
class Ours:
    """The confidence-driven display (Sec. 3.2-3.5): layers at the view volume's bounds, mode by
    its half-width.

    Attributes:
        display: the headset (reachable range, grids, eye).
        thresholds: half-widths (dpt) between varifocal, panel-aligned and layered modes.
        spacing_dpt: focal-stack spacing in dpt of the layered mode (0.1 dpt, Sec. 5.7).
        ntf: NTF settings of the layered mode.
        panel_aligned_order: decomposition order ``m`` of the closed form (Eq. 6; 10 in Sec. 5.6).
        panel_aligned_refine: NTF iterations after the closed form on the two bound slices.
    """

    display: DisplaySpec = field(default_factory=prototype)
    thresholds: ModeThresholds = field(default_factory=ModeThresholds)
    spacing_dpt: float = 0.1
    ntf: NTFSettings = field(default_factory=NTFSettings)
    panel_aligned_order: int = 10
    panel_aligned_refine: int = 5

    def mode_for(self, target: Target) -> tuple[Mode, ViewVolume]:
        """The mode and the (clamped) view volume this display uses for ``target``."""
        _check_target(target)
        volume = target.volume.clamp(self.display)
        return choose_mode(volume, self.thresholds), volume

    def show(self, scene: Scene, target: Target, *, callback: Callback | None = None) -> Shown:
        """The patterns for ``scene`` and ``target``; ``callback(iteration, front, back)`` sees
        every NTF iteration."""
        start = time.perf_counter()
        _check_scene(scene, self.display)
        mode, volume = self.mode_for(target)
        near, far = volume.near_dpt, volume.far_dpt
        if mode is Mode.VARIFOCAL:
            focus = min(max(target.focus_dpt, far), near)
            return _single_plane(
                scene, self.display, focus, render.dof_image(scene, focus, self.display.eye), start
            )
        if mode is Mode.PANEL_ALIGNED:
            depths = torch.tensor([far, near], dtype=torch.float64)
            stack = render.focal_stack(scene, depths, self.display.eye)
            init = panel_aligned_closed_form(
                stack[1],
                stack[0],
                near,
                far,
                scene.fov_rad,
                front_hw(self.display, (scene.height, scene.width)),
                pupil_m=self.display.eye.pupil_m,
                order=self.panel_aligned_order,
            )
            settings = NTFSettings(
                self.panel_aligned_refine, self.ntf.tol, self.ntf.update, self.ntf.max_views_side
            )
        else:
            depths = render.stack_depths(near, far, self.spacing_dpt)
            stack = render.focal_stack(scene, depths, self.display.eye)
            init, settings = None, self.ntf
        weights = interpolate_weights(depths, target.depths_dpt, target.weights)
        return _layered(
            scene, self.display, near, far, depths, stack, weights, settings, mode, start, callback, init
        )
