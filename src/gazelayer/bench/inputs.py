"""The benchmark's inputs: deterministic scenes at the prototype's angular pitch, the geometry of
each mode's case, and a non-trivial calibration."""

from __future__ import annotations

import torch

from gazelayer import align, optics
from gazelayer.scene import Scene

__all__ = [
    "LAYERED_DPT",
    "PANEL_ALIGNED_DPT",
    "VARIFOCAL_DPT",
    "STACK_SPACING_DPT",
    "bench_scene",
    "bench_planes_scene",
    "bench_calibration",
]

#: near, far (dpt) of the layered case: half-width 0.15 dpt -> layered mode
LAYERED_DPT = (1.3, 1.0)
#: near, far (dpt) of the panel-aligned case: half-width 0.1 dpt -> panel-aligned mode
PANEL_ALIGNED_DPT = (1.2, 1.0)
#: the varifocal case's focus (dpt)
VARIFOCAL_DPT = 1.5
#: the layered stack's spacing (dpt)
STACK_SPACING_DPT = 0.1


def bench_scene(size: int, device=None) -> Scene:
    """The deterministic benchmark scene: ``size`` x ``size`` pixels at the prototype's back pitch,
    a seeded uniform-noise colour texture on a wall slanting from 0.8 dpt (left) to 1.6 dpt
    (right) with a square of side ``size / 4`` at 2.0 dpt in the middle."""
    if not (isinstance(size, int) and size >= 8):
        raise ValueError(f"size must be an int >= 8 pixels, got {size!r}")
    g = torch.Generator().manual_seed(1234)
    color = torch.rand(3, size, size, generator=g)
    depth = torch.linspace(0.8, 1.6, size)[None, :].repeat(size, 1)
    a, b = 3 * size // 8, 3 * size // 8 + max(1, size // 4)
    depth[a:b, a:b] = 2.0
    fov = optics.prototype().window(size).back.fov_rad
    return Scene(color.to(device), depth.to(device), fov, "bench")


def bench_planes_scene(size: int, device=None) -> Scene:
    """A genuinely layered benchmark scene (where no single plane is a good answer): the left
    half at 1.3 dpt and the right half at 1.0 dpt (the layered volume's ends), textured with
    seeded noise at the front panel's resolution (upsampled x2, so that the front can show it
    sharp), at the prototype's back pitch."""
    if not (isinstance(size, int) and size >= 8):
        raise ValueError(f"size must be an int >= 8 pixels, got {size!r}")
    g = torch.Generator().manual_seed(4321)
    low = torch.rand(1, 3, size // 2, size // 2, generator=g)
    color = torch.nn.functional.interpolate(low, size=(size, size), mode="bilinear", align_corners=False)[0]
    depth = torch.full((size, size), LAYERED_DPT[1])
    depth[:, : size // 2] = LAYERED_DPT[0]
    fov = optics.prototype().window(size).back.fov_rad
    return Scene(color.clamp(0, 1).to(device), depth.to(device), fov, "bench-planes")


def bench_calibration() -> align.Calibration:
    """A non-trivial calibration: magnification changing with position, a small rotation, a back
    layer slightly shifted, and lateral chromatic aberration (per-channel radial distortion)."""
    dist = tuple((0.02 + 0.002 * c, -0.005, 0.0, 0.0, 0.0) for c in range(align.N_CHANNELS))
    front = align.LayerCalibration(
        1.0, ((1.0, 0.01), (1.0, 0.01)), ((0.0,), (0.0,)), 0.002, 0.0, distortion=dist
    )
    back = align.LayerCalibration(
        1.0,
        ((1.0, -0.02), (1.0, -0.02)),
        ((0.003,), (-0.002,)),
        -0.001,
        0.0,
        ((1.0, 0.0, 0.004), (0.0, 1.0, -0.003)),
        dist,
    )
    return align.Calibration(front, back)
