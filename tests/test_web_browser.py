"""The web viewer in a real browser: headless Chromium (Debian's ``chromium``) driven by Playwright.

Loads the page, clicks a point of a test scene of known depth (a slanted plane), moves the
tracker-accuracy slider and checks that the reported mode and view volume change as they must
and that the perceived image updates; then switches to a built-in scene for the screenshot.
The same code path writes the README's screenshot: set ``GAZELAYER_SCREENSHOT=docs/screenshot.png``
(it then also runs at the viewer's default size); otherwise the screenshot goes to a temporary
folder and is only checked. ``GAZELAYER_CHROMIUM`` names another Chromium binary.
"""

from __future__ import annotations

import os
import pathlib
import shutil
import socket
import threading
import time

import pytest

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
TIMEOUT_MS = 60_000
SCREENSHOT_SCENE, SCREENSHOT_GAZE, SCREENSHOT_ACCURACY = "shelf", (0.3, 0.12), 0.4  # slider fraction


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


@pytest.fixture(scope="module")
def screenshot_path(tmp_path_factory) -> pathlib.Path:
    env = os.environ.get("GAZELAYER_SCREENSHOT")
    return pathlib.Path(env) if env else tmp_path_factory.mktemp("shot") / "screenshot.png"


@pytest.fixture(scope="module")
def server_url():
    """The viewer served by uvicorn on a free loopback port, in a thread of this process."""
    import uvicorn

    from gazelayer.web import SceneStore, ViewerConfig, create_app
    from test_web_api import SMALL_EFFORT, ramp_scene

    config = (
        ViewerConfig()
        if os.environ.get("GAZELAYER_SCREENSHOT")
        else ViewerConfig(
            full_px=32, preview_px=16, fov_deg=3.0, effort=SMALL_EFFORT, preview_effort=SMALL_EFFORT
        )
    )
    store = SceneStore(config.full_px, config.fov_rad)
    store.add(ramp_scene(config.full_px, config.fov_deg), "ramp")
    app = create_app(config, store=store, default_scene="ramp")
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        sock.close()


@pytest.fixture(scope="module")
def page(server_url):
    binary = _chromium()
    if binary is None:
        pytest.skip(
            "no Chromium binary found (install Debian's package: apt-get install chromium, "
            "or set GAZELAYER_CHROMIUM); the browser test needs it"
        )
    sync_api = pytest.importorskip("playwright.sync_api", reason="the browser test needs Playwright")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=binary, args=CHROMIUM_ARGS)
        try:
            pg = browser.new_page(viewport={"width": 1400, "height": 900})
            errors: list[str] = []
            pg.on("pageerror", lambda exc: errors.append(str(exc)))
            pg.set_default_timeout(TIMEOUT_MS)
            pg.goto(server_url)
            pg.errors = errors
            yield pg
        finally:
            browser.close()


def _wait_refined(pg, after_id: int) -> int:
    """Wait until the page shows a refined (full-size) result newer than request ``after_id``."""
    pg.wait_for_function(
        "(n) => { const s = document.getElementById('status');"
        " return s.dataset.state === 'refined' && Number(s.dataset.requestId) > n; }",
        arg=after_id,
        timeout=TIMEOUT_MS,
    )
    return int(pg.get_attribute("#status", "data-request-id"))


def _readout(pg) -> dict:
    return {
        "mode": pg.get_attribute("#mode", "data-mode"),
        "half_width_dpt": float(pg.get_attribute("#volume", "data-half-width-dpt")),
        "perceived": pg.get_attribute("#perceived", "src"),
        "error": pg.inner_text("#error"),
    }


def _drag_slider(pg, selector: str, fraction: float) -> None:
    """Drag a range input's thumb with the mouse to ``fraction`` of its track."""
    box = pg.locator(selector).bounding_box()
    y = box["y"] + box["height"] / 2
    current = pg.eval_on_selector(selector, "e => (e.value - e.min) / (e.max - e.min)")
    pg.mouse.move(box["x"] + 8 + current * (box["width"] - 16), y)
    pg.mouse.down()
    for k in range(1, 9):
        f = current + (fraction - current) * k / 8
        pg.mouse.move(box["x"] + f * box["width"], y)
        time.sleep(0.02)
    pg.mouse.move(
        box["x"] + fraction * box["width"] + (10 if fraction >= 1 else -10 if fraction <= 0 else 0), y
    )
    pg.mouse.up()


def test_click_and_accuracy_slider_change_mode_and_volume(page, screenshot_path):
    pg = page
    last = _wait_refined(pg, 0)
    start = _readout(pg)
    assert start["error"] == ""
    assert start["mode"] in {"varifocal", "panel_aligned", "layered"}
    assert start["perceived"].startswith("data:image/png;base64,")

    # the eye looks at a point of the scene: the gaze marker and the reading follow the click
    img = pg.locator("#scene-image").bounding_box()
    pg.mouse.click(img["x"] + 0.3 * img["width"], img["y"] + 0.7 * img["height"])
    last = _wait_refined(pg, last)
    marker = pg.locator("#gaze-true").bounding_box()
    assert abs(marker["x"] + marker["width"] / 2 - (img["x"] + 0.3 * img["width"])) < 3
    assert abs(marker["y"] + marker["height"] / 2 - (img["y"] + 0.7 * img["height"])) < 3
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
    assert poor["perceived"] != precise["perceived"]
    assert poor["error"] == ""
    assert pg.errors == []

    # the depth strip was drawn (not blank)
    painted = pg.evaluate(
        "() => { const c = document.getElementById('depth-strip');"
        " const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;"
        " let n = 0; for (let i = 3; i < d.length; i += 4) n += d[i] > 0; return n; }"
    )
    assert painted > 1000

    # the README's screenshot: a built-in scene, a moderate tracker
    pg.select_option("#scene-select", SCREENSHOT_SCENE)
    last = _wait_refined(pg, last)
    pg.mouse.click(
        img["x"] + SCREENSHOT_GAZE[0] * img["width"], img["y"] + SCREENSHOT_GAZE[1] * img["height"]
    )
    last = _wait_refined(pg, last)
    _drag_slider(pg, "#accuracy", SCREENSHOT_ACCURACY)
    _wait_refined(pg, last)
    assert _readout(pg)["error"] == ""
    screenshot_path.parent.mkdir(parents=True, exist_ok=True)
    pg.screenshot(path=str(screenshot_path), full_page=True)
    assert screenshot_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
