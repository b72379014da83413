"""The decomposition worker, decoupled from presentation (paper Sec. 3.4, 4).

A *decomposer* is any callable ``decomposer(job) -> Iterator[Patterns]`` that yields the
intermediate patterns after each step (an NTF iteration, or the first pattern shown) (so the presenter can show them at the next vsync,
Sec. 4). :class:`DecompositionWorker` runs it either on its own thread (real time) or a few
iterations per frame on the caller's thread (``threaded=False``, for the virtual clock, where the
run must be deterministic). Either way it holds at most one pending job (a newer job replaces it,
and supersedes the running one after its current iteration) and one published result: nothing
grows without bound.
"""

from __future__ import annotations

import collections
import queue
import threading
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import torch

from gazelayer.focus import FocusEstimate, Mode, ViewVolume
from gazelayer.planner import Plan

__all__ = ["Job", "Patterns", "Decomposer", "DecompositionWorker"]


@dataclass(frozen=True, eq=False)
class Job:
    """One decomposition request.

    Attributes:
        job_id: increasing id.
        plan: the frame planner's decision (:class:`gazelayer.planner.Plan`): volume (clamped to
            the display), mode, layer positions (the drives' targets), focal stack and weights.
        estimate: the focus estimate it came from.
        created_s: runtime time the job was made (s).
        sample_received_s: arrival time (s, runtime clock) of the gaze sample behind it, ``None``
            for a scene-range fallback.
        init: optional warm start ``(front, back)`` in [0, 1] (the previous patterns), used when
            the plan's configuration asks for it.
    """

    job_id: int
    plan: Plan
    estimate: FocusEstimate
    created_s: float
    sample_received_s: float | None = None
    init: tuple[torch.Tensor, torch.Tensor] | None = None

    @property
    def mode(self) -> Mode:
        """The plan's display mode."""
        return self.plan.mode

    @property
    def volume(self) -> ViewVolume:
        """The plan's view volume (dpt, clamped to the display)."""
        return self.plan.volume

    @property
    def front_dpt(self) -> float:
        """The front layer's position the plan assumes (dpt)."""
        return self.plan.front_dpt

    @property
    def back_dpt(self) -> float:
        """The back layer's position the plan assumes (dpt)."""
        return self.plan.back_dpt


@dataclass(frozen=True, eq=False)
class Patterns:
    """Attenuation patterns published by the worker.

    Attributes:
        job_id: the job they belong to.
        count: 1-based index of this publication within the job (the planner's
            :attr:`gazelayer.planner.Step.count`: the varifocal image or closed form shown first
            counts, so it is not the number of NTF iterations made, which is
            ``Step.ntf_iterations``).
        front: ``(C, h, w)`` front pattern in [0, 1], reference frame.
        back: ``(C, H, W)`` back pattern in [0, 1], reference frame.
        front_dpt, back_dpt: layer positions the decomposition assumed (dpt).
        mode: display mode.
        final: the decomposer has finished this job.
    """

    job_id: int
    count: int
    front: torch.Tensor
    back: torch.Tensor
    front_dpt: float
    back_dpt: float
    mode: Mode
    final: bool = False

    @property
    def iteration(self) -> int:
        """The former name of :attr:`count` (it never counted NTF iterations); kept as an alias
        for one release."""
        return self.count


Decomposer = Callable[[Job], Iterator[Patterns]]
"""``decomposer(job)`` yields :class:`Patterns` after each iteration."""


def _valid(p: Any) -> str:
    if not isinstance(p, Patterns):
        return f"decomposer yielded {type(p).__name__}, not Patterns"
    for name in ("front", "back"):
        t = getattr(p, name)
        if not isinstance(t, torch.Tensor) or t.ndim != 3:
            return f"{name} pattern must be a (C, H, W) tensor"
        if not bool(torch.isfinite(t).all()):
            return f"{name} pattern of job {p.job_id} step {p.count} is not finite"
    return ""


class DecompositionWorker:
    """Runs a :data:`Decomposer` on the newest job and publishes its intermediate patterns.

    Args:
        decomposer: the decomposition.
        threaded: run on a daemon thread (``True``) or only inside :meth:`step` (``False``).
        max_errors: how many error messages to keep (older ones are dropped; the count is kept).

    Attributes:
        finished: jobs whose decomposer ran to the end.
        superseded: jobs abandoned for a newer one.
        failed: jobs whose decomposer raised.
        rejected: published patterns refused (non-finite or malformed).
        errors: the latest error messages (bounded).
    """

    def __init__(self, decomposer: Decomposer, *, threaded: bool = True, max_errors: int = 20) -> None:
        if not callable(decomposer):
            raise ValueError("decomposer must be callable: job -> iterator of Patterns")
        self._decomposer = decomposer
        self.threaded = bool(threaded)
        self._jobs: queue.Queue[Job] = queue.Queue(maxsize=1)
        self._lock = threading.Lock()
        self._latest: Patterns | None = None
        self.finished = 0
        self.superseded = 0
        self.failed = 0
        self.rejected = 0
        self.errors: collections.deque[str] = collections.deque(maxlen=max_errors)
        self._stop = threading.Event()
        self._gen: Iterator[Patterns] | None = None
        self._job: Job | None = None
        self._thread: threading.Thread | None = None
        if self.threaded:
            self._thread = threading.Thread(target=self._run, name="gazelayer-decompose", daemon=True)
            self._thread.start()

    # -- shared ---------------------------------------------------------------------------
    def submit(self, job: Job) -> None:
        """Queue ``job``, replacing any job still waiting (bounded: one pending job)."""
        while True:
            try:
                self._jobs.put_nowait(job)
                return
            except queue.Full:
                try:
                    self._jobs.get_nowait()
                except queue.Empty:
                    pass

    def latest(self) -> Patterns | None:
        """The newest published patterns (``None`` before the first)."""
        with self._lock:
            return self._latest

    @property
    def current_job(self) -> Job | None:
        """The job being decomposed."""
        return self._job

    def _publish(self, p: Any) -> bool:
        why = _valid(p)
        if why:
            self.rejected += 1
            self.errors.append(why)
            return False
        with self._lock:
            self._latest = p
        return True

    def _fail(self, job: Job, exc: BaseException) -> None:
        self.failed += 1
        line = traceback.format_exception_only(type(exc), exc)[-1].strip()
        self.errors.append(f"job {job.job_id}: {line}")

    def _close_gen(self) -> None:
        if self._gen is not None:
            try:
                self._gen.close()  # type: ignore[attr-defined]
            except Exception as exc:
                self.errors.append(f"closing job: {exc}")
        self._gen = None

    def _start(self, job: Job) -> None:
        if self._gen is not None:
            self.superseded += 1
            self._close_gen()
        self._job = job
        try:
            self._gen = iter(self._decomposer(job))
        except Exception as exc:
            self._fail(job, exc)
            self._gen = None

    def _iterate(self) -> None:
        job = self._job
        try:
            p = next(self._gen)
        except StopIteration:
            self.finished += 1
            self._gen = None
            return
        except Exception as exc:
            self._fail(job, exc)
            self._close_gen()
            return
        self._publish(p)

    def _advance_once(self) -> bool:
        """Take up the newest pending job (superseding the current one), then run one iteration.
        Returns whether there was anything to do."""
        try:
            self._start(self._jobs.get_nowait())
        except queue.Empty:
            pass
        if self._gen is None:
            return False
        self._iterate()
        return True

    # -- stepped mode ---------------------------------------------------------------------
    def step(self, iterations: int = 1) -> int:
        """Run up to ``iterations`` iterations on the caller's thread (``threaded=False`` only);
        returns how many ran."""
        if self.threaded:
            raise RuntimeError("step() is for a worker made with threaded=False")
        done = 0
        for _ in range(iterations):
            if not self._advance_once():
                break
            done += 1
        return done

    # -- threaded mode --------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                if self._gen is None:
                    try:
                        self._start(self._jobs.get(timeout=0.05))
                    except queue.Empty:
                        continue
                self._advance_once()
            except Exception as exc:
                self.errors.append(f"worker: {exc}")
        self._close_gen()

    def close(self, timeout_s: float = 60.0) -> None:
        """Stop the thread (waits at most ``timeout_s`` for the current iteration)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        elif self._gen is not None:
            self._close_gen()
