"""Diffraction-limited view volume (paper Sec. 5.1, Fig. 7).

Model
-----
Light from a pixel of the back panel reaches the eye through the front panel, whose pixel grid
(pitch ``p1 = 0.0254 / ppi_front`` m) acts as an array of apertures of width ``a = p1`` (fill
factor 1). Each aperture diffracts the light into a central lobe whose first zero lies at the
half-angle ``theta = 1.22 * lambda / a`` (the Airy disc of a circular aperture of diameter ``a``;
``lambda`` = 550 nm, the peak of photopic sensitivity). Seen from the eye, the diffracted light
appears to come from a spot on the back panel whose diameter is that lobe's width over the
physical gap ``g`` between the panels,

    b = 2 * theta * g = 2.44 * lambda * g / p1.

The back layer keeps its resolution while this spot does not exceed one back pixel
(``p2 = 0.0254 / ppi_back``). Hence the largest physical gap is

    g_max = p2 * p1 / (2.44 * lambda)                                    (1)

-- about 2.07 mm for the prototype (329 / 706 ppi); with a fill factor ``phi`` the aperture is
``phi * p1``. The angles are the same whether measured
in the panel space or in the virtual-image space behind the magnifier (the eye sits at the lens,
so a lateral size ``x`` at panel distance ``s`` subtends ``x / s`` either way), so (1) is the
criterion in the virtual image, too. The magnifier of focal length ``f`` maps a panel at
``s < f`` to a virtual image at ``D = 1/s - 1/f`` dpt (:func:`gazelayer.optics.image_dpt_from_panel_m`),
so the gap ``g_max`` spans

    dD = 1/s1 - 1/(s1 + g_max)  ~=  g_max / s1**2   dpt                  (2)

with the front panel at ``s1``. The view volume in diopters therefore *grows* with both pixel
pitches (falls with both pixel densities) and *shrinks* as the layers move away from the user
(``s1`` grows towards ``f``). With the front layer's image at 4 dpt the prototype supports
0.668 dpt (paper: 0.66 dpt); with the back layer at infinity (the farthest position) the front
layer can come no nearer than 0.436 dpt (paper: 0.44 dpt).

This is a **calibrated** model, not a reproduction: the paper does not state its model, and the
three constants (lobe factor 2.44, fill factor 1, 550 nm) enter only through one number,
``lobe * lambda / fill``, which we chose so that the prototype's gap gives the paper's 0.66 dpt.
The second number (0.44 dpt for far layers) is then a prediction of the magnifier geometry alone
(both volumes scale with the same gap), and it matches. :func:`sensitivity` shows how much the
convention moves both: a square aperture's first zero (factor 2) gives 0.81 / 0.53 dpt, a fill
factor of 0.8 gives 0.54 / 0.35 dpt, 450 nm gives 0.81 / 0.53 dpt. The planner can enforce the
limit (``PlannerConfig.max_gap_m`` = :func:`max_gap_m`; off by default, as in the paper).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from gazelayer import atomic
from gazelayer.optics import INCH_M, DisplaySpec, image_dpt_from_panel_m, panel_m_from_image_dpt, prototype

__all__ = [
    "DiffractionModel",
    "max_gap_m",
    "volume_dpt",
    "far_volume_dpt",
    "prototype_summary",
    "sensitivity",
    "curves",
    "plot_fig7",
    "PAPER",
]

#: The paper's values (Sec. 5.1): volume with the front layer at 4 dpt; for layers far away.
PAPER = {"front_4dpt_volume_dpt": 0.66, "far_volume_dpt": 0.44}


@dataclass(frozen=True)
class DiffractionModel:
    """Constants of the diffraction criterion.

    Attributes:
        wavelength_m: wavelength of the light in metres (550 nm, green).
        lobe_factor: diffraction spot diameter in units of ``lambda / aperture`` (2.44: the Airy
            disc's first-zero diameter).
        fill_factor: the front pixel's aperture width over its pitch (1: no black matrix).
    """

    wavelength_m: float = 550e-9
    lobe_factor: float = 2.44
    fill_factor: float = 1.0

    def __post_init__(self) -> None:
        for name in ("wavelength_m", "lobe_factor", "fill_factor"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite positive number, got {v!r}")


def _as_ppi(name: str, ppi) -> torch.Tensor:
    t = torch.as_tensor(ppi, dtype=torch.float64)
    if not torch.isfinite(t).all() or (t <= 0).any():
        raise ValueError(f"{name} must be finite and > 0 pixels per inch, got {ppi!r}")
    return t


def _out(t: torch.Tensor):
    return float(t) if t.ndim == 0 else t


def max_gap_m(front_ppi, back_ppi, model: DiffractionModel = DiffractionModel()):
    """Largest physical gap (m) between the panels at which the diffraction spot of the front
    panel's pixel apertures stays within one back pixel: Eq. (1) of the module docstring,
    ``g = p_back * a_front / (lobe_factor * lambda)``.

    Args:
        front_ppi: pixel density of the front panel in pixels per inch (float or tensor).
        back_ppi: pixel density of the back panel in pixels per inch (broadcasts with ``front_ppi``).
        model: the criterion's constants.
    """
    p1 = INCH_M / _as_ppi("front_ppi", front_ppi) * model.fill_factor
    p2 = INCH_M / _as_ppi("back_ppi", back_ppi)
    return _out(p2 * p1 / (model.lobe_factor * model.wavelength_m))


def volume_dpt(
    front_ppi,
    back_ppi,
    front_dpt,
    magnifier_f_m: float = 0.07,
    model: DiffractionModel = DiffractionModel(),
    far_limit_dpt: float = 0.0,
):
    """Diffraction-limited view volume (dpt) with the front layer's virtual image at
    ``front_dpt``: the back layer may lie at most ``g_max`` (Eq. 1) behind the front panel, which
    spans ``1/s1 - 1/(s1 + g_max)`` dpt (Eq. 2). Capped at ``front_dpt - far_limit_dpt`` when the
    back layer would pass the farthest reachable image distance.

    Args:
        front_ppi, back_ppi: pixel densities (pixels per inch), floats or broadcastable tensors.
        front_dpt: the front layer's virtual-image distance in dpt (>= 0).
        magnifier_f_m: the magnifier's focal length in metres (7 cm).
        model: the criterion's constants.
        far_limit_dpt: farthest reachable virtual-image distance in dpt (0 = infinity).
    """
    gap = torch.as_tensor(max_gap_m(front_ppi, back_ppi, model), dtype=torch.float64)
    d1 = torch.as_tensor(front_dpt, dtype=torch.float64)
    if not torch.isfinite(d1).all() or (d1 < far_limit_dpt).any():
        raise ValueError(f"front_dpt must be finite and >= far_limit_dpt={far_limit_dpt}, got {front_dpt!r}")
    s1 = torch.as_tensor(panel_m_from_image_dpt(d1, magnifier_f_m), dtype=torch.float64)
    s2_far = panel_m_from_image_dpt(far_limit_dpt, magnifier_f_m)
    s2 = torch.minimum(s1 + gap, torch.as_tensor(s2_far, dtype=torch.float64))
    d2 = torch.as_tensor(image_dpt_from_panel_m(s2, magnifier_f_m), dtype=torch.float64)
    return _out(d1 - d2)


def far_volume_dpt(
    front_ppi,
    back_ppi,
    back_dpt: float = 0.0,
    magnifier_f_m: float = 0.07,
    model: DiffractionModel = DiffractionModel(),
):
    """View volume (dpt) for layers far from the user: the back layer at ``back_dpt`` (default
    infinity, the farthest position) and the front layer ``g_max`` nearer in panel space.

    Returns:
        ``(volume_dpt, front_dpt)``: the supported separation and the front layer's position.
    """
    if not (math.isfinite(back_dpt) and back_dpt >= 0):
        raise ValueError(f"back_dpt must be finite and >= 0, got {back_dpt!r}")
    gap = torch.as_tensor(max_gap_m(front_ppi, back_ppi, model), dtype=torch.float64)
    s2 = panel_m_from_image_dpt(back_dpt, magnifier_f_m)
    s1 = (s2 - gap).clamp_min(1e-9)
    d1 = torch.as_tensor(image_dpt_from_panel_m(s1, magnifier_f_m), dtype=torch.float64)
    return _out(d1 - back_dpt), _out(d1)


def prototype_summary(
    display: DisplaySpec | None = None, front_dpt: float = 4.0, model: DiffractionModel = DiffractionModel()
) -> dict:
    """The Sec. 5.1 numbers for ``display`` (default: the prototype, 329 / 706 ppi, f = 7 cm).

    Returns:
        ``{"front_4dpt_volume_dpt", "far_volume_dpt", "far_front_dpt", "max_gap_mm", "paper"}``.
    """
    display = display or prototype()
    f1, f2, f = display.front.ppi, display.back.ppi, display.magnifier_f_m
    far, far_front = far_volume_dpt(f1, f2, display.far_limit_dpt, f, model)
    return {
        "front_4dpt_volume_dpt": volume_dpt(f1, f2, front_dpt, f, model, display.far_limit_dpt),
        "far_volume_dpt": far,
        "far_front_dpt": far_front,
        "max_gap_mm": max_gap_m(f1, f2, model) * 1e3,
        "front_dpt": front_dpt,
        "paper": dict(PAPER),
    }


#: The variations of :func:`sensitivity`: ``(parameter, values)``, one at a time from the default.
SENSITIVITY = (
    ("lobe_factor", (2.44, 2.0, 1.22)),
    ("fill_factor", (1.0, 0.8, 0.6)),
    ("wavelength_m", (550e-9, 450e-9, 650e-9)),
)


def sensitivity(display: DisplaySpec | None = None, front_dpt: float = 4.0) -> list[dict]:
    """The Sec. 5.1 numbers of ``display`` (default: the prototype) with one constant of
    :class:`DiffractionModel` changed at a time (:data:`SENSITIVITY`: lobe factor 2.44 / 2 / 1.22,
    fill factor 1 / 0.8 / 0.6, wavelength 550 / 450 / 650 nm).

    Returns:
        ``[{"parameter", "value", "max_gap_mm", "front_4dpt_volume_dpt", "far_volume_dpt",
        "default": bool}]``.
    """
    base = DiffractionModel()
    out = []
    for name, values in SENSITIVITY:
        for v in values:
            model = dataclasses.replace(base, **{name: v})
            s = prototype_summary(display, front_dpt, model)
            out.append(
                {
                    "parameter": name,
                    "value": v,
                    "max_gap_mm": s["max_gap_mm"],
                    "front_4dpt_volume_dpt": s["front_4dpt_volume_dpt"],
                    "far_volume_dpt": s["far_volume_dpt"],
                    "default": v == getattr(base, name),
                }
            )
    return out


def curves(
    front_ppi=None,
    back_ppi=(400.0, 706.0, 1000.0, 1400.0),
    front_dpt: float = 4.0,
    magnifier_f_m: float = 0.07,
    model: DiffractionModel = DiffractionModel(),
) -> dict:
    """Fig. 7's data: view volume versus front pixel density for several back densities, (a) with
    the front layer at ``front_dpt`` and (b) with the back layer at infinity.

    Returns:
        ``{"front_ppi": [...], "near": [{"back_ppi", "volume_dpt": [...]}], "far": [...],
        "front_dpt": front_dpt}``.
    """
    fp = (
        torch.linspace(100.0, 800.0, 71, dtype=torch.float64)
        if front_ppi is None
        else torch.as_tensor(front_ppi, dtype=torch.float64)
    )
    out = {"front_ppi": fp.tolist(), "front_dpt": front_dpt, "near": [], "far": []}
    for bp in back_ppi:
        near = volume_dpt(fp, bp, front_dpt, magnifier_f_m, model)
        far, _ = far_volume_dpt(fp, bp, 0.0, magnifier_f_m, model)
        out["near"].append({"back_ppi": float(bp), "volume_dpt": torch.as_tensor(near).tolist()})
        out["far"].append({"back_ppi": float(bp), "volume_dpt": torch.as_tensor(far).tolist()})
    return out


def plot_fig7(
    path,
    display: DisplaySpec | None = None,
    front_dpt: float = 4.0,
    model: DiffractionModel = DiffractionModel(),
) -> None:
    """Fig. 7 as a PNG: the diffraction-limited volume (dpt) over front x back pixel density,
    (a) front layer at ``front_dpt``, (b) layers far away (back at infinity); the display's
    panels are marked."""
    from matplotlib.figure import Figure

    display = display or prototype()
    fp = torch.linspace(100, 800, 141, dtype=torch.float64)
    bp = torch.linspace(200, 1600, 141, dtype=torch.float64)
    F, B = torch.meshgrid(fp, bp, indexing="xy")
    near = volume_dpt(F, B, front_dpt, display.magnifier_f_m, model)
    far, _ = far_volume_dpt(F, B, 0.0, display.magnifier_f_m, model)
    summ = prototype_summary(display, front_dpt, model)
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, data, key, title in (
        (axes[0], near, "front_4dpt_volume_dpt", f"(a) front layer at {front_dpt:g} dpt"),
        (axes[1], far, "far_volume_dpt", "(b) layers far (back at 0 dpt)"),
    ):
        levels = [0.1, 0.2, 0.3, 0.44, 0.6, 0.66, 0.8, 1.0, 1.5, 2.0]
        im = ax.contourf(F.numpy(), B.numpy(), data.clamp(max=2.5).numpy(), levels=40, cmap="viridis")
        cs = ax.contour(F.numpy(), B.numpy(), data.numpy(), levels=levels, colors="white", linewidths=0.6)
        ax.clabel(cs, fmt="%.2f", fontsize=7)
        ax.plot(display.front.ppi, display.back.ppi, "r*", ms=12)
        ax.annotate(
            f"{summ[key]:.2f} dpt (paper {PAPER[key]:.2f})",
            (display.front.ppi, display.back.ppi),
            xytext=(8, 8),
            textcoords="offset points",
            color="red",
            fontsize=9,
        )
        ax.set_xlabel("front pixel density (ppi)")
        ax.set_ylabel("back pixel density (ppi)")
        ax.set_title(title)
        fig.colorbar(im, ax=ax, label="view volume (dpt)")
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
