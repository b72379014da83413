"""The displayed checkerboard and its detection in camera images (Sec. 3.7).

The board is drawn on the panel's own pixel grid with squares of an integer number of pixels, so
its inner corners lie exactly on pixel boundaries and are known in the normalised panel frame of
:mod:`gazelayer.align`. Corners are found per colour channel (the channels differ by the lens's
lateral chromatic aberration) with OpenCV's ``findChessboardCornersSB`` and returned in a fixed
order that matches :meth:`Board.corners`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Board", "BoardNotFoundError", "detect_corners"]


class BoardNotFoundError(ValueError):
    """The checkerboard was not found in a camera image."""


@dataclass(frozen=True)
class Board:
    """A checkerboard of ``cols x rows`` squares filling ``fill`` of the panel's width.

    ``cols`` and ``rows`` should differ in parity (one odd, one even) so that the board has no
    180-degree symmetry. Inner corners: ``(cols - 1) x (rows - 1)``.
    """

    cols: int = 14
    rows: int = 13
    fill: float = 0.94

    def __post_init__(self) -> None:
        if not (
            isinstance(self.cols, int) and isinstance(self.rows, int) and self.cols >= 3 and self.rows >= 3
        ):
            raise ValueError(f"cols and rows must be ints >= 3, got {self.cols!r}, {self.rows!r}")
        if self.cols == self.rows:
            raise ValueError("cols and rows must differ (a square board's orientation is ambiguous)")
        if not (0 < self.fill <= 1):
            raise ValueError(f"fill must lie in (0, 1], got {self.fill!r}")

    @property
    def pattern_size(self) -> tuple[int, int]:
        """Inner corners per row and per column, OpenCV's ``patternSize``."""
        return self.cols - 1, self.rows - 1

    def square_px(self, n_px: int) -> int:
        """Side of one square in panel pixels for a panel ``n_px`` pixels across."""
        sq = int(self.fill * n_px) // self.cols
        if sq < 4:
            raise ValueError(f"a {n_px}-pixel panel is too small for a {self.cols}x{self.rows} board")
        return sq

    def _origin_px(self, n_px: int) -> tuple[int, int]:
        sq = self.square_px(n_px)
        return (n_px - sq * self.cols) // 2, (n_px - sq * self.rows) // 2

    def image(self, n_px: int) -> np.ndarray:
        """The panel image ``(n_px, n_px)`` float32: black and white squares on a white panel."""
        sq = self.square_px(n_px)
        x0, y0 = self._origin_px(n_px)
        img = np.ones((n_px, n_px), dtype=np.float32)
        yy, xx = np.mgrid[0 : sq * self.rows, 0 : sq * self.cols]
        img[y0 : y0 + sq * self.rows, x0 : x0 + sq * self.cols] = ((yy // sq + xx // sq) % 2).astype(
            np.float32
        )
        return img

    def corners(self, n_px: int) -> np.ndarray:
        """Inner corners ``(N, 2)`` in the normalised panel frame, row by row from the top left."""
        sq = self.square_px(n_px)
        x0, y0 = self._origin_px(n_px)
        cx, cy = self.pattern_size
        jx = x0 + sq * (1 + np.arange(cx))  # pixel boundaries
        jy = y0 + sq * (1 + np.arange(cy))
        gy, gx = np.meshgrid(jy, jx, indexing="ij")
        return np.stack([2.0 * gx / n_px - 1.0, 2.0 * gy / n_px - 1.0], axis=-1).reshape(-1, 2)


def detect_corners(image: np.ndarray, board: Board, where: str) -> np.ndarray:
    """Corners ``(C, N, 2)`` (camera pixels, x and y) of ``board`` in each channel of ``image``
    (``(H, W)`` or ``(H, W, C)``, uint8 or float in [0, 1]), ordered like :meth:`Board.corners`.

    ``where`` names the capture (e.g. ``"front panel at 2.50 dpt"``) in the error raised when the
    board is not found in a channel. The image must show the panel upright and unmirrored.
    """
    import cv2

    img = np.asarray(image)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3:
        raise ValueError(f"camera image for {where} must be (H, W) or (H, W, C), got {np.shape(image)}")
    if img.dtype != np.uint8:
        if not np.isfinite(img).all():
            raise ValueError(f"camera image for {where} contains NaN or inf")
        img = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    cols, rows = board.pattern_size
    out = []
    for c in range(img.shape[2]):
        chan = np.ascontiguousarray(img[..., c])
        found, pts = cv2.findChessboardCornersSB(chan, (cols, rows), flags=cv2.CALIB_CB_ACCURACY)
        if not found or pts is None:
            raise BoardNotFoundError(
                f"checkerboard ({cols}x{rows} inner corners) not found in channel {c} "
                f"of the camera image of the {where}"
            )
        # OpenCV 4.x returns (N, 1, 2), 5.x may return (N, 2): normalise
        pts = np.asarray(pts, dtype=np.float64).reshape(rows, cols, 2)
        if pts[0, -1, 0] < pts[0, 0, 0]:
            pts = pts[:, ::-1]
        if pts[-1, 0, 1] < pts[0, 0, 1]:
            pts = pts[::-1]
        row_dir = pts[0, -1] - pts[0, 0]
        if abs(row_dir[1]) > abs(row_dir[0]):
            raise BoardNotFoundError(
                f"checkerboard in channel {c} of the {where} is rotated by about 90 deg; "
                "the camera must see the panel upright"
            )
        out.append(pts.reshape(-1, 2))
    return np.stack(out)
