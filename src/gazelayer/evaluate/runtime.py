"""Runtime of one decomposition iteration (paper Sec. 5.7, Fig. 14).

For each back-panel resolution and view-volume size (full width, centred on ``center_dpt``) the
focal stack of a built-in scene is rendered with the paper's 0.1 dpt slice spacing
(:func:`gazelayer.render.stack_depths`) and decomposed by :func:`gazelayer.decompose.ntf`
(front panel at half the back resolution, like the prototype). Each full iteration (front then
back update) is timed from the NTF callback -- synchronising CUDA first -- and the median is
reported in ms, with the device named. Both the stack size and the circles of confusion grow with
the volume, so the time per iteration does too. Timings are measurements of this machine, not
assertions; the tests check only the shape of the output.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from gazelayer.cli import options
from gazelayer.decompose import ntf
from gazelayer.layers import LayerGeometry
from gazelayer.render import focal_stack, stack_depths
from gazelayer.scene import builtin

__all__ = ["device_name", "iteration_ms", "runtime_study", "plot_fig14", "register_cli"]


def device_name(device: torch.device | str) -> str:
    """A human-readable name of ``device`` (the GPU's model, or the CPU's with its thread count)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        return torch.cuda.get_device_name(dev)
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"CPU {cpu} ({torch.get_num_threads()} torch threads)"


def iteration_ms(
    back_px: int,
    volume_dpt: float,
    center_dpt: float = 1.5,
    iterations: int = 3,
    scene_name: str = "candle",
    device: torch.device | str = "cpu",
    spacing_dpt: float = 0.1,
) -> dict:
    """Median ms of one NTF iteration for a ``back_px`` x ``back_px`` back panel.

    Args:
        back_px: back-panel pixels across (the front has half, at least 1).
        volume_dpt: view-volume full width in dpt (> 0).
        center_dpt: the volume's centre in dpt (>= volume_dpt / 2).
        iterations: timed iterations (>= 1), after which the median is taken.
        scene_name: the built-in scene whose focal stack is decomposed.
        device: torch device to run on.
        spacing_dpt: focal-stack slice spacing in dpt (0.1, Sec. 5.7).

    Returns:
        ``{"back_px", "volume_dpt", "n_slices", "ms_per_iteration", "device"}``.
    """
    if not (isinstance(back_px, int) and back_px >= 2):
        raise ValueError(f"back_px must be an int >= 2, got {back_px!r}")
    if not (volume_dpt > 0):
        raise ValueError(f"volume_dpt must be > 0, got {volume_dpt!r}")
    if center_dpt < volume_dpt / 2:
        raise ValueError(f"center_dpt must be >= volume_dpt / 2 = {volume_dpt / 2}, got {center_dpt!r}")
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    scene = builtin(scene_name, back_px, device=device)
    near, far = center_dpt + volume_dpt / 2, center_dpt - volume_dpt / 2
    depths = stack_depths(near, far, spacing_dpt).to(device)
    stack = focal_stack(scene, depths).clamp(0, 1)
    weights = torch.full((len(depths),), 1.0 / len(depths), device=device)
    dev = torch.device(device)
    stamps: list[float] = []

    def tick(_i, _front, _back) -> None:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        stamps.append(time.perf_counter())

    if dev.type == "cuda":
        torch.cuda.synchronize(dev)
    stamps.append(time.perf_counter())
    ntf(
        stack,
        depths,
        weights,
        LayerGeometry(near, far, scene.fov_rad),
        max(1, back_px // 2),
        max_iterations=iterations,
        tol=0.0,
        callback=tick,
    )
    per = [1e3 * (b - a) for a, b in zip(stamps[1:-1], stamps[2:])] or [1e3 * (stamps[1] - stamps[0])]
    return {
        "back_px": back_px,
        "volume_dpt": float(volume_dpt),
        "n_slices": int(len(depths)),
        "ms_per_iteration": statistics.median(per),
        "device": device_name(device),
    }


def runtime_study(
    resolutions=(64, 96, 128),
    volumes_dpt=(0.2, 0.4, 0.6, 0.8, 1.0),
    iterations: int = 3,
    device: torch.device | str = "cpu",
    progress: bool = True,
) -> dict:
    """Fig. 14's data: ms per iteration for every resolution x volume size.

    Returns:
        ``{"device", "rows": [iteration_ms(...), ...]}``.
    """
    from tqdm.auto import tqdm

    rows = []
    grid = [(r, v) for r in resolutions for v in volumes_dpt]
    for r, v in tqdm(grid, desc="runtime", disable=not progress, leave=False):
        rows.append(iteration_ms(int(r), float(v), iterations=iterations, device=device))
    return {"device": device_name(device), "rows": rows}


def plot_fig14(result: dict, path) -> None:
    """Fig. 14 as a PNG: ms per iteration versus volume size, one line per resolution."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5, 3.6), layout="constrained")
    ax = fig.subplots()
    for r in sorted({row["back_px"] for row in result["rows"]}):
        rows = [row for row in result["rows"] if row["back_px"] == r]
        ax.plot(
            [x["volume_dpt"] for x in rows], [x["ms_per_iteration"] for x in rows], "o-", label=f"{r}x{r} px"
        )
    ax.set_xlabel("view volume (dpt)")
    ax.set_ylabel("ms per iteration")
    ax.set_title(f"NTF iteration runtime ({result['device']})", fontsize=9)
    ax.legend()
    fig.savefig(path, dpi=110)


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    options.require(
        all(r >= 2 for r in args.resolutions), f"--resolutions must be >= 2 px, got {args.resolutions}"
    )
    options.require(
        all(0 < v <= 3.0 for v in args.volumes),
        f"--volumes must lie in (0, 3] dpt (centred at 1.5), got {args.volumes}",
    )
    options.require(args.iterations >= 1, f"--iterations must be >= 1, got {args.iterations}")
    options.require(
        torch.device(args.device).type != "cuda" or torch.cuda.is_available(),
        "--device cuda: no CUDA device here",
    )
    res = runtime_study(tuple(args.resolutions), tuple(args.volumes), args.iterations, args.device)
    print(f"device: {res['device']}", file=out)
    print("| back px | volume (dpt) | slices | ms / iteration |\n|---|---|---|---|", file=out)
    for r in res["rows"]:
        print(
            f"| {r['back_px']} | {r['volume_dpt']:.2f} | {r['n_slices']} | {r['ms_per_iteration']:.1f} |",
            file=out,
        )
    options.write_json(options.json_target(args), res)
    if args.plot:
        plot_fig14(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``runtime`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "runtime",
        help="ms per decomposition iteration (Fig. 14)",
        description="Median ms of one NTF iteration versus view-volume size at several resolutions "
        "(Sec. 5.7, Fig. 14), on the chosen device.",
    )
    p.add_argument(
        "--resolutions", type=int, nargs="+", default=[64, 96, 128], help="back-panel pixels across"
    )
    p.add_argument(
        "--volumes", type=float, nargs="+", default=[0.2, 0.4, 0.6, 0.8, 1.0], help="volume sizes in dpt"
    )
    p.add_argument("--iterations", type=int, default=3, help="timed iterations per case")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", help="torch device")
    options.add_json(p)
    options.add_plot(p, "Fig. 14")
    p.set_defaults(func=_run)
