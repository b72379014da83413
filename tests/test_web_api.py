"""The web viewer's JSON/PNG API through the ASGI test client (no browser), its scheduler, and a
fuzz of every field of the API (each case a 2xx or a 4xx, never a 500)."""

from __future__ import annotations

import asyncio
import base64
import io
import itertools
import json
import math
import os
import socket
import threading
import time

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from gazelayer import displays, render, scene
from gazelayer.cli import main as cli_main
from gazelayer.displays import DisplayKind
from gazelayer.focus import Mode, estimate_focus
from gazelayer.optics import prototype
from gazelayer.planner import NTFSettings
from gazelayer.tracking.sources import synthetic_sample
from gazelayer.web import SceneStore, ViewerConfig, create_app, pipeline
from gazelayer.web.encode import colormap_stops, png_bytes, png_data_url, to_srgb8
from gazelayer.web.jobs import Busy, Cancelled, Claims, LRUCache, Scheduler
from gazelayer.web.pipeline import Effort
from gazelayer.web.schemas import MAX_REQUEST_ID, ComputeRequest

FULL_PX, PREVIEW_PX, FOV_DEG = 32, 16, 2.0  # twice the prototype's pitch
SMALL_EFFORT = Effort(NTFSettings(max_iterations=2, max_views_side=3), spacing_dpt=0.25)  # quick
PROTO_PITCH_DEG = 46 / 1440


def ramp_scene(n_px: int = FULL_PX, fov_deg: float = FOV_DEG, height_px: int | None = None) -> scene.Scene:
    """A test scene whose depth is known: a slanted plane from 0.5 dpt (left) to 3.5 dpt
    (right), within the prototype's reach, textured with a colour grating."""
    h = n_px if height_px is None else height_px
    x = torch.linspace(0, 1, n_px)
    depth = (0.5 + 3.0 * x)[None, :].expand(h, n_px).contiguous()
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(n_px), indexing="ij")
    color = torch.stack(
        [
            0.5 + 0.4 * torch.sin(xx * 0.9),
            0.5 + 0.4 * torch.cos(yy * 0.7),
            ((xx // 4 + yy // 4) % 2) * 0.8 + 0.1,
        ]
    ).float()
    return scene.Scene(color, depth, math.radians(fov_deg), "ramp")


def near_scene(n_px: int = FULL_PX, fov_deg: float = FOV_DEG) -> scene.Scene:
    """The ramp with a square patch at 6.6 dpt (15 cm) in its right half: nearer than the
    prototype reaches (5 dpt), like the hall's near object."""
    s = ramp_scene(n_px, fov_deg)
    depth = s.depth_dpt.clone()
    depth[n_px // 4 : 3 * n_px // 4, n_px // 2 :] = 6.6
    return scene.Scene(s.color, depth, s.fov_rad, "near")


def _config(**kw) -> ViewerConfig:
    base = dict(
        full_px=FULL_PX,
        preview_px=PREVIEW_PX,
        fov_deg=FOV_DEG,
        max_upload_bytes=64_000,
        effort=SMALL_EFFORT,
        preview_effort=SMALL_EFFORT,
    )
    return ViewerConfig(**(base | kw))


def _app(**kw):
    config = _config(**kw)
    store = SceneStore(config.full_px, config.fov_rad, max_uploads=config.max_uploads)
    store.add(ramp_scene(), "ramp")
    store.add(near_scene(), "near")
    return create_app(config, store=store)


@pytest.fixture(scope="module")
def client():
    with TestClient(_app()) as c:
        yield c


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return Image.open(io.BytesIO(data)).size


def _data_url_bytes(url: str) -> bytes:
    prefix = "data:image/png;base64,"
    assert url.startswith(prefix)
    return base64.b64decode(url[len(prefix) :])


def _data_url_size(url: str) -> tuple[int, int]:
    return _png_size(_data_url_bytes(url))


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
            "scene-box",
            "view-depth",
            "accuracy",
            "vergence-error",
            "true-focus",
            "architecture",
            "compare",
            "perceived",
            "ground-truth",
            "metrics",
            "front-pattern",
            "back-pattern",
            "depth-strip",
            "mode",
            "volume",
            "notices",
            "progress",
            "banner",
        ):
            assert f'id="{element}"' in r.text

    @pytest.mark.parametrize("path, kind", [("/viewer.js", "javascript"), ("/viewer.css", "text/css")])
    def test_assets(self, client, path, kind):
        r = client.get(path)
        assert r.status_code == 200 and kind in r.headers["content-type"] and len(r.text) > 500

    def test_config_matches_the_request_model(self, client):
        c = client.get("/api/config").json()
        assert c["full_px"] == FULL_PX and c["preview_px"] == PREVIEW_PX
        assert sorted(c["architectures"]) == sorted(k.value for k in DisplayKind)
        assert c["architectures"][:4] == [
            "ours",
            "varifocal",
            "static_lf",
            "conventional",
        ]  # then ours forced
        assert c["uses_tracker"] == {k.value: k.uses_target for k in DisplayKind}
        assert c["uses_tracker"]["static_lf"] is False and c["uses_tracker"]["ours_layered"] is True
        assert c["limits"]["size_px"] == [16, FULL_PX]
        lo, hi = c["limits"]["accuracy_deg"]
        assert _compute(client, accuracy_deg=lo, size_px=16).status_code == 200
        assert _compute(client, accuracy_deg=hi * 1.01).status_code == 422

    def test_default_is_256_px_at_the_prototypes_pitch(self):
        config = ViewerConfig()
        store = SceneStore(config.full_px, config.fov_rad)
        hall = store.describe_one("hall")
        assert config.full_px >= 256 and hall["width_px"] == config.full_px
        assert hall["pitch_deg"] == pytest.approx(PROTO_PITCH_DEG)
        assert hall["pitch_vs_prototype"] == pytest.approx(1.0)


class TestScenes:
    def test_list(self, client):
        listed = client.get("/api/scenes").json()
        assert [s["name"] for s in listed][:3] == list(scene.builtin_names())
        hall = listed[0]
        assert hall["width_px"] == FULL_PX and hall["source"] == "builtin"
        assert hall["fov_deg"] == pytest.approx(FOV_DEG)
        assert hall["pitch_deg"] == pytest.approx(FOV_DEG / FULL_PX)
        assert hall["pitch_vs_prototype"] == pytest.approx(FOV_DEG / FULL_PX / PROTO_PITCH_DEG)
        assert 0 <= hall["far_dpt"] < hall["near_dpt"]
        assert hall["depth_colormap"] == colormap_stops("viridis")

    def test_image(self, client):
        r = client.get("/api/scenes/shelf/image.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        assert _png_size(r.content) == (FULL_PX, FULL_PX)

    def test_depth_map_view(self, client):
        """The depth PNG maps the ramp's far left to the colour map's first colour and its near
        right to the last."""
        r = client.get("/api/scenes/ramp/depth.png")
        assert r.status_code == 200 and r.headers["content-type"] == "image/png"
        rgb = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))
        assert rgb.shape == (FULL_PX, FULL_PX, 3)
        stops = colormap_stops("viridis")
        hexed = lambda px: "#" + "".join(f"{int(c):02x}" for c in px)  # noqa: E731
        assert hexed(rgb[5, 0]) == stops[0] and hexed(rgb[5, -1]) == stops[-1]
        assert client.get("/api/scenes/nowhere/depth.png").status_code == 404

    def test_ground_truth_cache_is_the_renderer(self):
        store = SceneStore(16, math.radians(1.0))
        eye = displays.display_for(store.full("candle")).eye
        first = store.ground_truth("candle", 16, 1.2, eye)
        assert torch.equal(first, render.dof_image(store.full("candle"), 1.2, eye))
        assert store.ground_truth("candle", 16, 1.2, eye) is first  # cached

    def test_a_reused_name_gets_a_new_token(self):
        store = SceneStore(16, max_uploads=1, builtins=False)
        first = store.add(ramp_scene(16), "x", "upload")
        token = store.token(first)
        store.add(ramp_scene(16), "y", "upload")  # drops "x"
        again = store.add(ramp_scene(16), "x", "upload")
        assert again == "x" and store.token(again) != token

    def test_unknown_scene_is_404(self, client):
        r = client.get("/api/scenes/nowhere/image.png")
        assert r.status_code == 404 and "nowhere" in r.json()["detail"]


class TestCompute:
    def test_happy_path(self, client):
        r = _compute(client, gaze_x_deg=0.2, gaze_y_deg=-0.1, accuracy_deg=1.0, request_id=1)
        assert r.status_code == 200, r.text
        d = r.json()
        assert d["stale"] is False and d["request_id"] == 1 and d["size_px"] == FULL_PX
        assert d["decomposed"] is True and d["decomposed_for"] == ["ours"] and d["cached"] is False
        assert d["mode"] in {m.value for m in Mode} and d["uses_tracker"] is True
        v = d["volume"]
        assert v["near_dpt"] >= v["far_dpt"] >= 0 and v["clamped"] is False
        assert v["half_width_dpt"] == pytest.approx((v["near_dpt"] - v["far_dpt"]) / 2)
        assert d["focus"]["far_dpt"] <= d["focus"]["focus_dpt"] <= d["focus"]["near_dpt"]
        for key in ("perceived", "ground_truth", "back"):
            assert _data_url_size(d["images"][key]) == (FULL_PX, FULL_PX)
        assert _data_url_size(d["images"]["front"]) == (FULL_PX // 2, FULL_PX // 2)  # front: half the pixels
        h = d["histogram"]
        assert h["bin_dpt"] == 0.01 and sum(h["counts"]) == FULL_PX * FULL_PX
        assert len(h["counts"]) == round(3.5 / 0.01) + 1  # up to the ramp's nearest depth
        for name in ("V", "W", "U"):
            assert sum(d["sets"][name]["weights"]) == pytest.approx(1.0, abs=1e-4)
        m = d["metrics"]
        assert 0 <= m["ssim"] <= 1 and 0 <= m["flip"] <= 1 and (m["psnr_db"] is None or m["psnr_db"] > 0)
        assert d["pitch_deg"] == pytest.approx(FOV_DEG / FULL_PX) and d["comparison"] is None

    def test_agrees_with_the_modules(self, client):
        """The glue passes the tracker reading (of an eye verged on the scene point under the
        gaze), the scene and the display on unchanged."""
        req = {
            "gaze_x_deg": -0.3,
            "gaze_y_deg": 0.25,
            "accuracy_deg": 0.3,
            "vergence_error_dpt": 0.2,
            "seed": 3,
            "true_focus_dpt": 3.0,  # the eye's accommodation: not what the tracker measures
        }
        d = _compute(client, **req).json()
        s = ramp_scene()
        gaze = (math.radians(req["gaze_x_deg"]), math.radians(req["gaze_y_deg"]))
        fixation = s.depth_at(gaze)
        sample = synthetic_sample(gaze, fixation, req["accuracy_deg"], seed=3)
        est = estimate_focus(s.depth_dpt, sample.gaze_rad, sample.vergence_dpt + 0.2, 0.3, s.fov_rad)
        target = displays.Target.from_estimate(est, displays.display_for(s))
        assert d["fixation_dpt"] == pytest.approx(fixation) and d["true_focus_dpt"] == 3.0
        assert d["measured_vergence_dpt"] == pytest.approx(sample.vergence_dpt + 0.2)
        assert d["measured_gaze_deg"] == pytest.approx([math.degrees(g) for g in sample.gaze_rad])
        assert d["focus"]["focus_dpt"] == pytest.approx(est.focus_dpt)
        assert d["volume"]["near_dpt"] == pytest.approx(target.volume.near_dpt)
        assert d["volume"]["far_dpt"] == pytest.approx(target.volume.far_dpt)

    def test_reading_outside_the_window_is_clamped_to_it(self, client):
        d = _compute(client, gaze_x_deg=0.9, gaze_y_deg=0.9, accuracy_deg=4.0).json()  # seed 0: +x, -y error
        assert d["measured_gaze_clamped"] is True
        assert d["measured_gaze_deg"][0] == pytest.approx(FOV_DEG / 2)
        assert "gaze_clamped" in [n["kind"] for n in d["notices"]]

    def test_volume_grows_with_the_tracker_error(self, client):
        precise = _compute(client, gaze_x_deg=-0.2, gaze_y_deg=0.3, accuracy_deg=0.05, size_px=16).json()
        poor = _compute(client, gaze_x_deg=-0.2, gaze_y_deg=0.3, accuracy_deg=4.0, size_px=16).json()
        assert precise["mode"] == Mode.VARIFOCAL.value
        assert poor["mode"] == Mode.LAYERED.value
        assert poor["volume"]["half_width_dpt"] > precise["volume"]["half_width_dpt"] + 0.1

    @pytest.mark.parametrize(
        "arch, tracked, layers",
        [
            ("ours", True, None),
            ("varifocal", True, None),
            ("static_lf", False, (5.0, 0.8)),
            ("conventional", False, (0.5, 0.5)),
        ],
    )
    def test_architectures_report_what_they_use(self, client, arch, tracked, layers):
        d = _compute(client, architecture=arch, size_px=PREVIEW_PX, true_focus_dpt=1.5).json()
        assert d["architecture"] == arch and d["size_px"] == PREVIEW_PX and d["preview"] is True
        assert d["true_focus_dpt"] == 1.5 and d["uses_tracker"] is tracked
        assert (d["mode"] is not None) is (arch == "ours")  # only ours has modes
        assert (d["volume"] is not None) is (arch == "ours")  # only ours places a view volume
        assert d["layers"]["front_transparent"] is (arch in ("varifocal", "conventional"))
        if layers is not None:
            assert (d["layers"]["front_dpt"], d["layers"]["back_dpt"]) == pytest.approx(layers)
        assert _data_url_size(d["images"]["perceived"]) == (PREVIEW_PX, PREVIEW_PX)

    @pytest.mark.parametrize("kind, mode", [("ours_layered", "layered"), ("ours_varifocal", "varifocal")])
    def test_ours_forced_into_a_mode(self, client, kind, mode):
        """This reading makes ours panel-aligned (half-width 0.095 dpt); the forced kinds keep
        their mode on the same volume."""
        free = _compute(client, gaze_x_deg=-0.2, accuracy_deg=0.5, size_px=16).json()
        forced = _compute(client, gaze_x_deg=-0.2, accuracy_deg=0.5, size_px=16, architecture=kind).json()
        assert free["mode"] == "panel_aligned" and forced["mode"] == mode
        assert forced["volume"] == free["volume"] and forced["uses_tracker"] is True

    def test_eye_focus_re_perceives_the_same_patterns(self, client):
        """Changing only the true focus perceives the cached patterns again (Eq. 2), without a
        decomposition: the patterns and the tracker reading stay, the perceived image follows
        the focus and equals the layers' own forward model."""
        common = {"client_id": "scrub", "gaze_x_deg": 0.1, "accuracy_deg": 4.0}
        first = _compute(client, true_focus_dpt=1.0, request_id=1, **common).json()
        second = _compute(client, true_focus_dpt=2.5, request_id=2, **common).json()
        assert first["decomposed"] is True and first["mode"] == "layered"
        assert second["decomposed"] is False and second["cached"] is False
        for key in ("front", "back"):
            assert second["images"][key] == first["images"][key]
        assert second["measured_vergence_dpt"] == first["measured_vergence_dpt"]
        assert second["images"]["perceived"] != first["images"]["perceived"]
        decs = [
            d
            for k, d in client.app.state.decompositions._items.items()
            if k[-1] == (0.1, 0.0, 4.0, 0.0, 0, "paper")
        ]
        assert len(decs) == 1
        expected = png_data_url(decs[0].shown.perceive(2.5).clamp(0, 1))
        assert second["images"]["perceived"] == expected

    def test_identical_settings_are_not_recomputed(self, client, monkeypatch):
        body = {"gaze_x_deg": -0.4, "accuracy_deg": 2.0, "true_focus_dpt": 1.2}
        first = _compute(client, **body).json()
        calls = []
        monkeypatch.setattr(pipeline, "perceive", lambda *a, **k: calls.append(1))
        again = _compute(client, request_id=5, **body).json()
        assert calls == [] and again["cached"] is True and again["decomposed"] is False
        assert again["request_id"] == 5 and again["images"] == first["images"]

    @pytest.mark.parametrize("arch", ["static_lf", "conventional"])
    def test_fixed_displays_do_not_decompose_for_a_new_gaze(self, client, arch):
        first = _compute(client, architecture=arch, gaze_x_deg=-0.5, size_px=PREVIEW_PX).json()
        moved = _compute(
            client, architecture=arch, gaze_x_deg=0.5, accuracy_deg=3.0, size_px=PREVIEW_PX
        ).json()
        assert moved["decomposed"] is False and moved["images"]["back"] == first["images"]["back"]

    def test_comparison_of_two_displays(self, client):
        body = {"gaze_x_deg": 0.3, "accuracy_deg": 3.0, "size_px": PREVIEW_PX}
        d = _compute(client, compare_with="varifocal", **body).json()
        alone = _compute(client, architecture="varifocal", **body).json()
        c = d["comparison"]
        assert c["architecture"] == "varifocal" and d["architecture"] == "ours"
        assert c["metrics"] == pytest.approx(alone["metrics"])
        assert c["images"]["perceived"] == alone["images"]["perceived"]
        lo, hi = d["ssim_map_range"]
        assert 0 <= lo <= 0.95 and hi == 1.0
        for url in (d["images"]["ssim_map"], c["images"]["ssim_map"]):
            assert _data_url_size(url) == (PREVIEW_PX, PREVIEW_PX)
        assert _compute(client, compare_with="ours", **body).json()["comparison"] is None  # itself

    def test_target_beyond_the_reachable_range_says_so(self, client):
        """Looking at the 6.6 dpt patch: the volume is clamped to the display's 5 dpt, and the
        answer says so, naming the reachable range."""
        s = near_scene()
        gaze = (0.5, 0.0)  # deg: inside the patch
        assert s.depth_at(tuple(math.radians(g) for g in gaze)) == pytest.approx(6.6)
        d = _compute(client, scene="near", gaze_x_deg=gaze[0], gaze_y_deg=gaze[1], accuracy_deg=0.3).json()
        kinds = {n["kind"]: n["text"] for n in d["notices"]}
        assert "0.00–5.00 dpt" in kinds["beyond_range"] and d["volume"]["clamped"] is True
        assert d["volume"]["near_dpt"] == pytest.approx(5.0)
        assert "6.60 dpt" in kinds["focus_outside"]
        inside = _compute(client, gaze_x_deg=0.0, accuracy_deg=0.3).json()
        assert inside["notices"] == [] and inside["volume"]["clamped"] is False

    @pytest.mark.parametrize(
        "field, value",
        [
            ("accuracy_deg", 0.0),
            ("accuracy_deg", 99.0),
            ("vergence_error_dpt", 5.0),
            ("true_focus_dpt", -1.0),
            ("true_focus_dpt", 10.5),
            ("size_px", 4),
            ("size_px", 100_000),
            ("gaze_x_deg", 180.0),
            ("architecture", "hologram"),
            ("compare_with", "hologram"),
            ("accuracy_deg", "fast"),
            ("client_id", "../etc"),
            ("request_id", -1),
            ("request_id", MAX_REQUEST_ID + 1),
            ("seed", 2**31),
        ],
    )
    def test_out_of_range_is_422(self, client, field, value):
        r = _compute(client, **{field: value})
        assert r.status_code == 422
        detail = r.json()["detail"]
        assert any(field in e["loc"] for e in detail) and all(e["msg"] for e in detail)

    @pytest.mark.parametrize("literal", ["NaN", "Infinity", "-Infinity", "1e400", "-1e400"])
    @pytest.mark.parametrize(
        "field", ["gaze_x_deg", "accuracy_deg", "vergence_error_dpt", "true_focus_dpt", "request_id", "seed"]
    )
    def test_non_finite_numbers_are_422_naming_the_field(self, client, field, literal):
        body = f'{{"scene": "ramp", "client_id": "nan", "{field}": {literal}}}'
        r = client.post("/api/compute", content=body, headers={"content-type": "application/json"})
        assert r.status_code == 422, r.text
        assert any(field in e["loc"] for e in r.json()["detail"])

    def test_size_above_the_servers_full_size_is_422(self, client):
        r = _compute(client, size_px=FULL_PX + 1)
        assert r.status_code == 422 and "size_px" in r.json()["detail"]

    def test_gaze_outside_the_field_is_422(self, client):
        r = _compute(client, gaze_x_deg=1.2)  # the window spans +-1 deg
        assert r.status_code == 422 and "gaze_x_deg" in r.json()["detail"]

    def test_unknown_field_is_422(self, client):
        assert _compute(client, focus=3).status_code == 422

    def test_unknown_scene_is_404(self, client):
        r = _compute(client, scene="atlantis")
        assert r.status_code == 404 and "atlantis" in r.json()["detail"]

    def test_a_huge_request_id_does_not_make_later_requests_stale(self, client):
        big = _compute(client, client_id="default", request_id=MAX_REQUEST_ID, size_px=16).json()
        later = _compute(client, client_id="default", request_id=1, size_px=16, accuracy_deg=0.7).json()
        assert big["stale"] is False and later["stale"] is False


def _rgbd_files(w: int = 24, h: int | None = None, depth_value: float = 2.0) -> tuple[bytes, bytes]:
    h = w if h is None else h
    rgb = (np.arange(w * h * 3).reshape(h, w, 3) % 251).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    depth = np.full((h, w), 0.5, np.float32)
    depth[:, w // 2 :] = depth_value
    dbuf = io.BytesIO()
    np.save(dbuf, depth)
    return buf.getvalue(), dbuf.getvalue()


def _upload(client, color, depth, cname="c.png", dname="d.npy", data=None):
    return client.post(
        "/api/scenes/upload",
        files={
            "color": (cname, color, "image/png"),
            "depth": (dname, depth, "application/octet-stream"),
        },
        data=data or {},
    )


class TestUpload:
    def test_happy_path(self, client):
        color, depth = _rgbd_files()
        r = _upload(client, color, depth, cname="my photo.png")
        assert r.status_code == 200, r.text
        info = r.json()
        assert info["source"] == "upload" and info["name"].startswith("my-photo")
        assert info["far_dpt"] == pytest.approx(0.5) and info["near_dpt"] == pytest.approx(2.0)
        # the unit the depth map was read in is stated (issue 18: every loader says so)
        assert info["depth_read_as"] == ".npy array read as diopters (the default for .npy arrays)"
        assert info["name"] in [s["name"] for s in client.get("/api/scenes").json()]
        d = _compute(client, scene=info["name"], accuracy_deg=0.5).json()
        assert d["stale"] is False and d["mode"] in {m.value for m in Mode}

    def test_aspect_ratio_is_kept(self, client):
        """A 3:2 upload (48 x 32 px, resampled to the full 32 px across) stays 3:2 in every image."""
        color, depth = _rgbd_files(48, 32)
        info = _upload(client, color, depth, data={"fov_deg": "2.4"}).json()
        assert (info["width_px"], info["height_px"]) == (32, 21)  # round(32 * 2 / 3)
        assert info["fov_y_deg"] == pytest.approx(2.4 * 21 / 32)
        d = _compute(client, scene=info["name"], accuracy_deg=3.0).json()
        for key in ("perceived", "ground_truth", "back"):
            assert _data_url_size(d["images"][key]) == (32, 21)
        front_hw = displays.display_for(ramp_scene(32, 2.4, 21)).front_hw((21, 32))  # the ratio, to a pixel
        assert _data_url_size(d["images"]["front"])[::-1] == front_hw

    def test_field_of_view(self, client):
        color, depth = _rgbd_files()
        r = _upload(client, color, depth, data={"fov_deg": "1.5", "name": "wide"})
        assert (
            r.status_code == 200 and r.json()["fov_deg"] == pytest.approx(1.5) and r.json()["name"] == "wide"
        )
        r = _upload(client, color, depth, data={"fov_deg": ""})  # the page's empty field
        assert r.status_code == 200
        assert r.json()["pitch_vs_prototype"] == pytest.approx(1.0)  # load_rgbd's default field
        for bad in ("120", "nan", "inf", "-3", "0"):
            r = _upload(client, color, depth, data={"fov_deg": bad})
            assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "fov_deg"]

    def test_a_4096_px_upload_does_not_get_a_field_beyond_90_deg(self, client):
        """4096 px at the prototype's pitch would span 130.8 deg: refused from the header, before
        decoding, saying what to do; with a field given an upload loads at that field."""
        buf = io.BytesIO()
        Image.new("RGB", (4096, 4096), (90, 120, 150)).save(buf, format="PNG")
        _, depth = _rgbd_files(16)
        r = _upload(client, buf.getvalue(), depth)
        assert r.status_code == 422
        msg = r.json()["detail"]
        assert "your colour image" in msg and "130.8°" in msg and "at most 90" in msg
        color, depth = _rgbd_files(48)
        ok = _upload(client, color, depth, data={"fov_deg": "60"})
        assert ok.status_code == 200 and ok.json()["fov_deg"] == pytest.approx(60)

    def test_a_pitch_finer_than_the_prototypes_is_refused(self, client):
        color, depth = _rgbd_files(24)
        r = _upload(client, color, depth, data={"fov_deg": "0.5"})  # 0.021 deg/px < 0.032
        assert r.status_code == 422 and "finer than the prototype" in r.json()["detail"]

    def test_depths_nearer_than_10_dpt_are_refused(self, client):
        color, depth = _rgbd_files(depth_value=300.0)  # a depth map in the wrong unit
        r = _upload(client, color, depth)
        assert r.status_code == 422
        assert "your depth map" in r.json()["detail"] and "300 dpt" in r.json()["detail"]

    def test_too_large_is_413(self, client):
        _, depth = _rgbd_files()
        r = _upload(client, b"\0" * 70_000, depth)
        assert r.status_code == 413 and "your colour image" in r.json()["detail"]

    @pytest.mark.parametrize(
        "cname, cbytes, words",
        [
            ("c.exe", None, "your colour image must be a file ending in"),
            ("c.png", b"not an image", "your colour image is not a readable image"),
            ("c.png", "huge", "your colour image is 5000x5000 px"),
        ],
    )
    def test_bad_files_are_422_in_the_users_words(self, client, cname, cbytes, words):
        color, depth = _rgbd_files()
        if cbytes == "huge":  # a few kB of PNG that would decode to 5000 x 5000 px
            buf = io.BytesIO()
            Image.new("L", (5000, 5000)).save(buf, format="PNG")
            cbytes = buf.getvalue()
        r = _upload(client, cbytes or color, depth, cname=cname)
        assert r.status_code == 422 and words in r.json()["detail"]
        assert "gazelayer-web-" not in r.json()["detail"]  # no server paths in messages

    def test_mismatched_sizes_speak_of_your_files(self, client):
        color, _ = _rgbd_files(24)
        _, depth = _rgbd_files(20)
        r = _upload(client, color, depth)
        detail = r.json()["detail"]
        assert r.status_code == 422 and "your depth map" in detail and "your colour image" in detail
        assert "-color." not in detail and "-depth." not in detail and "/tmp" not in detail

    def test_unreadable_depth_speaks_of_your_depth_map(self, client):
        color, _ = _rgbd_files(24)
        r = _upload(client, color, b"\x93NUMPY garbage", dname="d.npy")
        assert r.status_code == 422 and "your depth map" in r.json()["detail"]

    def test_missing_file_name_does_not_echo_the_bytes(self, client):
        color, depth = _rgbd_files()
        secret = b"SECRET-BYTES-" + color
        r = client.post(
            "/api/scenes/upload",
            files={"color": ("", secret, "image/png"), "depth": ("d.npy", depth, "application/octet-stream")},
        )
        assert 400 <= r.status_code < 500
        assert b"SECRET" not in r.content and len(r.content) < 2000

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


# ------------------------------------------------------------------------------------------------
# scheduling: per-client queues, a worker pool, cancellation


def _run(coro):
    return asyncio.run(coro)


class TestScheduler:
    def test_a_slow_client_does_not_starve_another(self):
        async def go():
            s = Scheduler(workers=2)
            release, finished = threading.Event(), []

            def slow(ticket):
                assert release.wait(10)
                return "slow"

            slow_task = asyncio.create_task(s.run("a", 1, "k", slow))
            await asyncio.sleep(0.05)
            fast = await asyncio.wait_for(s.run("b", 1, "k", lambda t: "fast"), 5)
            finished.append(fast)
            assert not slow_task.done()  # b was answered while a still ran
            release.set()
            finished.append(await slow_task)
            s.shutdown()
            return finished

        assert _run(go()) == ["fast", "slow"]

    def test_one_computation_per_client_and_newest_wins(self):
        async def go():
            s = Scheduler(workers=2)
            release, started = threading.Event(), []

            def job(name):
                def run(ticket):
                    started.append(name)
                    assert release.wait(10)
                    return name

                return run

            first = asyncio.create_task(s.run("a", 1, "k", job("first")))
            await asyncio.sleep(0.05)
            middle = asyncio.create_task(s.run("a", 2, "k", job("middle")))
            await asyncio.sleep(0.05)
            last = asyncio.create_task(s.run("a", 3, "k", job("last")))
            await asyncio.sleep(0.05)
            assert started == ["first"]  # one at a time per client, though 2 workers are free
            release.set()
            out = [await first, await middle, await last]
            s.shutdown()
            return out, started

        out, started = _run(go())
        assert out == ["first", None, "last"] and started == ["first", "last"]  # middle superseded

    def test_newer_request_for_other_work_cancels_the_running_one(self):
        async def go(new_key):
            s = Scheduler(workers=1, poll_s=0.01)
            seen = []

            def long(ticket):
                for _ in range(100):
                    ticket.report("decomposing", 1, 2)
                    time.sleep(0.005)
                return "finished"

            old = asyncio.create_task(s.run("a", 1, "k", long))
            await asyncio.sleep(0.1)
            seen.append(s.progress("a"))
            new = await s.run("a", 2, new_key, lambda t: "new")
            try:
                seen.append(await old)
            except Cancelled:
                seen.append("cancelled")
            s.shutdown()
            return seen, new

        (progress, old), new = _run(go("other"))
        assert progress == {"request_id": 1, "stage": "decomposing", "done": 1, "total": 2}
        assert old == "cancelled" and new == "new"
        (_, old), new = _run(go("k"))  # the same work (another eye focus): let it finish
        assert old == "finished" and new == "new"

    def test_a_gone_client_is_cancelled_at_the_next_step(self):
        async def go():
            s = Scheduler(workers=1, poll_s=0.01)
            steps = []

            def long(ticket):
                for i in range(1000):
                    ticket.check()
                    steps.append(i)
                    time.sleep(0.005)
                return "finished"

            t0 = time.monotonic()

            async def gone_after_50ms():
                return time.monotonic() - t0 > 0.05

            with pytest.raises(Cancelled):
                await s.run("a", 1, "k", long, gone_after_50ms)
            s.shutdown()
            return len(steps)

        assert 0 < _run(go()) < 200  # stopped soon after the client left, not after 1000 steps

    def test_queues_are_bounded(self):
        async def go():
            s = Scheduler(workers=2, max_queue=2)
            release = threading.Event()
            running = asyncio.create_task(s.run("a", 0, "k", lambda t: release.wait(10)))
            await asyncio.sleep(0.05)
            waiting = [asyncio.create_task(s.run("a", 0, "k", lambda t: "w")) for _ in range(2)]
            await asyncio.sleep(0.05)
            with pytest.raises(Busy, match="at most 2"):
                await s.run("a", 0, "k", lambda t: "x")  # same id: nothing supersedes the queue
            other = await asyncio.wait_for(s.run("b", 0, "k", lambda t: "b"), 5)  # other client: fine
            release.set()
            out = [await running, *[await w for w in waiting], other]
            assert s.active_clients() == 0  # records dropped once idle
            s.shutdown()
            return out

        assert _run(go()) == [True, "w", "w", "b"]

    def test_invalid(self):
        with pytest.raises(ValueError, match="workers"):
            Scheduler(0)
        with pytest.raises(ValueError, match="max_entries"):
            LRUCache(0)

    def test_lru(self):
        c = LRUCache(2)
        c.put("a", 1)
        c.put("b", 2)
        assert c.get("a") == 1
        c.put("c", 3)  # drops b, the least recently used
        assert c.get("b") is None and c.get("a") == 1 and len(c) == 2
        c.drop(lambda k: k == "a")
        assert c.get("a") is None


class TestClaims:
    def test_one_decomposition_for_two_clients_that_want_the_same(self, monkeypatch):
        """Two clients ask for the static light field (its patterns ignore the gaze) at once: it
        is decomposed once, the second request waits without a worker and finds it cached."""
        calls, started, release = [], threading.Event(), threading.Event()
        real = pipeline.decompose

        def slow(scene_, kind, *args, **kw):
            if kind is DisplayKind.STATIC_LF:
                calls.append(1)
                started.set()
                assert release.wait(10)
            return real(scene_, kind, *args, **kw)

        monkeypatch.setattr(pipeline, "decompose", slow)
        with TestClient(_app()) as c:
            answers = {}
            body = {"architecture": "static_lf", "size_px": 16}
            first = threading.Thread(target=lambda: answers.update(a=_compute(c, gaze_x_deg=-0.5, **body)))
            first.start()
            assert started.wait(10)
            second = threading.Thread(target=lambda: answers.update(b=_compute(c, gaze_x_deg=0.5, **body)))
            second.start()
            time.sleep(0.3)
            fresh = _compute(c, architecture="varifocal", size_px=16)  # a worker is still free
            assert fresh.status_code == 200 and fresh.json()["stale"] is False
            release.set()
            first.join(10)
            second.join(10)
        assert len(calls) == 1
        a, b = answers["a"].json(), answers["b"].json()
        assert a["decomposed"] is True and b["decomposed"] is False and b["stale"] is False

    def test_a_waiter_whose_client_leaves_is_cancelled(self):
        async def go():
            claims = Claims(poll_s=0.01)
            assert claims.claim("k") and not claims.claim("k") and "k" in claims

            async def gone():
                return True

            with pytest.raises(Cancelled):
                await claims.wait("k", gone)
            claims.release("k")
            await asyncio.wait_for(claims.wait("k"), 1)  # released: no wait
            assert "k" not in claims and claims.claim("k")

        _run(go())


class TestCancellationOverHTTP:
    def test_a_request_whose_client_has_gone_is_cancelled(self, monkeypatch):
        """A real server: the client sends a compute request and closes the connection; the
        decomposition, polled at every step, stops within a second."""
        import uvicorn

        started, stopped = threading.Event(), threading.Event()

        def slow_decompose(scene_, kind, reading, *, effort, report):
            started.set()
            try:
                for i in range(2000):
                    report("decomposing", i, 2000)
                    time.sleep(0.005)
            except Cancelled:
                stopped.set()
                raise
            raise AssertionError("not cancelled")

        monkeypatch.setattr(pipeline, "decompose", slow_decompose)
        sock = socket.socket()
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
        server = uvicorn.Server(uvicorn.Config(_app(), log_level="warning"))
        thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
        thread.start()
        try:
            deadline = time.monotonic() + 30
            while not server.started:
                assert time.monotonic() < deadline and thread.is_alive()
                time.sleep(0.02)
            body = json.dumps({"scene": "ramp", "client_id": "leaver"}).encode()
            conn = socket.create_connection(("127.0.0.1", port))
            conn.sendall(
                b"POST /api/compute HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                b"Content-Length: %d\r\n\r\n%s" % (len(body), body)
            )
            assert started.wait(10)
            conn.close()
            t0 = time.monotonic()
            assert stopped.wait(5)
            assert time.monotonic() - t0 < 2
        finally:
            server.should_exit = True
            thread.join(10)
            sock.close()


class TestProgress:
    def test_progress_of_a_running_decomposition(self, monkeypatch):
        release = threading.Event()

        def slow_decompose(scene_, kind, reading, *, effort, report):
            report("decomposing", 3, 8)
            assert release.wait(10)
            raise ValueError("stop here")

        monkeypatch.setattr(pipeline, "decompose", slow_decompose)
        with TestClient(_app()) as c:
            assert c.get("/api/progress", params={"client_id": "p"}).json() == {"running": False}
            worker = threading.Thread(target=lambda: _compute(c, client_id="p", request_id=4))
            worker.start()
            deadline = time.monotonic() + 10
            while (p := c.get("/api/progress", params={"client_id": "p"}).json())["running"] is False:
                assert time.monotonic() < deadline
                time.sleep(0.02)
            while p.get("stage") != "decomposing":
                p = c.get("/api/progress", params={"client_id": "p"}).json()
            release.set()
            worker.join(10)
        assert p == {"running": True, "request_id": 4, "stage": "decomposing", "done": 3, "total": 8}


class TestPerceivedImage:
    @pytest.mark.parametrize("kind", ["varifocal", "conventional", "ours"])
    def test_is_the_displays_forward_model(self, kind):
        """The one-plane shortcut (a disc blur of the back pattern) equals Eq. 2 through both
        layers, for small and large defocus; two layers go through Eq. 2 itself."""
        s = ramp_scene(24, 24 * PROTO_PITCH_DEG)
        req = ComputeRequest(scene="ramp", accuracy_deg=0.2 if kind != "ours" else 4.0, gaze_x_deg=0.2)
        dec = pipeline.decompose(s, DisplayKind(kind), pipeline.read_tracker(s, req), effort=SMALL_EFFORT)
        assert (dec.shown.mode is Mode.VARIFOCAL) is (kind != "ours")
        for focus in (0.0, 0.5, 1.7, 3.5):
            assert torch.allclose(
                pipeline.perceived_image(dec.shown, focus), dec.shown.perceive(focus), atol=1e-4
            )


class TestDecomposeProgress:
    def test_reports_every_iteration_of_the_cap(self):
        s = ramp_scene(16, 1.0)
        req = ComputeRequest(scene="ramp", accuracy_deg=4.0)  # a wide volume: layered
        reports = []
        reading = pipeline.read_tracker(s, req)
        dec = pipeline.decompose(
            s, DisplayKind.OURS, reading, effort=SMALL_EFFORT, report=lambda *a: reports.append(a)
        )
        assert dec.shown.mode is Mode.LAYERED
        total = 2 + SMALL_EFFORT.ntf.max_iterations  # the first pattern and the NTF's start (issue 19)
        assert reports[0] == ("focal stack", 0, total)
        assert reports[1:] == [("decomposing", i, total) for i in range(1, total + 1)]


# ------------------------------------------------------------------------------------------------
# fuzz: every field of the compute request and the upload form, hostile values included

_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, -0.0, 1e-300, 1e308, 2**53, 2**63, -(2**63), 1.5, 0.05, 4.0, 10.0, 256, 16]),
)
_ANY = st.one_of(
    _NUMBERS,
    st.none(),
    st.booleans(),
    st.text(max_size=80),
    st.sampled_from(
        ["ramp", "near", "hall", "ours", "static_lf", "conventional", "varifocal", "../x", "a" * 70]
    ),
    st.lists(st.integers(), max_size=3),
    st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)
_FIELDS = list(ComputeRequest.model_fields)


@pytest.fixture(scope="module")
def fuzz_client():
    with TestClient(_app(full_px=16, preview_px=16, fov_deg=1.0), raise_server_exceptions=False) as c:
        yield c


def _check_answer(r, compute: bool = True) -> None:
    assert r.status_code < 500, (r.status_code, r.text[:500])
    assert r.status_code in (200, 400, 404, 413, 422, 429), r.status_code
    if r.headers.get("content-type", "").startswith("application/x-ndjson"):  # "stream": true
        parts = [json.loads(line) for line in r.text.splitlines()]
        assert parts and all(p["part"] in ("image", "metrics", "full", "end") for p in parts)
        for part in parts:
            json.dumps(part, allow_nan=False)  # every line JSON without NaN
        body = parts[0] | {"stale": parts[0].get("stale", False)}
    else:
        body = r.json()
        json.dumps(body, allow_nan=False)  # always JSON, never NaN
    if r.status_code == 200 and compute:
        assert body["stale"] is True or body["images"]["perceived"].startswith("data:image/png")


class TestFuzz:
    @settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(body=st.dictionaries(st.sampled_from([*_FIELDS, "extra"]), _ANY, max_size=6), scene=st.booleans())
    def test_compute_fields(self, fuzz_client, body, scene):
        if scene:
            body.setdefault("scene", "ramp")
        body["client_id"] = body.get("client_id", f"f{next(_CLIENTS)}")
        r = fuzz_client.post(
            "/api/compute",
            content=json.dumps(body, allow_nan=True),
            headers={"content-type": "application/json"},
        )
        _check_answer(r)

    @settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(
        field=st.sampled_from(
            ["gaze_x_deg", "gaze_y_deg", "accuracy_deg", "vergence_error_dpt", "true_focus_dpt"]
        ),
        value=st.floats(allow_nan=False, allow_infinity=False, min_value=-100, max_value=100),
        arch=st.sampled_from(["ours", "varifocal", "static_lf", "conventional"]),
    )
    def test_valid_looking_numbers_never_fail_deep_inside(self, fuzz_client, field, value, arch):
        r = fuzz_client.post("/api/compute", json={"scene": "near", field: value, "architecture": arch})
        _check_answer(r)

    @pytest.mark.parametrize(
        "raw",
        [
            b"",
            b"{",
            b"[]",
            b"null",
            b'"ramp"',
            b'{"scene": "ramp", "gaze_x_deg": 1' + b"0" * 5000 + b"}",
            b'{"scene": "ramp", "request_id": 1' + b"0" * 30 + b"}",
            b'{"scene": ' + b'"a' * 100 + b'"}',
            b"\xff\xfe",
        ],
    )
    def test_malformed_bodies(self, fuzz_client, raw):
        r = fuzz_client.post("/api/compute", content=raw, headers={"content-type": "application/json"})
        _check_answer(r)

    @settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(
        fov=st.one_of(st.none(), st.text(max_size=12), st.floats().map(repr)),
        name=st.one_of(st.none(), st.text(max_size=80)),
        cname=st.sampled_from(["c.png", "", "c", "c.npy", "../c.png", "c.exe"]),
    )
    def test_upload_fields(self, fuzz_client, fov, name, cname):
        color, depth = _rgbd_files(16)
        data = {k: v for k, v in (("fov_deg", fov), ("name", name)) if v is not None}
        r = fuzz_client.post(
            "/api/scenes/upload",
            files={
                "color": (cname, color, "image/png"),
                "depth": ("d.npy", depth, "application/octet-stream"),
            },
            data=data,
        )
        _check_answer(r, compute=False)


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


class TestViewerConfig:
    @pytest.mark.parametrize(
        "kw",
        [
            {"full_px": 8},
            {"preview_px": 64, "full_px": 32},
            {"max_upload_bytes": 0},
            {"max_uploads": 0},
            {"workers": 0},
            {"fov_deg": 91},
        ],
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
        assert "--host" in out and "127.0.0.1" in out and "--scene" in out and "--workers" in out

    @pytest.mark.parametrize(
        "argv, message",
        [
            (["serve", "--color", "c.png"], "--color needs --depth"),
            (["serve", "--port", "0"], "--port"),
            (["serve", "--scene", "atlantis"], "--scene"),
            (["serve", "--fov-deg", "-1"], "--fov-deg"),
        ],
    )
    def test_invalid(self, capsys, argv, message):
        assert cli_main(argv) == 2
        assert message in capsys.readouterr().err


def test_prototype_reach_is_what_the_notices_name():
    proto = prototype()
    assert (proto.far_limit_dpt, proto.near_limit_dpt) == (0.0, 5.0)


class TestFusion:
    """The fusion strategy (gazelayer.fusion) is a request setting and a select of the viewer."""

    def test_offered_and_switchable(self, client):
        from gazelayer.fusion import DEFAULT_FUSION, Fusion

        c = client.get("/api/config").json()
        assert c["fusions"] == [f.value for f in Fusion] and c["fusion"] == DEFAULT_FUSION.value
        assert 'id="fusion"' in client.get("/").text
        ranges = {}
        for name in ("paper", "posterior"):
            r = _compute(client, fusion=name, gaze_x_deg=0.5, accuracy_deg=2.0, size_px=PREVIEW_PX)
            assert r.status_code == 200, r.text
            f = r.json()["focus"]
            ranges[name] = f["near_dpt"] - f["far_dpt"]
        # the posterior's 95 % cone (2.45 accuracies) sees more of the ramp than the paper's
        assert ranges["posterior"] > ranges["paper"]
        assert _compute(client, fusion="papr").status_code == 422


class TestStaticLightFieldEffort:
    """The static light field works at its own (bounded) effort; every other display at the
    viewer's."""

    def test_for_kind(self):
        from gazelayer.web.pipeline import Effort

        wide = Effort(spacing_dpt=0.3)
        effort = Effort(spacing_dpt=0.1, static_lf=wide)
        assert effort.for_kind(displays.DisplayKind.STATIC_LF) is wide
        for kind in displays.DisplayKind:
            if kind is not displays.DisplayKind.STATIC_LF:
                assert effort.for_kind(kind) is effort
        assert Effort().for_kind(displays.DisplayKind.STATIC_LF) == Effort()
        with pytest.raises(ValueError, match="static_lf must be an Effort"):
            Effort(static_lf=0.3)

    def test_the_viewer_decomposes_the_static_light_field_at_its_effort(self, monkeypatch):
        from gazelayer.web import pipeline
        from gazelayer.web.config import ViewerConfig

        effort = ViewerConfig().effort
        assert effort.static_lf is not None and effort.static_lf.spacing_dpt > effort.spacing_dpt
        built = []
        real = displays.architecture
        monkeypatch.setattr(
            pipeline.displays,
            "architecture",
            lambda kind, d, cfg: built.append((kind, cfg)) or real(kind, d, cfg),
        )
        sc = scene.builtin("hall", 32)
        reading = pipeline.read_tracker(sc, pipeline.ComputeRequest(scene="hall"), "hall")
        for kind in (DisplayKind.STATIC_LF, DisplayKind.OURS):
            pipeline.decompose(sc, kind, reading, effort=effort)
            pipeline.request_cost(sc, [kind], reading, 1.0, effort=effort)
        assert [(k, c.spacing_dpt) for k, c in built] == [
            (DisplayKind.STATIC_LF, 0.3),
            (DisplayKind.STATIC_LF, 0.3),
            (DisplayKind.OURS, 0.1),
            (DisplayKind.OURS, 0.1),
        ]
