"""The real decomposition behind the runtime: focal stack -> patterns, per mode (Sec. 3.3-3.5).

:func:`make_decomposer` returns a :data:`~gazelayer.runtime.worker.Decomposer` for a scene:

* :attr:`Mode.VARIFOCAL`: the back layer shows the depth-of-field image focused at the inferred
  focus, the front is transparent (one "iteration");
* :attr:`Mode.PANEL_ALIGNED`: the closed form of Eq. 6 (order ``order``) on the images focused
  at the two layers, then ``refine_iterations`` NTF iterations on the focal stack (Sec. 3.5: "used
  as an initialization ... followed by a few iterative steps");
* :attr:`Mode.LAYERED`: NTF (Eq. 4) on the weighted focal stack, one published iteration at a
  time, warm-started from the previous patterns.

Focal-stack slices are spaced ``spacing_dpt`` apart across the volume; U's weights (Sec. 3.4) are
moved onto the slices by linear interpolation (each candidate depth's weight is split between its
two neighbouring slices, so nothing is lost) and normalised to one.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

import torch

from gazelayer.checks import real_number
from gazelayer.focus import FocusEstimate, Mode, ViewVolume
from gazelayer.optics import DisplaySpec
from gazelayer.runtime.worker import Decomposer, Job, Patterns
from gazelayer.scene import Scene

__all__ = ["slice_weights", "make_decomposer"]


def slice_weights(
    estimate: FocusEstimate, volume: ViewVolume, spacing_dpt: float = 0.1
) -> tuple[torch.Tensor, torch.Tensor]:
    """Focal-stack depths across ``volume`` and their weights from ``estimate``'s U (Sec. 3.4).

    Args:
        estimate: the focus estimate (U's depths and weights).
        volume: the (clamped) view volume in dpt.
        spacing_dpt: slice spacing in dpt (> 0); at least two slices (one if the volume is empty).

    Returns:
        ``(depths_dpt (N,), weights (N,))`` float32 on U's device, ascending, weights summing to 1.
    """
    real_number("spacing_dpt", spacing_dpt, positive=True)
    far, near = volume.far_dpt, volume.near_dpt
    dev = estimate.depths_dpt.device
    n = 1 if near - far <= 1e-9 else max(2, math.ceil((near - far) / spacing_dpt - 1e-9) + 1)
    depths = torch.linspace(far, near, n, dtype=torch.float64, device=dev)
    d = estimate.depths_dpt.to(torch.float64).clamp(far, near)
    w = estimate.weights.to(torch.float64)
    if n == 1:
        return depths.float(), torch.ones(1, device=dev)
    pos = (d - far) / (near - far) * (n - 1)
    i0 = pos.floor().clamp(0, n - 2).long()
    frac = pos - i0
    out = torch.zeros(n, dtype=torch.float64, device=dev)
    out.index_add_(0, i0, w * (1 - frac))
    out.index_add_(0, i0 + 1, w * frac)
    if not float(out.sum()) > 0:
        out[:] = 1.0
    return depths.float(), (out / out.sum()).float()


def make_decomposer(
    scene: Scene,
    display: DisplaySpec,
    *,
    max_iterations: int = 30,
    tol: float = 1e-4,
    spacing_dpt: float = 0.1,
    order: int = 10,
    refine_iterations: int = 3,
    warm_floor: float = 0.05,
) -> Decomposer:
    """The runtime's decomposition of ``scene`` on ``display`` (see the module docstring).

    Args:
        scene: the RGB-D scene, on the back panel's grid (``display.back.n_px`` square).
        display: panel sizes, field and eye.
        max_iterations: NTF iterations per layered job.
        tol: NTF stops when the objective's relative change is at most this.
        spacing_dpt: focal-stack slice spacing in dpt.
        order: decomposition order ``m`` of the panel-aligned closed form (the paper's 10).
        refine_iterations: NTF iterations after the closed form.
        warm_floor: a warm start is clamped to ``[warm_floor, 1]`` (multiplicative updates can
            never lift an exact zero).
    """
    from gazelayer.decompose import ntf_steps
    from gazelayer.panel_aligned import panel_aligned_closed_form
    from gazelayer.render import dof_image, focal_stack

    n = display.back.n_px
    if tuple(scene.depth_dpt.shape) != (n, n):
        raise ValueError(f"scene must be {n}x{n} like the back panel, got {tuple(scene.depth_dpt.shape)}")
    if abs(scene.fov_rad - display.fov_rad) > 1e-6 * display.fov_rad:
        raise ValueError(f"scene.fov_rad {scene.fov_rad} differs from the display's {display.fov_rad}")
    f_px = display.front.n_px
    fov, pupil, eye = display.fov_rad, display.eye.pupil_m, display.eye

    def _ntf_patterns(job: Job, init, first: int, count: int) -> Iterator[Patterns]:
        depths, weights = slice_weights(job.estimate, job.volume, spacing_dpt)
        stack = focal_stack(scene, depths, eye)
        steps = ntf_steps(
            stack,
            depths,
            weights,
            job.front_dpt,
            job.back_dpt,
            f_px,
            fov,
            pupil,
            max_iterations=count,
            tol=tol,
            init=init,
        )  # the model is built once per job
        with contextlib.closing(steps):  # a superseded job closes this generator, and so the NTF
            for s in steps:
                if s.iteration == 0:  # the starting point, already shown (or nothing to show)
                    continue
                done = s.converged or s.iteration == count
                yield Patterns(
                    job.job_id,
                    first + s.iteration - 1,
                    s.front,
                    s.back,
                    job.front_dpt,
                    job.back_dpt,
                    job.mode,
                    done,
                )

    def decompose(job: Job) -> Iterator[Patterns]:
        if job.mode is Mode.VARIFOCAL:
            back = dof_image(scene, job.estimate.focus_dpt, eye)
            front = torch.ones(back.shape[0], f_px, f_px, device=back.device, dtype=back.dtype)
            yield Patterns(job.job_id, 1, front, back, job.front_dpt, job.back_dpt, job.mode, True)
            return
        if job.mode is Mode.PANEL_ALIGNED:
            r_front = dof_image(scene, job.front_dpt, eye)
            r_back = dof_image(scene, job.back_dpt, eye)
            front, back = panel_aligned_closed_form(
                r_front, r_back, job.front_dpt, job.back_dpt, fov, f_px, pupil_m=pupil, order=order
            )
            yield Patterns(
                job.job_id, 1, front, back, job.front_dpt, job.back_dpt, job.mode, refine_iterations == 0
            )
            if refine_iterations:
                yield from _ntf_patterns(
                    job, (front.clamp(warm_floor, 1), back.clamp(warm_floor, 1)), 2, refine_iterations
                )
            return
        init = None
        if job.init is not None and job.init[0].shape[-1] == f_px and job.init[1].shape[-1] == n:
            init = (job.init[0].clamp(warm_floor, 1), job.init[1].clamp(warm_floor, 1))
        yield from _ntf_patterns(job, init, 1, max_iterations)

    return decompose
