"""The user's own RGB-D files: colour and depth images, read with OpenCV and NumPy, with errors
that name the file (paper Sec. 3.3 input)."""

from __future__ import annotations

import enum
import os
import pathlib
from dataclasses import dataclass

import numpy as np
import torch

from gazelayer.scene.core import Scene, prototype_fov_rad, srgb_to_linear

__all__ = [
    "DepthUnit",
    "DepthFile",
    "ACCEPTED_DEPTH",
    "MAX_IMAGE_PX",
    "load_rgbd",
    "load_depth",
    "read_rgbd",
    "read_depth",
]

ACCEPTED_DEPTH = (
    "accepted depth files: .npy arrays (diopters; or metres / millimetres with the depth unit), "
    "16-bit PNG/TIFF (millimetres, 0 = no depth; or another depth unit), floating-point "
    "TIFF/EXR/PFM (diopters; or another depth unit)"
)
"""What the depth loader reads, and the unit it assumes for each (every message that refuses a
depth file ends with it)."""

MAX_IMAGE_PX = 8192
"""The largest side (pixels) of a user's colour or depth image: 8192 px is 5.7 times the
prototype's 1440-px panel; larger files are refused before they are decoded."""


# ----------------------------------------------------------------------------------------------
# the user's files


class DepthUnit(enum.Enum):
    """Unit of the values of a depth file."""

    DIOPTERS = "dpt"
    METRES = "m"
    MILLIMETRES = "mm"

    @property
    def words(self) -> str:
        return {"dpt": "diopters", "m": "metres", "mm": "millimetres"}[self.value]


@dataclass(frozen=True, eq=False)
class DepthFile:
    """A depth map read from the user's file, with how it was read (:func:`read_depth`).

    Attributes:
        depth_dpt: ``(H, W)`` float32 tensor in dpt.
        path: the file.
        kind: what the file holds (``".npy array"``, ``"16-bit image"``, ``"floating-point image"``).
        unit: the unit its values were read in.
        assumed: whether ``unit`` is the file kind's default (no unit was given).
    """

    depth_dpt: torch.Tensor
    path: pathlib.Path
    kind: str
    unit: DepthUnit
    assumed: bool

    def how(self) -> str:
        """How the values were read, e.g. ``16-bit image read as millimetres (the default for
        16-bit images)``."""
        why = f" (the default for {self.kind}s)" if self.assumed else " (as given)"
        return f"{self.kind} read as {self.unit.words}{why}"

    def note(self) -> str:
        """One line saying the unit the values were read in, e.g. ``depth file 'd.png': 16-bit
        image read as millimetres (the default for 16-bit images), 0.5-2.1 dpt``."""
        far, near = (float(v) for v in torch.aminmax(self.depth_dpt))
        return f"depth file {str(self.path)!r}: {self.how()}, {far:.3g}-{near:.3g} dpt"


def _imread(path: pathlib.Path, role: str) -> np.ndarray:
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # must precede OpenCV's first EXR read
    import cv2

    if not path.exists():
        raise FileNotFoundError(f"{role} file {str(path)!r} does not exist")
    if not path.is_file():
        raise ValueError(f"{role} file {str(path)!r} is not a file")
    hw = _header_size(path)
    if hw is not None:
        _check_size(hw, path, role)  # before decoding: a 30000^2 PNG is a few KB on disk
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if (
        img is None
        and path.suffix.lower() == ".exr"
        and "OpenEXR: NO" in " ".join(cv2.getBuildInformation().split())
    ):
        raise ValueError(
            f"{role} file {str(path)!r}: this OpenCV build has no OpenEXR support; "
            "convert the file to 16-bit PNG/TIFF or .npy"
        )
    if img is None:
        raise ValueError(f"{role} file {str(path)!r} could not be read as an image")
    _check_size(img.shape[:2], path, role)
    return img


def _header_size(path: pathlib.Path) -> tuple[int, int] | None:
    """``(height, width)`` from a PNG's header (its first 24 bytes), else ``None`` (unknown)."""
    with open(path, "rb") as f:
        head = f.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":
        return int.from_bytes(head[20:24], "big"), int.from_bytes(head[16:20], "big")
    return None


def _check_size(hw, path: pathlib.Path, role: str) -> None:
    h, w = (int(v) for v in hw)
    if max(h, w) > MAX_IMAGE_PX:
        raise ValueError(
            f"{role} file {str(path)!r} is {w}x{h} px; at most {MAX_IMAGE_PX} px a side is accepted "
            "(scale it down first)"
        )


def _load_color(path: pathlib.Path) -> np.ndarray:
    img = _imread(path, "colour")
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[2] not in (1, 3, 4):
        raise ValueError(f"colour file {str(path)!r} has {img.shape[2]} channels; need 1, 3 or 4")
    if img.shape[2] >= 3:
        img = img[..., 2::-1]  # OpenCV's BGR(A) -> RGB
    img = np.repeat(img, 3, axis=2) if img.shape[2] == 1 else img
    if img.dtype == np.uint8:
        rgb = srgb_to_linear(img.astype(np.float32) / 255.0)
    elif img.dtype == np.uint16:
        rgb = srgb_to_linear(img.astype(np.float32) / 65535.0)
    elif img.dtype in (np.float32, np.float64):  # EXR/PFM: linear already
        rgb = img.astype(np.float32)
        if not np.isfinite(rgb).all() or rgb.min() < 0 or rgb.max() > 1:
            raise ValueError(
                f"colour file {str(path)!r}: floating-point colour must be finite and "
                f"in [0, 1] (linear), got [{np.nanmin(rgb)}, {np.nanmax(rgb)}]"
            )
    else:
        raise ValueError(f"colour file {str(path)!r} has unsupported sample type {img.dtype}")
    return np.ascontiguousarray(rgb.transpose(2, 0, 1))


def _load_depth(path: pathlib.Path, unit: DepthUnit | None) -> tuple[np.ndarray, str, DepthUnit]:
    """``(depth in dpt, the file's kind, the unit its values were read in)``."""
    if path.suffix.lower() == ".npy":
        if not path.exists():
            raise FileNotFoundError(f"depth file {str(path)!r} does not exist")
        if not path.is_file():
            raise ValueError(f"depth file {str(path)!r} is not a file")
        try:
            raw = np.load(path, allow_pickle=False, mmap_mode="r")
        except (OSError, ValueError, EOFError) as exc:  # EOFError: an empty or truncated file
            raise ValueError(
                f"depth file {str(path)!r} could not be read: {exc or type(exc).__name__}"
            ) from None
        if raw.ndim == 2:
            _check_size(raw.shape, path, "depth")
        raw = np.asarray(raw)
        kind, default = ".npy array", DepthUnit.DIOPTERS
    else:
        raw = _imread(path, "depth")
        if raw.dtype == np.uint8:
            raise ValueError(
                f"depth file {str(path)!r} is an 8-bit image (256 levels: too few for depth, and no "
                f"unit); {ACCEPTED_DEPTH}"
            )
        if raw.dtype == np.uint16:
            kind, default = "16-bit image", DepthUnit.MILLIMETRES
        else:
            kind, default = "floating-point image", DepthUnit.DIOPTERS
        if raw.ndim == 3:
            if not np.array_equal(raw[..., :1].repeat(raw.shape[2], 2), raw):
                raise ValueError(f"depth file {str(path)!r} has {raw.shape[2]} different channels; need one")
            raw = raw[..., 0]
    unit = default if unit is None else unit
    if raw.ndim != 2 or raw.dtype.kind not in "fiu":
        raise ValueError(
            f"depth file {str(path)!r} must hold a 2-D numeric array, got {raw.dtype} {raw.shape}; "
            f"{ACCEPTED_DEPTH}"
        )
    if raw.dtype in (np.uint8, np.int8):
        raise ValueError(f"depth file {str(path)!r} holds 8-bit values (256 levels); {ACCEPTED_DEPTH}")
    z = raw.astype(np.float64)
    if np.isnan(z).any():
        raise ValueError(f"depth file {str(path)!r} contains NaN")
    if unit is DepthUnit.DIOPTERS:
        if np.isinf(z).any():
            raise ValueError(
                f"depth file {str(path)!r}: diopters must be finite (0 = infinity), got "
                f"{int(np.isinf(z).sum())} infinite value(s); read as {unit.words}"
            )
        if (z < 0).any():
            raise ValueError(
                f"depth file {str(path)!r}: diopters must be >= 0 (0 = infinity), got minimum "
                f"{z.min():.6g}; read as {unit.words}"
            )
        return z.astype(np.float32), kind, unit
    if (z <= 0).any():
        raise ValueError(
            f"depth file {str(path)!r}: metric depth must be > 0, got minimum {z.min():.6g} "
            f"{unit.value} (zero often marks missing depth; fill it first)"
        )
    metres = z / 1000.0 if unit is DepthUnit.MILLIMETRES else z
    return (1.0 / metres).astype(np.float32), kind, unit  # +inf metres -> 0 dpt


def read_depth(depth_path, depth_unit: DepthUnit | None = None, *, device=None) -> DepthFile:
    """:func:`load_depth` with how the file was read: a :class:`DepthFile` (its :meth:`~DepthFile.note`
    says which unit was assumed)."""
    if depth_unit is not None and not isinstance(depth_unit, DepthUnit):
        raise ValueError(f"depth_unit must be a DepthUnit or None, got {depth_unit!r}")
    path = pathlib.Path(depth_path)
    z, kind, unit = _load_depth(path, depth_unit)
    return DepthFile(torch.from_numpy(z).to(device or "cpu"), path, kind, unit, depth_unit is None)


def load_depth(depth_path, depth_unit: DepthUnit | None = None, *, device=None) -> torch.Tensor:
    """A depth map from the user's file, ``(H, W)`` float32 in dpt (the depth half of
    :func:`load_rgbd`, with its conventions and messages).

    Args:
        depth_path: ``.npy`` array ``(H, W)``, a 16-bit PNG/TIFF, or a floating-point EXR/TIFF/PFM
            (8-bit images are refused: too few levels).
        depth_unit: unit of the values; ``None``: millimetres for 16-bit images, diopters for
            ``.npy`` and floating-point images (:func:`read_depth` also says which was used).
        device: torch device of the tensor.

    Raises:
        ValueError: naming the file (unreadable, an 8-bit image, larger than
            :data:`MAX_IMAGE_PX` a side, NaN, inf or negative diopters, zero or negative metric
            depth).
        FileNotFoundError: for a missing file.
    """
    return read_depth(depth_path, depth_unit, device=device).depth_dpt


def load_rgbd(
    color_path,
    depth_path,
    depth_unit: DepthUnit | None = None,
    fov_rad: float | None = None,
    name: str | None = None,
    *,
    device=None,
) -> Scene:
    """A :class:`Scene` from the user's colour and depth files (Sec. 3.3 input).

    Args:
        color_path: PNG/JPEG/TIFF (8 or 16 bit, sRGB-encoded, decoded to linear) or EXR/PFM
            (floating point, taken as linear, must lie in [0, 1]); grey images are replicated,
            alpha is dropped. Read with OpenCV (EXR support enabled).
        depth_path: ``.npy`` array ``(H, W)``, a 16-bit PNG, or a floating-point EXR/TIFF/PFM
            (see :func:`load_depth`).
        depth_unit: unit of the depth values. ``None``: the file's own convention, millimetres
            for 16-bit PNG/TIFF, diopters for ``.npy`` and floating-point images. Diopters must be
            >= 0 (0 = infinity); metric depth must be > 0 (``inf`` m is infinity).
        fov_rad: field across the width in rad; default ``W`` times the prototype's back-panel
            pitch (docs/design.md).
        name: the scene's name; default the colour file's stem.
        device: torch device of the tensors.

    Raises:
        ValueError: naming the file: unreadable, mismatched sizes, larger than
            :data:`MAX_IMAGE_PX` a side, an 8-bit depth image, NaN, negative or zero metric depth,
            out-of-range colour.
        FileNotFoundError: for a missing file.
    """
    return read_rgbd(color_path, depth_path, depth_unit, fov_rad, name, device=device)[0]


def read_rgbd(
    color_path,
    depth_path,
    depth_unit: DepthUnit | None = None,
    fov_rad: float | None = None,
    name: str | None = None,
    *,
    device=None,
) -> tuple[Scene, DepthFile]:
    """:func:`load_rgbd`, with how the depth file was read: ``(scene, DepthFile)``."""
    cpath = pathlib.Path(color_path)
    color = _load_color(cpath)
    depth = read_depth(depth_path, depth_unit)
    dpath, z = depth.path, depth.depth_dpt
    if tuple(z.shape) != color.shape[1:]:
        raise ValueError(
            f"depth file {str(dpath)!r} is {z.shape[1]}x{z.shape[0]} px but colour "
            f"file {str(cpath)!r} is {color.shape[2]}x{color.shape[1]} px"
        )
    fov = prototype_fov_rad(color.shape[2]) if fov_rad is None else fov_rad
    dev = device or "cpu"
    sc = Scene(torch.from_numpy(color).to(dev), z.to(dev), fov, cpath.stem if name is None else name)
    return sc, depth
