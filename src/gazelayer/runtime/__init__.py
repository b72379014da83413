"""The runtime that drives a headset (paper Fig. 2, Sec. 3.4, 3.6, 4): gaze in -> focus interval
-> view volume and mode -> drive targets; a decomposition worker decoupled from presentation;
a presenter that aligns the newest patterns for the panels' current positions at every refresh.

* :mod:`~gazelayer.runtime.loop`: :class:`Runtime`, :class:`RuntimeConfig`;
* :mod:`~gazelayer.runtime.worker`: :class:`Job`, :class:`Patterns`, :class:`DecompositionWorker`;
* :mod:`~gazelayer.runtime.pipeline`: :func:`make_decomposer` (the frame planner's steps, published);
* :mod:`~gazelayer.runtime.sinks`: :class:`MemorySink`, :class:`PngSink`, :class:`VideoSink`.
"""

from gazelayer.runtime.loop import Runtime, RuntimeConfig
from gazelayer.runtime.pipeline import make_decomposer
from gazelayer.runtime.sinks import MemorySink, PngSink, PresentedFrame, Sink, VideoSink, video_frame_size
from gazelayer.runtime.worker import Decomposer, DecompositionWorker, Job, Patterns

__all__ = [
    "Runtime",
    "RuntimeConfig",
    "make_decomposer",
    "MemorySink",
    "PngSink",
    "PresentedFrame",
    "Sink",
    "VideoSink",
    "video_frame_size",
    "Decomposer",
    "DecompositionWorker",
    "Job",
    "Patterns",
]
