"""``gazelayer serve``: the live web viewer (look through the simulated headset in a browser)."""

from __future__ import annotations

import argparse

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "serve",
        help="start the web viewer: click where the eye looks, change the tracker, see the result",
        description=(
            "Start the live web viewer on http://HOST:PORT/. Click the scene where the eye looks "
            "(or move a cursor with the arrow keys and press Enter), move the tracker-accuracy and "
            "vergence-error sliders, pick a display architecture (and a second one to compare), "
            "and see the view volume, the mode, the two layer patterns, the perceived image and its "
            "PSNR/SSIM/FLIP against the ground truth; the eye-focus slider re-perceives the same "
            "patterns at another accommodation. Binds the loopback interface unless --host says "
            "otherwise."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind; anything but loopback exposes the viewer to the network",
    )
    p.add_argument("--port", type=int, default=8765, help="TCP port")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scene", metavar="NAME", help="built-in scene to open with")
    src.add_argument("--color", metavar="F", help="your own colour image (with --depth)")
    p.add_argument("--depth", metavar="F", help="depth map in dpt of --color (.npy or image)")
    p.add_argument(
        "--size",
        type=int,
        default=256,
        metavar="PX",
        help="simulation size in pixels across of the refinement (and the largest a request may ask for)",
    )
    p.add_argument(
        "--preview-size",
        type=int,
        default=64,
        metavar="PX",
        help="size of the quick preview computed first when the gaze, tracker or display changes "
        "(same field, coarser pitch)",
    )
    p.add_argument(
        "--fov-deg",
        type=float,
        default=0.0,
        metavar="DEG",
        help="field across of the built-in scenes, a centred window of the headset's 46 deg; "
        "0: SIZE pixels at the prototype's pitch (46/1440 deg, 8.2 deg on 256 px)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="computations run in parallel (for different browser tabs or clients; one each)",
    )
    p.add_argument(
        "--full-effort",
        action="store_true",
        help="run the NTF to its defaults (30 iterations, Eq. 1's pupil views) instead "
        "of the interactive caps (8 iterations, 5x5 views); slow on a CPU",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    if (args.color is None) != (args.depth is None):
        raise ValueError("--color and --depth go together")
    if not 0 < args.port < 65536:
        raise ValueError(f"--port must lie in 1..65535, got {args.port}")
    if args.fov_deg < 0:
        raise ValueError(f"--fov-deg must be >= 0 (0: the prototype's pitch), got {args.fov_deg}")

    import uvicorn

    from gazelayer.web import SceneStore, ViewerConfig, create_app
    from gazelayer.web.pipeline import Effort

    extra = {"effort": Effort()} if args.full_effort else {}
    config = ViewerConfig(
        full_px=args.size,
        preview_px=min(args.preview_size, args.size),
        fov_deg=args.fov_deg or None,
        workers=args.workers,
        **extra,
    )
    store = SceneStore(config.full_px, config.fov_rad, max_uploads=config.max_uploads)
    default = args.scene
    if args.color is not None:
        default = store.add_files(args.color, args.depth)
    elif default is not None and default not in store:
        raise ValueError(f"--scene must be one of {store.names()}, got {default!r}")
    app = create_app(config, store=store, default_scene=default)
    print(f"gazelayer viewer on http://{args.host}:{args.port}/ (Ctrl-C stops it)", flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0
