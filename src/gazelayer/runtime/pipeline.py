"""The real decomposition behind the runtime: the frame planner's steps, published one by one
(Sec. 3.3-3.5, 4).

:func:`make_decomposer` returns a :data:`~gazelayer.runtime.worker.Decomposer` for a scene: for
each :class:`~gazelayer.runtime.worker.Job` it runs the job's :class:`gazelayer.planner.Plan` with
:func:`gazelayer.planner.steps` and publishes every step as :class:`Patterns` -- the same steps
:class:`gazelayer.displays.Ours` runs to the end, so the runtime shows exactly the display the
studies evaluate. The job's previous patterns are the warm start of a layered plan when the
planner's configuration asks for one (``PlannerConfig.warm_start``). The decomposer owns an
:class:`gazelayer.opcache.OperatorCache` for its life, so a geometry planned again reuses its
panel-aligned system and spectra.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator

from gazelayer import planner
from gazelayer.opcache import OperatorCache
from gazelayer.optics import DisplaySpec
from gazelayer.runtime.worker import Decomposer, Job, Patterns
from gazelayer.scene import Scene

__all__ = ["make_decomposer"]


def make_decomposer(scene: Scene, display: DisplaySpec) -> Decomposer:
    """The runtime's decomposition of ``scene`` on ``display`` (see the module docstring).

    Args:
        scene: the RGB-D scene, on the back panel's grid (``display.back.n_px`` square, over
            ``display.fov_rad``).
        display: panel sizes, field and eye; every job's plan must be for this display.
    """
    n = display.back.n_px
    if tuple(scene.depth_dpt.shape) != (n, n):
        raise ValueError(f"scene must be {n}x{n} like the back panel, got {tuple(scene.depth_dpt.shape)}")
    if not math.isclose(scene.fov_rad, display.fov_rad, rel_tol=1e-6):
        raise ValueError(f"scene.fov_rad {scene.fov_rad} differs from the display's {display.fov_rad}")

    operators = OperatorCache()  # this decomposer's built operators, kept across its jobs

    def decompose(job: Job) -> Iterator[Patterns]:
        if job.plan.display != display:
            raise ValueError("the job's plan is for another display than this decomposer's")
        steps = planner.steps(job.plan, scene, job.init, operators=operators)
        with contextlib.closing(steps):  # a superseded job closes this generator, and so the work
            for s in steps:
                yield Patterns(
                    job.job_id, s.count, s.front, s.back, job.front_dpt, job.back_dpt, job.mode, s.final
                )

    return decompose
