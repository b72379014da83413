"""The web viewer's JSON/PNG API through the ASGI test client (no server, no browser)."""

from __future__ import annotations

import base64
import io
import itertools
import math
import os
import threading
import time

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient
from PIL import Image

from gazelayer import displays, render, scene
from gazelayer.cli import main as cli_main
from gazelayer.displays import NTFSettings
from gazelayer.focus import Mode, estimate_focus
from gazelayer.tracking.sources import synthetic_sample
from gazelayer.web import SceneStore, ViewerConfig, create_app, pipeline
from gazelayer.web.encode import png_bytes, to_srgb8, weight_histogram
from gazelayer.web.jobs import LatestRequests
from gazelayer.web.pipeline import HISTOGRAM_BINS, Effort

FULL_PX, PREVIEW_PX, FOV_DEG = 32, 16, 2.0  # twice the prototype's pitch
SMALL_EFFORT = Effort(NTFSettings(max_iterations=2, max_views_side=3), spacing_dpt=0.25)  # quick


def ramp_scene(n_px: int = FULL_PX, fov_deg: float = FOV_DEG) -> scene.Scene:
    """A test scene whose depth is known: a slanted plane from 0.5 dpt (left) to 3.5 dpt
    (right), within the prototype's reach, textured with a colour grating."""
    x = torch.linspace(0, 1, n_px)
    depth = (0.5 + 3.0 * x)[None, :].expand(n_px, n_px).contiguous()
    yy, xx = torch.meshgrid(torch.arange(n_px), torch.arange(n_px), indexing="ij")
    color = torch.stack(
        [
            0.5 + 0.4 * torch.sin(xx * 0.9),
            0.5 + 0.4 * torch.cos(yy * 0.7),
            ((xx // 4 + yy // 4) % 2) * 0.8 + 0.1,
        ]
    ).float()
    return scene.Scene(color, depth, math.radians(fov_deg), "ramp")


@pytest.fixture(scope="module")
def client():
    config = ViewerConfig(
        full_px=FULL_PX,
        preview_px=PREVIEW_PX,
        fov_deg=FOV_DEG,
        max_upload_bytes=64_000,
        effort=SMALL_EFFORT,
        preview_effort=SMALL_EFFORT,
    )
    store = SceneStore(config.full_px, config.fov_rad, max_uploads=config.max_uploads)
    store.add(ramp_scene(), "ramp")
    with TestClient(create_app(config, store=store)) as c:
        yield c


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return Image.open(io.BytesIO(data)).size


def _data_url_size(url: str) -> tuple[int, int]:
    prefix = "data:image/png;base64,"
    assert url.startswith(prefix)
    return _png_size(base64.b64decode(url[len(prefix) :]))


_CLIENTS = itertools.count()


def _compute(client, **kw):
    """POST /api/compute; each call is its own client unless ``client_id`` is given."""
    body = {"scene": "ramp", "client_id": f"t{next(_CLIENTS)}"} | kw
    return client.post("/api/compute", json=body)


class TestPage:
    def test_index_has_the_controls(self, client):
        r = client.get("/")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        for element in (
            "scene-image",
            "accuracy",
            "vergence-error",
            "true-focus",
            "architecture",
            "perceived",
            "front-pattern",
            "back-pattern",
            "depth-strip",
            "mode",
            "volume",
        ):
            assert f'id="{element}"' in r.text

    @pytest.mark.parametrize("path, kind", [("/viewer.js", "javascript"), ("/viewer.css", "text/css")])
    def test_assets(self, client, path, kind):
        r = client.get(path)
        assert r.status_code == 200 and kind in r.headers["content-type"] and len(r.text) > 500

    def test_config_matches_the_request_model(self, client):
        c = client.get("/api/config").json()
        assert c["full_px"] == FULL_PX and c["preview_px"] == PREVIEW_PX
        assert c["architectures"] == ["ours", "varifocal", "static_lf", "conventional"]
        lo, hi = c["limits"]["accuracy_deg"]
        assert _compute(client, accuracy_deg=lo, size_px=16).status_code == 200
        assert _compute(client, accuracy_deg=hi * 1.01).status_code == 422


class TestScenes:
    def test_list(self, client):
        listed = client.get("/api/scenes").json()
        assert [s["name"] for s in listed][:3] == list(scene.builtin_names())
        hall = listed[0]
        assert hall["width_px"] == FULL_PX and hall["source"] == "builtin"
        assert hall["fov_deg"] == pytest.approx(FOV_DEG)
        assert hall["pitch_vs_prototype"] == pytest.approx(FOV_DEG / FULL_PX / (46 / 1440))
        assert 0 <= hall["far_dpt"] < hall["near_dpt"]

    def test_image(self, client):
        r = client.get("/api/scenes/shelf/image.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        assert _png_size(r.content) == (FULL_PX, FULL_PX)

    def test_ground_truth_cache_is_the_renderer(self):
        store = SceneStore(16, math.radians(1.0))
        eye = displays.display_for(store.full("candle")).eye
        first = store.ground_truth("candle", 16, 1.2, eye)
        assert torch.equal(first, render.dof_image(store.full("candle"), 1.2, eye))
        assert store.ground_truth("candle", 16, 1.2, eye) is first  # cached

    def test_unknown_scene_is_404(self, client):
        r = client.get("/api/scenes/nowhere/image.png")
        assert r.status_code == 404 and "nowhere" in r.json()["detail"]


class TestCompute:
    def test_happy_path(self, client):
        r = _compute(client, gaze_x_deg=0.2, gaze_y_deg=-0.1, accuracy_deg=1.0, request_id=1)
        assert r.status_code == 200, r.text
        d = r.json()
        assert d["stale"] is False and d["request_id"] == 1 and d["size_px"] == FULL_PX
        assert d["mode"] in {m.value for m in Mode}
        v = d["volume"]
        assert v["near_dpt"] >= v["far_dpt"] >= 0
        assert v["half_width_dpt"] == pytest.approx((v["near_dpt"] - v["far_dpt"]) / 2)
        assert d["focus"]["far_dpt"] <= d["focus"]["focus_dpt"] <= d["focus"]["near_dpt"]
        for key in ("perceived", "ground_truth", "back"):
            assert _data_url_size(d["images"][key]) == (FULL_PX, FULL_PX)
        assert _data_url_size(d["images"]["front"]) == (FULL_PX // 2, FULL_PX // 2)  # front: half the pixels
        assert len(d["histogram"]["edges_dpt"]) == HISTOGRAM_BINS + 1
        assert sum(d["histogram"]["counts"]) == FULL_PX * FULL_PX
        for name in ("V", "W", "U"):
            assert len(d["sets"][name]) == HISTOGRAM_BINS
            assert sum(d["sets"][name]) == pytest.approx(1.0, abs=1e-5)
        m = d["metrics"]
        assert 0 <= m["ssim"] <= 1 and 0 <= m["flip"] <= 1 and (m["psnr_db"] is None or m["psnr_db"] > 0)

    def test_agrees_with_the_modules(self, client):
        """The glue passes the tracker reading, the scene and the display on unchanged."""
        req = {
            "gaze_x_deg": -0.3,
            "gaze_y_deg": 0.25,
            "accuracy_deg": 0.3,
            "vergence_error_dpt": 0.2,
            "seed": 3,
        }
        d = _compute(client, **req).json()
        s = ramp_scene()
        gaze = (math.radians(req["gaze_x_deg"]), math.radians(req["gaze_y_deg"]))
        truth = s.depth_at(gaze)
        sample = synthetic_sample(gaze, truth, req["accuracy_deg"], seed=3)
        est = estimate_focus(s.depth_dpt, sample.gaze_rad, sample.vergence_dpt + 0.2, 0.3, s.fov_rad)
        target = displays.Target.from_estimate(est, displays.display_for(s))
        assert d["true_focus_dpt"] == pytest.approx(truth) and d["measured_gaze_clamped"] is False
        assert d["measured_gaze_deg"] == pytest.approx([math.degrees(g) for g in sample.gaze_rad])
        assert d["focus"]["focus_dpt"] == pytest.approx(est.focus_dpt)
        assert d["volume"]["near_dpt"] == pytest.approx(target.volume.near_dpt)
        assert d["volume"]["far_dpt"] == pytest.approx(target.volume.far_dpt)

    def test_reading_outside_the_window_is_clamped_to_it(self, client):
        d = _compute(client, gaze_x_deg=0.9, gaze_y_deg=0.9, accuracy_deg=4.0).json()  # seed 0: +x, -y error
        assert d["measured_gaze_clamped"] is True
        assert d["measured_gaze_deg"][0] == pytest.approx(FOV_DEG / 2)

    def test_volume_grows_with_the_tracker_error(self, client):
        precise = _compute(client, gaze_x_deg=-0.2, gaze_y_deg=0.3, accuracy_deg=0.05, size_px=16).json()
        poor = _compute(client, gaze_x_deg=-0.2, gaze_y_deg=0.3, accuracy_deg=4.0, size_px=16).json()
        assert precise["mode"] == Mode.VARIFOCAL.value
        assert poor["mode"] == Mode.LAYERED.value
        assert poor["volume"]["half_width_dpt"] > precise["volume"]["half_width_dpt"] + 0.1

    @pytest.mark.parametrize("arch", ["ours", "varifocal", "static_lf", "conventional"])
    def test_architectures(self, client, arch):
        d = _compute(client, architecture=arch, size_px=PREVIEW_PX, true_focus_dpt=1.5).json()
        assert d["architecture"] == arch and d["size_px"] == PREVIEW_PX and d["preview"] is True
        assert d["true_focus_dpt"] == 1.5
        assert _data_url_size(d["images"]["perceived"]) == (PREVIEW_PX, PREVIEW_PX)

    @pytest.mark.parametrize(
        "field, value",
        [
            ("accuracy_deg", 0.0),
            ("accuracy_deg", 99.0),
            ("vergence_error_dpt", 5.0),
            ("true_focus_dpt", -1.0),
            ("size_px", 4),
            ("size_px", 100_000),
            ("gaze_x_deg", 180.0),
            ("architecture", "hologram"),
            ("accuracy_deg", "fast"),
            ("client_id", "../etc"),
        ],
    )
    def test_out_of_range_is_422(self, client, field, value):
        r = _compute(client, **{field: value})
        assert r.status_code == 422
        detail = r.json()["detail"]
        assert any(field in e["loc"] for e in detail) and all(e["msg"] for e in detail)

    def test_gaze_outside_the_field_is_422(self, client):
        r = _compute(client, gaze_x_deg=1.2)  # the window spans +-1 deg
        assert r.status_code == 422 and "gaze_x_deg" in r.json()["detail"]

    def test_unknown_field_is_422(self, client):
        assert _compute(client, focus=3).status_code == 422

    def test_unknown_scene_is_404(self, client):
        r = _compute(client, scene="atlantis")
        assert r.status_code == 404 and "atlantis" in r.json()["detail"]

    def test_older_request_is_stale(self, client):
        assert _compute(client, client_id="race", request_id=7, size_px=16).json()["stale"] is False
        r = _compute(client, client_id="race", request_id=5, size_px=16)
        assert r.status_code == 200 and r.json() == {"stale": True, "request_id": 5}


def _rgbd_files(n: int = 24) -> tuple[bytes, bytes]:
    rgb = (np.arange(n * n * 3).reshape(n, n, 3) % 251).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    depth = np.full((n, n), 0.5, np.float32)
    depth[:, n // 2 :] = 2.0
    dbuf = io.BytesIO()
    np.save(dbuf, depth)
    return buf.getvalue(), dbuf.getvalue()


class TestUpload:
    def test_happy_path(self, client):
        color, depth = _rgbd_files()
        r = client.post(
            "/api/scenes/upload",
            files={
                "color": ("my photo.png", color, "image/png"),
                "depth": ("d.npy", depth, "application/octet-stream"),
            },
        )
        assert r.status_code == 200, r.text
        info = r.json()
        assert info["source"] == "upload" and info["name"].startswith("my-photo")
        assert info["far_dpt"] == pytest.approx(0.5) and info["near_dpt"] == pytest.approx(2.0)
        assert info["name"] in [s["name"] for s in client.get("/api/scenes").json()]
        d = _compute(client, scene=info["name"], accuracy_deg=0.5).json()
        assert d["stale"] is False and d["mode"] in {m.value for m in Mode}

    def test_field_of_view(self, client):
        color, depth = _rgbd_files()
        files = {
            "color": ("c.png", color, "image/png"),
            "depth": ("d.npy", depth, "application/octet-stream"),
        }
        r = client.post("/api/scenes/upload", files=files, data={"fov_deg": "1.5", "name": "wide"})
        assert (
            r.status_code == 200 and r.json()["fov_deg"] == pytest.approx(1.5) and r.json()["name"] == "wide"
        )
        r = client.post("/api/scenes/upload", files=files, data={"fov_deg": ""})  # the page's empty field
        assert r.status_code == 200
        assert r.json()["pitch_vs_prototype"] == pytest.approx(1.0)  # load_rgbd's default field
        assert client.post("/api/scenes/upload", files=files, data={"fov_deg": "120"}).status_code == 422

    def test_too_large_is_413(self, client):
        color, depth = _rgbd_files()
        r = client.post(
            "/api/scenes/upload",
            files={
                "color": ("c.png", b"\0" * 70_000, "image/png"),
                "depth": ("d.npy", depth, "application/octet-stream"),
            },
        )
        assert r.status_code == 413 and "limit" in r.json()["detail"]

    @pytest.mark.parametrize(
        "cname, cbytes", [("c.exe", None), ("c.png", b"not an image"), ("c.png", "huge")]
    )
    def test_bad_files_are_422(self, client, cname, cbytes):
        color, depth = _rgbd_files()
        if cbytes == "huge":  # a few kB of PNG that would decode to 5000 x 5000 px
            buf = io.BytesIO()
            Image.new("L", (5000, 5000)).save(buf, format="PNG")
            cbytes = buf.getvalue()
        r = client.post(
            "/api/scenes/upload",
            files={
                "color": (cname, cbytes or color, "image/png"),
                "depth": ("d.npy", depth, "application/octet-stream"),
            },
        )
        assert r.status_code == 422 and r.json()["detail"]
        assert "gazelayer-web-" not in r.json()["detail"]  # no server paths in messages

    def test_mismatched_sizes_are_422(self, client):
        color, _ = _rgbd_files(24)
        _, depth = _rgbd_files(20)
        r = client.post(
            "/api/scenes/upload",
            files={
                "color": ("c.png", color, "image/png"),
                "depth": ("d.npy", depth, "application/octet-stream"),
            },
        )
        assert r.status_code == 422 and "px" in r.json()["detail"]

    def test_files_stay_in_the_temporary_folder_and_go(self):
        store = SceneStore(16, max_uploads=1)
        color, depth = _rgbd_files(16)
        first = store.add_upload(color, "../../a.png", depth, "/etc/passwd.npy")
        assert first == "a"
        folder = store._tmp.name
        assert os.listdir(folder) == []  # written, read, deleted
        second = store.add_upload(color, "b.png", depth, "b.npy")
        assert second in store and first not in store  # max_uploads=1 drops the oldest
        store.close()
        assert not os.path.exists(folder)


class TestConcurrency:
    """The event loop stays free during a computation; a newer request stops an older one."""

    def test_loop_not_blocked_and_newest_wins(self, monkeypatch):
        started, done = threading.Event(), threading.Event()

        def slow(scene_, req, *, is_stale, **_):
            started.set()
            deadline = time.monotonic() + 20
            while not is_stale():  # like the NTF callback, polled every iteration
                if time.monotonic() > deadline:
                    raise AssertionError("never superseded")
                time.sleep(0.01)
            done.set()
            raise pipeline.Superseded

        monkeypatch.setattr(pipeline, "simulate", slow)
        app = create_app(ViewerConfig(full_px=16, preview_px=16))
        with TestClient(app) as c:
            results = {}
            worker = threading.Thread(
                target=lambda: results.update(old=_compute(c, scene="hall", client_id="x", request_id=1))
            )
            worker.start()
            assert started.wait(10)
            t0 = time.monotonic()
            assert c.get("/api/config").status_code == 200  # answered while the computation runs
            assert time.monotonic() - t0 < 5
            monkeypatch.setattr(pipeline, "simulate", lambda *a, **k: {"stale": False, "request_id": 2})
            new = _compute(c, scene="hall", client_id="x", request_id=2)
            worker.join(10)
        assert done.is_set()
        assert results["old"].json() == {"stale": True, "request_id": 1}
        assert new.json() == {"stale": False, "request_id": 2}

    def test_superseded_stops_the_decomposition(self):
        from gazelayer.web.schemas import ComputeRequest

        req = ComputeRequest(scene="ramp", accuracy_deg=4.0)  # a wide volume: layered, NTF runs
        with pytest.raises(pipeline.Superseded):
            pipeline.simulate(ramp_scene(16), req, effort=SMALL_EFFORT, is_stale=lambda: True)
        assert (
            pipeline.simulate(ramp_scene(16), req, effort=SMALL_EFFORT, is_stale=lambda: False)["mode"]
            == "layered"
        )


class TestLatestRequests:
    def test_newest_wins(self):
        latest = LatestRequests(max_clients=2)
        latest.arrived("a", 3)
        assert not latest.is_stale("a", 3) and latest.is_stale("a", 2)
        latest.arrived("a", 1)  # a late old request does not rewind the client
        assert latest.is_stale("a", 2)
        latest.arrived("b", 1)
        latest.arrived("c", 1)  # "a" is forgotten: unknown clients are never stale
        assert not latest.is_stale("a", 0)

    def test_invalid(self):
        with pytest.raises(ValueError, match="max_clients"):
            LatestRequests(0)


class TestEncode:
    def test_srgb(self):
        x = torch.tensor([0.0, 0.5, 1.0]).reshape(1, 1, 3)
        assert to_srgb8(x)[0, :, 0].tolist() == [0, 188, 255]

    def test_png_round_trip(self):
        img = torch.rand(3, 5, 7)
        back = np.asarray(Image.open(io.BytesIO(png_bytes(img))))
        assert back.shape == (5, 7, 3) and np.array_equal(back, to_srgb8(img))

    def test_invalid_image(self):
        with pytest.raises(ValueError, match="image"):
            to_srgb8(torch.zeros(2, 4, 4))

    def test_weight_histogram(self):
        edges = torch.tensor([0.0, 1.0, 2.0, 3.0])
        h = weight_histogram(
            torch.tensor([0.5, 1.0, 2.5, 3.0, 9.0]), torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0]), edges
        )
        assert h == [1.0, 2.0, 7.0]

    def test_weight_histogram_invalid(self):
        with pytest.raises(ValueError, match="edges_dpt"):
            weight_histogram(torch.zeros(3), None, torch.tensor([1.0, 0.0]))
        with pytest.raises(ValueError, match="weights"):
            weight_histogram(torch.zeros(3), torch.zeros(2), torch.tensor([0.0, 1.0]))


class TestViewerConfig:
    @pytest.mark.parametrize(
        "kw", [{"full_px": 8}, {"preview_px": 64, "full_px": 32}, {"max_upload_bytes": 0}, {"max_uploads": 0}]
    )
    def test_invalid(self, kw):
        with pytest.raises(ValueError):
            ViewerConfig(**kw)

    def test_unknown_default_scene(self):
        with pytest.raises(ValueError, match="default_scene"):
            create_app(ViewerConfig(full_px=16, preview_px=16), default_scene="atlantis")


class TestServeCommand:
    def test_help(self, capsys):
        with pytest.raises(SystemExit) as e:
            cli_main(["serve", "--help"])
        assert e.value.code == 0
        out = capsys.readouterr().out
        assert "--host" in out and "127.0.0.1" in out and "--scene" in out

    @pytest.mark.parametrize(
        "argv, message",
        [
            (["serve", "--color", "c.png"], "--color and --depth"),
            (["serve", "--port", "0"], "--port"),
            (["serve", "--scene", "atlantis"], "--scene"),
        ],
    )
    def test_invalid(self, capsys, argv, message):
        assert cli_main(argv) == 2
        assert message in capsys.readouterr().err
