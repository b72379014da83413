"""What every study shares: the compared displays by name, study sizes, JSON-able display specs.

The studies' cases travel as JSON (:mod:`.sweep`), so displays are named by the registry's
:class:`gazelayer.displays.DisplayKind` and rebuilt in the worker by :func:`make_architecture`:
the registry's :func:`gazelayer.displays.architecture` with the frame planner's settings that a
:class:`StudySize` implies (:meth:`StudySize.planner_config`). *Ours forced into a mode* is the
planner with ``PlannerConfig.mode`` set.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from gazelayer import displays
from gazelayer.certify import Solver
from gazelayer.displays import DisplayKind
from gazelayer.evaluate import convergence
from gazelayer.focus import ModeThresholds
from gazelayer.optics import DisplaySpec, EyeModel, PanelSpec, prototype
from gazelayer.planner import LayeredStart, PlannerConfig

__all__ = [
    "ARCHITECTURES",
    "DisplayKind",
    "StudySize",
    "make_architecture",
    "spec_to_dict",
    "spec_from_dict",
    "offsets_dpt",
]


#: The four architectures of Table 1 and Fig. 8, in the paper's order.
ARCHITECTURES = displays.COMPARED


@dataclass(frozen=True)
class StudySize:
    """How big a study runs (the knobs that trade fidelity for time).

    Attributes:
        n_px: scene width in back-panel pixels, at the display's angular pitch (docs/design.md).
        ntf_iterations: NTF iteration cap of the layered decompositions.
        max_views_side: cap on the pupil grid's side in the decompositions (``None``: Eq. 1
            exactly; the perceived images are always evaluated with Eq. 1's full sampling).
        n_offsets: focus-offset samples per uncertainty.
        spacing_dpt: focal-stack spacing of the layered decompositions in dpt (0.1, Sec. 5.7).
        solver: the named solver of the decompositions (:class:`gazelayer.certify.Solver` value):
            ``"ntf"``, the accelerated NTF to the certified tolerance
            (:data:`gazelayer.evaluate.convergence.CONVERGED_TOL`, at most ``ntf_iterations``;
            the studies check its fits), or ``"paper"``, Eq. 4 to the relative change 5e-3.
    """

    n_px: int = 48
    ntf_iterations: int = 60
    max_views_side: int | None = 7
    n_offsets: int = 3
    spacing_dpt: float = 0.1
    solver: str = "ntf"

    def __post_init__(self) -> None:
        if not (isinstance(self.n_px, int) and self.n_px >= 11):
            raise ValueError(f"n_px must be an int >= 11, got {self.n_px!r}")
        if not (isinstance(self.ntf_iterations, int) and self.ntf_iterations >= 1):
            raise ValueError(f"ntf_iterations must be an int >= 1, got {self.ntf_iterations!r}")
        if self.max_views_side is not None and not (
            isinstance(self.max_views_side, int) and self.max_views_side >= 1
        ):
            raise ValueError(f"max_views_side must be None or an int >= 1, got {self.max_views_side!r}")
        if not (isinstance(self.n_offsets, int) and self.n_offsets >= 1):
            raise ValueError(f"n_offsets must be an int >= 1, got {self.n_offsets!r}")
        if not (math.isfinite(self.spacing_dpt) and self.spacing_dpt > 0):
            raise ValueError(f"spacing_dpt must be > 0, got {self.spacing_dpt!r}")
        if self.solver not in [v.value for v in convergence.SOLVERS]:
            raise ValueError(
                f"solver must be one of {[v.value for v in convergence.SOLVERS]}, got {self.solver!r}"
            )

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def planner_config(self, thresholds: ModeThresholds = ModeThresholds()) -> PlannerConfig:
        """The frame planner's settings at this size: NTF iterations and view cap, stack spacing,
        and the panel-aligned closed form refined by as many NTF iterations as the layered NTF
        runs (every decomposing mode gets the same budget: a fair comparison of the modes), the
        NTF of :attr:`solver` from the paper's transparent start (Table 1 and Figs. 9-11 compare
        decompositions of one target; the runtime's faster first pattern for a new target,
        :class:`gazelayer.planner.LayeredStart`, is measured by ``gazelayer bench --cases
        time_to_target``)."""
        solver = Solver(self.solver)
        tol = convergence.CONVERGED_TOL if solver is Solver.NTF else 5e-3
        ntf = convergence.ntf_settings(solver, self.ntf_iterations, tol, self.max_views_side)
        return PlannerConfig(
            thresholds,
            spacing_dpt=self.spacing_dpt,
            ntf=ntf,
            panel_aligned_refine=self.ntf_iterations,
            layered_start=LayeredStart.TRANSPARENT,
        )

    @staticmethod
    def from_dict(d: dict) -> StudySize:
        return StudySize(**d)


def offsets_dpt(sigma_dpt: float, n: int, extent: float = 1.0) -> list[float]:
    """``n`` focus offsets evenly over ``[-extent * sigma, +extent * sigma]`` (dpt); ``[0]`` for
    ``n == 1``."""
    if n == 1:
        return [0.0]
    return [float(-extent * sigma_dpt + 2 * extent * sigma_dpt * i / (n - 1)) for i in range(n)]


def make_architecture(
    kind: DisplayKind,
    display: DisplaySpec,
    size: StudySize,
    thresholds: ModeThresholds = ModeThresholds(),
    static_dpt: tuple[float, float] = (5.0, 0.8),
) -> displays.Architecture:
    """The registry's architecture for ``kind`` at a study's size (:meth:`StudySize.planner_config`).

    Args:
        kind: which display.
        display: the headset (already windowed to the scene's width).
        size: NTF iterations, view cap and stack spacing of the decompositions.
        thresholds: our mode thresholds (ignored by the forced kinds).
        static_dpt: the static light-field display's (front, back) layer positions in dpt.
    """
    return displays.architecture(kind, display, size.planner_config(thresholds), static_dpt=static_dpt)


def spec_to_dict(display: DisplaySpec) -> dict:
    """A JSON-able dict of ``display`` (round trip: :func:`spec_from_dict`)."""
    return dataclasses.asdict(display)


def spec_from_dict(d: dict | None) -> DisplaySpec:
    """The :class:`DisplaySpec` of :func:`spec_to_dict`; ``None`` gives the prototype."""
    if d is None:
        return prototype()
    d = dict(d)
    return DisplaySpec(
        PanelSpec(**d.pop("front")), PanelSpec(**d.pop("back")), eye=EyeModel(**d.pop("eye")), **d
    )
