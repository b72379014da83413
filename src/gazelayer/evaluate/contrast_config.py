"""The contrast study's configuration (paper Sec. 5.2, Fig. 8): its grid, budgets and solvers
(:class:`ContrastConfig`), and the planner settings of every run (:func:`planner_config`).
:mod:`gazelayer.evaluate.contrast` runs it."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from gazelayer.certify import Solver
from gazelayer.evaluate import convergence
from gazelayer.planner import LayeredStart, NTFSettings, PlannerConfig

__all__ = ["ContrastConfig", "planner_config"]


@dataclass(frozen=True)
class ContrastConfig:
    """The contrast study's grid and budgets.

    Attributes:
        sigmas_dpt: uncertainties (half-widths) in dpt, ascending.
        cpd: grating frequencies in cycles/degree.
        true_dpt: the true focus distance in dpt.
        n_offsets: offsets per uncertainty, evenly in ``[-1.5 sigma, 1.5 sigma]``.
        width_px, rows: the grating's size in back pixels.
        ntf_iterations: cap on the NTF iterations of every run (layered and panel-aligned
            refinement; the converged budget's runs stop earlier by ``tol``).
        tol: the NTF's relative tolerance (the planner's default 5e-3).
        max_views_side: cap on the pupil grid's side in the decompositions (``None``: Eq. 1).
            The judging eye is never capped. The static light field's 4.2 dpt span asks for up
            to ~60 per side; 15 changes its contrast by 3e-4 at a 7x lower cost.
        spacing_dpt: the layered stack's spacing in dpt (0.1, Sec. 5.7).
        budget_multiples: the compute budgets as multiples of the panel-aligned closed form's
            own cost (ascending, the first >= 1); a converged budget is always added.
        budgets_ms: explicit budgets in ms instead of the multiples (e.g. the runtime's frame
            budget on its device, :func:`derived_thresholds`), or ``None``.
        probe_px: side of the square grating the modes' costs are timed on (``None``: the
            study's own ``rows x width_px`` grating).
        cost_repeats: timed repeats per mode and ``sigma`` (the fastest taken: contention only
            adds time), after one warm-up.
        monotone_tolerance: the stated noise of a curve's monotonicity in ``sigma``: a rise up
            to this much (relative contrast) counts as noise (reported with every curve).
        solvers: the named solvers (:class:`gazelayer.certify.Solver` values ``"paper"``,
            ``"ntf"``) whose equal-time budgets get their own curves; the converged budget is
            always the accelerated ``"ntf"``'s, certified (:mod:`gazelayer.evaluate.convergence`).
        converged_iterations: the cap on the ``"ntf"`` runs' iterations (they serve its budgets
            and the converged one).
        converged_tol: the ``"ntf"`` runs' relative tolerance.
        reference_iterations: the cap on each stage of the reference solve of a checked fit
            (:class:`gazelayer.certify.ReferenceSettings.max_iterations`; smaller only to test).
    """

    sigmas_dpt: tuple = (0.02, 0.05, 0.08, 0.11, 0.15, 0.2, 0.3, 0.4)
    cpd: tuple = (2.0, 4.0, 8.0, 14.0)
    true_dpt: float = 1.5
    n_offsets: int = 7
    width_px: int = 64
    rows: int = 8
    ntf_iterations: int = 40
    tol: float = 5e-3
    max_views_side: int | None = 15
    spacing_dpt: float = 0.1
    budget_multiples: tuple = (1.0, 4.0, 16.0, 64.0)
    budgets_ms: tuple | None = None
    probe_px: int | None = 64
    cost_repeats: int = 5
    monotone_tolerance: float = 0.01
    solvers: tuple = ("paper", "ntf")
    converged_iterations: int = convergence.CONVERGED_ITERATIONS
    converged_tol: float = convergence.CONVERGED_TOL
    reference_iterations: int = convergence.REFERENCE.max_iterations

    def __post_init__(self) -> None:
        sig = tuple(float(x) for x in self.sigmas_dpt)
        if len(sig) < 2 or any(not (math.isfinite(x) and x > 0) for x in sig):
            raise ValueError(f"sigmas_dpt must be >= 2 positive dpt values, got {self.sigmas_dpt!r}")
        if list(sig) != sorted(sig) or len(set(sig)) != len(sig):
            raise ValueError(f"sigmas_dpt must be strictly ascending, got {self.sigmas_dpt!r}")
        if not self.cpd or any(not (math.isfinite(f) and f > 0) for f in self.cpd):
            raise ValueError(f"cpd must be positive frequencies, got {self.cpd!r}")
        if not (math.isfinite(self.true_dpt) and self.true_dpt >= 0):
            raise ValueError(f"true_dpt must be >= 0 dpt, got {self.true_dpt!r}")
        for name, low in (
            ("n_offsets", 1),
            ("width_px", 8),
            ("rows", 1),
            ("ntf_iterations", 1),
            ("reference_iterations", 1),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and v >= low):
                raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
        if not (isinstance(self.cost_repeats, int) and self.cost_repeats >= 1):
            raise ValueError(f"cost_repeats must be an int >= 1, got {self.cost_repeats!r}")
        if self.probe_px is not None and not (isinstance(self.probe_px, int) and self.probe_px >= 8):
            raise ValueError(f"probe_px must be None or an int >= 8, got {self.probe_px!r}")
        mult = tuple(float(m) for m in self.budget_multiples)
        if not mult or mult[0] < 1 or list(mult) != sorted(set(mult)):
            raise ValueError(
                f"budget_multiples must be ascending, distinct and >= 1, got {self.budget_multiples!r}"
            )
        if self.budgets_ms is not None:
            ms = tuple(float(b) for b in self.budgets_ms)
            if not ms or any(not (math.isfinite(b) and b > 0) for b in ms) or list(ms) != sorted(set(ms)):
                raise ValueError(f"budgets_ms must be ascending positive ms, got {self.budgets_ms!r}")
            object.__setattr__(self, "budgets_ms", ms)
        if not (math.isfinite(self.monotone_tolerance) and self.monotone_tolerance >= 0):
            raise ValueError(f"monotone_tolerance must be >= 0, got {self.monotone_tolerance!r}")
        # validates tol, max_views_side
        NTFSettings(self.ntf_iterations, self.tol, max_views_side=self.max_views_side)
        NTFSettings(self.converged_iterations, self.converged_tol)
        solvers = tuple(self.solvers)
        if not solvers or any(x not in [v.value for v in convergence.SOLVERS] for x in solvers):
            raise ValueError(
                f"solvers must name some of {[v.value for v in convergence.SOLVERS]}, got {self.solvers!r}"
            )
        object.__setattr__(self, "solvers", tuple(dict.fromkeys(solvers)))
        object.__setattr__(self, "sigmas_dpt", sig)
        object.__setattr__(self, "cpd", tuple(float(f) for f in self.cpd))
        object.__setattr__(self, "true_dpt", float(self.true_dpt))
        object.__setattr__(self, "budget_multiples", mult)

    def run_settings(self, solver: str = "paper") -> dict:
        """The settings a run of ``solver`` depends on (part of every case; :func:`planner_config`):
        ``"paper"`` at ``ntf_iterations`` and ``tol``, ``"ntf"`` at ``converged_iterations`` and
        ``converged_tol``."""
        paper = solver == Solver.PAPER.value
        return {
            "ntf_iterations": self.ntf_iterations if paper else self.converged_iterations,
            "tol": self.tol if paper else self.converged_tol,
            "max_views_side": self.max_views_side,
            "spacing_dpt": self.spacing_dpt,
            "solver": Solver(solver).value,
        }

    def planner_config(self, solver: str = "paper") -> PlannerConfig:
        """The planner settings of ``solver``'s runs (:func:`planner_config` of :meth:`run_settings`)."""
        return planner_config(**self.run_settings(solver))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def quick() -> ContrastConfig:
        return ContrastConfig()

    @staticmethod
    def full() -> ContrastConfig:
        return ContrastConfig(
            sigmas_dpt=(0.01, 0.02, 0.04, 0.06, 0.08, 0.1, 0.125, 0.15, 0.2, 0.3, 0.45, 0.6),
            cpd=(1.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0),
            n_offsets=11,
            width_px=128,
            ntf_iterations=60,
            max_views_side=None,
            budget_multiples=(1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0),
            probe_px=256,
        )

    @staticmethod
    def tiny() -> ContrastConfig:
        return ContrastConfig(
            sigmas_dpt=(0.02, 0.1, 0.3),
            cpd=(4.0, 12.0),
            n_offsets=3,
            width_px=32,
            ntf_iterations=6,
            max_views_side=5,
            budget_multiples=(1.0, 4.0, 16.0),
            probe_px=None,
            cost_repeats=1,
        )


def planner_config(
    ntf_iterations: int, tol: float, max_views_side: int | None, spacing_dpt: float, solver: str = "paper"
) -> PlannerConfig:
    """The planner settings of every run: the paper's m = 10, the NTF of the named ``solver``
    (:func:`gazelayer.evaluate.convergence.ntf_settings`; also the panel-aligned refinement's)
    capped at ``ntf_iterations`` and stopping at the relative change ``tol``, views capped at
    ``max_views_side`` per side, the layered stack every ``spacing_dpt`` dpt, NTF from the paper's
    transparent start (Fig. 8 compares the modes step by step; the runtime's faster first pattern,
    :class:`gazelayer.planner.LayeredStart`, is timed by ``gazelayer bench --cases
    time_to_target``)."""
    ntf = convergence.ntf_settings(Solver(solver), ntf_iterations, tol, max_views_side)
    return PlannerConfig(
        spacing_dpt=spacing_dpt,
        ntf=ntf,
        panel_aligned_order=10,
        panel_aligned_refine=ntf_iterations,
        layered_start=LayeredStart.TRANSPARENT,
    )
