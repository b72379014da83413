"""How the NTF of Eq. 4 is run: one frozen :class:`NTFSettings` with one set of defaults.

The defaults are what the planner runs (over-relaxed, with momentum and the exact line search,
``tol = 5e-3``: chosen by measurement, issue 19). :meth:`NTFSettings.paper` is the paper's
Eq. 4 (what the studies of Sec. 5 run); ``NTFSettings.paper(tol=1e-4)`` is what
``decompose.ntf`` ran by default before the settings carried its options.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from gazelayer.checks import real_number
from gazelayer.layers import PupilSampling

__all__ = ["Update", "NTFSettings", "FIT_CELL_PX", "LINE_SEARCH_MAX_STEP"]

#: The accurate eye's pupil-cell size (pixels) for fitting: coarser than the judging eye's
#: :data:`gazelayer.layers.CELL_PX` (see :attr:`NTFSettings.cell_px`). A single layer is exact at
#: any size.
FIT_CELL_PX = 1.0

#: The largest step along a multiplicative update's direction that the line search takes
#: (``line_search``; 1 is the update itself).
LINE_SEARCH_MAX_STEP = 8.0


class Update(enum.Enum):
    """Form of the multiplicative update of Eq. 4."""

    #: ratio of the weighted sums over slices (and views): monotone, the default (docs/design.md).
    RATIO_OF_SUMS = "ratio_of_sums"
    #: the paper's printed Eq. 4: weighted sum over slices of per-slice ratios.
    PRINTED = "printed"


def _int_at_least(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an int >= {low}, got {value!r}")
    return value


def _flag(name: str, value) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be a bool, got {value!r}")
    return value


@dataclass(frozen=True)
class NTFSettings:
    """How the NTF of Eq. 3-4 is run (:func:`gazelayer.decompose.ntf_steps`), validated once, on
    construction.

    Attributes:
        max_iterations: cap on full (front + back) iterations (>= 0).
        tol: stop when the objective's relative change over one iteration is at most ``tol``
            (>= 0).
        update: the form of Eq. 4 (:class:`Update`).
        max_views_side: cap on the pupil grid's (or cells') side per slice (``None``: Eq. 1, or
            :func:`gazelayer.layers.cell_side`, exactly); an approximation that speeds up stacks
            with very large blurs (e.g. static layers far apart).
        relaxation: the over-relaxation exponent ``ω`` in [1, 3] of the updates, safeguarded so
            that the objective never increases (1 is Eq. 4). The default 2 was chosen by
            measurement (issue 19): the same objective in half the iterations or fewer.
        coarse_iterations: coarse-to-fine (issue 19): iterations of the same NTF on the display at
            half the resolution (stack and start reduced by 2x2 area means, the field unchanged)
            before the full-resolution NTF, whose upsampled patterns are one more candidate start
            taken when their objective is lower; 0: none.
        momentum: Nesterov's extrapolation with adaptive restart of the updates, safeguarded so
            that the objective never increases (issue 19).
        line_search: an exact line search along each half-step's multiplicative direction
            (Eq. 4's update, the other layer fixed: a quadratic), kept only when it lowers the
            objective further (issue 19). Needs ``momentum`` (alone it zig-zags: measured 1.17-1.25
            times the plain NTF's objective after 100-300 iterations with relaxation 2).
        eps: added to numerator and denominator of every ratio (> 0; no 0/0; keeps monotonicity).
        sampling: the forward model fitted (:class:`gazelayer.layers.PupilSampling`): the accurate
            eye (default), or Eq. 1's fast grid, the paper's (patterns fitted with it lose
            0.2-2.2 dB, 1.0 on average, under the accurate eye that judges results, issue 13).
        cell_px: the accurate eye's pupil-cell size for the fit (> 0): :data:`FIT_CELL_PX` = 1 px,
            twice the judging eye's. Measured (issue 13): under the judging eye as good as fitting
            with its own cells (the same or up to 0.2 dB better) at about half the time.
    """

    max_iterations: int = 30
    tol: float = 5e-3
    update: Update = Update.RATIO_OF_SUMS
    max_views_side: int | None = None
    relaxation: float = 2.0
    coarse_iterations: int = 0
    momentum: bool = True
    line_search: bool = True
    eps: float = 1e-6
    sampling: PupilSampling = PupilSampling.ACCURATE
    cell_px: float = FIT_CELL_PX

    def __post_init__(self) -> None:
        _int_at_least("max_iterations", self.max_iterations, 0)
        _int_at_least("coarse_iterations", self.coarse_iterations, 0)
        object.__setattr__(self, "tol", real_number("tol", self.tol, nonnegative=True))
        object.__setattr__(self, "eps", real_number("eps", self.eps, positive=True))
        if not isinstance(self.update, Update):
            raise ValueError(f"update must be an Update, got {self.update!r}")
        if self.max_views_side is not None:
            _int_at_least("max_views_side", self.max_views_side, 1)
        relaxation = real_number("relaxation", self.relaxation)
        if not 1.0 <= relaxation <= 3.0:
            raise ValueError(f"relaxation must lie in [1, 3], got {self.relaxation!r}")
        object.__setattr__(self, "relaxation", relaxation)
        _flag("momentum", self.momentum)
        _flag("line_search", self.line_search)
        if self.line_search and not self.momentum:
            raise ValueError(
                "line_search=True needs momentum=True (alone its exact steps zig-zag: measured 1.17-1.25 x "
                "the plain NTF's objective after 100-300 iterations with relaxation 2)"
            )
        if not isinstance(self.sampling, PupilSampling):
            raise ValueError(f"sampling must be a PupilSampling, got {self.sampling!r}")
        object.__setattr__(self, "cell_px", real_number("cell_px", self.cell_px, positive=True))

    @staticmethod
    def paper(
        max_iterations: int = 30, tol: float = 5e-3, *, max_views_side: int | None = None
    ) -> NTFSettings:
        """The paper's NTF: Eq. 4's updates in the ratio-of-sums form, without over-relaxation,
        momentum or line search (what the studies reproducing Sec. 5 run)."""
        return NTFSettings(
            max_iterations,
            tol,
            max_views_side=max_views_side,
            relaxation=1.0,
            momentum=False,
            line_search=False,
        )
