"""Mode thresholds from contrast curves (paper Sec. 5.2): the robust policy rule, crossings and the
monotonicity measure of a curve.

The robust rule is the pair ``t1 <= t2`` that maximises the area under the contrast of the policy
"varifocal below ``t1``, panel-aligned below ``t2``, layered above" over the sampled ``sigma`` range
(curves interpolated linearly in ``sigma``). A crossing caused by noise encloses little area and
cannot move the thresholds. Every crossing is still listed. A threshold at an end of the sampled
range is not a threshold: the result says so in ``threshold_notes`` and gives ``None``.
"""

from __future__ import annotations

import math

import torch

__all__ = ["policy_thresholds", "crossings", "max_rise", "policy", "budget_thresholds", "MODE_KEYS"]

#: The forced-mode curves' keys, in the order of the thresholds (varifocal, panel-aligned, layered).
MODE_KEYS = ("ours_varifocal", "ours_panel_aligned", "ours_layered")


def _interp(s: list[float], c: list[float | None], grid: torch.Tensor) -> torch.Tensor:
    """``c`` (``None``: unaffordable) interpolated linearly on ``grid``; -1 (below any contrast)
    wherever a neighbouring sample is unaffordable."""
    out = torch.empty_like(grid)
    st = torch.tensor(s, dtype=torch.float64)
    i = torch.searchsorted(st, grid, right=True).clamp(1, len(s) - 1)
    for j, x in enumerate(grid.tolist()):
        a, b = int(i[j]) - 1, int(i[j])
        if c[a] is None or c[b] is None:
            out[j] = -1.0
            continue
        t = (x - s[a]) / (s[b] - s[a])
        out[j] = (1 - t) * c[a] + t * c[b]
    return out


def policy_thresholds(
    sigmas_dpt, varifocal, panel_aligned, layered, n_grid: int = 801
) -> tuple[float, float, list[str]]:
    """The robust thresholds: the pair ``t1 <= t2`` (dpt) maximising the area under the policy's
    contrast (varifocal below ``t1``, panel-aligned in ``[t1, t2)``, layered above) over the
    sampled range of ``sigmas_dpt``, the curves interpolated linearly (``None`` entries: the mode
    is unaffordable there and never chosen). Ties go to the cheaper mode (larger ``t1``, then
    larger ``t2``).

    Returns:
        ``(t1, t2, notes)``; ``notes`` says where a threshold lies at an end of the sampled range
        (no switch inside it) or where the panel-aligned range is empty (``t1 == t2``).
    """
    s = [float(x) for x in sigmas_dpt]
    curves = [list(varifocal), list(panel_aligned), list(layered)]
    if len(s) < 2 or any(len(c) != len(s) for c in curves):
        raise ValueError("sigmas_dpt and the three curves must have the same length >= 2")
    if s != sorted(s) or s[0] <= 0:
        raise ValueError(f"sigmas_dpt must be positive and ascending, got {s}")
    grid = torch.linspace(s[0], s[-1], n_grid, dtype=torch.float64)
    v, p, l = (_interp(s, c, grid) for c in curves)
    dx = (grid[1] - grid[0]).item()

    def cum(y: torch.Tensor) -> torch.Tensor:  # trapezoid integral from s[0] to each grid point
        return torch.cat([torch.zeros(1, dtype=y.dtype), torch.cumsum((y[1:] + y[:-1]) * dx / 2, 0)])

    cv, cp, cl = cum(v), cum(p), cum(l)
    # area(i, j) = cv[i] + cp[j] - cp[i] + cl[-1] - cl[j] for i <= j
    a = (cv - cp)[:, None] + (cp - cl)[None, :] + cl[-1]
    a = torch.where(torch.ones_like(a, dtype=torch.bool).triu(), a, torch.full_like(a, -math.inf))
    # ties (equal area within rounding) go to the cheaper mode: the largest t1, then the largest t2
    ties = (a >= a.max() - 1e-12 * max(1.0, abs(float(a.max())))).nonzero()
    i, j = (int(x) for x in ties[torch.argmax(ties[:, 0] * n_grid + ties[:, 1])])
    t1, t2 = float(grid[i]), float(grid[j])
    notes = []
    if i == 0:
        notes.append(f"varifocal is nowhere the best mode in the sampled range (threshold <= {s[0]:g} dpt)")
    if i == n_grid - 1:
        notes.append(f"varifocal is the best mode over the whole sampled range (threshold >= {s[-1]:g} dpt)")
    if i == j and i < n_grid - 1:
        notes.append("no panel-aligned range: where varifocal stops being best, layered beats panel-aligned")
    elif j == n_grid - 1 and i < n_grid - 1:
        notes.append(f"panel-aligned still beats layered at the largest sigma (threshold >= {s[-1]:g} dpt)")
    return t1, t2, notes


def crossings(sigmas_dpt, a, b) -> list[float]:
    """Every ``sigma`` (dpt) where ``a - b`` changes sign between two samples (linearly
    interpolated); pairs with an unaffordable (``None``) side are skipped."""
    out = []
    for i in range(1, len(sigmas_dpt)):
        if None in (a[i - 1], a[i], b[i - 1], b[i]):
            continue
        d0, d1 = a[i - 1] - b[i - 1], a[i] - b[i]
        if (d0 >= 0 > d1) or (d0 < 0 <= d1):
            t = d0 / (d0 - d1)
            out.append(sigmas_dpt[i - 1] + t * (sigmas_dpt[i] - sigmas_dpt[i - 1]))
    return out


def max_rise(values) -> float:
    """The largest increase of a curve over any later sample (0 for a non-increasing curve;
    ``None`` entries skipped)."""
    v = [x for x in values if x is not None]
    best, low = 0.0, math.inf
    for x in v:
        best = max(best, x - low)
        low = min(low, x)
    return best


def policy(sigmas_dpt, t1: float, t2: float):
    """The mode index (0 varifocal, 1 panel-aligned, 2 layered) the policy ``(t1, t2)`` of
    :func:`policy_thresholds` picks at a sampled ``sigma``; a threshold at the largest sample
    keeps its mode there."""
    end = sigmas_dpt[-1]
    return lambda x: 0 if (x < t1 or t1 >= end) else 1 if (x < t2 or t2 >= end) else 2


def budget_thresholds(sigmas_dpt, curves: dict) -> dict:
    """Thresholds of one budget from its forced-mode curves ``{"ours_varifocal": [...],
    "ours_panel_aligned": [...], "ours_layered": [...]}``: ``{"thresholds_dpt": {"varifocal",
    "panel_aligned"} (``None`` where not a threshold), "threshold_notes", "policy_dpt": [t1, t2],
    "crossings": {"varifocal_vs_best_other", "panel_aligned_vs_layered"}}``."""
    s = list(sigmas_dpt)
    v, p, l = (curves[k] for k in MODE_KEYS)
    t1, t2, notes = policy_thresholds(s, v, p, l)
    best_other = [
        None if (a is None and b is None) else max(x for x in (a, b) if x is not None) for a, b in zip(p, l)
    ]
    inside = lambda t: s[0] < t < s[-1]  # noqa: E731
    th = {"varifocal": t1 if inside(t1) else None, "panel_aligned": t2 if (inside(t2) and t2 > t1) else None}
    return {
        "thresholds_dpt": th,
        "threshold_notes": notes,
        "policy_dpt": [t1, t2],
        "crossings": {
            "varifocal_vs_best_other": crossings(s, v, best_other),
            "panel_aligned_vs_layered": crossings(s, p, l),
        },
    }
