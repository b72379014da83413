"""The eye-focus scrub of the web viewer in Chromium (issue 31): input -> image, per display.

The viewer runs at its default configuration (256 px at the prototype's pitch, the default
effort, the torch threads and heap settings of ``gazelayer serve``) in this process (uvicorn on a loopback port); headless Chromium (Playwright,
``/usr/bin/chromium`` or ``GAZELAYER_CHROMIUM``) opens it at 1400 x 900 on the shelf with a
1.6 deg tracker. For each display it

0. opens the page on it and waits for the first full-size image (its decomposition included:
   the preview, then the full size), the time printed as ``first``;
1. takes ``--steps`` single steps of the eye-focus slider (one input event, 0.2 dpt each), waiting for
   each step's image and quality: the browser's input -> image and the server's time of each
   stage (perceive, ground truth, metrics = PSNR and SSIM, FLIP, encode = the PNGs), medians;
2. drags the slider with the mouse (``--drag-events`` moves, one every ``--interval-ms``) and
   releases it: input -> image of every image shown during the drag (median, 95th percentile,
   maximum, from the input event that asked for the value an image shows to its decoded image on
   the page), how many images were shown, and release -> the released value's image.

Usage::

    python benchmarks/bench_web_scrub.py                      # every display of the page's first four
    python benchmarks/bench_web_scrub.py --displays ours_layered varifocal --json out/scrub.json
    python benchmarks/bench_web_scrub.py --static-lf           # also the static light field (its first image takes seconds)
    python benchmarks/bench_web_scrub.py --threads 2           # torch on both cores (slower here: Chromium shares them)

The figures depend on the machine's load: the script prints ``/proc/loadavg`` before and after,
and the process's CPU time beside the wall time.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import socket
import statistics
import threading
import time

import torch

from gazelayer.cli.options import write_json

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
DISPLAYS = ("varifocal", "ours_panel_aligned", "ours_layered", "conventional", "ours")
QUERY = "?scene=shelf&gx=-1.2&gy=-2.3&acc=1.6&verr=0&focus=1.00&arch={arch}"
STAGES = ("perceive", "ground_truth", "metrics", "flip", "encode")


def _loadavg() -> str:
    try:
        return pathlib.Path("/proc/loadavg").read_text().split(" ")[:3].__str__()
    except OSError:
        return "n/a"


class _Viewer:
    def __init__(self) -> None:
        import uvicorn

        from gazelayer.web import ViewerConfig, create_app

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}/"
        self.server = uvicorn.Server(uvicorn.Config(create_app(ViewerConfig()), log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        while not self.server.started:
            time.sleep(0.05)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(15)
        self.sock.close()


def _wait_quality(pg, after_id: int, timeout_ms: int) -> None:
    pg.wait_for_function(
        "(n) => { const t = window.gazelayerTimings; const e = t[t.length - 1];"
        " return e && e.request_id > n && e.metrics_ms !== undefined && e.painted_ms !== undefined; }",
        arg=after_id,
        timeout=timeout_ms,
    )


def _last_id(pg) -> int:
    return pg.evaluate(
        "() => { const t = window.gazelayerTimings; return t.length ? t[t.length - 1].request_id : 0; }"
    )


def _pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, round(q * (len(xs) - 1))))]


def _steps(pg, n: int, timeout_ms: int) -> dict:
    """Single arrow-key steps of the slider, each waited for."""
    pg.focus("#true-focus")
    rows = []
    for _ in range(n):
        before = _last_id(pg)
        pg.evaluate(  # one input event: the slider 0.2 dpt further (a value not asked for before)
            "() => { const s = document.getElementById('true-focus'); s.value = (Number(s.value) + 0.2).toFixed(2);"
            " s.dispatchEvent(new Event('input', { bubbles: true })); }"
        )
        _wait_quality(pg, before, timeout_ms)
        rows.append(pg.evaluate("() => window.gazelayerTimings[window.gazelayerTimings.length - 1]"))
    stage = {s: statistics.median(1e3 * r["stage_seconds"][s] for r in rows) for s in STAGES}
    return {
        "input_to_image_ms": statistics.median(r["painted_ms"] - r["input_ms"] for r in rows),
        "input_to_quality_ms": statistics.median(r["metrics_ms"] - r["input_ms"] for r in rows),
        "server_image_ms": statistics.median(1e3 * r["server_image_s"] for r in rows),
        "stages_ms": stage,
    }


def _drag(pg, events: int, interval_s: float, timeout_ms: int) -> dict:
    """A mouse drag of the slider from 20 % to 80 % of its track, then the release."""
    pg.evaluate("() => { window.gazelayerTimings.length = 0; }")
    box = pg.locator("#true-focus").bounding_box()
    y = box["y"] + box["height"] / 2
    x = lambda f: box["x"] + 8 + f * (box["width"] - 16)
    pg.mouse.move(x(0.2), y)
    pg.mouse.down()
    t0 = time.perf_counter()
    for k in range(1, events + 1):
        pg.mouse.move(x(0.2 + 0.6 * k / events), y)
        time.sleep(max(0.0, t0 + k * interval_s - time.perf_counter()))
    pg.mouse.up()
    released = pg.evaluate("() => performance.now()")
    target = float(pg.input_value("#true-focus"))
    pg.wait_for_function(
        "(f) => { const t = window.gazelayerTimings; const e = t[t.length - 1];"
        " return e && e.true_focus_dpt === f && e.painted_ms !== undefined; }",
        arg=target,
        timeout=timeout_ms,
    )
    rows = pg.evaluate("() => window.gazelayerTimings")
    lat = [r["painted_ms"] - r["input_ms"] for r in rows if "painted_ms" in r]
    return {
        "images": len(rows),
        "median_ms": statistics.median(lat),
        "p95_ms": _pct(lat, 0.95),
        "max_ms": max(lat),
        "release_to_final_ms": rows[-1]["painted_ms"] - released,
        "images_after_release": sum(r["image_ms"] > released for r in rows),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--displays", nargs="*", default=list(DISPLAYS), help="architectures (DisplayKind names)")
    p.add_argument(
        "--static-lf",
        action="store_true",
        help="also the static light field (its first image takes seconds: its decomposition)",
    )
    p.add_argument("--steps", type=int, default=5, help="single slider steps per display")
    p.add_argument("--drag-events", type=int, default=30, help="mouse moves of the drag")
    p.add_argument("--interval-ms", type=float, default=33.0, help="time between the drag's moves")
    p.add_argument("--timeout-s", type=float, default=900.0, help="longest wait for one image")
    p.add_argument("--json", type=pathlib.Path, help="write the figures here")
    p.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads of the server (default: what `gazelayer serve` uses, $OMP_NUM_THREADS or 1)",
    )
    args = p.parse_args(argv)
    from playwright.sync_api import sync_playwright

    from gazelayer.cli import torch_threads
    from gazelayer.heap import keep_temporaries_in_heap

    keep_temporaries_in_heap()  # as the gazelayer command does at start
    threads = torch_threads(args.threads)
    if threads is not None:  # None: an $OMP_NUM_THREADS torch reads itself, as `gazelayer` leaves it
        torch.set_num_threads(threads)

    displays = list(args.displays) + (["static_lf"] if args.static_lf else [])
    binary = os.environ.get("GAZELAYER_CHROMIUM", "/usr/bin/chromium")
    load0, cpu0, wall0 = _loadavg(), time.process_time(), time.perf_counter()
    print(f"load {load0}; torch threads {torch.get_num_threads()}; cpus {os.cpu_count()}")
    viewer = _Viewer()
    out: dict = {"load_before": load0, "torch_threads": torch.get_num_threads(), "displays": {}}
    timeout_ms = int(1e3 * args.timeout_s)
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=binary, args=CHROMIUM_ARGS)
            pg = browser.new_page(viewport={"width": 1400, "height": 900})
            head = f"{'display':20s} {'first':>6s} {'step':>6s} " + " ".join(f"{s:>12s}" for s in STAGES)
            head += f" {'drag med':>9s} {'p95':>6s} {'max':>6s} {'imgs':>5s} {'release':>8s}"
            print(head)
            for arch in displays:
                opened = time.perf_counter()
                pg.goto(viewer.url + QUERY.format(arch=arch))
                pg.wait_for_function(
                    "() => document.getElementById('status').dataset.state === 'refined'", timeout=timeout_ms
                )
                pg.wait_for_function("() => window.gazelayerTimings.length > 0", timeout=timeout_ms)
                first_s = time.perf_counter() - opened
                steps = _steps(pg, args.steps, timeout_ms)
                drag = _drag(pg, args.drag_events, args.interval_ms / 1e3, timeout_ms)
                out["displays"][arch] = {"first_image_s": first_s, "steps": steps, "drag": drag}
                print(
                    f"{arch:20s} {first_s:6.1f} {steps['input_to_image_ms']:6.0f} "
                    + " ".join(f"{steps['stages_ms'][s]:12.1f}" for s in STAGES)
                    + f" {drag['median_ms']:9.0f} {drag['p95_ms']:6.0f} {drag['max_ms']:6.0f}"
                    f" {drag['images']:5d} {drag['release_to_final_ms']:8.0f}",
                    flush=True,
                )
            browser.close()
    finally:
        viewer.stop()
    out |= {
        "load_after": _loadavg(),
        "wall_s": time.perf_counter() - wall0,
        "cpu_s": time.process_time() - cpu0,
    }
    print(
        "first: page opened -> its first full-size image, decomposition included (s); "
        "step: input -> image of a single slider step (ms, median); stages: the server's (ms, median); "
        "drag: input -> image of the images shown (ms), images shown, release -> final image (ms)"
    )
    print(
        f"load after {out['load_after']}; wall {out['wall_s']:.1f} s, CPU {out['cpu_s']:.1f} s (this process)"
    )
    if args.json:
        write_json(args.json, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
