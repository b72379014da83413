"""Perceived contrast of sine gratings and the mode thresholds derived from it (paper Sec. 5.2, Fig. 8).

Method (Sec. 5.2). A vertical sine grating of ``f`` cycles/degree, ``0.5 + 0.4 sin(2 pi f x)``, on
a fronto-parallel plane at the true focus ``D_t`` (1.5 dpt by default) is shown by each display
for an eye tracker of uncertainty ``sigma``: the inferred focus is ``D_i = D_t + eps`` and the
view volume ``2 sigma`` wide, centred on ``D_i``, for offsets ``eps`` evenly in
``[-1.5 sigma, 1.5 sigma]``. The eye, focused at ``D_t``, sees :meth:`Shown.perceive`; the
ground truth is :func:`gazelayer.render.dof_image` at ``D_t`` (the grating itself). The relative
contrast is the Michelson contrast ``(max - min) / (max + min)`` of the perceived grating over
that of the ground truth, both measured on the central half of the row-averaged profile (away
from the clamped edges), averaged over the frequencies and the offsets.

Frequencies stop below the back panel's Nyquist limit (the prototype's 31.3 px/deg carry at most
15.6 cpd), so the paper's 1-20 cpd become 1-14 cpd here; a 20 cpd grating cannot be shown by the
panel at all.

Mode thresholds (:func:`derive_thresholds`). *Ours* forced into each of its modes gives three
curves over ``sigma``: the varifocal threshold is where the varifocal mode's contrast falls, for
the last time, below the better of the two-layer modes, the panel-aligned threshold where
panel-aligned then falls below layered (each crossing interpolated linearly between the sampled
``sigma``). The two modes are compared on equal terms: the same offsets, pupil sampling and NTF
iterations (the panel-aligned closed form is refined by as many iterations as the layered NTF
runs; :meth:`gazelayer.evaluate.setup.StudySize.planner_config`). When the simulation finds no range in
which panel-aligned beats layered, no thresholds are derived and the error says so (the study
reports it, never a made-up value).
:func:`derived_thresholds` runs this for any :class:`DisplaySpec` (cached per display and size)
and returns a :class:`gazelayer.focus.ModeThresholds` to pass to ``displays.Ours`` or
``focus.choose_mode``. The paper finds 0.08 and 0.125 dpt for its prototype.
"""

from __future__ import annotations

import argparse
import functools
import math
from dataclasses import dataclass

import torch

from gazelayer import render
from gazelayer.cli import options
from gazelayer.displays import Target
from gazelayer.evaluate.setup import (
    ARCHITECTURES,
    DisplayKind,
    StudySize,
    add_sweep_arguments,
    make_architecture,
    offsets_dpt,
    spec_from_dict,
    spec_to_dict,
)
from gazelayer.evaluate.sweep import run_cases
from gazelayer.focus import ModeThresholds, ViewVolume
from gazelayer.optics import DisplaySpec, prototype
from gazelayer.scene import Scene

__all__ = [
    "PAPER_THRESHOLDS_DPT",
    "ContrastConfig",
    "grating_scene",
    "michelson",
    "contrast_case",
    "contrast_study",
    "derive_thresholds",
    "derived_thresholds",
    "plot_fig8",
    "register_cli",
]

#: The paper's thresholds (Sec. 5.2) for its prototype, in dpt of half-width.
PAPER_THRESHOLDS_DPT = {"varifocal": 0.08, "panel_aligned": 0.125}

_FORCED = (DisplayKind.OURS_VARIFOCAL, DisplayKind.OURS_PANEL_ALIGNED, DisplayKind.OURS_LAYERED)


def grating_scene(
    cpd: float,
    depth_dpt: float,
    width_px: int,
    pitch_rad: float,
    rows: int = 8,
    mean: float = 0.5,
    amplitude: float = 0.4,
) -> Scene:
    """A grey vertical sine grating ``mean + amplitude sin(2 pi cpd x_deg)`` on a plane at
    ``depth_dpt``, ``rows x width_px`` pixels of ``pitch_rad`` rad.

    Args:
        cpd: spatial frequency in cycles per degree (> 0, below the Nyquist limit
            ``1 / (2 pitch_deg)``).
        depth_dpt: the plane's depth in dpt (>= 0).
        width_px, rows: the image's size in pixels.
        pitch_rad: angular pixel pitch in rad.
        mean, amplitude: the grating's mean and amplitude (``0 <= mean - amplitude``,
            ``mean + amplitude <= 1``).
    """
    pitch_deg = math.degrees(pitch_rad)
    nyquist = 0.5 / pitch_deg
    if not (math.isfinite(cpd) and 0 < cpd < nyquist):
        raise ValueError(
            f"cpd must lie in (0, {nyquist:.3g}) (the Nyquist limit of {pitch_deg:.4g} deg pixels), got {cpd!r}"
        )
    if not (0 <= mean - amplitude and mean + amplitude <= 1 and amplitude > 0):
        raise ValueError(
            f"need 0 <= mean - amplitude < mean + amplitude <= 1, got mean={mean}, amplitude={amplitude}"
        )
    x_deg = ((torch.arange(width_px, dtype=torch.float64) + 0.5) - width_px / 2) * pitch_deg
    profile = (mean + amplitude * torch.sin(2 * math.pi * cpd * x_deg)).to(torch.float32)
    color = profile.expand(3, rows, width_px).contiguous()
    depth = torch.full((rows, width_px), float(depth_dpt), dtype=torch.float32)
    return Scene(color, depth, width_px * pitch_rad, f"grating-{cpd:g}cpd")


def michelson(image: torch.Tensor) -> float:
    """Michelson contrast ``(max - min) / (max + min)`` of the channel- and row-averaged profile of
    ``image`` ``(C, H, W)`` over its central half ``[W/4, 3W/4)``."""
    if not (isinstance(image, torch.Tensor) and image.ndim == 3 and image.shape[-1] >= 4):
        raise ValueError(
            f"image must be a (C, H, W) tensor with W >= 4, got {getattr(image, 'shape', image)}"
        )
    profile = image.double().mean(dim=(0, 1))
    w = profile.numel()
    centre = profile[w // 4 : w - w // 4]
    hi, lo = float(centre.max()), float(centre.min())
    return (hi - lo) / (hi + lo) if hi + lo > 0 else 0.0


@dataclass(frozen=True)
class ContrastConfig:
    """The contrast study's grid.

    Attributes:
        sigmas_dpt: uncertainties (half-widths) in dpt, ascending.
        cpd: grating frequencies in cycles/degree.
        true_dpt: the true focus distance in dpt.
        n_offsets: offsets per uncertainty, evenly in ``[-1.5 sigma, 1.5 sigma]``.
        width_px: grating width in back pixels.
        size: decomposition settings (:class:`StudySize`; its ``n_px``/``n_offsets`` unused), the
            same for every display and mode. The quick size caps the pupil grid at 15 per side:
            Eq. 1 asks for at most about 15 for *ours* at these ``sigma`` (2.5 sigma = 1 dpt of
            defocus, 7 px of CoC), but for about 60 for the static light field's 4.2 dpt span,
            whose contrast the cap changes by 0.0003 (0.3228 vs 0.3226) at a 7x lower cost.
    """

    sigmas_dpt: tuple = (0.02, 0.05, 0.08, 0.11, 0.15, 0.25, 0.4)
    cpd: tuple = (2.0, 4.0, 8.0, 14.0)
    true_dpt: float = 1.5
    n_offsets: int = 5
    width_px: int = 64
    size: StudySize = StudySize(n_px=64, ntf_iterations=15, max_views_side=15)

    def __post_init__(self) -> None:
        sig = tuple(float(x) for x in self.sigmas_dpt)
        if not sig or any(not (math.isfinite(x) and x > 0) for x in sig):
            raise ValueError(f"sigmas_dpt must be positive dpt values, got {self.sigmas_dpt!r}")
        if list(sig) != sorted(sig):
            raise ValueError(f"sigmas_dpt must be ascending, got {self.sigmas_dpt!r}")
        if not self.cpd or any(not (math.isfinite(f) and f > 0) for f in self.cpd):
            raise ValueError(f"cpd must be positive frequencies, got {self.cpd!r}")
        if not (math.isfinite(self.true_dpt) and self.true_dpt >= 0):
            raise ValueError(f"true_dpt must be >= 0 dpt, got {self.true_dpt!r}")
        if not (isinstance(self.n_offsets, int) and self.n_offsets >= 1):
            raise ValueError(f"n_offsets must be an int >= 1, got {self.n_offsets!r}")
        if not (isinstance(self.width_px, int) and self.width_px >= 8):
            raise ValueError(f"width_px must be an int >= 8, got {self.width_px!r}")
        object.__setattr__(self, "sigmas_dpt", sig)
        object.__setattr__(self, "cpd", tuple(float(f) for f in self.cpd))
        object.__setattr__(self, "true_dpt", float(self.true_dpt))

    @staticmethod
    def quick() -> ContrastConfig:
        return ContrastConfig()

    @staticmethod
    def full() -> ContrastConfig:
        return ContrastConfig(
            sigmas_dpt=(0.01, 0.02, 0.04, 0.06, 0.08, 0.1, 0.125, 0.15, 0.2, 0.3, 0.45, 0.6),
            cpd=(1.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0),
            n_offsets=7,
            width_px=128,
            size=StudySize(n_px=128, ntf_iterations=30, max_views_side=None),
        )

    @staticmethod
    def tiny() -> ContrastConfig:
        return ContrastConfig(
            sigmas_dpt=(0.02, 0.1, 0.3),
            cpd=(4.0, 12.0),
            n_offsets=3,
            width_px=48,
            size=StudySize(n_px=48, ntf_iterations=6, max_views_side=5),
        )


def contrast_case(case: dict) -> dict:
    """One display, uncertainty and offset: relative contrast per frequency (a sweep case).

    ``case``: ``{"kind", "sigma_dpt", "offset_dpt", "true_dpt", "cpd", "width_px", "size", "spec"}``
    (``spec`` from :func:`spec_to_dict`, ``size`` from :meth:`StudySize.to_dict`).

    Returns:
        ``{"per_cpd": [...], "relative_contrast": mean, "mode": ...}``.
    """
    kind = DisplayKind(case["kind"])
    spec = spec_from_dict(case["spec"]).window(case["width_px"])
    size = StudySize.from_dict(case["size"])
    arch = make_architecture(kind, spec, size)
    d_t = case["true_dpt"]
    d_i = max(0.0, d_t + case["offset_dpt"])
    target = Target(d_i, ViewVolume.around(d_i, case["sigma_dpt"]))
    per, mode = [], None
    for f in case["cpd"]:
        scene = grating_scene(f, d_t, case["width_px"], spec.back.pitch_rad)
        shown = arch.show(scene, target)
        mode = shown.mode.value
        gt = render.dof_image(scene, d_t, spec.eye)
        per.append(michelson(shown.perceive(d_t)) / michelson(gt))
    return {"per_cpd": per, "relative_contrast": sum(per) / len(per), "mode": mode}


def _cases(config: ContrastConfig, display: DisplaySpec, kinds) -> list[dict]:
    base = {
        "true_dpt": config.true_dpt,
        "cpd": list(config.cpd),
        "width_px": config.width_px,
        "size": config.size.to_dict(),
        "spec": spec_to_dict(display),
    }
    cases = []
    for kind in kinds:
        if not kind.uses_target:  # the target is ignored
            cases.append(dict(base, kind=kind.value, sigma_dpt=config.sigmas_dpt[0], offset_dpt=0.0))
            continue
        for s in config.sigmas_dpt:
            for e in offsets_dpt(s, config.n_offsets, 1.5):
                cases.append(dict(base, kind=kind.value, sigma_dpt=s, offset_dpt=e))
    return cases


def _cross(s: list[float], diff: list[float], i: int) -> float:
    t = diff[i - 1] / (diff[i - 1] - diff[i])
    return s[i - 1] + t * (s[i] - s[i - 1])


def _varifocal_crossing(s, v, p, l) -> tuple[float, int]:
    d1 = [vi - max(pi, li) for vi, pi, li in zip(v, p, l)]
    if d1[-1] >= 0:
        raise ValueError(
            f"the varifocal mode is still the best at sigma = {s[-1]} dpt: sample larger uncertainties"
        )
    last = max((i for i in range(1, len(s)) if d1[i] < 0 <= d1[i - 1]), default=None)
    if last is None:
        raise ValueError(
            f"the varifocal mode is not the best even at sigma = {s[0]} dpt: sample smaller uncertainties"
        )
    return _cross(s, d1, last), last


def derive_thresholds(sigmas_dpt, varifocal, panel_aligned, layered) -> ModeThresholds:
    """Mode thresholds (dpt) from the forced-mode contrast curves over ``sigmas_dpt`` (ascending).

    * varifocal: the *last* crossing of the varifocal curve below ``max(panel_aligned, layered)``
      -- above it the varifocal mode is nowhere the best (robust to a noisy tie at tiny ``sigma``);
    * panel-aligned: the first crossing, above that, of the panel-aligned curve below the layered one.

    Each crossing is interpolated linearly between the sampled ``sigma``.

    Raises:
        ValueError: when a crossing does not happen inside the sampled range, or when the
            panel-aligned mode is already below the layered one where varifocal stops winning
            (no panel-aligned range: ``ModeThresholds`` needs ``0 < varifocal < panel_aligned``).
    """
    s = [float(x) for x in sigmas_dpt]
    v, p, l = (list(map(float, c)) for c in (varifocal, panel_aligned, layered))
    if not (len(s) == len(v) == len(p) == len(l) >= 2):
        raise ValueError("sigmas_dpt and the three curves must have the same length >= 2")
    if s != sorted(s) or s[0] <= 0:
        raise ValueError(f"sigmas_dpt must be positive and ascending, got {s}")

    t1, last = _varifocal_crossing(s, v, p, l)
    d2 = [pi - li for pi, li in zip(p, l)]
    if d2[last] < 0:
        raise ValueError(
            f"no panel-aligned range: where the varifocal mode stops winning (sigma = {t1:.3g} dpt) the "
            f"panel-aligned mode is already below the layered one ({p[last]:.3f} < {l[last]:.3f} at "
            f"sigma = {s[last]} dpt)"
        )
    t2 = next((_cross(s, d2, i) for i in range(last + 1, len(s)) if d2[i] < 0 <= d2[i - 1]), None)
    if t2 is None:
        raise ValueError(
            f"panel-aligned beats layered up to sigma = {s[-1]} dpt: sample larger uncertainties"
        )
    return ModeThresholds(t1, t2)


def contrast_study(
    display: DisplaySpec | None = None,
    config: ContrastConfig | None = None,
    *,
    kinds=None,
    scheduler: str | None = None,
    cache_dir=None,
    workers: int | None = None,
    progress: bool = True,
) -> dict:
    """Fig. 8: average relative contrast versus uncertainty for every display, and the thresholds.

    Args:
        display: the headset (default: the prototype).
        config: the grid (default :meth:`ContrastConfig.quick`).
        kinds: displays to run (default: the architectures of Fig. 8 and ours forced into each mode;
            ``ours`` itself follows from the forced curves and the derived thresholds).
        scheduler, cache_dir, workers: see :func:`gazelayer.evaluate.sweep.run_cases`.

    Returns:
        ``{"thresholds_dpt": {"varifocal", "panel_aligned"} (a value is None, and "threshold_error"
        says why, where the curves do not cross),
        "paper_thresholds_dpt", "curves": [{"display", "sigma_dpt", "relative_contrast"}], "config"}``.
    """
    display = display or prototype()
    config = config or ContrastConfig.quick()
    kinds = (
        list(kinds)
        if kinds is not None
        else [DisplayKind.VARIFOCAL, DisplayKind.STATIC_LF, DisplayKind.CONVENTIONAL, *_FORCED]
    )
    cases = _cases(config, display, kinds)
    results = run_cases(
        contrast_case,
        cases,
        cache_dir=cache_dir,
        scheduler=scheduler,
        workers=workers,
        version="contrast-2",
        desc="contrast",
        progress=progress,
    )
    sig = list(config.sigmas_dpt)
    by: dict[str, list[float]] = {}
    for kind in kinds:
        if not kind.uses_target:
            val = next(r["relative_contrast"] for c, r in zip(cases, results) if c["kind"] == kind.value)
            by[kind.value] = [val] * len(sig)
            continue
        means = []
        for s in sig:
            vals = [
                r["relative_contrast"]
                for c, r in zip(cases, results)
                if c["kind"] == kind.value and c["sigma_dpt"] == s
            ]
            means.append(sum(vals) / len(vals))
        by[kind.value] = means
    out = {
        "paper_thresholds_dpt": dict(PAPER_THRESHOLDS_DPT),
        "thresholds_dpt": {"varifocal": None, "panel_aligned": None},
        "config": {
            "sigmas_dpt": sig,
            "cpd": list(config.cpd),
            "true_dpt": config.true_dpt,
            "n_offsets": config.n_offsets,
            "width_px": config.width_px,
            "size": config.size.to_dict(),
        },
    }
    if all(k.value in by for k in _FORCED):
        forced = [by[k.value] for k in _FORCED]
        try:
            out["thresholds_dpt"]["varifocal"], _ = _varifocal_crossing(sig, *forced)
            th = derive_thresholds(sig, *forced)
            out["thresholds_dpt"]["panel_aligned"] = th.panel_aligned_below_dpt
        except ValueError as exc:
            out["threshold_error"] = str(exc)
        th = out["thresholds_dpt"]
        if (
            th["varifocal"] is not None
        ):  # ours: the mode the thresholds pick (layered when no panel-aligned range)
            v, p, l = forced
            pa = th["panel_aligned"] if th["panel_aligned"] is not None else th["varifocal"]
            by[DisplayKind.OURS.value] = [
                v[i] if x < th["varifocal"] else p[i] if x < pa else l[i] for i, x in enumerate(sig)
            ]
    order = [k.value for k in (*ARCHITECTURES, *_FORCED)]
    out["curves"] = [{"display": k, "sigma_dpt": sig, "relative_contrast": by[k]} for k in order if k in by]
    return out


@functools.lru_cache(maxsize=16)
def _derived(display: DisplaySpec, config: ContrastConfig, cache_dir: str | None) -> ModeThresholds:
    res = contrast_study(display, config, kinds=list(_FORCED), cache_dir=cache_dir, workers=1, progress=False)
    if "threshold_error" in res:
        raise ValueError(f"cannot derive mode thresholds for this display: {res['threshold_error']}")
    return ModeThresholds(res["thresholds_dpt"]["varifocal"], res["thresholds_dpt"]["panel_aligned"])


def derived_thresholds(
    display: DisplaySpec | None = None, config: ContrastConfig | None = None, cache_dir: str | None = None
) -> ModeThresholds:
    """The mode thresholds of ``display`` derived from its own contrast analysis (Sec. 5.2),
    cached in memory per (display, config) and, with ``cache_dir``, per case on disk.

    Pass the result to ``displays.Ours(display, PlannerConfig(thresholds=...))`` or
    ``focus.choose_mode``.
    """
    display = display or prototype()
    if not isinstance(display, DisplaySpec):
        raise ValueError(f"display must be a DisplaySpec, got {type(display).__name__}")
    config = config or ContrastConfig.quick()
    return _derived(display, config, None if cache_dir is None else str(cache_dir))


_STYLE = {
    "ours": ("k", "-", "ours"),
    "varifocal": ("tab:blue", "-", "varifocal"),
    "static_lf": ("tab:green", "-", "LF stereoscope (static)"),
    "conventional": ("tab:red", "-", "conventional"),
    "ours_varifocal": ("tab:blue", ":", "ours: varifocal mode"),
    "ours_panel_aligned": ("tab:purple", "--", "ours: panel-aligned mode"),
    "ours_layered": ("tab:orange", "--", "ours: layered mode"),
}


def plot_fig8(result: dict, path) -> None:
    """Fig. 8 as a PNG: average relative contrast versus uncertainty, thresholds marked."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    for c in result["curves"]:
        color, ls, label = _STYLE[c["display"]]
        ax.plot(
            c["sigma_dpt"],
            c["relative_contrast"],
            ls,
            color=color,
            marker="o",
            ms=3,
            label=label,
            lw=2.2 if c["display"] == "ours" else 1.3,
        )
    th = result.get("thresholds_dpt") or {}
    for val in result["paper_thresholds_dpt"].values():
        ax.axvline(val, color="grey", ls=":", lw=0.8)
    txt = []
    for name in ("varifocal", "panel_aligned"):
        if th.get(name) is not None:
            ax.axvline(th[name], color="k", ls="-.", lw=0.8)
            txt.append(f"{name} {th[name]:.3f}")
        else:
            txt.append(f"{name} –")
    ax.set_title("derived thresholds: " + ", ".join(txt) + " dpt (paper 0.08 / 0.125, grey)", fontsize=9)
    ax.set_xlabel("focus uncertainty sigma (dpt); view volume 2 sigma")
    ax.set_ylabel("relative contrast")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    config = {"quick": ContrastConfig.quick, "full": ContrastConfig.full, "tiny": ContrastConfig.tiny}[
        args.size
    ]()
    res = contrast_study(None, config, scheduler=args.scheduler, cache_dir=args.cache, workers=args.workers)
    th = res["thresholds_dpt"] or {}
    if th.get("varifocal") is not None:
        print(f"derived: varifocal below {th['varifocal']:.3f} dpt (paper 0.08)", file=out)
    if th.get("panel_aligned") is not None:
        print(f"derived: panel-aligned below {th['panel_aligned']:.3f} dpt (paper 0.125)", file=out)
    if "threshold_error" in res:
        print(f"not derived: {res['threshold_error']}", file=out)
    for c in res["curves"]:
        print(f"{c['display']:>20}: " + " ".join(f"{v:.3f}" for v in c["relative_contrast"]), file=out)
    options.write_json(options.json_target(args), res)
    if args.plot:
        plot_fig8(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``contrast`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "contrast",
        help="relative contrast and derived mode thresholds (Fig. 8)",
        description="Relative Michelson contrast of sine gratings at the true focus versus focus "
        "uncertainty for each display, and the mode thresholds derived from it (Sec. 5.2).",
    )
    add_sweep_arguments(p)
    p.set_defaults(func=_run)
