"""A convergence certificate for the NTF fit of Eq. 3 (paper Sec. 3.4), checkable by a reader.

The fit is the box-constrained weighted least-squares problem (docs/design.md, "Decomposition
notes")

    min_{p1, p2}  f(p1, p2) = sum_n w_n mean((r_n(p1, p2) - r_hat_n)^2),   0 <= p_i <= 1,

with ``r_n`` the forward model of Eq. 2 (:class:`gazelayer.layers.StackModel`) and the mean over
the ``C H W`` values of a slice (:func:`gazelayer.decompose.weighted_objective`). With the other
layer fixed, ``r_n = F_n p`` is linear (:class:`gazelayer.layers.LayerOperator`), so the exact
gradient is ``grad_p f = (2 / (C H W)) sum_n w_n F_n^T (r_n - r_hat_n)``: one adjoint per layer.

**The certificate** (:class:`Certificate`, :func:`certify`) of a pair of patterns holds

* ``objective``: ``f`` of the pair (Eq. 3, float64 sums);
* the *projected gradient* ``g_P`` (the KKT residual of the box, Calamai and More 1987): per
  pattern value ``g`` where ``0 < p < 1``, ``min(g, 0)`` where ``p = 0`` and ``max(g, 0)`` where
  ``p = 1``. It is zero exactly at a point satisfying the first-order (KKT) conditions.
  ``projected_gradient_norm`` is its Euclidean norm ``||g_P||_2``;
* ``kkt_residual = ||g_P||_1``, the scale a reader can compare across sizes: to first order,
  moving every pattern value by at most ``delta`` lowers ``f`` by at most ``delta * ||g_P||_1``
  (in ``f``'s units, a mean squared error of intensities in [0, 1]). Each value's gradient
  carries the ``1 / (C H W)`` of the mean, so the sum does not grow with the pixel count;
  ``relative_kkt = kkt_residual / objective`` is the same as a fraction of the objective;
* on request, the *gap* to a reference optimum, ``objective / reference - 1``, with the reference
  floored at :data:`GAP_FLOOR_MSE` = 1e-5 (a PSNR of 50 dB; an 8-bit display's quantisation alone
  is 1.3e-6, 59 dB): below the floor the gap is the excess ``objective - reference`` over 1e-5,
  so that a stack the layers show almost exactly (a grating on a layer) does not divide one
  invisible error by another; above it, exactly the ratio minus one. The reference is the same
  problem solved to a tight tolerance (:class:`ReferenceSettings`) from the pair itself (and,
  with ``from_transparent``, also from transparent layers; the lowest objective found, never
  above the pair's own). The problem is not convex: the gap measures the distance to the best
  optimum the reference found, not to a global one.

**The reference solver** (:class:`ReferenceSettings`' defaults, measured by ``benchmarks/bench_certify.py``; figures
in ``drafts/issue26.md``): from far away the accelerated NTF of :func:`gazelayer.decompose.ntf`
(over-relaxation 2, momentum, exact line search: the planner's defaults) reaches 1 % and 0.1 % of
the optimum 2-7 times sooner than scipy's L-BFGS-B on the exact gradient; near the optimum the NTF
slows to a crawl (linear convergence) while L-BFGS-B in float64 converges fast. So the reference
is :attr:`Solver.NTF` to a relative change of ``tol``, then (``polish``) L-BFGS-B in float64 to
a relative reduction of ``polish_tol`` per iteration. L-BFGS-B in float32 stops after a step or
two near the optimum (its line search meets the objective's rounding), so it always runs in
float64 here.
"""

from __future__ import annotations

import enum
import functools
import math
import time
from dataclasses import dataclass

import numpy as np
import torch

from gazelayer import decompose
from gazelayer.checks import image_tensor, real_number
from gazelayer.layers import Layer, LayerGeometry, PupilSampling, StackModel

__all__ = [
    "Solver",
    "FitProblem",
    "ReferenceSettings",
    "Reference",
    "Certificate",
    "objective_and_gradient",
    "projected_gradient",
    "reference_optimum",
    "certify",
    "GAP_LIMIT",
    "GAP_FLOOR_MSE",
]

#: The largest gap to the reference at which a fit counts as converged (issue 26: 1 %).
GAP_LIMIT = 0.01

#: The floor of the reference in the gap's denominator (a mean squared error; PSNR 50 dB).
GAP_FLOOR_MSE = 1e-5


class Solver(enum.Enum):
    """A solver of Eq. 3 (the reference of the certificate, or a study's named solver)."""

    #: Eq. 4 from the transparent start, no acceleration (:meth:`gazelayer.planner.NTFSettings.paper`).
    PAPER = "paper"
    #: the accelerated NTF: over-relaxation 2, momentum and the exact line search.
    NTF = "ntf"
    #: scipy's L-BFGS-B on the exact gradient (:func:`objective_and_gradient`).
    LBFGSB = "lbfgsb"


@dataclass(frozen=True, eq=False)
class FitProblem:
    """One instance of Eq. 3: the target stack, its weights and the forward model fitted.

    Attributes:
        stack: target focal stack ``(N, C, H, W)`` in [0, 1] on the back grid.
        focus_dpt: the slices' focus distances ``(N,)`` in dpt.
        weights: slice weights ``(N,)``, >= 0, summing to 1 (slices of weight 0 are dropped, as
            :func:`gazelayer.decompose.ntf` does).
        geometry: the layers' distances (dpt), field (rad) and eye.
        front_hw: the front grid ``(h, w)`` in pixels.
        sampling: the pupil integration the fit uses (default: the accurate eye).
        cell_px: the accurate eye's pupil-cell size in pixels (default
            :data:`gazelayer.decompose.FIT_CELL_PX`, what the NTF fits with).
        max_views_side: the cap on cells per side (``None``: none), as in the fit certified.
    """

    stack: torch.Tensor
    focus_dpt: torch.Tensor
    weights: torch.Tensor
    geometry: LayerGeometry
    front_hw: tuple[int, int]
    sampling: PupilSampling = PupilSampling.ACCURATE
    cell_px: float = decompose.FIT_CELL_PX
    max_views_side: int | None = None

    def __post_init__(self) -> None:
        image_tensor("stack", self.stack, ndim=4, unit_range=True)
        n = self.stack.shape[0]
        for name in ("focus_dpt", "weights"):
            v = getattr(self, name)
            if not isinstance(v, torch.Tensor) or tuple(v.shape) != (n,):
                raise ValueError(f"{name} must be a tensor of shape ({n},) like the stack's slices")
        w = self.weights.double()
        if not torch.isfinite(w).all() or (w < 0).any() or abs(float(w.sum()) - 1.0) > 1e-4:
            raise ValueError(f"weights must be finite, >= 0 and sum to 1, got {self.weights.tolist()}")
        if not isinstance(self.geometry, LayerGeometry):
            raise ValueError(f"geometry must be a LayerGeometry, got {type(self.geometry).__name__}")
        hw = tuple(self.front_hw)
        if len(hw) != 2 or not all(isinstance(v, int) and v >= 1 for v in hw):
            raise ValueError(f"front_hw must be two ints >= 1 (pixels), got {self.front_hw!r}")
        if not isinstance(self.sampling, PupilSampling):
            raise ValueError(f"sampling must be a PupilSampling, got {self.sampling!r}")
        real_number("cell_px", self.cell_px, positive=True)

    @functools.cached_property
    def active(self) -> torch.Tensor:
        """Indices of the slices of non-zero weight."""
        return (self.weights > 0).nonzero().flatten()

    @functools.cached_property
    def model(self) -> StackModel:
        """The forward model of the active slices (built once per problem)."""
        return StackModel.create(
            self.geometry,
            self.front_hw,
            tuple(self.stack.shape[-2:]),
            self.focus_dpt[self.active.cpu()],
            max_views_side=self.max_views_side,
            sampling=self.sampling,
            cell_px=self.cell_px,
            device=self.stack.device,
            dtype=self.stack.dtype,
        )

    def pattern_shapes(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """``((C, h, w), (C, H, W))``: the front's and the back's shape."""
        c, h, w = self.stack.shape[1:]
        return (c, *self.front_hw), (c, h, w)

    def check_pair(self, front: torch.Tensor, back: torch.Tensor) -> None:
        """Refuse patterns of the wrong shape or outside [0, 1] (naming them)."""
        for name, x, shape in zip(("front", "back"), (front, back), self.pattern_shapes()):
            image_tensor(name, x, ndim=3, unit_range=True)
            if tuple(x.shape) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {tuple(x.shape)}")

    def certify(self, front: torch.Tensor, back: torch.Tensor, *, reference: ReferenceSettings | None = None):
        """:func:`certify` of ``(front, back)`` on this problem."""
        return certify(self, front, back, reference=reference)


@dataclass(frozen=True)
class ReferenceSettings:
    """How the reference optimum of the gap is found.

    Attributes:
        solver: :attr:`Solver.NTF` (the fastest, measured) or :attr:`Solver.LBFGSB`.
        tol: the NTF's relative change of the objective per iteration at which it stops, or
            L-BFGS-B's ``ftol`` (its relative reduction per iteration).
        max_iterations: the cap on iterations (NTF: full front + back iterations).
        from_transparent: also solve from transparent layers, and take the lower optimum.
        polish: after ``solver``, L-BFGS-B in float64 from its result (to ``polish_tol``).
        polish_tol: L-BFGS-B's ``ftol`` of the polish.
    """

    solver: Solver = Solver.NTF
    tol: float = 1e-5
    max_iterations: int = 1000
    from_transparent: bool = False
    polish: bool = True
    polish_tol: float = 1e-13

    def __post_init__(self) -> None:
        if self.solver not in (Solver.NTF, Solver.LBFGSB):
            raise ValueError(f"solver must be Solver.NTF or Solver.LBFGSB, got {self.solver!r}")
        real_number("tol", self.tol, nonnegative=True)
        if isinstance(self.max_iterations, bool) or not (
            isinstance(self.max_iterations, int) and self.max_iterations >= 1
        ):
            raise ValueError(f"max_iterations must be an int >= 1, got {self.max_iterations!r}")
        if not isinstance(self.from_transparent, bool):
            raise ValueError(f"from_transparent must be a bool, got {self.from_transparent!r}")
        if not isinstance(self.polish, bool):
            raise ValueError(f"polish must be a bool, got {self.polish!r}")
        real_number("polish_tol", self.polish_tol, nonnegative=True)


@dataclass(frozen=True, eq=False)
class Reference:
    """A reference optimum (:func:`reference_optimum`).

    Attributes:
        objective: its objective (Eq. 3).
        front, back: its patterns.
        iterations: the solver's iterations (summed over its starts).
        seconds: wall time of the solve.
        solver: which solver.
    """

    objective: float
    front: torch.Tensor
    back: torch.Tensor
    iterations: int
    seconds: float
    solver: Solver


@dataclass(frozen=True)
class Certificate:
    """What :func:`certify` found (definitions in the module docstring).

    Attributes:
        objective: Eq. 3 of the pair (a mean squared error).
        projected_gradient_norm: ``||g_P||_2``.
        kkt_residual: ``||g_P||_1``, comparable across sizes.
        relative_kkt: ``kkt_residual / objective`` (``inf`` at objective 0 with a residual).
        reference: the reference optimum's objective, or ``None`` (not requested).
        gap: ``(objective - reference) / max(reference, GAP_FLOOR_MSE)``, or ``None``.
        reference_solver: the reference's solver name, or ``None``.
        reference_iterations: its iterations (0 without a reference).
        reference_seconds: its wall time (0 without one).
    """

    objective: float
    projected_gradient_norm: float
    kkt_residual: float
    relative_kkt: float
    reference: float | None = None
    gap: float | None = None
    reference_solver: str | None = None
    reference_iterations: int = 0
    reference_seconds: float = 0.0

    @property
    def converged(self) -> bool | None:
        """The gap is at most :data:`GAP_LIMIT` (``None`` without a reference)."""
        return None if self.gap is None else self.gap <= GAP_LIMIT

    def to_dict(self) -> dict:
        """A JSON-able dict of the fields."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def objective_and_gradient(
    problem: FitProblem, front: torch.Tensor, back: torch.Tensor
) -> tuple[float, torch.Tensor, torch.Tensor]:
    """Eq. 3's objective at ``(front, back)`` and its exact gradient with respect to each
    pattern, through the layer operators' adjoints (module docstring).

    Args:
        problem: the fit.
        front: ``(C, h, w)``; back: ``(C, H, W)`` (any real values: the model is bilinear).

    Returns:
        ``(f, grad_front (C, h, w), grad_back (C, H, W))``, the gradients in the patterns' dtype.
    """
    model, act = problem.model, problem.active
    target = problem.stack[act]
    w = problem.weights[act].to(device=target.device)
    a_front = model.operator(Layer.FRONT, back)
    views = a_front.views(front)
    perceived = a_front.forward_views(views)
    f = float(decompose.weighted_objective(target, perceived, w))
    scale = (2.0 * w / target[0].numel()).to(target.dtype)[:, None, None, None]
    residual = (perceived - target).mul_(scale)
    g_front = a_front.adjoint(residual)
    g_back = model.operator(Layer.BACK, views).adjoint(residual)
    return f, g_front, g_back


def projected_gradient(pattern: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
    """The projected gradient of the box ``0 <= pattern <= 1`` (the KKT residual): ``grad`` where
    the value is inside, ``min(grad, 0)`` at 0 and ``max(grad, 0)`` at 1 (same shape)."""
    if (
        not (isinstance(pattern, torch.Tensor) and isinstance(grad, torch.Tensor))
        or pattern.shape != grad.shape
    ):
        raise ValueError("pattern and grad must be tensors of the same shape")
    out = grad.clone()
    lower, upper = pattern <= 0, pattern >= 1
    out[lower] = grad[lower].clamp(max=0.0)
    out[upper] = grad[upper].clamp(min=0.0)
    return out


def _ntf_reference(problem: FitProblem, start, settings: ReferenceSettings):
    res = decompose.ntf(
        problem.stack,
        problem.focus_dpt,
        problem.weights,
        problem.geometry,
        problem.front_hw,
        decompose.NTFSettings(  # the accelerated NTF (over-relaxed, momentum, line search)
            max_iterations=settings.max_iterations,
            tol=settings.tol,
            max_views_side=problem.max_views_side,
            sampling=problem.sampling,
            cell_px=problem.cell_px,
        ),
        init=start,
    )
    return float(res.objective[-1]), res.front, res.back, res.iterations


def _float64(problem: FitProblem) -> FitProblem:
    if problem.stack.dtype == torch.float64:
        return problem
    return FitProblem(
        problem.stack.double(),
        problem.focus_dpt,
        problem.weights,
        problem.geometry,
        problem.front_hw,
        problem.sampling,
        problem.cell_px,
        problem.max_views_side,
    )


def _lbfgsb_reference(problem: FitProblem, start, max_iterations: int, tol: float):
    """L-BFGS-B in float64 from ``start``; the result's objective in the problem's own dtype."""
    from scipy.optimize import minimize

    shapes = problem.pattern_shapes()
    sizes = [math.prod(s) for s in shapes]
    wide = _float64(problem)

    def split(x: np.ndarray, like: torch.Tensor):
        t = torch.from_numpy(x).to(device=like.device, dtype=like.dtype)
        return t[: sizes[0]].reshape(shapes[0]), t[sizes[0] :].reshape(shapes[1])

    x0 = torch.cat([start[0].flatten(), start[1].flatten()]).double().cpu().numpy()
    # scipy's ftol compares reductions with max(|f|, 1): scaled by the start's objective, the
    # tolerance is relative for the small objectives of Eq. 3 (mean squared errors)
    scale = 1.0 / max(objective_and_gradient(wide, *split(x0, wide.stack))[0], 1e-30)

    def fun(x: np.ndarray):
        f, gf, gb = objective_and_gradient(wide, *split(x, wide.stack))
        return scale * f, scale * torch.cat([gf.flatten(), gb.flatten()]).cpu().numpy()

    got = minimize(
        fun,
        x0,
        jac=True,
        method="L-BFGS-B",
        bounds=[(0.0, 1.0)] * x0.size,
        options={"maxiter": max_iterations, "ftol": tol, "gtol": 0.0, "maxcor": 20},
    )
    front, back = (p.clamp(0.0, 1.0) for p in split(got.x, problem.stack))
    f, _, _ = objective_and_gradient(problem, front, back)
    return f, front, back, int(got.nit)


def reference_optimum(
    problem: FitProblem,
    start: tuple[torch.Tensor, torch.Tensor],
    settings: ReferenceSettings = ReferenceSettings(),
) -> Reference:
    """The problem solved to ``settings.tol`` from ``start`` (and from transparent layers with
    ``settings.from_transparent``), then polished (``settings.polish``): the lowest objective
    found (never above ``start``'s: the solvers are monotone from their start).

    A multiplicative update cannot lift an exact zero, so the NTF starts from ``start`` clamped
    to ``[1e-4, 1]`` (the pair itself stays a candidate: the lower of the two is taken).
    """
    problem.check_pair(*start)
    if not isinstance(settings, ReferenceSettings):
        raise ValueError(f"settings must be a ReferenceSettings, got {type(settings).__name__}")
    t0 = time.perf_counter()
    starts = [start]
    if settings.from_transparent:
        starts.append(
            tuple(
                torch.ones(s, dtype=problem.stack.dtype, device=problem.stack.device)
                for s in problem.pattern_shapes()
            )
        )
    best, iterations = None, 0
    for s in starts:
        if settings.solver is Solver.NTF:
            got = _ntf_reference(problem, tuple(p.clamp(1e-4, 1.0) for p in s), settings)
        else:
            got = _lbfgsb_reference(problem, s, settings.max_iterations, settings.tol)
        iterations += got[3]
        if settings.polish:
            polished = _lbfgsb_reference(problem, got[1:3], settings.max_iterations, settings.polish_tol)
            iterations += polished[3]
            got = polished if polished[0] < got[0] else got
        if best is None or got[0] < best[0]:
            best = got
    own = objective_and_gradient(problem, *start)[0]
    if own < best[0]:
        best = (own, start[0], start[1], 0)
    return Reference(best[0], best[1], best[2], iterations, time.perf_counter() - t0, settings.solver)


def certify(
    problem: FitProblem,
    front: torch.Tensor,
    back: torch.Tensor,
    *,
    reference: ReferenceSettings | Reference | None = None,
) -> Certificate:
    """The certificate of ``(front, back)`` on ``problem`` (definitions: module docstring).

    Args:
        problem: the fit (:class:`FitProblem`).
        front: ``(C, h, w)`` and back ``(C, H, W)`` patterns in [0, 1].
        reference: ``None`` (no gap), the settings of a reference solve from this pair
            (:func:`reference_optimum`), or a :class:`Reference` already found (e.g. shared by
            several fits of one problem).
    """
    if not isinstance(problem, FitProblem):
        raise ValueError(f"problem must be a FitProblem, got {type(problem).__name__}")
    problem.check_pair(front, back)
    f, gf, gb = objective_and_gradient(problem, front, back)
    pg = torch.cat([projected_gradient(front, gf).flatten(), projected_gradient(back, gb).flatten()]).double()
    l2, l1 = float(pg.norm()), float(pg.abs().sum())
    rel = l1 / f if f > 0 else (0.0 if l1 == 0 else math.inf)
    if reference is None:
        return Certificate(f, l2, l1, rel)
    if isinstance(reference, ReferenceSettings):
        reference = reference_optimum(problem, (front, back), reference)
    elif not isinstance(reference, Reference):
        raise ValueError(f"reference must be None, a ReferenceSettings or a Reference, got {reference!r}")
    ref = reference.objective
    gap = (f - ref) / max(ref, GAP_FLOOR_MSE)
    return Certificate(
        f, l2, l1, rel, ref, gap, reference.solver.value, reference.iterations, reference.seconds
    )
