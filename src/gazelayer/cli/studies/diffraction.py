"""``gazelayer evaluate diffraction``: the command line of :mod:`gazelayer.evaluate.diffraction`."""

from __future__ import annotations

import argparse
import dataclasses
import math

from gazelayer.cli import options
from gazelayer.evaluate.diffraction import DiffractionModel, curves, plot_fig7, prototype_summary, sensitivity
from gazelayer.optics import prototype


def _run(args: argparse.Namespace) -> int:
    out = options.report_stream(args)
    with options.bad_input("--wavelength-nm / --lobe-factor / --fill-factor"):
        model = DiffractionModel(args.wavelength_nm * 1e-9, args.lobe_factor, args.fill_factor)
    limits = prototype()
    options.require(
        math.isfinite(args.front_dpt) and limits.far_limit_dpt <= args.front_dpt <= limits.near_limit_dpt,
        f"--front-dpt must lie in the display's range [{limits.far_limit_dpt:g}, {limits.near_limit_dpt:g}] dpt, "
        f"got {args.front_dpt:g}",
    )
    result = {
        "prototype": prototype_summary(None, args.front_dpt, model),
        "curves": curves(front_dpt=args.front_dpt, model=model),
        "model": dataclasses.asdict(model),
        "sensitivity": sensitivity(None, args.front_dpt),
        "calibrated": True,
    }
    p = result["prototype"]
    print(f"max panel gap: {p['max_gap_mm']:.3f} mm", file=out)
    print(
        f"front layer at {args.front_dpt:g} dpt: {p['front_4dpt_volume_dpt']:.3f} dpt (paper 0.66)", file=out
    )
    print(
        f"layers far (back at 0 dpt): {p['far_volume_dpt']:.3f} dpt, front at {p['far_front_dpt']:.3f} dpt (paper 0.44)",
        file=out,
    )
    print("a calibrated model (see --help); one constant changed at a time:", file=out)
    print("| parameter | value | gap (mm) | front at 4 dpt (dpt) | far (dpt) |", file=out)
    for r in result["sensitivity"]:
        print(
            f"| {r['parameter']} | {r['value']:.3g} | {r['max_gap_mm']:.2f} | {r['front_4dpt_volume_dpt']:.3f} "
            f"| {r['far_volume_dpt']:.3f} |",
            file=out,
        )
    options.write_json(options.json_target(args), result)
    if args.plot:
        plot_fig7(options.output_path(args.plot, "--plot"), None, args.front_dpt, model)
    return 0


def register_cli(subparsers) -> None:
    """Add ``diffraction`` to ``gazelayer evaluate``."""
    p = options.add_command(
        subparsers,
        "diffraction",
        help="diffraction-limited view volume (Fig. 7, Sec. 5.1)",
        description="Largest layer separation (dpt) at which diffraction through the front panel's "
        "pixel grid keeps the back layer's resolution, for the prototype and as Fig. 7. A calibrated "
        "model: its constants were chosen to give the paper's 0.66 dpt; the JSON's sensitivity "
        "table shows how the convention moves the numbers.",
    )
    p.add_argument("--front-dpt", type=float, default=4.0, help="front layer position in dpt (default 4)")
    p.add_argument("--wavelength-nm", type=float, default=550.0, help="wavelength in nm (default 550)")
    p.add_argument(
        "--lobe-factor", type=float, default=2.44, help="spot diameter in lambda / aperture (default 2.44)"
    )
    p.add_argument("--fill-factor", type=float, default=1.0, help="aperture width / pixel pitch (default 1)")
    options.add_json(p)
    options.add_plot(p, "Fig. 7 (a), (b)")
    p.set_defaults(func=_run)
