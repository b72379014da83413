"""The web viewer in a real browser: headless Chromium (Debian's ``chromium``) driven by Playwright.

The server runs the viewer at its default resolution (256 px at the prototype's pitch) with a
small NTF effort, on a test scene of known depth (a slanted plane) and the built-in scenes. The
tests click, drag sliders, type arrow keys, reload, upload a 3:2 image, stop the server, and
check what a user would see at 1400 x 900, 800 and 400 px wide.

The same code path writes the README's screenshot: set ``GAZELAYER_SCREENSHOT=docs/screenshot.png``
(that test then runs the viewer's default configuration, full effort included); otherwise the
screenshot goes to a temporary folder and is only checked. ``GAZELAYER_CHROMIUM`` names another
Chromium binary. The eye-focus scrub prints its time per step (a benchmark figure, not asserted).
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import shutil
import socket
import statistics
import threading
import time
import urllib.parse

import numpy as np
import pytest
from PIL import Image

pytestmark = pytest.mark.browser

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TIMEOUT_MS = 90_000
PROTO_PITCH_DEG = 46 / 1440
FULL_PX = 256
SCREENSHOT_QUERY = "?scene=shelf&gx=-1.2&gy=-2.3&acc=1.6&verr=0&arch=ours&cmp=varifocal"


def _chromium() -> str | None:
    for candidate in (
        os.environ.get("GAZELAYER_CHROMIUM"),
        "/usr/bin/chromium",
        shutil.which("chromium"),
        shutil.which("chromium-browser"),
    ):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


class Server:
    """The viewer served by uvicorn on a free loopback port, in a thread of this process."""

    def __init__(
        self,
        default_config: bool = False,
        *,
        upload_dir: pathlib.Path | None = None,
        port: int = 0,
        max_upload_bytes: int = 16 * 2**20,
    ) -> None:
        import uvicorn

        from gazelayer.web import SceneStore, ViewerConfig, create_app
        from test_web_api import SMALL_EFFORT, ramp_scene

        if default_config:
            config = ViewerConfig(upload_dir=upload_dir)
        else:
            config = ViewerConfig(
                full_px=FULL_PX,
                preview_px=64,
                effort=SMALL_EFFORT,
                preview_effort=SMALL_EFFORT,
                upload_dir=upload_dir,
                max_upload_bytes=max_upload_bytes,
            )
        store = SceneStore(config.full_px, config.fov_rad, upload_dir=config.upload_dir)
        store.add(ramp_scene(config.full_px, config.full_px * PROTO_PITCH_DEG), "ramp")
        app = create_app(config, store=store, default_scene="ramp")
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a restart on the same port
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}/"
        self.server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if time.monotonic() > deadline or not self.thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.05)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)
        self.sock.close()


@pytest.fixture(scope="module")
def server():
    s = Server()
    try:
        yield s
    finally:
        s.stop()


@pytest.fixture(scope="module")
def browser():
    binary = _chromium()
    if binary is None:
        pytest.skip(
            "no Chromium binary found (install Debian's package: apt-get install chromium, "
            "or set GAZELAYER_CHROMIUM); the browser test needs it"
        )
    sync_api = pytest.importorskip("playwright.sync_api", reason="the browser test needs Playwright")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=binary, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def open_page(browser):
    """``open_page(url, width=1400, height=900)``: a fresh page; at the end of the test no
    page error may have happened."""
    pages = []

    def make(url: str, width: int = 1400, height: int = 900):
        pg = browser.new_page(viewport={"width": width, "height": height})
        pg.errors = []
        pg.on("pageerror", lambda exc: pg.errors.append(str(exc)))
        pg.set_default_timeout(TIMEOUT_MS)
        pg.goto(url)
        pages.append(pg)
        return pg

    yield make
    for pg in pages:
        assert pg.errors == []
        pg.close()


def _request_id(pg) -> int:
    return int(pg.get_attribute("#status", "data-request-id"))


def _wait_refined(pg, after_id: int) -> int:
    """Wait until the page shows a full-size result newer than request ``after_id``."""
    pg.wait_for_function(
        "(n) => { const s = document.getElementById('status');"
        " return s.dataset.state === 'refined' && Number(s.dataset.requestId) > n; }",
        arg=after_id,
        timeout=TIMEOUT_MS,
    )
    return _request_id(pg)


def _readout(pg) -> dict:
    hw = pg.get_attribute("#volume", "data-half-width-dpt")
    return {
        "mode": pg.get_attribute("#mode", "data-mode"),
        "half_width_dpt": float(hw) if hw else None,
        "perceived": pg.get_attribute("#perceived", "src"),
        "error": pg.inner_text("#error"),
    }


def _drag_slider(pg, selector: str, fraction: float, steps: int = 8, pause_s: float = 0.02) -> None:
    """Drag a range input's thumb with the mouse to ``fraction`` of its track."""
    box = pg.locator(selector).bounding_box()
    y = box["y"] + box["height"] / 2
    current = pg.eval_on_selector(selector, "e => (e.value - e.min) / (e.max - e.min)")
    pg.mouse.move(box["x"] + 8 + current * (box["width"] - 16), y)
    pg.mouse.down()
    for k in range(1, steps + 1):
        f = current + (fraction - current) * k / steps
        pg.mouse.move(box["x"] + 8 + f * (box["width"] - 16), y)
        time.sleep(pause_s)
    pg.mouse.move(
        box["x"] + fraction * box["width"] + (10 if fraction >= 1 else -10 if fraction <= 0 else 0), y
    )
    pg.mouse.up()


def _answers(r) -> list[dict]:
    """The parts of a compute answer (NDJSON, or one JSON object), each its own dict."""
    return [json.loads(line) for line in r.text().splitlines() if line.strip()]


def _full_answers(parts: list[dict]) -> list[dict]:
    """Whole answers from parts: an image part merged with the metrics part of its request."""
    out: dict[int, dict] = {}
    for p in parts:
        if p.get("stale") and p.get("part") is None:
            continue
        rid = p["request_id"]
        if p.get("part") in ("image", "full"):
            out[rid] = dict(p)
        elif p.get("part") == "metrics" and rid in out:
            out[rid] |= {k: v for k, v in p.items() if k != "images"}
            out[rid]["images"] = out[rid]["images"] | p["images"]
    return list(out.values())


def _in_viewport(pg, selector: str) -> bool:
    box = pg.locator(selector).bounding_box()
    vp = pg.viewport_size
    return (
        box is not None
        and box["x"] >= 0
        and box["y"] >= 0
        and box["x"] + box["width"] <= vp["width"]
        and box["y"] + box["height"] <= vp["height"]
    )


def _click_scene(pg, fx: float, fy: float) -> None:
    img = pg.locator("#scene-image").bounding_box()
    pg.mouse.click(img["x"] + fx * img["width"], img["y"] + fy * img["height"])


def _query(pg) -> dict:
    return dict(urllib.parse.parse_qsl(urllib.parse.urlparse(pg.url).query))


def test_first_view_at_1400x900_is_real_resolution_and_above_the_fold(server, open_page):
    pg = open_page(server.url)
    _wait_refined(pg, 0)
    assert pg.evaluate("() => document.getElementById('perceived').naturalWidth") >= 256
    for selector in ("#scene-image", "#perceived", "#metrics", "#mode", "#volume"):
        assert _in_viewport(pg, selector), selector
    assert "PSNR" in pg.inner_text("#metrics") and "SSIM" in pg.inner_text("#metrics")
    info = pg.inner_text("#scene-info")
    assert "0.0319°/px" in info and "the prototype's pitch" in info
    assert "request" not in pg.inner_text("#status")  # no internal counters on the page


def test_click_and_accuracy_slider_change_mode_and_volume(server, open_page):
    pg = open_page(server.url)
    last = _wait_refined(pg, 0)
    start = _readout(pg)
    assert start["error"] == "" and start["mode"] in {"varifocal", "panel_aligned", "layered"}
    assert start["perceived"].startswith("data:image/png;base64,")

    # the eye looks at a point of the scene: the gaze marker follows the click
    _click_scene(pg, 0.3, 0.7)
    last = _wait_refined(pg, last)
    img = pg.locator("#scene-image").bounding_box()
    marker = pg.locator("#gaze-true").bounding_box()
    assert abs(marker["x"] + marker["width"] / 2 - (img["x"] + 0.3 * img["width"])) < 3
    assert abs(marker["y"] + marker["height"] / 2 - (img["y"] + 0.7 * img["height"])) < 3
    assert pg.locator("#gaze-cursor").is_hidden()  # nothing pending
    clicked = _readout(pg)

    # a precise tracker: a thin view volume, varifocal mode
    _drag_slider(pg, "#accuracy", 0.0)
    last = _wait_refined(pg, last)
    precise = _readout(pg)
    assert float(pg.input_value("#accuracy")) == pytest.approx(0.05)
    assert precise["mode"] == "varifocal", precise
    assert precise["perceived"] != clicked["perceived"] or clicked["mode"] == "varifocal"

    # a poor tracker: the volume widens and the display goes layered
    _drag_slider(pg, "#accuracy", 1.0)
    last = _wait_refined(pg, last)
    poor = _readout(pg)
    assert float(pg.input_value("#accuracy")) == pytest.approx(4.0)
    assert poor["half_width_dpt"] > precise["half_width_dpt"] + 0.1
    assert poor["mode"] == "layered", poor
    assert poor["perceived"] != precise["perceived"] and poor["error"] == ""

    # the depth strip was drawn, and says in words what it shows
    painted = pg.evaluate(
        "() => { const c = document.getElementById('depth-strip');"
        " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
        " let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; }"
    )
    assert painted > 1000
    label = pg.get_attribute("#depth-strip", "aria-label")
    assert "View volume" in label and "Eye focus" in label


def test_eye_focus_slider_re_perceives_without_decomposing(server, open_page):
    pg = open_page(server.url + "?scene=ramp&gx=0.5&gy=0&acc=3")
    last = _wait_refined(pg, 0)
    before = _readout(pg)
    assert before["mode"] == "layered"
    responses = []
    pg.on("requestfinished", lambda q: responses.append(q) if q.url.endswith("/api/compute") else None)
    t0 = time.perf_counter()
    _drag_slider(pg, "#true-focus", 0.6, steps=12, pause_s=0.05)
    last = _wait_refined(pg, last)
    wall = time.perf_counter() - t0
    parts = [p for q in responses if (r := q.response()) and r.status == 200 for p in _answers(r)]
    shown = [a for a in _full_answers(parts) if not a["stale"]]
    assert shown, "no answer during the drag"
    assert all(a["decomposed"] is False for a in shown)  # the same patterns, perceived again
    assert all(a["size_px"] == FULL_PX for a in shown)  # no preview needed
    assert _readout(pg)["perceived"] != before["perceived"]
    assert not pg.is_checked("#focus-follows-gaze")
    assert pg.get_attribute("#timing", "data-decomposed") == "false"
    server_ms = [1e3 * a["seconds"] for a in shown if not a["cached"] and "seconds" in a]
    print(
        f"\neye-focus scrub at {FULL_PX} px (layered, test effort): {len(shown)} steps shown in {wall:.2f} s; "
        f"server {statistics.median(server_ms):.0f} ms per step (median)"
    )


def test_target_beyond_the_reachable_range_names_the_range(server, open_page):
    pg = open_page(server.url + "?scene=hall&acc=0.5")
    last = _wait_refined(pg, 0)
    _click_scene(pg, 211.5 / 256, 202.5 / 256)  # the hall's near object, 6.6 dpt
    _wait_refined(pg, last)
    notices = pg.inner_text("#notices")
    assert "reachable range 0.00–5.00 dpt" in notices and "6.6" in notices
    assert "clamped" in pg.inner_text("#volume")
    assert _in_viewport(pg, "#notices")


def test_per_display_readouts_and_comparison(server, open_page):
    pg = open_page(server.url + "?scene=ramp&acc=2")
    last = _wait_refined(pg, 0)
    assert pg.locator("#volume").is_visible() and pg.locator("#reading").is_visible()
    pg.select_option("#architecture", "conventional")
    last = _wait_refined(pg, last)
    assert pg.locator("#volume").is_hidden() and pg.locator("#reading").is_hidden()
    assert pg.locator("#tracker-note").is_visible()
    assert pg.get_attribute("#mode", "data-mode") == "" and "no modes" in pg.inner_text("#mode")
    assert "one fixed plane" in pg.inner_text("#mode")
    assert "0.50 dpt" in pg.inner_text("#layers")
    pg.select_option("#architecture", "varifocal")
    last = _wait_refined(pg, last)
    assert "moved to the inferred focus" in pg.inner_text("#mode")  # what it does, not "fixed design"
    pg.select_option("#architecture", "ours")
    pg.select_option("#compare", "varifocal")
    _wait_refined(pg, last)
    assert pg.locator("#compare-panel").is_visible()
    assert "ours vs. varifocal" in pg.inner_text("#compare-title")
    for selector in ("#compare-perceived", "#ssim-a", "#ssim-b"):
        assert pg.get_attribute(selector, "src").startswith("data:image/png")
    assert "SSIM" in pg.inner_text("#compare-metrics")


def test_keyboard_gaze_and_help(server, open_page):
    pg = open_page(server.url + "?scene=ramp&gx=0&gy=0")
    last = _wait_refined(pg, 0)
    pg.focus("#scene-box")
    for _ in range(4):
        pg.keyboard.press("ArrowRight")
    pg.keyboard.press("Shift+ArrowDown")
    assert pg.locator("#gaze-cursor").is_visible()  # a cursor, not yet looked at
    assert _query(pg)["gx"] == "0.000"
    pg.keyboard.press("Enter")
    _wait_refined(pg, last)
    fov = FULL_PX * PROTO_PITCH_DEG
    q = _query(pg)
    assert float(q["gx"]) == pytest.approx(4 * fov / 32, abs=2.5e-3)  # rounded to 0.001 deg a step
    assert float(q["gy"]) == pytest.approx(fov / 8, abs=1e-3)
    assert pg.locator("#gaze-cursor").is_hidden()
    assert f"({float(q['gx']):.2f}°" in pg.get_attribute("#scene-box", "aria-label")  # text alternative

    # hover help for the sets and the volume
    for key, words in (("V", "vergence"), ("W", "gaze"), ("U", "95 %"), ("volume", "reachable range")):
        pg.hover(f"#legend [data-help={key}]")
        assert pg.locator("#tip").is_visible() and words in pg.inner_text("#tip")
    pg.mouse.move(1, 1)
    strip = pg.locator("#depth-strip").bounding_box()
    pg.mouse.move(strip["x"] + strip["width"] / 2, strip["y"] + strip["height"] / 2)
    assert "dpt" in pg.inner_text("#tip") and "maximum" in pg.inner_text("#tip")

    # the depth-map view of the scene
    pg.click("#view-depth")
    assert pg.get_attribute("#scene-image", "src").endswith("/depth.png")
    assert pg.locator("#depth-legend").is_visible() and _query(pg)["view"] == "depth"


def test_reload_restores_the_state_from_the_url(server, open_page):
    pg = open_page(server.url + "?scene=candle")
    last = _wait_refined(pg, 0)
    _click_scene(pg, 0.6, 0.35)
    last = _wait_refined(pg, last)
    _drag_slider(pg, "#vergence-error", 0.7)
    last = _wait_refined(pg, last)
    pg.select_option("#architecture", "varifocal")
    last = _wait_refined(pg, last)
    before = {
        "query": _query(pg),
        "verr": pg.input_value("#vergence-error"),
        "marker": pg.locator("#gaze-true").bounding_box(),
        "perceived": _readout(pg)["perceived"],
    }
    assert before["query"]["scene"] == "candle" and before["query"]["arch"] == "varifocal"
    pg.reload()
    _wait_refined(pg, 0)
    assert _query(pg) == before["query"]
    assert pg.input_value("#scene-select") == "candle" and pg.input_value("#architecture") == "varifocal"
    assert pg.input_value("#vergence-error") == before["verr"]
    marker = pg.locator("#gaze-true").bounding_box()
    assert abs(marker["x"] - before["marker"]["x"]) < 2 and abs(marker["y"] - before["marker"]["y"]) < 2
    assert _readout(pg)["perceived"] == before["perceived"]  # the same view
    assert "from cache" in pg.inner_text("#status")  # identical settings: not recomputed


def _upload_files(w: int, h: int) -> tuple[bytes, bytes]:
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack([(xx * 7) % 256, (yy * 5) % 256, ((xx // 8 + yy // 8) % 2) * 200], -1).astype(np.uint8)
    cbuf = io.BytesIO()
    Image.fromarray(rgb).save(cbuf, format="PNG")
    depth = np.where(xx < w // 2, 0.8, 2.2).astype(np.float32)
    dbuf = io.BytesIO()
    np.save(dbuf, depth)
    return cbuf.getvalue(), dbuf.getvalue()


def test_a_3_2_upload_is_shown_at_3_2_in_every_panel(server, open_page):
    pg = open_page(server.url)
    last = _wait_refined(pg, 0)
    color, depth = _upload_files(240, 160)
    pg.click("#upload-box summary")
    pg.set_input_files(
        'input[name="color"]', files=[{"name": "wide.png", "mimeType": "image/png", "buffer": color}]
    )
    pg.set_input_files(
        'input[name="depth"]',
        files=[{"name": "wide.npy", "mimeType": "application/octet-stream", "buffer": depth}],
    )
    pg.click("#upload-form button[type=submit]")
    pg.wait_for_function("() => document.getElementById('upload-message').textContent.startsWith('added')")
    _wait_refined(pg, last)
    assert pg.input_value("#scene-select").startswith("wide")
    for selector in ("#scene-image", "#perceived", "#ground-truth", "#front-pattern", "#back-pattern"):
        box = pg.locator(selector).bounding_box()
        assert box["width"] / box["height"] == pytest.approx(1.5, rel=0.05), selector
        natural = pg.eval_on_selector(selector, "e => e.naturalWidth / e.naturalHeight")
        assert natural == pytest.approx(1.5, rel=0.05), selector

    # a bad upload speaks of the user's file
    pg.set_input_files(
        'input[name="color"]', files=[{"name": "x.png", "mimeType": "image/png", "buffer": b"not a png"}]
    )
    pg.click("#upload-form button[type=submit]")
    pg.wait_for_function(
        "() => document.getElementById('upload-message').textContent.includes('your colour image')"
    )
    assert "gazelayer-web" not in pg.inner_text("#upload-message")


@pytest.mark.parametrize("width, height", [(800, 1000), (400, 800)])
def test_narrow_layout_keeps_the_scene_and_its_result_adjacent(server, open_page, width, height):
    pg = open_page(server.url + "?scene=shelf", width, height)
    last = _wait_refined(pg, 0)
    _click_scene(pg, 0.3, 0.2)
    _wait_refined(pg, last)
    scene_box = pg.locator("#scene-image").bounding_box()
    seen = pg.locator("#perceived").bounding_box()
    assert _in_viewport(pg, "#scene-image") and _in_viewport(pg, "#perceived")
    # side by side: the perceived image right of the scene, in the same row
    assert seen["x"] >= scene_box["x"] + scene_box["width"] - 1
    assert seen["y"] < scene_box["y"] + scene_box["height"] and scene_box["y"] < seen["y"] + seen["height"]
    assert pg.evaluate("() => document.documentElement.scrollWidth") <= width  # no sideways scrolling
    # the strip's canvas is drawn at its displayed size: its text stays 12 css px
    css_w = pg.eval_on_selector("#depth-strip", "e => e.clientWidth")
    assert pg.eval_on_selector("#depth-strip", "e => e.width / devicePixelRatio") == pytest.approx(
        css_w, abs=1
    )


def test_a_stopped_server_shows_the_unreachable_state(open_page):
    own = Server()
    try:
        pg = open_page(own.url + "?scene=ramp")
        _wait_refined(pg, 0)
        before = _readout(pg)["perceived"]
    finally:
        own.stop()
    _click_scene(pg, 0.8, 0.5)
    pg.wait_for_function("() => document.getElementById('status').dataset.state === 'unreachable'")
    assert "unreachable" in pg.inner_text("#status") and pg.locator("#banner").is_visible()
    assert "stale" in pg.inner_text("#banner")
    assert pg.locator("#result-panel .imgwrap.stale").count() == 2  # the last result, marked stale
    assert _readout(pg)["perceived"] == before
    assert pg.locator("#gaze-cursor").is_visible()  # the new gaze: pending, not shown as done


@pytest.fixture(scope="module")
def screenshot_path(tmp_path_factory) -> pathlib.Path:
    env = os.environ.get("GAZELAYER_SCREENSHOT")
    return pathlib.Path(env) if env else tmp_path_factory.mktemp("shot") / "screenshot.png"


def test_screenshot(server, open_page, screenshot_path):
    """The README's screenshot: the shelf, a moderate tracker, ours compared with varifocal."""
    own = Server(default_config=True) if os.environ.get("GAZELAYER_SCREENSHOT") else None
    try:
        pg = open_page((own or server).url + SCREENSHOT_QUERY)
        _wait_refined(pg, 0)
        assert _readout(pg)["error"] == ""
        screenshot_path.parent.mkdir(parents=True, exist_ok=True)
        pg.screenshot(path=str(screenshot_path), full_page=True)
    finally:
        if own is not None:
            own.stop()
    data = screenshot_path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = Image.open(io.BytesIO(data)).size
    assert w == 1400 and h >= 900


def test_the_latest_value_wins_after_a_scripted_drag(server, open_page):
    """A quick drag of the eye-focus slider: no answer is shown over a newer one, and after the
    release at most one image (the step then running) comes before the released value's."""
    pg = open_page(server.url + "?scene=ramp&gx=0.5&gy=0&acc=3")
    last = _wait_refined(pg, 0)
    pg.evaluate("() => { window.gazelayerTimings.length = 0; }")
    _drag_slider(pg, "#true-focus", 0.75, steps=24, pause_s=0.01)
    released = pg.evaluate("() => performance.now()")
    target = float(pg.input_value("#true-focus"))
    _wait_refined(pg, last)
    pg.wait_for_function(
        "(f) => { const t = window.gazelayerTimings; return t.length && t[t.length - 1].true_focus_dpt === f"
        " && document.getElementById('metrics').dataset.pending === 'false'; }",
        arg=target,
    )
    timings = pg.evaluate("() => window.gazelayerTimings")
    ids = [t["request_id"] for t in timings]
    assert ids == sorted(set(ids))  # each image newer than the one before it
    after = [t for t in timings if t["image_ms"] > released]
    assert 1 <= len(after) <= 2, after
    assert after[-1]["true_focus_dpt"] == target
    assert f"perceived at {target:.2f} dpt" in pg.inner_text("#perceived-caption")
    assert "PSNR" in pg.inner_text("#metrics")
    assert f"ground truth at {target:.2f} dpt" in pg.inner_text("#truth-caption")


def _upload_in_page(pg, color: bytes, depth: bytes, unit: str = "", dname: str = "d.npy") -> str:
    pg.evaluate("() => { document.getElementById('upload-box').open = true; }")
    pg.set_input_files(
        'input[name="color"]', files=[{"name": "kept.png", "mimeType": "image/png", "buffer": color}]
    )
    pg.set_input_files(
        'input[name="depth"]',
        files=[{"name": dname, "mimeType": "application/octet-stream", "buffer": depth}],
    )
    pg.select_option('select[name="depth_unit"]', unit)
    pg.evaluate("() => { document.getElementById('upload-message').textContent = ''; }")
    pg.click("#upload-form button[type=submit]")
    pg.wait_for_function(
        "() => { const t = document.getElementById('upload-message').textContent; return t && t !== 'uploading…'; }"
    )
    return pg.inner_text("#upload-message")


def test_uploads_survive_a_restart_and_a_gone_scene_says_so(open_page, tmp_path):
    """An upload with its depth in metres is read in metres; the server stops (the idle page
    notices within the heartbeat), comes back on its upload folder (the scene is still there),
    then comes back without it (the page says the scene is gone, marks what it shows stale,
    offers to upload again and no longer lists it as a choice)."""
    kept = tmp_path / "uploads"
    first = Server(upload_dir=kept)
    port = first.port
    try:
        pg = open_page(first.url)
        last = _wait_refined(pg, 0)
        color, depth = _upload_files(96, 64)  # depths 0.8 and 2.2: metres here
        message = _upload_in_page(pg, color, depth, unit="m")
        assert message.startswith("added") and "read as metres (as given)" in message, message
        assert "kept across restarts" in message
        _wait_refined(pg, last)
        name = pg.input_value("#scene-select")
        assert "Depths 0.45–1.25 dpt" in pg.inner_text("#scene-info")  # 1/2.2 and 1/0.8
    finally:
        first.stop()
    t0 = time.monotonic()
    pg.wait_for_function(
        "() => document.getElementById('status').dataset.state === 'unreachable'", timeout=15_000
    )
    print(f"\nheartbeat: an idle page noticed the stopped server after {time.monotonic() - t0:.1f} s")
    assert pg.locator("#result-panel .imgwrap.stale").count() == 2

    second = Server(upload_dir=kept, port=port)
    try:
        pg.wait_for_function("() => document.getElementById('banner').hidden", timeout=30_000)
        assert name in pg.eval_on_selector_all(
            "#scene-select option:not([disabled])", "os => os.map(o => o.value)"
        )
        assert pg.locator("#result-panel .imgwrap.stale").count() == 0
    finally:
        second.stop()

    third = Server(port=port)  # no upload folder: the upload is gone
    try:
        pg.wait_for_function(
            "() => document.getElementById('banner').textContent.includes('no longer on the server')",
            timeout=40_000,
        )
        assert name in pg.inner_text("#banner") and "stale" in pg.inner_text("#banner")
        assert pg.locator("#result-panel .imgwrap.stale").count() == 2
        gone = pg.eval_on_selector_all(
            "#scene-select option", "os => os.map(o => [o.value, o.disabled, o.textContent])"
        )
        assert [g for g in gone if g[0] == name] == [[name, True, f"{name} (gone from the server)"]]
        pg.click("#upload-again")
        assert pg.evaluate("() => document.getElementById('upload-box').open")
        # choosing another scene clears the banner
        pg.select_option("#scene-select", "ramp")
        _wait_refined(pg, 0)
        assert pg.locator("#banner").is_hidden() and pg.locator("#result-panel .imgwrap.stale").count() == 0
    finally:
        third.stop()


def test_bodies_over_their_limit_are_413_in_mib(open_page):
    own = Server(max_upload_bytes=2**19)  # a small file limit: 0.5 MiB
    try:
        pg = open_page(own.url)
        _wait_refined(pg, 0)
        status, detail = pg.evaluate(
            "async () => { const r = await fetch('/api/compute', {method: 'POST', headers: {'Content-Type':"
            " 'application/json'}, body: 'x'.repeat(70000)}); return [r.status, (await r.json()).detail]; }"
        )
        assert status == 413 and "0.0625 MiB" in detail and "bytes" not in detail
        assert pg.text_content("#upload-limit") == "each file at most 0.5 MiB"
        _, depth = _upload_files(16, 16)
        message = _upload_in_page(pg, b"\0" * (2**19 + 1), depth)
        assert "larger than the limit of 0.5 MiB" in message, message
    finally:
        own.stop()


def test_at_800x900_the_slider_and_the_image_are_above_the_fold_and_help_is_described(server, open_page):
    pg = open_page(server.url + "?scene=shelf&acc=1.6", 800, 900)
    _wait_refined(pg, 0)
    for selector in ("#scene-image", "#perceived", "#true-focus", "#metrics"):
        assert _in_viewport(pg, selector), selector
    assert pg.evaluate("() => document.documentElement.scrollWidth") <= 800
    terms = pg.eval_on_selector_all(
        ".help",
        "es => es.map(e => { const ref = e.getAttribute('aria-describedby');"
        " const d = ref && document.getElementById(ref); return [e.tabIndex, ref, d ? d.textContent.trim() : ''] })",
    )
    assert len(terms) >= 10
    for tab_index, ref, text in terms:
        assert tab_index < 0 and ref and len(text) > 20, (tab_index, ref, text)
    # keyboard users reach the explanations through the glossary's summary, not through each term
    pg.focus("#glossary summary")
    pg.keyboard.press("Enter")
    assert pg.locator("#help-V").is_visible()


def test_a_long_decomposition_shows_its_progress(server, open_page, monkeypatch):
    """The static light field's decomposition takes minutes at full effort: the page says which
    step it is at, with a progress bar and the time so far (a slowed decomposition here)."""
    from gazelayer.web import pipeline

    real = pipeline.decompose

    def slowed(scene_, kind, reading, *, effort, report):
        if kind.value == "static_lf":
            for i in range(6):
                report("decomposing", i, 6)
                time.sleep(0.4)
        return real(scene_, kind, reading, effort=effort, report=report)

    monkeypatch.setattr(pipeline, "decompose", slowed)
    pg = open_page(server.url + "?scene=ramp&arch=static_lf&gx=0.31&gy=0.17")
    pg.wait_for_function(
        "() => /decomposing.* · iteration [1-5]\\/6 · \\d+ s/.test(document.getElementById('status-text').textContent)"
    )
    assert pg.locator("#progress").is_visible()
    _wait_refined(pg, 0)
    assert pg.locator("#progress").is_hidden()
