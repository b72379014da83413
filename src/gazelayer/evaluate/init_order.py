"""Decomposition order of the panel-aligned initialisation (paper Sec. 5.6, Fig. 13).

Scene (b) (the built-in ``"shelf"``) on a window of the prototype (front panel at half the back
resolution, the prototype's angular pitch), a view volume of +-0.1 dpt around 0.2 dpt: the layers
sit at the volume's ends (front 0.3 dpt, back 0.1 dpt) and the panel-aligned focal stack is the two
depth-of-field images focused on them (:func:`gazelayer.render.focal_stack`). For every order
``m`` the study runs

* the closed form of Eq. 6 alone (:func:`gazelayer.panel_aligned.panel_aligned_closed_form`),
* the closed form followed by ``k`` NTF iterations (:func:`gazelayer.decompose.ntf` with
  ``init=``), the paper's "initialisation scheme",

against plain NTF on the same two-image stack from transparent layers, both with ``k`` iterations
(equal iteration budget) and to convergence. Quality is the PSNR (:func:`gazelayer.metrics.psnr`)
of the perceived image (:func:`gazelayer.layers.perceive_stack`) against the depth-of-field ground
truth, averaged over focus distances spread evenly across the volume; runtime is the median
wall-clock ms of the decomposition over a few repeats (CUDA synchronised; the closed form after one
untimed call that fills its cache of transfer functions), on the device named in the result. The paper reports 38.65 dB at m = 10 on its own scene (b); ours differs.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable, Sequence

import torch

from gazelayer.cli import options
from gazelayer.decompose import ntf
from gazelayer.layers import LayerGeometry, perceive_stack
from gazelayer.metrics import psnr
from gazelayer.optics import prototype
from gazelayer.panel_aligned import panel_aligned_system, system_closed_form
from gazelayer.render import focal_stack
from gazelayer.scene import MIDDLEBURY_SCALE, named
from gazelayer.timing import time_ms

__all__ = ["PAPER_PSNR_DB_AT_10", "run_init_order", "plot_fig13", "register_cli"]

#: The paper's Fig. 13: PSNR of the closed form at m = 10 on its scene (b).
PAPER_PSNR_DB_AT_10 = 38.65


def _timed(fn: Callable[[], tuple], repeats: int, device: torch.device) -> tuple[tuple, float]:
    """``fn()``'s result (from an untimed first run, which also computes the closed form's spectra
    on its system, once per order) and its median wall-clock ms over ``repeats`` runs."""
    out = fn()
    return out, time_ms(fn, device, repeats=repeats, warmup=0)


def run_init_order(
    scene_name: str = "shelf",
    n_px: int = 128,
    center_dpt: float = 0.2,
    half_width_dpt: float = 0.1,
    orders: Sequence[int] = tuple(range(1, 17)),
    refine_iterations: int = 5,
    ntf_iterations: int = 50,
    n_eval: int = 5,
    repeats: int = 3,
    device: torch.device | str = "cpu",
    progress: bool = False,
    middlebury_scale: float = MIDDLEBURY_SCALE,
) -> dict:
    """The Fig. 13 study: PSNR and runtime versus decomposition order.

    Args:
        scene_name: a scene name (:func:`gazelayer.scene.names`; ``"shelf"`` is the paper's scene (b)).
        n_px: back-panel pixels across (a window of the prototype's field; front ``n_px / 2``).
        center_dpt: the view volume's centre in dpt.
        half_width_dpt: its half-width in dpt (layers at ``center +- half_width``; > 0).
        orders: decomposition orders ``m`` (positive ints).
        refine_iterations: ``k``, NTF iterations after the closed form (>= 1).
        ntf_iterations: cap on plain NTF's iterations for the converged baseline (>= 1).
        n_eval: focus distances (>= 2) spread evenly over the volume for the PSNR.
        repeats: timed repeats per case (>= 1); the median is reported.
        device: torch device.
        progress: tqdm progress bar on stderr.
        middlebury_scale: scale of the Middlebury miniature when ``scene_name`` is ``"middlebury"``.

    Returns:
        A JSON-ready dict: the setup, ``orders``, ``closed_form`` / ``refined`` (``psnr_db`` and
        ``ms`` per order), ``ntf_k`` and ``ntf`` (plain NTF: ``psnr_db``, ``ms``, ``iterations``)
        and the paper's figure at m = 10.
    """
    orders = list(orders)
    if not orders or any(isinstance(m, bool) or not isinstance(m, int) or m < 1 for m in orders):
        raise ValueError(f"orders must be positive ints, got {orders!r}")
    for name, v, low in (
        ("n_px", n_px, 4),
        ("refine_iterations", refine_iterations, 1),
        ("ntf_iterations", ntf_iterations, 1),
        ("n_eval", n_eval, 2),
        ("repeats", repeats, 1),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < low:
            raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
    if not (half_width_dpt > 0 and center_dpt - half_width_dpt >= 0):
        raise ValueError(
            f"need half_width_dpt > 0 and center_dpt - half_width_dpt >= 0, got "
            f"center_dpt={center_dpt!r}, half_width_dpt={half_width_dpt!r}"
        )
    dev = torch.device(device)
    display = prototype().window(n_px)
    fov, front_px, pupil = display.fov_rad, display.front.n_px, display.eye.pupil_m
    front_dpt, back_dpt = center_dpt + half_width_dpt, center_dpt - half_width_dpt
    scene = named(scene_name, n_px, fov, middlebury_scale=middlebury_scale, device=dev)
    eval_dpt = torch.linspace(back_dpt, front_dpt, n_eval, dtype=torch.float64)
    truth = focal_stack(scene, eval_dpt, display.eye)
    layer_dpt = torch.tensor([back_dpt, front_dpt], dtype=torch.float64)
    stack = focal_stack(
        scene, layer_dpt, display.eye
    )  # (2, 3, H, W): focused on the back, then the front layer
    weights = torch.full((2,), 0.5, device=dev)
    geometry = LayerGeometry.of(display, front_dpt, back_dpt)

    def quality(front: torch.Tensor, back: torch.Tensor) -> float:
        seen = perceive_stack(front, back, geometry, eval_dpt)
        return statistics.fmean(psnr(s.clamp(0, 1), t) for s, t in zip(seen, truth))

    system = panel_aligned_system(tuple(stack[0].shape), geometry, front_px)  # its spectra kept on it

    def closed(m: int):
        return system_closed_form(system, stack[1], stack[0], order=m)

    def run_ntf(iterations: int, init=None):
        res = ntf(
            stack,
            layer_dpt,
            weights,
            geometry,
            front_px,
            max_iterations=iterations,
            tol=0.0 if init is not None else 1e-4,
            init=init,
        )
        return res.front, res.back, res.iterations

    closed_rows, refined_rows = [], []
    from tqdm.auto import tqdm

    for m in tqdm(orders, desc="init-order", unit="order", disable=not progress):
        (f, b), ms = _timed(lambda: closed(m), repeats, dev)
        closed_rows.append((quality(f, b), ms))
        (rf, rb, _), ms_r = _timed(lambda: run_ntf(refine_iterations, closed(m)), repeats, dev)
        refined_rows.append((quality(rf, rb), ms_r))
    (kf, kb, _), ms_k = _timed(lambda: run_ntf(refine_iterations), repeats, dev)
    (nf, nb, n_it), ms_n = _timed(lambda: run_ntf(ntf_iterations), repeats, dev)

    from gazelayer.evaluate.runtime import device_name

    return {
        "scene": scene_name,
        "n_px": n_px,
        "front_px": front_px,
        "fov_rad": fov,
        "pupil_m": pupil,
        "front_dpt": front_dpt,
        "back_dpt": back_dpt,
        "eval_focus_dpt": eval_dpt.tolist(),
        "device": device_name(dev),
        "repeats": repeats,
        "orders": orders,
        "closed_form": {"psnr_db": [q for q, _ in closed_rows], "ms": [t for _, t in closed_rows]},
        "refined": {
            "ntf_iterations": refine_iterations,
            "psnr_db": [q for q, _ in refined_rows],
            "ms": [t for _, t in refined_rows],
        },
        "ntf_k": {"iterations": refine_iterations, "psnr_db": quality(kf, kb), "ms": ms_k},
        "ntf": {"iterations": n_it, "psnr_db": quality(nf, nb), "ms": ms_n},
        "paper": {"order": 10, "psnr_db": PAPER_PSNR_DB_AT_10},
    }


def plot_fig13(result: dict, path) -> None:
    """Fig. 13 as a PNG: PSNR (left) and runtime in ms (right) versus the decomposition order."""
    from matplotlib.figure import Figure

    m = result["orders"]
    k = result["refined"]["ntf_iterations"]
    fig = Figure(figsize=(9, 3.6), layout="constrained")
    (ax_q, ax_t) = fig.subplots(1, 2)
    for ax, key, unit in ((ax_q, "psnr_db", "PSNR (dB)"), (ax_t, "ms", "runtime (ms)")):
        ax.plot(m, result["closed_form"][key], "o-", label="closed form (Eq. 6)")
        ax.plot(m, result["refined"][key], "s-", label=f"closed form + {k} NTF it.")
        ax.axhline(result["ntf_k"][key], color="gray", ls=":", label=f"NTF, {k} it.")
        ax.axhline(result["ntf"][key], color="k", ls="--", label=f"NTF, {result['ntf']['iterations']} it.")
        ax.set_xlabel("decomposition order m")
        ax.set_ylabel(unit)
    ax_q.plot([result["paper"]["order"]], [result["paper"]["psnr_db"]], "r*", ms=10, label="paper, m = 10")
    ax_q.legend(fontsize=7)
    ax_t.set_yscale("log")
    fig.suptitle(
        f"scene {result['scene']}, {result['n_px']} px, layers {result['back_dpt']:.2f}-"
        f"{result['front_dpt']:.2f} dpt ({result['device']})",
        fontsize=9,
    )
    fig.savefig(path, dpi=110)


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    options.require(args.max_order >= 1, f"--max-order must be >= 1, got {args.max_order}")
    for flag, value, low in (
        ("--size", args.size, 4),
        ("--refine-iterations", args.refine_iterations, 1),
        ("--ntf-iterations", args.ntf_iterations, 1),
        ("--n-eval", args.n_eval, 2),
        ("--repeats", args.repeats, 1),
    ):
        options.require(value >= low, f"{flag} must be >= {low}, got {value}")
    options.require(
        args.half_width_dpt > 0 and args.center_dpt - args.half_width_dpt >= 0,
        f"need --half-width-dpt > 0 and --center-dpt >= --half-width-dpt, got {args.center_dpt:g}, "
        f"{args.half_width_dpt:g}",
    )
    res = run_init_order(
        options.scene_name(args),
        args.size,
        args.center_dpt,
        args.half_width_dpt,
        tuple(range(1, args.max_order + 1)),
        args.refine_iterations,
        args.ntf_iterations,
        args.n_eval,
        args.repeats,
        args.device,
        progress=True,
        middlebury_scale=options.middlebury_scale(args),
    )
    k = res["refined"]["ntf_iterations"]
    print(
        f"scene {res['scene']}, {res['n_px']} px (front {res['front_px']}), layers at {res['back_dpt']:.2f} and "
        f"{res['front_dpt']:.2f} dpt, device: {res['device']}",
        file=out,
    )
    print(f"| m | closed form dB | ms | + {k} NTF dB | ms |\n|---|---|---|---|---|", file=out)
    for i, m in enumerate(res["orders"]):
        c, r = res["closed_form"], res["refined"]
        print(
            f"| {m} | {c['psnr_db'][i]:.2f} | {c['ms'][i]:.1f} | {r['psnr_db'][i]:.2f} | {r['ms'][i]:.1f} |",
            file=out,
        )
    for key in ("ntf_k", "ntf"):
        print(
            f"plain NTF, {res[key]['iterations']} it.: {res[key]['psnr_db']:.2f} dB, {res[key]['ms']:.1f} ms",
            file=out,
        )
    print(f"paper (its own scene (b)), m = 10: {res['paper']['psnr_db']:.2f} dB", file=out)
    options.write_json(options.json_target(args), res)
    if args.plot:
        plot_fig13(res, options.output_path(args.plot, "--plot"))
    return 0


def register_cli(subparsers) -> None:
    """Add ``init-order`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "init-order",
        help="decomposition order of the initialisation (Fig. 13, Sec. 5.6)",
        description="PSNR (averaged over focus distances across the view volume) and runtime of the "
        "panel-aligned closed form (Eq. 6) versus its order m, alone and followed by a few "
        "NTF iterations, against plain NTF (Sec. 5.6, Fig. 13). Example: gazelayer evaluate "
        "init-order --size 128 --json fig13.json --plot fig13.png",
    )
    options.add_scene_source(p, default="shelf", files=False, fov=False)
    options.add_size(p, 128, what="back-panel pixels across (default 128; front half)")
    p.add_argument("--center-dpt", type=float, default=0.2, help="view-volume centre in dpt (default 0.2)")
    p.add_argument(
        "--half-width-dpt", type=float, default=0.1, help="view-volume half-width in dpt (default 0.1)"
    )
    p.add_argument("--max-order", type=int, default=16, help="orders m = 1..MAX (default 16)")
    p.add_argument(
        "--refine-iterations", type=int, default=5, help="NTF iterations after the closed form (default 5)"
    )
    p.add_argument(
        "--ntf-iterations", type=int, default=50, help="cap on plain NTF's iterations (default 50)"
    )
    p.add_argument(
        "--n-eval", type=int, default=5, help="focus distances across the volume for the PSNR (default 5)"
    )
    p.add_argument(
        "--repeats", type=int, default=3, help="timed repeats per case, median reported (default 3)"
    )
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", help="torch device")
    options.add_json(p)
    options.add_plot(p, "Fig. 13 (PSNR and ms versus m)")
    p.set_defaults(func=_run)
