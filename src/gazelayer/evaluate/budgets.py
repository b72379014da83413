"""The arithmetic of equal-compute budgets (paper Sec. 5.2, Fig. 8): from each mode's measured
cumulative cost per step to the iterations a budget affords, made monotone in the uncertainty.

Pure functions over lists; the contrast study (:mod:`gazelayer.evaluate.contrast`) measures the
costs (:func:`gazelayer.evaluate.contrast.mode_costs`) and reads its runs' curves with :func:`at`.
"""

from __future__ import annotations

__all__ = ["monotone_costs", "cumulative_cost", "iterations_within", "monotone_iterations", "at"]


def monotone_costs(costs: list[dict]) -> list[dict]:
    """:func:`gazelayer.evaluate.contrast.mode_costs` per ascending ``sigma`` made non-decreasing in ``sigma`` (the running
    maximum of every entry): a wider volume never needs fewer slices or pupil views, so a cost
    that falls with ``sigma`` is timing noise (a loaded machine), which would otherwise give a
    wider volume more iterations."""
    out, run = [], None
    for c in costs:
        if run is None:
            run = {k: (list(v) if isinstance(v, list) else v) for k, v in c.items()}
        else:
            run = {
                k: ([max(a, b) for a, b in zip(run[k], v)] if isinstance(v, list) else max(run[k], v))
                for k, v in c.items()
            }
        out.append({k: (list(v) if isinstance(v, list) else v) for k, v in run.items()})
    return out


def cumulative_cost(cum: list[float], k: int, first: int) -> float:
    """Cumulative cost (ms) of ``k`` iterations from ``cum`` (entry ``i`` = ``first + i``
    iterations), extrapolated linearly beyond by the last measured iteration's cost."""
    i = k - first
    if i < len(cum):
        return cum[i]
    per = (cum[-1] - cum[-3]) / 2  # steady state: the model set-up lies in the first steps
    return cum[-1] + (i - len(cum) + 1) * per


def iterations_within(costs: dict, budget_ms: float, cap: int) -> dict:
    """The iterations each mode can afford within ``budget_ms`` (ms), from :func:`gazelayer.evaluate.contrast.mode_costs`:
    ``{"varifocal": bool, "panel_aligned": k or None, "layered": k' or None}`` -- ``k`` NTF
    iterations after the closed form (>= 0), ``k'`` layered NTF iterations (>= 1), at most ``cap``;
    ``None`` (``False``) where the mode cannot show anything within the budget."""

    def most(cum: list[float], first: int) -> int | None:
        if cumulative_cost(cum, first, first) > budget_ms:
            return None
        k = first
        while k < cap and cumulative_cost(cum, k + 1, first) <= budget_ms:
            k += 1
        return k

    return {
        "varifocal": costs["varifocal_ms"] <= budget_ms,
        "panel_aligned": most(costs["panel_aligned_ms"], 0),
        "layered": most(costs["layered_ms"], 1),
    }


def monotone_iterations(affordable: list[dict]) -> list[dict]:
    """:func:`iterations_within` per ascending ``sigma`` made non-increasing in ``sigma`` (the
    running minimum per mode; ``None`` / ``False``, unaffordable, below any count). The costs are
    non-decreasing (:func:`monotone_costs`), but the extrapolation beyond the measured steps
    follows each probe's last steps, whose slope is timing noise; a wider volume never affords
    more."""
    out, run = [], None
    for a in affordable:
        if run is None:
            run = dict(a)
        else:
            run = {
                "varifocal": run["varifocal"] and a["varifocal"],
                **{
                    m: None if (run[m] is None or a[m] is None) else min(run[m], a[m])
                    for m in ("panel_aligned", "layered")
                },
            }
        out.append(dict(run))
    return out


def at(curve: list[float], counts: list[int], k: int | None) -> float | None:
    """The contrast after ``k`` NTF iterations of a run (its last step when it stopped earlier);
    ``None`` when ``k`` is ``None`` (unaffordable)."""
    if k is None:
        return None
    best = None
    for c, n in zip(curve, counts):
        if n <= k:
            best = c
    return best
