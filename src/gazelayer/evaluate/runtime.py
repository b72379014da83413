"""Runtime of one decomposition iteration (paper Sec. 5.7, Fig. 14).

For each back-panel resolution (the display's whole field at that many pixels, the front at the
display's front/back ratio, :func:`gazelayer.displays.display_for`) and view-volume size (full
width, centred on ``center_dpt``), the frame planner runs the layered mode exactly as the runtime
does (:func:`gazelayer.planner.steps`, forced ``Mode.LAYERED``): a focal stack with the paper's
0.1 dpt slice spacing across the volume, decomposed by NTF with the accurate forward model's pupil
cells (:class:`gazelayer.layers.StackModel`, or a cap on them). Every step after the first is one
full NTF iteration (front then back update and the objective); the median over the timed steps is
reported in ms (CUDA synchronised), with the slice count, the views per slice (the products of
the two layers the model computes: more for slices far from a layer) and their total, and the first
step's time (stack rendering, model set-up and the first iteration) beside. Both the stack size
and the circles of confusion grow with the volume, so the time per iteration does too. Timings
are measurements of this machine, not assertions; the tests check only the mechanics.
"""

from __future__ import annotations

import statistics
import time

import torch

from gazelayer import atomic, decompose, layers, planner
from gazelayer.displays import display_for
from gazelayer.focus import Mode, ViewVolume
from gazelayer.optics import prototype
from gazelayer.planner import LayeredStart, NTFSettings, PlannerConfig, Target
from gazelayer.scene import builtin
from gazelayer.timing import sync

__all__ = ["device_name", "MIN_VOLUME_DPT", "iteration_ms", "runtime_study", "plot_fig14"]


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


MIN_VOLUME_DPT = 0.01
"""The narrowest view volume timed (dpt): a tenth of the slice spacing. Narrower ones are one
plane to the planner (a volume of 1e-300 dpt is varifocal, with no NTF to time)."""


def iteration_ms(
    back_px: int,
    volume_dpt: float,
    center_dpt: float = 1.5,
    iterations: int = 3,
    scene_name: str = "candle",
    device: torch.device | str = "cpu",
    spacing_dpt: float = 0.1,
    max_views_side: int | None = None,
) -> dict:
    """Median ms of one NTF iteration of the planner's layered mode on a ``back_px`` x ``back_px``
    back panel over the prototype's field.

    Args:
        back_px: back-panel pixels across (the front at the prototype's 1:2, at least 1).
        volume_dpt: view-volume full width in dpt (>= :data:`MIN_VOLUME_DPT`).
        center_dpt: the volume's centre in dpt (>= volume_dpt / 2).
        iterations: timed iterations (>= 1), after the first step; the median is taken.
        scene_name: the built-in scene whose focal stack is decomposed.
        device: torch device to run on.
        spacing_dpt: focal-stack slice spacing in dpt (0.1, Sec. 5.7).
        max_views_side: cap on the pupil grid's side (``None``: Eq. 1).

    Returns:
        ``{"back_px", "front_px", "volume_dpt", "n_slices", "views_per_slice", "n_views",
        "ms_per_iteration", "first_step_ms", "device"}``.
    """
    if not (isinstance(back_px, int) and back_px >= 2):
        raise ValueError(f"back_px must be an int >= 2, got {back_px!r}")
    if not (volume_dpt >= MIN_VOLUME_DPT):
        raise ValueError(f"volume_dpt must be >= {MIN_VOLUME_DPT} dpt, got {volume_dpt!r}")
    if center_dpt < volume_dpt / 2:
        raise ValueError(f"center_dpt must be >= volume_dpt / 2 = {volume_dpt / 2}, got {center_dpt!r}")
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations must be an int >= 1, got {iterations!r}")
    dev = torch.device(device)
    scene = builtin(scene_name, back_px, prototype().fov_rad, device=dev)
    display = display_for(scene)
    cfg = PlannerConfig(
        mode=Mode.LAYERED,
        spacing_dpt=spacing_dpt,
        ntf=NTFSettings.paper(iterations + 1, 0.0, max_views_side=max_views_side),
        layered_start=LayeredStart.TRANSPARENT,  # the paper's NTF, one iteration per step
    )
    plan = planner.Planner(display, cfg).plan(
        Target(center_dpt, ViewVolume.around(center_dpt, volume_dpt / 2))
    )
    fhw = display.front_hw((back_px, back_px))
    # the views of the model the NTF fits (gazelayer.decompose.ntf_steps builds the same one:
    # its slices of weight > 0, cells of decompose.FIT_CELL_PX)
    model = layers.StackModel.create(
        layers.LayerGeometry.of(display, plan.front_dpt, plan.back_dpt),
        fhw,
        (back_px, back_px),
        plan.stack_dpt[plan.weights.cpu() > 0],
        max_views_side=max_views_side,
        cell_px=decompose.FIT_CELL_PX,
        device=dev,
    )
    views = list(model.n_views)
    sync(dev)
    stamps = [time.perf_counter()]
    for _ in planner.steps(plan, scene):
        sync(dev)
        stamps.append(time.perf_counter())
    per = [1e3 * (b - a) for a, b in zip(stamps[1:-1], stamps[2:])]
    return {
        "back_px": back_px,
        "front_px": fhw[1],
        "volume_dpt": float(volume_dpt),
        "n_slices": int(plan.stack_dpt.numel()),
        "views_per_slice": views,
        "n_views": sum(views),
        "ms_per_iteration": statistics.median(per),
        "first_step_ms": 1e3 * (stamps[1] - stamps[0]),
        "device": device_name(dev),
    }


def runtime_study(
    resolutions=(64, 96, 128),
    volumes_dpt=(0.2, 0.4, 0.6, 0.8, 1.0),
    iterations: int = 3,
    device: torch.device | str = "cpu",
    progress: bool = True,
    max_views_side: int | None = None,
) -> dict:
    """Fig. 14's data: ms per iteration for every resolution x volume size (:func:`iteration_ms`).

    Returns:
        ``{"device", "max_views_side", "rows": [iteration_ms(...), ...]}``.
    """
    from tqdm.auto import tqdm

    rows = []
    grid = [(r, v) for r in resolutions for v in volumes_dpt]
    for r, v in tqdm(grid, desc="runtime", disable=not progress, leave=False):
        rows.append(
            iteration_ms(
                int(r), float(v), iterations=iterations, device=device, max_views_side=max_views_side
            )
        )
    return {"device": device_name(device), "max_views_side": max_views_side, "rows": rows}


def plot_fig14(result: dict, path) -> None:
    """Fig. 14 as a PNG: ms per iteration versus volume size, one line per resolution."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 3.6), layout="constrained")
    ax, ax_v = fig.subplots(1, 2)
    for r in sorted({row["back_px"] for row in result["rows"]}):
        rows = [row for row in result["rows"] if row["back_px"] == r]
        vol = [x["volume_dpt"] for x in rows]
        ax.plot(vol, [x["ms_per_iteration"] for x in rows], "o-", label=f"{r}x{r} px")
        ax_v.plot(vol, [x["n_views"] for x in rows], "o-", label=f"{r}x{r} px")
        for x in rows:
            ax_v.annotate(
                f"{x['n_slices']}",
                (x["volume_dpt"], x["n_views"]),
                fontsize=6,
                xytext=(2, 2),
                textcoords="offset points",
            )
    ax.set_xlabel("view volume (dpt)")
    ax.set_ylabel("ms per iteration")
    ax.set_yscale("log")
    ax.set_title(f"NTF iteration runtime ({result['device']})", fontsize=9)
    ax.legend(fontsize=7)
    ax_v.set_xlabel("view volume (dpt)")
    ax_v.set_ylabel("views computed, all slices")
    ax_v.set_yscale("log")
    ax_v.set_title("views per iteration (numbers: slices)", fontsize=9)
    with atomic.replacing(path) as tmp:  # a full disk leaves no half-written figure
        fig.savefig(tmp, dpi=110)
