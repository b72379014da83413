"""Uploads that last (kept in a bounded upload folder, offered again by the next server) and every
field of the upload honoured or refused: the depth unit (dpt, m, mm) read and reported, an
unknown form field answered 422 naming it, messages that offer only what the form has."""

from __future__ import annotations

import io
import json
import os

import numpy as np
import pytest
from fastapi.testclient import TestClient
from PIL import Image

from gazelayer.web import SceneStore, create_app
from test_web_api import FOV_DEG, FULL_PX, _config, _rgbd_files, _upload, ramp_scene


def _served(upload_dir=None, **kw):
    config = _config(upload_dir=upload_dir, **kw)
    store = SceneStore(
        config.full_px,
        config.fov_rad,
        max_uploads=config.max_uploads,
        upload_dir=config.upload_dir,
        max_stored_bytes=config.max_stored_upload_bytes,
    )
    store.add(ramp_scene(), "ramp")
    return TestClient(create_app(config, store=store))


def _metric_depth(values_m: tuple[float, float], w: int = 24) -> bytes:
    depth = np.full((w, w), values_m[0], np.float32)
    depth[:, w // 2 :] = values_m[1]
    buf = io.BytesIO()
    np.save(buf, depth)
    return buf.getvalue()


def _png16(values_mm: tuple[int, int], w: int = 24) -> bytes:
    depth = np.full((w, w), values_mm[0], np.uint16)
    depth[:, w // 2 :] = values_mm[1]
    buf = io.BytesIO()
    Image.fromarray(depth).save(buf, format="PNG")
    return buf.getvalue()


class TestDepthUnit:
    @pytest.mark.parametrize(
        "unit, raw, far, near, words",
        [
            ("m", (0.8, 2.0), 0.5, 1.25, "read as metres (as given)"),
            ("mm", (800.0, 2000.0), 0.5, 1.25, "read as millimetres (as given)"),
            ("dpt", (0.5, 1.25), 0.5, 1.25, "read as diopters (as given)"),
        ],
    )
    def test_the_unit_is_honoured_and_reported(self, unit, raw, far, near, words):
        color, _ = _rgbd_files()
        with _served() as c:
            r = _upload(c, color, _metric_depth(raw), data={"depth_unit": unit})
        assert r.status_code == 200, r.text
        info = r.json()
        assert info["depth_unit"] == unit and words in info["depth_read_as"]
        assert (info["far_dpt"], info["near_dpt"]) == (pytest.approx(far), pytest.approx(near))

    def test_left_empty_the_files_convention_is_used_and_named(self):
        color, _ = _rgbd_files()
        with _served() as c:
            npy = _upload(c, color, _metric_depth((0.5, 2.0)), data={"depth_unit": ""}).json()
            png = _upload(c, color, _png16((800, 2000)), dname="d.png").json()
        assert npy["depth_unit"] == "dpt" and "the default for .npy arrays" in npy["depth_read_as"]
        assert png["depth_unit"] == "mm" and png["near_dpt"] == pytest.approx(1.25)

    def test_an_unknown_unit_is_422_naming_the_field(self):
        color, depth = _rgbd_files()
        with _served() as c:
            r = _upload(c, color, depth, data={"depth_unit": "inch"})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "depth_unit"]

    def test_a_depth_map_in_the_wrong_unit_offers_the_forms_units(self):
        color, _ = _rgbd_files()
        with _served() as c:
            r = _upload(c, color, _metric_depth((800.0, 2000.0)))  # mm read as dpt
        assert r.status_code == 422
        msg = r.json()["detail"]
        assert "your depth map" in msg and "(dpt, m or mm)" in msg

    def test_refusals_name_only_files_the_form_takes(self):
        color, _ = _rgbd_files()
        eight_bit = io.BytesIO()
        Image.new("L", (24, 24), 7).save(eight_bit, format="PNG")
        with _served() as c:
            r = _upload(c, color, eight_bit.getvalue(), dname="d.png")
        msg = r.json()["detail"]
        assert r.status_code == 422 and "8-bit" in msg
        assert "EXR" not in msg and "depth unit" in msg


class TestUnknownFields:
    def test_an_unknown_form_field_is_422_naming_it(self):
        color, depth = _rgbd_files()
        with _served() as c:
            r = _upload(c, color, depth, data={"depth_units": "m"})
        assert r.status_code == 422
        (item,) = r.json()["detail"]
        assert item["loc"] == ["body", "depth_units"] and "depth_unit" in item["msg"]

    def test_an_unknown_json_key_is_422_naming_it(self):
        with _served() as c:
            r = c.post("/api/compute", json={"scene": "ramp", "focus_dpt": 1.0})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "focus_dpt"]


class TestUploadsLast:
    def test_an_upload_is_offered_again_after_a_restart(self, tmp_path):
        color, _ = _rgbd_files()
        with _served(tmp_path) as c:
            info = _upload(
                c,
                color,
                _metric_depth((0.8, 2.0)),
                data={"depth_unit": "m", "fov_deg": "1.5", "name": "kept"},
            ).json()
            assert info["kept"] is True and c.get("/api/config").json()["uploads_kept"] is True
        with _served(tmp_path) as c:  # the next server on the same folder
            scenes = {s["name"]: s for s in c.get("/api/scenes").json()}
            assert "kept" in scenes
            again = scenes["kept"]
            for key in (
                "width_px",
                "height_px",
                "fov_deg",
                "far_dpt",
                "near_dpt",
                "depth_unit",
                "depth_read_as",
            ):
                assert (
                    again[key] == pytest.approx(info[key])
                    if isinstance(info[key], float)
                    else again[key] == info[key]
                )
            r = c.post("/api/compute", json={"scene": "kept", "size_px": 16})
            assert r.status_code == 200 and r.json()["scene"] == "kept"

    def test_without_a_folder_an_upload_is_gone_after_a_restart_and_404_says_so(self):
        color, depth = _rgbd_files()
        with _served() as c:
            name = _upload(c, color, depth).json()["name"]
        with _served() as c:
            r = c.post("/api/compute", json={"scene": name})
            assert r.status_code == 404 and r.json()["scene_gone"] == name
            assert name not in [s["name"] for s in c.get("/api/scenes").json()]

    def test_the_folder_is_bounded_by_count_and_bytes(self, tmp_path):
        color, depth = _rgbd_files()
        with _served(tmp_path, max_uploads=2) as c:
            names = [_upload(c, color, depth, data={"name": f"u{k}"}).json()["name"] for k in range(3)]
            listed = [s["name"] for s in c.get("/api/scenes").json()]
        assert names[0] not in listed and names[1] in listed and names[2] in listed
        assert len([p for p in tmp_path.iterdir()]) == 2  # the oldest pair's folder deleted
        one_pair = sum(f.stat().st_size for p in tmp_path.iterdir() for f in p.iterdir()) // 2
        store = SceneStore(FULL_PX, upload_dir=tmp_path, max_stored_bytes=one_pair + 10)
        assert [n for n in store.names() if n.startswith("u")] == [names[2]]  # the newest fits
        assert len(list(tmp_path.iterdir())) == 1

    def test_a_broken_kept_pair_is_skipped_and_named(self, tmp_path):
        color, depth = _rgbd_files()
        store = SceneStore(FULL_PX, upload_dir=tmp_path)
        name = store.add_upload(color, "c.png", depth, "d.npy")
        (folder,) = tmp_path.iterdir()
        (folder / "depth.npy").write_bytes(b"garbage")
        again = SceneStore(FULL_PX, upload_dir=tmp_path)
        assert name not in again and len(again.skipped) == 1 and name in again.skipped[0]
        assert list(tmp_path.iterdir()) == []

    def test_a_refused_upload_leaves_nothing_in_the_folder(self, tmp_path):
        color, _ = _rgbd_files()
        store = SceneStore(FULL_PX, upload_dir=tmp_path)
        with pytest.raises(ValueError, match="your depth map"):
            store.add_upload(color, "c.png", _metric_depth((800.0, 900.0)), "d.npy")
        assert list(tmp_path.iterdir()) == []

    def test_meta_says_what_the_pair_is(self, tmp_path):
        color, depth = _rgbd_files()
        store = SceneStore(FULL_PX, FOV_DEG * np.pi / 180, upload_dir=tmp_path)
        store.add_upload(color, "c.png", depth, "d.npy", name="m", fov_rad=0.03)
        (folder,) = tmp_path.iterdir()
        meta = json.loads((folder / "meta.json").read_text())
        assert meta["name"] == "m" and meta["fov_rad"] == 0.03 and meta["depth_unit"] is None
        assert sorted(os.listdir(folder)) == ["color.png", "depth.npy", "meta.json"]


class TestServeOptions:
    def test_help_names_the_upload_folder(self, capsys):
        from gazelayer.cli import main as cli_main

        with pytest.raises(SystemExit):
            cli_main(["serve", "--help"])
        out = " ".join(capsys.readouterr().out.split())
        assert "--upload-dir" in out and "--temporary-uploads" in out and "256 MiB" in out

    @pytest.mark.parametrize(
        "argv, message",
        [
            (["--temporary-uploads", "--upload-dir", "x"], "exclude each other"),
            (["--upload-dir", "FILE"], "is not a folder"),
            (["--upload-dir", ""], "must name a folder"),
        ],
    )
    def test_invalid(self, capsys, tmp_path, argv, message):
        from gazelayer.cli import main as cli_main

        afile = tmp_path / "a-file"
        afile.write_text("")
        argv = [str(afile) if a == "FILE" else a for a in argv]
        assert cli_main(["serve", *argv]) == 2
        assert message in capsys.readouterr().err

    def test_the_default_folder_follows_xdg_cache_home(self, monkeypatch, tmp_path):
        from gazelayer.web.config import default_upload_dir

        monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
        assert default_upload_dir() == tmp_path / "gazelayer" / "uploads"
