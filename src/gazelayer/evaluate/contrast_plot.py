"""Fig. 8's figure and the names of its budgets (:mod:`gazelayer.evaluate.contrast`'s results)."""

from __future__ import annotations

import math

from gazelayer import atomic
from gazelayer.certify import Solver

__all__ = ["budget_label", "plot_fig8"]

_STYLE = {
    "ours": ("k", "-", "ours"),
    "varifocal": ("tab:blue", "-", "varifocal"),
    "static_lf": ("tab:green", "-", "LF stereoscope (static)"),
    "conventional": ("tab:red", "-", "conventional"),
    "ours_varifocal": ("tab:blue", ":", "ours: varifocal mode"),
    "ours_panel_aligned": ("tab:purple", "--", "ours: panel-aligned mode"),
    "ours_layered": ("tab:orange", "--", "ours: layered mode"),
}


def budget_label(b: dict) -> str:
    """A budget's name in text: its solver and its ms (or "converged", certified, or "to its
    tolerance")."""
    solver = b.get("solver", Solver.PAPER.value)
    if b["converged"]:
        return f"{solver}, converged (~{b['budget_ms']:.0f} ms)"
    if b.get("to_tolerance"):
        return f"{solver}, to its tolerance (~{b['budget_ms']:.0f} ms)"
    mult = f" = {b['multiple']:g}x closed form" if b.get("multiple") else ""
    return f"{solver}, {b['budget_ms']:.1f} ms{mult}"


def plot_fig8(result: dict, path) -> None:
    """Fig. 8 as a PNG: one panel per budget, average relative contrast versus uncertainty,
    thresholds marked (the paper's dotted grey)."""
    from matplotlib.figure import Figure

    budgets = result["budgets"]
    n = len(budgets)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(4.2 * cols, 3.4 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, b in zip(axes.flat, budgets):
        for c in b["curves"]:
            color, ls, label = _STYLE[c["display"]]
            xs = [x for x, y in zip(c["sigma_dpt"], c["relative_contrast"]) if y is not None]
            ys = [y for y in c["relative_contrast"] if y is not None]
            ax.plot(
                xs,
                ys,
                ls,
                color=color,
                marker="o",
                ms=2.5,
                label=label,
                lw=2.2 if c["display"] == "ours" else 1.2,
            )
        for val in result["paper_thresholds_dpt"].values():
            ax.axvline(val, color="grey", ls=":", lw=0.8)
        th = b["thresholds_dpt"]
        for name in ("varifocal", "panel_aligned"):
            if th[name] is not None:
                ax.axvline(th[name], color="k", ls="-.", lw=0.8)
        txt = ", ".join("–" if th[k] is None else f"{th[k]:.3f}" for k in ("varifocal", "panel_aligned"))
        ax.set_title(f"{budget_label(b)}\nthresholds {txt} dpt", fontsize=8)
        ax.set_xlabel("uncertainty sigma (dpt); volume 2 sigma", fontsize=8)
        ax.set_ylabel("relative contrast", fontsize=8)
        ax.set_ylim(0, 1.05)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
