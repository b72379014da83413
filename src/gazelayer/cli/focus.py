"""``gazelayer focus``: the focus interval, view volume and mode for one eye-tracker reading
(paper Sec. 3.1-3.2)."""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

__all__ = ["register", "EXAMPLES", "example_depth_dpt", "read_depth_dpt"]

# Built-in depth maps: EXAMPLE_PX^2 pixels at the prototype's angular pitch (46 deg / 1440 px),
# i.e. a field of about 8.2 deg around the view axis.
EXAMPLE_PX = 256
PROTOTYPE_FOV_DEG = 46.0
EXAMPLE_FOV_DEG = PROTOTYPE_FOV_DEG / 1440 * EXAMPLE_PX

EXAMPLES = {
    "wall": "a flat wall at 2 dpt",
    "two-planes": "left half at 1 dpt, right half at 3 dpt (the edge runs through the field centre)",
    "ramp": "a slanted floor from 0.25 dpt (top row) to 4 dpt (bottom row)",
}


def example_depth_dpt(name: str):
    """The built-in depth map ``name`` (see :data:`EXAMPLES`), ``(256, 256)`` float32 in dpt."""
    import torch

    n = EXAMPLE_PX
    if name == "wall":
        return torch.full((n, n), 2.0)
    if name == "two-planes":
        depth = torch.full((n, n), 1.0)
        depth[:, n // 2 :] = 3.0
        return depth
    if name == "ramp":
        rows = torch.linspace(0.25, 4.0, n)
        return rows[:, None].expand(n, n).contiguous()
    raise ValueError(f"--example must be one of {', '.join(EXAMPLES)}, got {name!r}")


def read_depth_dpt(path: str | pathlib.Path):
    """Read a depth map: ``.npy`` holding a 2-D array in dpt, or a single-channel 16-bit PNG in
    millimetres (converted to ``1000 / mm`` dpt; 0 mm, "no surface", reads as 0 dpt = infinity).
    Returns a float32 ``(H, W)`` tensor in dpt."""
    import numpy as np
    import torch

    path = pathlib.Path(path)
    if not path.is_file():
        raise ValueError(f"--depth: no such file: {path}")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            array = np.load(path, allow_pickle=False)
        except (ValueError, OSError) as exc:
            raise ValueError(f"--depth: cannot read {path} as .npy: {exc}") from None
        if array.dtype.kind not in "fiu":
            raise ValueError(f"--depth: {path} must hold real numbers (dpt), got dtype {array.dtype}")
        if array.ndim != 2:
            raise ValueError(f"--depth: {path} must hold a 2-D (H, W) depth map, got shape {array.shape}")
        return torch.from_numpy(array.astype(np.float32))
    if suffix == ".png":
        import cv2

        array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if array is None:
            raise ValueError(f"--depth: cannot read {path} as PNG")
        if array.dtype != np.uint16 or array.ndim != 2:
            raise ValueError(
                f"--depth: {path} must be a single-channel 16-bit PNG in millimetres, got dtype "
                f"{array.dtype} with shape {array.shape}"
            )
        mm = array.astype(np.float32)
        dpt = np.where(mm > 0, 1000.0 / np.maximum(mm, 1.0), 0.0).astype(np.float32)
        return torch.from_numpy(dpt)
    raise ValueError(f"--depth: {path} must be a .npy (dpt) or a 16-bit .png (mm) file")


def _pair_deg(text: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        x, y = (float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in degrees (e.g. 0.5,-1), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"gaze angles must be finite, got {text!r}")
    return x, y


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "focus",
        help="focus interval, view volume and display mode from one eye-tracker reading",
        description=(
            "Estimate the interval of likely focus distances (paper Sec. 3.1) from a depth map, a "
            "gaze direction, a vergence distance and the eye tracker's accuracy; print the interval "
            "(95 % of the weight), the inferred focus, which cue it came from, the view volume "
            "clamped to the prototype's reachable range and the display mode (Sec. 3.2)."
        ),
        epilog=(
            "Built-in examples: "
            + "; ".join(f"{k}: {v}" for k, v in EXAMPLES.items())
            + f". They are {EXAMPLE_PX}x{EXAMPLE_PX} px at the prototype's pitch "
            f"({EXAMPLE_FOV_DEG:.2f} deg field). Negative gaze angles need '=': --gaze-deg=-1,0.5."
        ),
    )
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--example", choices=sorted(EXAMPLES), default=None, help="use a built-in depth map (default: wall)"
    )
    src.add_argument(
        "--depth",
        metavar="FILE",
        help="depth map: .npy in dpt, or a 16-bit PNG in millimetres (0 = infinity)",
    )
    p.add_argument(
        "--real-depth",
        metavar="FILE",
        help="optional depth map of the real world (same format and size); the nearer surface wins",
    )
    p.add_argument(
        "--gaze-deg",
        type=_pair_deg,
        default=(0.0, 0.0),
        metavar="X,Y",
        help="gaze direction in degrees, x right, y down, 0,0 at the field centre (default 0,0)",
    )
    p.add_argument(
        "--vergence-dpt",
        type=float,
        default=None,
        help="vergence distance in dpt (default: unknown, use the gaze cone alone)",
    )
    p.add_argument(
        "--accuracy-deg", type=float, default=1.0, help="eye-tracker accuracy in degrees (default 1)"
    )
    p.add_argument("--ipd-mm", type=float, default=63.0, help="inter-pupillary distance in mm (default 63)")
    p.add_argument(
        "--fov-deg",
        type=float,
        default=None,
        help=f"angular width of the depth map in degrees (default: {EXAMPLE_FOV_DEG:.2f} for the "
        f"examples, {PROTOTYPE_FOV_DEG:g} (the prototype's field) for files)",
    )
    p.add_argument(
        "--varifocal-below-dpt",
        type=float,
        default=0.08,
        help="half-width below which the mode is varifocal (default 0.08, Sec. 5.2)",
    )
    p.add_argument(
        "--panel-aligned-below-dpt",
        type=float,
        default=0.125,
        help="half-width below which the mode is panel-aligned (default 0.125, Sec. 5.2)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from gazelayer.focus import ModeThresholds, choose_mode, estimate_focus
    from gazelayer.optics import prototype
    from gazelayer.tracking import uncertainty_dpt

    if args.depth is not None:
        depth = read_depth_dpt(args.depth)
        label = str(args.depth)
        fov_deg = PROTOTYPE_FOV_DEG if args.fov_deg is None else args.fov_deg
    else:
        name = args.example or "wall"
        depth = example_depth_dpt(name)
        label = f"example {name!r}"
        fov_deg = EXAMPLE_FOV_DEG if args.fov_deg is None else args.fov_deg
    real = read_depth_dpt(args.real_depth) if args.real_depth is not None else None
    if not (math.isfinite(fov_deg) and 0 < fov_deg < 180):
        raise ValueError(f"--fov-deg must lie in (0, 180), got {fov_deg!r}")
    if not (math.isfinite(args.ipd_mm) and args.ipd_mm > 0):
        raise ValueError(f"--ipd-mm must be > 0, got {args.ipd_mm!r}")
    if not (math.isfinite(args.accuracy_deg) and args.accuracy_deg > 0):
        raise ValueError(f"--accuracy-deg must be > 0, got {args.accuracy_deg!r}")
    thresholds = ModeThresholds(args.varifocal_below_dpt, args.panel_aligned_below_dpt)
    gaze_rad = (math.radians(args.gaze_deg[0]), math.radians(args.gaze_deg[1]))
    ipd_m = args.ipd_mm / 1000
    est = estimate_focus(
        depth,
        gaze_rad,
        args.vergence_dpt,
        args.accuracy_deg,
        math.radians(fov_deg),
        ipd_m=ipd_m,
        real_depth_dpt=real,
    )
    display = prototype()
    volume = est.volume.clamp(display)
    mode = choose_mode(volume, thresholds)
    eps = uncertainty_dpt(args.accuracy_deg, ipd_m)

    if args.json:
        out = est.to_dict()
        out.update(
            mode=mode.value,
            view_volume={
                "near_dpt": volume.near_dpt,
                "far_dpt": volume.far_dpt,
                "half_width_dpt": volume.half_width_dpt,
            },
            uncertainty_dpt=eps,
            input={
                "depth": label,
                "shape": list(depth.shape),
                "fov_deg": fov_deg,
                "gaze_deg": list(args.gaze_deg),
                "vergence_dpt": args.vergence_dpt,
                "accuracy_deg": args.accuracy_deg,
                "ipd_mm": args.ipd_mm,
            },
        )
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0
    h, w = depth.shape
    vergence = "unknown" if args.vergence_dpt is None else f"{args.vergence_dpt:g} dpt"
    print(f"depth map    {label}, {w}x{h} px, {fov_deg:.2f} deg wide")
    print(
        f"tracker      gaze {args.gaze_deg[0]:g},{args.gaze_deg[1]:g} deg, vergence {vergence}, "
        f"accuracy {args.accuracy_deg:g} deg -> uncertainty {eps:.3f} dpt"
    )
    print(
        f"interval     {est.far_dpt:.3f} .. {est.near_dpt:.3f} dpt (95 % of the weight), "
        f"half-width {est.half_width_dpt:.3f} dpt"
    )
    print(f"focus        {est.focus_dpt:.3f} dpt")
    print(f"source       {est.source.value}")
    print(
        f"view volume  {volume.far_dpt:.3f} .. {volume.near_dpt:.3f} dpt "
        f"(display reaches {display.far_limit_dpt:g} .. {display.near_limit_dpt:g} dpt)"
    )
    print(f"mode         {mode.value}")
    return 0
