"""Timing of the web viewer's requests: ``python -m gazelayer.web.bench`` (needs the dev extra's
``httpx`` for FastAPI's test client).

For each display (and each of ours' modes, by tracker accuracy) on a built-in scene, through the
app's own HTTP API at its default size and effort: the preview, the full-size computation with
its decomposition, and the eye-focus scrub (a new true focus on the same patterns: no
decomposition), as the median of ``--steps`` focus values. Times are the server's own
(``seconds`` of the answer), and the client's round trip including the JSON.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

__all__ = ["main"]

CASES = (  # (label, architecture, accuracy in deg)
    ("ours, precise tracker", "ours", 0.3),
    ("ours, 1.6 deg tracker", "ours", 1.6),
    ("ours, 4 deg tracker", "ours", 4.0),
    ("varifocal", "varifocal", 1.0),
    ("static light field", "static_lf", 1.0),
    ("conventional", "conventional", 1.0),
)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gazelayer.web.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--scene", default="shelf")
    p.add_argument("--gaze-deg", type=float, nargs=2, default=(-1.2, -2.3), metavar=("X", "Y"))
    p.add_argument("--steps", type=int, default=7, help="eye-focus scrub steps per case")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--cases", nargs="*", help="labels of CASES to run (default: all)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from fastapi.testclient import TestClient

    from gazelayer.web import ViewerConfig, create_app

    config = ViewerConfig()
    print(
        f"scene {args.scene}, gaze {tuple(args.gaze_deg)} deg, full {config.full_px} px, "
        f"preview {config.preview_px} px, {args.threads} thread(s)"
    )
    print(f"{'case':24s} {'mode':14s} {'preview':>9s} {'full':>9s} {'scrub/step':>11s} {'round trip':>11s}")
    with TestClient(create_app(config)) as client:
        for k, (label, arch, acc) in enumerate(CASES):
            if args.cases and label not in args.cases:
                continue
            base = {
                "scene": args.scene,
                "gaze_x_deg": args.gaze_deg[0],
                "gaze_y_deg": args.gaze_deg[1],
                "accuracy_deg": acc,
                "architecture": arch,
                "client_id": f"bench{k}",
            }

            def ask(base=base, **kw) -> tuple[dict, float]:
                t0 = time.perf_counter()
                r = client.post("/api/compute", json=base | kw)
                r.raise_for_status()
                return r.json(), time.perf_counter() - t0

            preview, _ = ask(size_px=config.preview_px)
            full, _ = ask()
            assert full["decomposed"], full
            server, trip = [], []
            for i in range(args.steps):
                d, rt = ask(true_focus_dpt=round(0.6 + 0.35 * i, 3))
                assert not d["decomposed"] and not d["cached"], d
                server.append(d["seconds"])
                trip.append(rt)
            ms = lambda xs: f"{1e3 * statistics.median(xs):8.0f}ms"  # noqa: E731
            print(
                f"{label:24s} {str(full['mode'] or '-'):14s} {ms([preview['seconds']])} {ms([full['seconds']])} "
                f"{ms(server):>11s} {ms(trip):>11s}"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
