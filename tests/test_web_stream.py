"""The compute answer in two parts (the perceived image first, its quality after it), the newest
request of a client winning over one it overtook, the stage timings, the mode line of displays
without modes, the body-size limits of every POST (413, in MiB) and the heartbeat endpoint."""

from __future__ import annotations

import json
import threading
import time

import pytest
from fastapi.testclient import TestClient

from gazelayer.web import pipeline
from gazelayer.web.config import MAX_JSON_BODY_BYTES
from test_web_api import PREVIEW_PX, _app, _compute


@pytest.fixture(scope="module")
def client():
    with TestClient(_app()) as c:
        yield c


def _parts(r) -> list[dict]:
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("application/x-ndjson")
    return [json.loads(line) for line in r.text.splitlines() if line.strip()]


class TestStream:
    def test_image_first_then_the_quality_and_both_merge_to_the_plain_answer(self, client):
        body = {"gaze_x_deg": 0.2, "accuracy_deg": 3.0, "true_focus_dpt": 1.4}
        image, quality = _parts(_compute(client, stream=True, **body))
        assert image["part"] == "image" and quality["part"] == "metrics"
        assert "metrics" not in image and "ground_truth" not in image["images"]
        assert image["images"]["perceived"].startswith("data:image/png;base64,")
        assert image["image_seconds"] > 0 and image["mode"] == "layered"
        assert set(quality["images"]) == {"ground_truth"}
        assert quality["request_id"] == image["request_id"]
        plain = _compute(client, **body).json()  # a repeat: from the cache, one object
        assert plain["cached"] is True
        merged = image | {k: v for k, v in quality.items() if k not in ("part", "images")}
        assert merged["metrics"] == plain["metrics"]
        assert image["images"] | quality["images"] == plain["images"]
        stages = quality["stage_seconds"]
        assert set(stages) == {"decompose", "perceive", "ground_truth", "metrics", "flip", "encode"}
        assert all(v >= 0 for v in stages.values())

    def test_a_repeat_is_one_full_part(self, client):
        body = {"gaze_x_deg": -0.3, "accuracy_deg": 0.5, "size_px": PREVIEW_PX}
        _compute(client, **body)
        (only,) = _parts(_compute(client, stream=True, **body))
        assert only["part"] == "full" and only["cached"] is True and "metrics" in only

    def test_comparison_comes_with_the_quality(self, client):
        body = {"gaze_x_deg": 0.3, "accuracy_deg": 3.0, "size_px": PREVIEW_PX, "compare_with": "varifocal"}
        image, quality = _parts(_compute(client, stream=True, **body))
        assert "comparison" not in image and quality["comparison"]["architecture"] == "varifocal"
        assert set(quality["images"]) == {"ground_truth", "ssim_map"}


class TestNewestWins:
    def test_a_cancelled_step_left_unread_logs_nothing(self, caplog):
        """A scrub step whose reader left ends with ``None``, not with a :class:`Cancelled` that
        asyncio reports as "Task exception was never retrieved" (the bare coroutine does)."""
        import asyncio
        import gc

        from gazelayer.web.jobs import Cancelled, none_if_cancelled

        async def cancelled():
            raise Cancelled

        async def leave_unread(wrap) -> None:
            task = asyncio.ensure_future(wrap(cancelled()))
            await asyncio.sleep(0.01)
            assert task.done()
            del task
            gc.collect()

        for wrap, logged in ((lambda c: c, True), (none_if_cancelled, False)):
            caplog.clear()
            with caplog.at_level("ERROR", logger="asyncio"):
                asyncio.run(leave_unread(wrap))
                gc.collect()
            assert ("never retrieved" in caplog.text) is logged

    def test_an_overtaken_scrub_step_drops_its_quality(self, monkeypatch):
        """Two eye-focus steps of one client on the same patterns: the first, overtaken while its
        image is computed, sends its image and then ends stale (no ground truth, no metrics);
        the second is answered in full. No decomposition is computed twice."""
        real, gate, entered = pipeline.perceived_image, threading.Event(), threading.Event()
        decomposed = []
        real_decompose = pipeline.decompose

        def counting_decompose(*a, **k):
            decomposed.append(1)
            return real_decompose(*a, **k)

        def slow_first(shown, focus_dpt):
            if focus_dpt == 1.0:
                entered.set()
                assert gate.wait(20)
            return real(shown, focus_dpt)

        monkeypatch.setattr(pipeline, "perceived_image", slow_first)
        monkeypatch.setattr(pipeline, "decompose", counting_decompose)
        common = {"client_id": "drag", "gaze_x_deg": 0.1, "accuracy_deg": 3.0, "stream": True}
        with TestClient(_app()) as c:
            first: list = []
            t = threading.Thread(
                target=lambda: first.append(_compute(c, true_focus_dpt=1.0, request_id=1, **common))
            )
            t.start()
            assert entered.wait(30)
            second: list = []
            t2 = threading.Thread(
                target=lambda: second.append(_compute(c, true_focus_dpt=2.0, request_id=2, **common))
            )
            t2.start()
            deadline = time.monotonic() + 30
            clients = c.app.state.scheduler._clients
            while not ("drag" in clients and clients["drag"].newest[0] == 2) and time.monotonic() < deadline:
                time.sleep(0.01)  # until the second waits in the client's queue
            gate.set()
            t.join(30)
            t2.join(30)
        old = _parts(first[0])
        assert [p["part"] for p in old] == ["image", "end"] and old[1]["stale"] is True
        new = _parts(second[0])
        assert [p["part"] for p in new] == ["image", "metrics"] and new[0]["true_focus_dpt"] == 2.0
        assert new[0]["decomposed"] is False and len(decomposed) == 1

    def test_a_step_overtaken_while_its_quality_settles_skips_it(self, monkeypatch):
        """After its image, a step's quality waits ``metrics_settle_s`` for a newer value: the
        newer value (a drag's next move) ends it stale with no quality computed, and the newer
        step's quality follows its own settle."""
        from gazelayer.web import compute

        real_settle, settling = compute._settle, threading.Event()
        judged: list[float] = []
        real_judge = pipeline.judge

        def settle(ticket, seconds):
            assert seconds == 2.0
            settling.set()
            real_settle(ticket, seconds if ticket.request_id == 1 else 0.0)

        def judge(scene, dec, image, focus_dpt, *a, **k):
            judged.append(focus_dpt)
            return real_judge(scene, dec, image, focus_dpt, *a, **k)

        monkeypatch.setattr(compute, "_settle", settle)
        monkeypatch.setattr(pipeline, "judge", judge)
        common = {"client_id": "settle", "gaze_x_deg": 0.1, "accuracy_deg": 3.0, "stream": True}
        with TestClient(_app(metrics_settle_s=2.0)) as c:
            first: list = []
            t = threading.Thread(
                target=lambda: first.append(_compute(c, true_focus_dpt=1.0, request_id=1, **common))
            )
            t.start()
            assert settling.wait(60)  # the first step's image is out; its quality waits
            second = _compute(c, true_focus_dpt=2.0, request_id=2, **common)
            t.join(30)
        old = _parts(first[0])
        assert [p["part"] for p in old] == ["image", "end"] and old[1]["stale"] is True
        assert [p["part"] for p in _parts(second)] == ["image", "metrics"]
        assert judged == [2.0]  # no quality for the overtaken step

    def test_the_settle_is_checked(self):
        from gazelayer.web.config import ViewerConfig

        for bad in (-0.1, 3.0, float("nan"), True, "0.1"):
            with pytest.raises(ValueError, match="metrics_settle_s"):
                ViewerConfig(metrics_settle_s=bad)


class TestModeLine:
    @pytest.mark.parametrize(
        "arch, words",
        [
            ("varifocal", "moved to the inferred focus"),
            ("static_lf", "fixed depths"),
            ("conventional", "one fixed plane"),
        ],
    )
    def test_displays_without_modes_say_what_they_do(self, client, arch, words):
        d = _compute(client, architecture=arch, size_px=PREVIEW_PX).json()
        assert d["mode"] is None and words in d["mode_line"]

    def test_ours_has_a_mode_and_no_mode_line(self, client):
        d = _compute(client, size_px=PREVIEW_PX).json()
        assert d["mode"] in {"varifocal", "panel_aligned", "layered"} and d["mode_line"] is None


class TestBodyLimits:
    def test_a_compute_body_over_its_limit_is_413_in_mib(self, client):
        padding = "x" * (MAX_JSON_BODY_BYTES + 1)
        r = client.post("/api/compute", content=json.dumps({"scene": "ramp", "pad": padding}))
        assert r.status_code == 413 and "0.0625 MiB" in r.json()["detail"]

    def test_a_chunked_body_over_its_limit_is_413(self, client):
        def chunks():
            for _ in range(10):
                yield b" " * (MAX_JSON_BODY_BYTES // 4)

        r = client.post("/api/compute", content=chunks(), headers={"content-type": "application/json"})
        assert r.status_code == 413

    def test_an_upload_body_over_its_limit_is_413(self, client):
        limit = client.app.state.config.max_upload_body_bytes
        r = client.post(
            "/api/scenes/upload",
            content=b"-" * (limit + 1),
            headers={"content-type": "multipart/form-data; boundary=x"},
        )
        assert r.status_code == 413 and "MiB" in r.json()["detail"]

    def test_a_post_elsewhere_has_the_json_limit(self, client):
        r = client.post("/api/progress", content=b"x" * (MAX_JSON_BODY_BYTES + 1))
        assert r.status_code == 413

    def test_bodies_under_the_limit_pass(self, client):
        assert _compute(client, size_px=PREVIEW_PX).status_code == 200


def test_the_depth_strip_script_is_served_before_the_viewer(client):
    page = client.get("/").text
    assert page.index('src="/strip.js"') < page.index('src="/viewer.js"')
    r = client.get("/strip.js")
    assert (
        r.status_code == 200 and "javascript" in r.headers["content-type"] and "function drawStrip" in r.text
    )


def test_health_names_the_servers_instance(client):
    first = client.get("/api/health").json()
    assert first["ok"] is True and client.get("/api/health").json() == first
    with TestClient(_app()) as other:  # another start: another instance
        assert other.get("/api/health").json()["instance"] != first["instance"]


def test_config_gives_the_upload_limit_in_mib_and_the_depth_units(client):
    c = client.get("/api/config").json()
    assert c["max_upload_mib"] == pytest.approx(c["max_upload_bytes"] / 2**20)
    assert c["depth_units"] == ["dpt", "m", "mm"] and c["uploads_kept"] is False
