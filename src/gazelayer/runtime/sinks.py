"""Where presented panel images go: memory, PNG frames, a video file."""

from __future__ import annotations

import collections
import os
import pathlib
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import torch

from gazelayer import atomic
from gazelayer.focus import Mode

__all__ = ["PresentedFrame", "Sink", "MemorySink", "PngSink", "VideoSink", "video_frame_size", "to_uint8"]


@dataclass(frozen=True, eq=False)
class PresentedFrame:
    """One presented frame (one refresh of the front panel).

    Attributes:
        index: frame number from 0.
        time_s: vsync time on the runtime clock (s).
        front, back: the panel images, ``(3, h, w)`` and ``(3, H, W)`` float32 in [0, 1], as
            warped for the panels' current positions.
        front_dpt, back_dpt: the panels' positions used for the warp (dpt).
        mode: the mode of the shown patterns.
        job_id, iteration: which decomposition and which of its published steps they come from
            (:attr:`gazelayer.runtime.worker.Patterns.count`; -1, 0: none yet).
        stale: the frame repeats the last good frame (the new one failed or was not finite).
    """

    index: int
    time_s: float
    front: torch.Tensor
    back: torch.Tensor
    front_dpt: float
    back_dpt: float
    mode: Mode
    job_id: int
    iteration: int
    stale: bool = False


@runtime_checkable
class Sink(Protocol):
    """Receives every presented frame."""

    def write(self, frame: PresentedFrame) -> None: ...

    def close(self) -> None: ...


def to_uint8(image: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` float in [0, 1] -> ``(H, W, 3)`` uint8 BGR (OpenCV order), rounded."""
    if image.ndim != 3 or image.shape[0] != 3:
        raise ValueError(f"image must be (3, H, W), got {tuple(image.shape)}")
    a = (image.detach().clamp(0, 1) * 255 + 0.5).to(torch.uint8).permute(1, 2, 0).cpu().numpy()
    return np.ascontiguousarray(a[..., ::-1])


class MemorySink:
    """Keeps the last ``maxlen`` frames in memory (bounded)."""

    def __init__(self, maxlen: int = 64) -> None:
        if not (isinstance(maxlen, int) and maxlen > 0):
            raise ValueError(f"maxlen must be a positive int, got {maxlen!r}")
        self.frames: collections.deque[PresentedFrame] = collections.deque(maxlen=maxlen)
        self.count = 0

    def write(self, frame: PresentedFrame) -> None:
        self.frames.append(frame)
        self.count += 1

    def close(self) -> None:
        pass


class PngSink:
    """Writes ``front_NNNNNN.png`` and ``back_NNNNNN.png`` (8-bit sRGB-agnostic: the panel
    values as they are) into ``directory`` every ``every``-th frame, each atomically (a
    temporary file renamed: a killed run leaves no half-written frame).

    The folder is created and checked writable when the sink is made (an ``OSError`` then), so
    that a run fails before it starts rather than on its first frame."""

    def __init__(self, directory: str | os.PathLike, every: int = 1) -> None:
        if not (isinstance(every, int) and every > 0):
            raise ValueError(f"every must be a positive int, got {every!r}")
        self.directory = pathlib.Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        atomic.probe_folder(self.directory)
        self.every = every
        self.written = 0

    def write(self, frame: PresentedFrame) -> None:
        import cv2

        if frame.index % self.every:
            return
        for name, img in (("front", frame.front), ("back", frame.back)):
            path = self.directory / f"{name}_{frame.index:06d}.png"
            with atomic.replacing(path) as tmp:
                if not cv2.imwrite(str(tmp), to_uint8(img)):
                    raise OSError(f"could not write {path}")
        self.written += 1

    def close(self) -> None:
        pass


def video_frame_size(back_hw: tuple[int, int]) -> tuple[int, int]:
    """``(width, height)`` of :class:`VideoSink`'s frames for a back panel of ``back_hw = (H, W)``
    pixels: the front, scaled to the back's size, beside the back."""
    h, w = (int(v) for v in back_hw)
    return 2 * w, h


class VideoSink:
    """Writes frames to a video file with OpenCV's ``VideoWriter``: the front panel (scaled up,
    nearest neighbour, to the back's size) and the back panel side by side.

    The video is written under a temporary name next to ``path`` (``.NAME.XXXX.tmp.SUFFIX``) and
    renamed onto ``path`` by :meth:`close`, once the container is finalised: a run killed
    before that leaves no truncated, unplayable file under the final name.

    Args:
        path: output file (``.mp4`` uses the ``mp4v`` codec, ``.avi`` ``MJPG``); not a device.
        fps: frame rate of the file (the front panel's refresh rate).
        frame_size: ``(width, height)`` of every frame (:func:`video_frame_size`); given, the
            writer is opened at once and a file OpenCV cannot write fails here (``OSError``),
            before the run; ``None``: opened at the first frame.
    """

    def __init__(
        self, path: str | os.PathLike, fps: float = 60.0, frame_size: tuple[int, int] | None = None
    ) -> None:
        if not (isinstance(fps, (int, float)) and fps > 0 and fps < 1e6):
            raise ValueError(f"fps must be a number in (0, 1e6), got {fps!r}")
        self.path = pathlib.Path(path)
        if self.path.is_dir() or atomic.is_special(self.path):
            raise ValueError(f"path must be a regular file, got {str(self.path)!r}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps)
        self._writer = None
        self._tmp: pathlib.Path | None = None
        self._size: tuple[int, int] | None = None
        self.written = 0
        if frame_size is not None:
            self._open(tuple(int(v) for v in frame_size))

    def _open(self, size: tuple[int, int]) -> None:
        import cv2

        self._tmp = atomic.temp_path(self.path)
        fourcc = cv2.VideoWriter_fourcc(*("MJPG" if self.path.suffix.lower() == ".avi" else "mp4v"))
        self._size = size
        self._writer = cv2.VideoWriter(str(self._tmp), fourcc, self.fps, size)
        if not self._writer.isOpened():
            self._writer = None
            self._tmp.unlink(missing_ok=True)
            self._tmp = None
            raise OSError(f"OpenCV cannot write a video to {str(self.path)!r} (use a .mp4 or .avi file name)")

    def write(self, frame: PresentedFrame) -> None:
        import cv2

        back = to_uint8(frame.back)
        h, w = back.shape[:2]
        front = cv2.resize(to_uint8(frame.front), (w, h), interpolation=cv2.INTER_NEAREST)
        img = np.ascontiguousarray(np.concatenate([front, back], axis=1))
        if self._writer is None:
            if self._size is not None:
                raise RuntimeError("the video sink is closed")
            self._open((img.shape[1], img.shape[0]))
        if (img.shape[1], img.shape[0]) != self._size:
            raise ValueError(f"frame size changed from {self._size} to {(img.shape[1], img.shape[0])}")
        self._writer.write(img)
        self.written += 1

    def close(self) -> None:
        """Finalise the file and rename it onto ``path`` (a video of no frames is removed)."""
        if self._writer is None:
            return
        self._writer.release()
        self._writer = None
        tmp, self._tmp = self._tmp, None
        if self.written:
            os.replace(tmp, self.path)
        else:
            tmp.unlink(missing_ok=True)
