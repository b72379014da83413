"""``gazelayer serve``: the live web viewer (look through the simulated headset in a browser)."""

from __future__ import annotations

import argparse
import math
import pathlib

from gazelayer.cli import options

__all__ = ["register"]


def register(subparsers) -> None:
    p = options.add_command(
        subparsers,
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
    )
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1); anything but loopback exposes the viewer to the network",
    )
    p.add_argument("--port", type=int, default=8765, help="TCP port (default 8765)")
    options.add_scene_source(
        p,
        fov_help="field across of the scenes by name in degrees, a centred window of the headset's 46 deg "
        "(default 0: SIZE pixels at the prototype's pitch, 46/1440 deg, 8.2 deg on 256 px)",
    )
    options.add_size(
        p,
        what="simulation size in pixels across of the refinement (and the largest a request may ask for; "
        f"default {options.DEFAULT_SIZE_PX})",
    )
    p.add_argument(
        "--preview-size",
        type=int,
        default=64,
        metavar="PX",
        help="size of the quick preview computed first when the gaze, tracker or display changes "
        "(same field, coarser pitch; default 64)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="computations run in parallel (for different browser tabs or clients; one each; default 2)",
    )
    p.add_argument(
        "--full-effort",
        action="store_true",
        help="run the NTF with its defaults (30 iterations, the accurate eye's pupil cells uncapped, "
        "momentum and line search) instead of the interactive caps (8 iterations, at most 5x5 pupil "
        "cells per slice, neither); slow on a CPU",
    )
    p.add_argument(
        "--upload-dir",
        metavar="DIR",
        help="folder the uploaded RGB-D pairs are kept in, offered again after a restart (default "
        "$XDG_CACHE_HOME/gazelayer/uploads or ~/.cache/gazelayer/uploads; at most 8 pairs and 256 MiB, "
        "the oldest deleted first)",
    )
    p.add_argument(
        "--temporary-uploads",
        action="store_true",
        help="keep uploads only while the server runs (a temporary folder) instead of in --upload-dir",
    )
    options.add_json(p, "the viewer's address, scenes and settings once it listens")
    p.set_defaults(func=_run, fov_deg=0.0)


def _run(args: argparse.Namespace) -> int:
    from gazelayer.web.schemas import LIMITS

    options.require(0 < args.port < 65536, f"--port must lie in 1..65535, got {args.port}")
    lo, hi = LIMITS.size_px
    options.int_in(args.size, "--size", lo, hi)
    options.int_in(args.preview_size, "--preview-size", lo, args.size)
    args.workers = options.capped_workers(args.workers)
    options.require(
        math.isfinite(args.fov_deg) and 0 <= args.fov_deg <= 90,
        f"--fov-deg must lie in [0, 90] (0: the prototype's pitch), got {args.fov_deg:g}",
    )
    options.middlebury_scale(args)  # the store renders the Middlebury scene by name
    options.require(args.upload_dir != "", "--upload-dir must name a folder, got ''")
    options.require(
        not (args.temporary_uploads and args.upload_dir),
        "--temporary-uploads and --upload-dir exclude each other",
    )
    own = None
    if args.color is not None or args.depth is not None:  # your files keep the prototype's pitch
        own = options.load_scene(argparse.Namespace(**{**vars(args), "fov_deg": None}), args.size, min_px=16)
    elif args.scene is not None:
        options.scene_name(args)  # the store renders scenes by name itself

    import uvicorn

    from gazelayer import cost
    from gazelayer.web import SceneStore, ViewerConfig, create_app
    from gazelayer.web.config import default_upload_dir
    from gazelayer.web.pipeline import Effort

    extra = {"effort": Effort()} if args.full_effort else {}
    # a request may take the viewer's limit, or the command's (--max-memory) if that is less
    extra["max_request_bytes"] = min(ViewerConfig.max_request_bytes, cost.default_max_bytes())
    config = ViewerConfig(
        full_px=args.size,
        preview_px=min(args.preview_size, args.size),
        fov_deg=args.fov_deg or None,
        workers=args.workers,
        upload_dir=None if args.temporary_uploads else pathlib.Path(args.upload_dir or default_upload_dir()),
        **extra,
    )
    if config.upload_dir is not None:
        options.require(
            not config.upload_dir.exists() or config.upload_dir.is_dir(),
            f"--upload-dir {str(config.upload_dir)!r} is not a folder",
        )
    store = SceneStore(
        config.full_px,
        config.fov_rad,
        max_uploads=config.max_uploads,
        middlebury_scale=args.middlebury_scale,
        upload_dir=config.upload_dir,
        max_stored_bytes=config.max_stored_upload_bytes,
    )
    for skipped in store.skipped:
        print(
            f"an upload kept in {config.upload_dir} was not offered again: {skipped}",
            file=options.report_stream(args),
        )
    default = args.scene if own is None else store.add(own, own.name)
    app = create_app(config, store=store, default_scene=default)
    url = f"http://{args.host}:{args.port}/"
    options.write_json(
        options.json_target(args),
        {
            "url": url,
            "scenes": store.names(),
            "default_scene": default,
            "size_px": config.full_px,
            "upload_dir": None if config.upload_dir is None else str(config.upload_dir),
        },
    )
    print(f"gazelayer viewer on {url} (Ctrl-C stops it)", file=options.report_stream(args), flush=True)
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0
