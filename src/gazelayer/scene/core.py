"""The RGB-D scene and its colour encoding (paper Sec. 3.3; docs/design.md, "Conventions")."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
import torch

from gazelayer.checks import tensor_kind
from gazelayer.optics import prototype

__all__ = ["Scene", "srgb_to_linear", "linear_to_srgb", "prototype_fov_rad"]


# ----------------------------------------------------------------------------------------------
# colour encoding


def srgb_to_linear(x):
    """sRGB-encoded values in [0, 1] to linear intensity (IEC 61966-2-1). Tensors or arrays."""
    lib = torch if isinstance(x, torch.Tensor) else np
    return lib.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x):
    """Linear intensity in [0, 1] to sRGB encoding (for viewing / PNG files). Tensors or arrays."""
    lib = torch if isinstance(x, torch.Tensor) else np
    x = lib.clip(x, 0.0, 1.0)
    return lib.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


# ----------------------------------------------------------------------------------------------
# the scene


@dataclass(frozen=True)
class Scene:
    """An RGB-D scene (paper Sec. 3.3), validated on construction.

    Attributes:
        color: ``(3, H, W)`` float32 tensor, linear intensity in [0, 1].
        depth_dpt: ``(H, W)`` float32 tensor, depth in diopters (finite, >= 0; 0 = infinity), on
            the same device as ``color``. Depth is axial (``1 / z``), so a fronto-parallel plane has
            constant depth.
        fov_rad: field of view across the width ``W`` in radians (any real scalar, stored as a
            ``float``); pixels are square with pitch
            ``fov_rad / W``; pixel ``j`` is centred at ``((j + 0.5) / W - 0.5) * fov_rad``.
        name: a label for plots and file names.
    """

    color: torch.Tensor
    depth_dpt: torch.Tensor
    fov_rad: float
    name: str = "scene"

    def __post_init__(self) -> None:
        c, d = self.color, self.depth_dpt
        for name, x in (("color", c), ("depth_dpt", d)):
            if isinstance(x, torch.Tensor):
                tensor_kind(name, x)  # float16/bfloat16 and meta tensors refused by name
        if not isinstance(c, torch.Tensor) or c.dtype != torch.float32 or c.ndim != 3 or c.shape[0] != 3:
            raise ValueError(
                f"color must be a float32 tensor of shape (3, H, W), got "
                f"{getattr(c, 'dtype', type(c))} {tuple(getattr(c, 'shape', ()))}"
            )
        if not isinstance(d, torch.Tensor) or d.dtype != torch.float32 or d.shape != c.shape[1:]:
            raise ValueError(
                f"depth_dpt must be a float32 tensor of shape {tuple(c.shape[1:])} "
                f"(the colour's H, W), got {getattr(d, 'dtype', type(d))} "
                f"{tuple(getattr(d, 'shape', ()))}"
            )
        if d.device != c.device:
            raise ValueError(f"depth_dpt is on {d.device} but color on {c.device}")
        if c.shape[1] < 1 or c.shape[2] < 1:
            raise ValueError(f"color must have at least one pixel, got shape {tuple(c.shape)}")
        if not bool(torch.isfinite(c).all()) or bool((c < 0).any()) or bool((c > 1).any()):
            raise ValueError("color must be finite and within [0, 1]")
        if not bool(torch.isfinite(d).all()):
            raise ValueError("depth_dpt must be finite (0 dpt is infinity; NaN/inf are not depths)")
        if bool((d < 0).any()):
            raise ValueError(f"depth_dpt must be >= 0 dpt, got minimum {float(d.min())}")
        f = self.fov_rad
        if isinstance(f, torch.Tensor) and f.ndim == 0 and f.is_floating_point():
            f = f.item()
        if not (
            isinstance(f, numbers.Real) and not isinstance(f, bool) and math.isfinite(f) and 0 < f < math.pi
        ):
            raise ValueError(f"fov_rad must be a finite angle in (0, pi) rad, got {self.fov_rad!r}")
        object.__setattr__(self, "fov_rad", float(f))  # a NumPy or 0-d tensor scalar becomes a float
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a str, got {self.name!r}")

    @property
    def height(self) -> int:
        return int(self.color.shape[1])

    @property
    def width(self) -> int:
        return int(self.color.shape[2])

    @property
    def pitch_rad(self) -> float:
        """Angular size of one pixel in radians, ``fov_rad / W``."""
        return self.fov_rad / self.width

    @property
    def depth_range_dpt(self) -> tuple[float, float]:
        """``(far, near)``: the smallest and largest depth in dpt."""
        return float(self.depth_dpt.min()), float(self.depth_dpt.max())

    def to(self, device) -> Scene:
        """The same scene with its tensors on ``device``."""
        return Scene(self.color.to(device), self.depth_dpt.to(device), self.fov_rad, self.name)

    @property
    def half_field_rad(self) -> tuple[float, float]:
        """Half the field across and down, ``(x, y)`` in rad."""
        return self.fov_rad / 2, self.fov_rad * self.height / self.width / 2

    def pixel_at(self, gaze_rad: tuple[float, float]) -> tuple[int, int]:
        """``(row, col)`` of the pixel a ray at visual angle ``gaze_rad = (x, y)`` (rad; x right,
        y down, 0 at the centre) hits; a ray on the field's edge hits the edge pixel.

        Raises:
            ValueError: the ray lies outside the field (the message gives both in degrees).
        """
        x, y = (float(v) for v in gaze_rad)
        hx, hy = self.half_field_rad
        if not (abs(x) <= hx * (1 + 1e-9) and abs(y) <= hy * (1 + 1e-9)):
            raise ValueError(
                f"gaze ({math.degrees(x):.3g}, {math.degrees(y):.3g}) deg lies outside the field of "
                f"scene {self.name!r} (|x| <= {math.degrees(hx):.3g}, |y| <= {math.degrees(hy):.3g} deg)"
            )
        p = self.pitch_rad
        col = min(self.width - 1, max(0, math.floor(x / p + self.width / 2)))
        row = min(self.height - 1, max(0, math.floor(y / p + self.height / 2)))
        return row, col

    def depth_at(self, gaze_rad: tuple[float, float]) -> float:
        """Depth in dpt of the pixel :meth:`pixel_at` finds."""
        row, col = self.pixel_at(gaze_rad)
        return float(self.depth_dpt[row, col])

    def pixel_rad(self, row: int, col: int) -> tuple[float, float]:
        """Visual angle ``(x, y)`` in rad of the centre of pixel ``(row, col)``."""
        p = self.pitch_rad
        return ((col + 0.5) - self.width / 2) * p, ((row + 0.5) - self.height / 2) * p


def prototype_fov_rad(n_px: int) -> float:
    """The field in rad of ``n_px`` pixels at the prototype's back-panel pitch (46 deg / 1440 px)."""
    return n_px * prototype().back.pitch_rad
