"""The user's own RGB-D files: colour and depth images, read with OpenCV and NumPy, with errors
that name the file (paper Sec. 3.3 input)."""

from __future__ import annotations

import enum
import os
import pathlib

import numpy as np
import torch

from gazelayer.scene.core import Scene, prototype_fov_rad, srgb_to_linear

__all__ = ["DepthUnit", "load_rgbd", "load_depth"]


# ----------------------------------------------------------------------------------------------
# the user's files


class DepthUnit(enum.Enum):
    """Unit of the values of a depth file."""

    DIOPTERS = "dpt"
    METRES = "m"
    MILLIMETRES = "mm"


def _imread(path: pathlib.Path, role: str) -> np.ndarray:
    os.environ.setdefault("OPENCV_IO_ENABLE_OPENEXR", "1")  # must precede OpenCV's first EXR read
    import cv2

    if not path.is_file():
        raise FileNotFoundError(f"{role} file {str(path)!r} does not exist")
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
    return img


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


def _load_depth(path: pathlib.Path, unit: DepthUnit | None) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        if not path.is_file():
            raise FileNotFoundError(f"depth file {str(path)!r} does not exist")
        try:
            raw = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ValueError(f"depth file {str(path)!r} could not be read: {exc}") from None
        default = DepthUnit.DIOPTERS
    else:
        raw = _imread(path, "depth")
        if raw.dtype == np.uint8:
            raise ValueError(
                f"depth file {str(path)!r} is an 8-bit image (256 levels); use a 16-bit PNG in mm, "
                "a floating-point TIFF/EXR or a .npy array"
            )
        default = DepthUnit.MILLIMETRES if raw.dtype == np.uint16 else DepthUnit.DIOPTERS
        if raw.ndim == 3:
            if not np.array_equal(raw[..., :1].repeat(raw.shape[2], 2), raw):
                raise ValueError(f"depth file {str(path)!r} has {raw.shape[2]} different channels; need one")
            raw = raw[..., 0]
    unit = default if unit is None else unit
    if raw.ndim != 2 or raw.dtype.kind not in "fiu":
        raise ValueError(
            f"depth file {str(path)!r} must hold a 2-D numeric array, got {raw.dtype} {raw.shape}"
        )
    z = raw.astype(np.float64)
    if np.isnan(z).any():
        raise ValueError(f"depth file {str(path)!r} contains NaN")
    if unit is DepthUnit.DIOPTERS:
        if np.isinf(z).any() or (z < 0).any():
            raise ValueError(
                f"depth file {str(path)!r}: diopters must be finite and >= 0 "
                f"(0 = infinity), got minimum {z.min()}"
            )
        return z.astype(np.float32)
    if (z <= 0).any():
        raise ValueError(
            f"depth file {str(path)!r}: metric depth must be > 0, got minimum {z.min()} "
            f"{unit.value} (zero often marks missing depth; fill it first)"
        )
    metres = z / 1000.0 if unit is DepthUnit.MILLIMETRES else z
    return (1.0 / metres).astype(np.float32)  # +inf metres -> 0 dpt


def load_depth(depth_path, depth_unit: DepthUnit | None = None, *, device=None) -> torch.Tensor:
    """A depth map from the user's file, ``(H, W)`` float32 in dpt (the depth half of
    :func:`load_rgbd`, with its conventions and messages).

    Args:
        depth_path: ``.npy`` array ``(H, W)``, a 16-bit PNG/TIFF, or a floating-point EXR/TIFF/PFM
            (8-bit images are refused: too few levels).
        depth_unit: unit of the values; ``None``: millimetres for 16-bit images, diopters for
            ``.npy`` and floating-point images.
        device: torch device of the tensor.

    Raises:
        ValueError naming the file (unreadable, NaN, negative diopters, zero or negative metric
        depth); FileNotFoundError for a missing file.
    """
    if depth_unit is not None and not isinstance(depth_unit, DepthUnit):
        raise ValueError(f"depth_unit must be a DepthUnit or None, got {depth_unit!r}")
    return torch.from_numpy(_load_depth(pathlib.Path(depth_path), depth_unit)).to(device or "cpu")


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
        ValueError naming the file: unreadable, mismatched sizes, NaN, negative or zero metric
        depth, out-of-range colour. FileNotFoundError for a missing file.
    """
    if depth_unit is not None and not isinstance(depth_unit, DepthUnit):
        raise ValueError(f"depth_unit must be a DepthUnit or None, got {depth_unit!r}")
    cpath, dpath = pathlib.Path(color_path), pathlib.Path(depth_path)
    color = _load_color(cpath)
    depth = _load_depth(dpath, depth_unit)
    if depth.shape != color.shape[1:]:
        raise ValueError(
            f"depth file {str(dpath)!r} is {depth.shape[1]}x{depth.shape[0]} px but colour "
            f"file {str(cpath)!r} is {color.shape[2]}x{color.shape[1]} px"
        )
    fov = prototype_fov_rad(color.shape[2]) if fov_rad is None else fov_rad
    dev = device or "cpu"
    return Scene(
        torch.from_numpy(color).to(dev),
        torch.from_numpy(depth).to(dev),
        fov,
        cpath.stem if name is None else name,
    )
