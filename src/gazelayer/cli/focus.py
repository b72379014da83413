"""``gazelayer focus``: the focus interval, view volume and mode for one eye-tracker reading
(paper Sec. 3.1-3.2)."""

from __future__ import annotations

import argparse
import math

from gazelayer.cli import options

__all__ = ["register", "EXAMPLES", "example_depth_dpt"]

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


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
        "focus",
        max_seconds=options.INTERACTIVE_MAX_SECONDS,
        help="focus interval, view volume and display mode from one eye-tracker reading",
        description=(
            "Estimate the interval of likely focus distances (paper Sec. 3.1) from a depth map, a "
            "gaze direction, a vergence distance and the eye tracker's accuracy; print the interval "
            "(95 % of the weight), the inferred focus, which cue it came from, the view volume "
            "clamped to the prototype's reachable range and the display mode (Sec. 3.2), as the "
            "frame planner decides them."
        ),
        epilog=(
            "Built-in examples: "
            + "; ".join(f"{k}: {v}" for k, v in EXAMPLES.items())
            + f". They are {EXAMPLE_PX}x{EXAMPLE_PX} px at the prototype's pitch "
            f"({EXAMPLE_FOV_DEG:.2f} deg field), as is a scene by name (--scene)."
        ),
    )
    sources = options.add_scene_source(
        p,
        depth_only=True,
        fov_help=f"angular width of the depth map in degrees (default: its width at the prototype's "
        f"pitch, {PROTOTYPE_FOV_DEG:g} deg / 1440 px, as simulate and demo read files; "
        f"{EXAMPLE_FOV_DEG:.2f} for the examples and scenes)",
    )
    sources.add_argument(
        "--example", choices=sorted(EXAMPLES), default=None, help="a built-in depth map (default: wall)"
    )
    p.add_argument(
        "--real-depth",
        metavar="FILE",
        help="optional depth map of the real world (same format and size); the nearer surface wins",
    )
    options.add_gaze(
        p,
        default=(0.0, 0.0),
        help="gaze direction in degrees, x right, y down, 0 0 at the field centre (default 0 0)",
    )
    options.add_vergence(p)
    options.add_accuracy(p)
    p.add_argument("--ipd-mm", type=float, default=63.0, help="inter-pupillary distance in mm (default 63)")
    options.add_mode_thresholds(p)
    options.add_json(p, "the interval, the sets V, W, U, the volume and the mode")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from gazelayer import cost, scene, time_cost
    from gazelayer.displays import display_for_field
    from gazelayer.optics import prototype
    from gazelayer.planner import Planner, PlannerConfig, Reading
    from gazelayer.tracking import uncertainty_dpt

    if args.example is not None or (args.depth is None and args.scene is None):
        options.require(args.depth_unit is None, "--depth-unit goes with --depth")
        name = args.example or "wall"
        depth = example_depth_dpt(name)
        label = f"example {name!r}"
        fov_deg = EXAMPLE_FOV_DEG if args.fov_deg is None else args.fov_deg
    else:
        depth, label, fov = options.load_depth_source(args, EXAMPLE_PX)
        fov_deg = math.degrees(fov)
    options.require(
        math.isfinite(fov_deg) and 0 < fov_deg < 180, f"--fov-deg must lie in (0, 180), got {fov_deg:g}"
    )
    real = None
    if args.real_depth is not None:
        with options.bad_input("--real-depth"):
            real_file = scene.read_depth(args.real_depth)
        options.note(real_file.note())
        real = real_file.depth_dpt
        options.require(
            real.shape == depth.shape,
            f"--real-depth: {tuple(real.shape)} px differs from the depth map's {tuple(depth.shape)}",
        )
    options.require(
        math.isfinite(args.ipd_mm) and 30 <= args.ipd_mm <= 100,
        f"--ipd-mm must lie in [30, 100] mm (adults: 50-75), got {args.ipd_mm:g}",
    )
    accuracy = options.accuracy_deg(args)
    v = options.vergence_dpt(args.vergence_dpt)
    from gazelayer.cli import _case

    thresholds = options.mode_thresholds(args, derive=_case.derived_thresholds)
    h, w = depth.shape
    half_x, half_y = fov_deg / 2, fov_deg * h / w / 2
    gx, gy = args.gaze_deg
    options.require(
        abs(gx) <= half_x and abs(gy) <= half_y,
        f"--gaze-deg {gx:g} {gy:g} lies outside the field of the depth map (|x| <= {half_x:.3g}, "
        f"|y| <= {half_y:.3g} deg)",
    )
    ipd_m = args.ipd_mm / 1000
    display = display_for_field(w, math.radians(fov_deg))
    planner = Planner(display, PlannerConfig(thresholds=thresholds))
    box = cost.cone_box_px((h, w), math.radians(accuracy), math.radians(fov_deg) / w)
    cost.check(cost.focus_cost((h, w), box))  # an 8000^2 map at 45 deg: 3.2 GB of cone
    time_cost.check_seconds(time_cost.focus_seconds((h, w), box))
    fused = planner.estimate(
        depth, Reading((math.radians(gx), math.radians(gy)), v, accuracy, ipd_m), real_depth_dpt=real
    )
    est, plan = fused.estimate, planner.plan(planner.target(fused))
    volume, mode = plan.volume, plan.mode
    eps = uncertainty_dpt(accuracy, ipd_m)
    limits = prototype()

    if options.json_target(args) is not None:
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
                "vergence_dpt": v,
                "accuracy_deg": accuracy,
                "ipd_mm": args.ipd_mm,
            },
        )
        options.write_json(options.json_target(args), out)
    vergence = "unknown" if v is None else f"{v:g} dpt"
    lines = [
        f"depth map    {label}, {w}x{h} px, {fov_deg:.2f} deg wide",
        f"tracker      gaze {gx:g} {gy:g} deg, vergence {vergence}, accuracy {accuracy:g} deg -> "
        f"uncertainty {eps:.3f} dpt",
        f"interval     {est.far_dpt:.3f} .. {est.near_dpt:.3f} dpt (95 % of the weight), "
        f"half-width {est.half_width_dpt:.3f} dpt",
        f"focus        {est.focus_dpt:.3f} dpt",
        f"source       {est.source.value}",
        f"view volume  {volume.far_dpt:.3f} .. {volume.near_dpt:.3f} dpt "
        f"(display reaches {limits.far_limit_dpt:g} .. {limits.near_limit_dpt:g} dpt)",
        f"mode         {mode.value}",
    ]
    print("\n".join(lines), file=options.report_stream(args))
    return 0
