"""``gazelayer evaluate init-order``: the command line of :mod:`gazelayer.evaluate.init_order`."""

from __future__ import annotations

import argparse

import torch

from gazelayer.cli import options
from gazelayer.evaluate.init_order import plot_fig13, run_init_order


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    for flag, value, low, high in (
        ("--max-order", args.max_order, 1, 64),
        ("--size", args.size, 8, options.MAX_SIZE_PX),
        ("--refine-iterations", args.refine_iterations, 1, options.MAX_ITERATIONS),
        ("--ntf-iterations", args.ntf_iterations, 1, options.MAX_ITERATIONS),
        ("--n-eval", args.n_eval, 2, 1000),
        ("--repeats", args.repeats, 1, 100),
    ):
        options.int_in(value, flag, low, high)
    options.require(
        args.half_width_dpt > 0 and args.center_dpt - args.half_width_dpt >= 0,
        f"need --half-width-dpt > 0 and --center-dpt >= --half-width-dpt, got {args.center_dpt:g}, "
        f"{args.half_width_dpt:g}",
    )
    with options.bad_input("--scene / --size"):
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
    c = res["content_dpt"]
    print(
        f"scene {res['scene']}, {res['n_px']} px window (front {res['front_px']}) with content at "
        f"{c['min']:.3f}-{c['max']:.3f} dpt ({c['inside']:.0%} inside), layers at {res['back_dpt']:.2f} and "
        f"{res['front_dpt']:.2f} dpt, device: {res['device']}; rendering the two slices: {res['render_ms']:.1f} ms",
        file=out,
    )
    print(f"| m | closed form dB | ms | + {k} NTF dB | ms |\n|---|---|---|---|---|", file=out)
    for i, m in enumerate(res["orders"]):
        cf, r = res["closed_form"], res["refined"]
        print(
            f"| {m} | {cf['psnr_db'][i]:.2f} | {cf['ms'][i]:.1f} | {r['psnr_db'][i]:.2f} | {r['ms'][i]:.1f} |",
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
        "NTF iterations, against plain NTF, on a window of scene (b) whose content lies inside the "
        "volume (Sec. 5.6, Fig. 13). Example: gazelayer evaluate init-order --size 128 --json "
        "fig13.json --plot fig13.png",
    )
    options.add_scene_source(p, default="shelf", files=False, fov=False)
    options.add_size(p, 128, what="window side in back-panel pixels (default 128; front half)")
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
    p.add_argument("--repeats", type=int, default=3, help="timed repeats, median reported (default 3)")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", help="torch device")
    options.add_json(p)
    options.add_plot(p, "Fig. 13 (PSNR and ms versus m)")
    p.set_defaults(func=_run)
