"""The one opener of every input file (issue 30, ``gazelayer.inputs``): regular files only (never
blocking on a FIFO), a size cap, image sizes from every accepted format's header before decoding,
colour/depth agreement from the headers, and non-finite configuration values refused by key."""

from __future__ import annotations

import os
import struct
import threading
import time
import zlib

import cv2
import numpy as np
import pytest

from gazelayer import inputs, scene
from gazelayer.errors import InputError
from gazelayer.inputs import InputKind


class TestRegularFilesOnly:
    def test_a_fifo_without_writer_is_refused_without_blocking(self, tmp_path):
        fifo = tmp_path / "calib.json"
        os.mkfifo(fifo)
        done = {}

        def read():
            try:
                inputs.read_text(fifo, InputKind.CALIBRATION)
            except InputError as exc:
                done["error"] = str(exc)

        t = threading.Thread(target=read, daemon=True)
        t0 = time.perf_counter()
        t.start()
        t.join(10)
        assert not t.is_alive(), "the opener blocked on a FIFO"
        assert time.perf_counter() - t0 < 10
        assert "is a named pipe (FIFO), not a regular file" in done["error"]
        assert "calibration file" in done["error"]

    @pytest.mark.parametrize(
        "path, what", [("/dev/zero", "a character device"), ("/dev/null", "a character device")]
    )
    def test_devices_are_refused_by_name(self, path, what):
        with pytest.raises(InputError, match=f"replay file '{path}' is {what}"):
            inputs.read_bytes(path, InputKind.REPLAY)

    def test_a_folder_and_a_missing_file(self, tmp_path):
        with pytest.raises(InputError, match="is a directory, not a regular file"):
            inputs.read_bytes(tmp_path, InputKind.TRACKER_CONFIG)
        with pytest.raises(FileNotFoundError, match="tracker config file .* does not exist"):
            inputs.read_bytes(tmp_path / "nope.toml", InputKind.TRACKER_CONFIG)
        with pytest.raises(InputError, match="is a directory"):
            inputs.regular_file(tmp_path, InputKind.COLOUR)

    def test_the_size_cap(self, tmp_path):
        p = tmp_path / "big.toml"
        p.write_bytes(b"#" * 2000)
        with pytest.raises(InputError, match="is 2000 bytes; at most 1000 bytes"):
            inputs.read_bytes(p, InputKind.TRACKER_CONFIG, max_bytes=1000)
        assert len(inputs.read_bytes(p, InputKind.TRACKER_CONFIG, max_bytes=2000)) == 2000
        assert InputKind.TRACKER_CONFIG.max_bytes == 1 << 20

    def test_the_kind_is_an_enum(self, tmp_path):
        with pytest.raises(TypeError, match="kind must be an InputKind"):
            inputs.read_bytes(tmp_path, "calibration")

    def test_not_utf8(self, tmp_path):
        p = tmp_path / "c.json"
        p.write_bytes(b"\xff\xfe\x00")
        with pytest.raises(InputError, match="is not UTF-8 text"):
            inputs.read_text(p, InputKind.CALIBRATION)


def _exr_header(w: int, h: int) -> bytes:
    attr = b"dataWindow\0box2i\0" + struct.pack("<i", 16) + struct.pack("<4i", 0, 0, w - 1, h - 1)
    return b"\x76\x2f\x31\x01" + struct.pack("<i", 2) + attr + b"\0"


class TestImageHeaders:
    @pytest.mark.parametrize("ext", [".png", ".jpg", ".tif", ".webp", ".bmp", ".ppm", ".pfm"])
    def test_every_format_gives_its_size(self, tmp_path, ext):
        img = np.zeros((20, 30, 3), np.float32 if ext == ".pfm" else np.uint8)
        path = tmp_path / f"x{ext}"
        assert cv2.imwrite(str(path), img)
        assert inputs.image_size(path) == (20, 30)

    def test_openexr_and_npy_headers(self, tmp_path):
        (tmp_path / "x.exr").write_bytes(_exr_header(4000, 3000) + bytes(64))
        assert inputs.image_size(tmp_path / "x.exr") == (3000, 4000)
        np.save(tmp_path / "d.npy", np.zeros((7, 9), np.float32))
        shape, dtype = inputs.npy_shape(tmp_path / "d.npy")
        assert shape == (7, 9) and dtype == np.float32

    def test_a_truncated_npy_and_an_unknown_format(self, tmp_path):
        np.save(tmp_path / "d.npy", np.zeros((70, 90), np.float32))
        data = (tmp_path / "d.npy").read_bytes()
        (tmp_path / "d.npy").write_bytes(data[:200])
        with pytest.raises(InputError, match="is truncated"):
            inputs.npy_shape(tmp_path / "d.npy")
        (tmp_path / "x.hdr").write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 20 +X 30\n" + bytes(100))
        with pytest.raises(InputError, match="no header of PNG, JPEG, TIFF"):
            inputs.image_size(tmp_path / "x.hdr")

    def test_huge_tiff_and_jpeg_headers_are_refused_before_decoding(self, tmp_path, monkeypatch):
        from test_fuzz_cli import _huge_jpeg, _huge_tiff

        _huge_tiff(tmp_path / "d.tif", 40000)
        _huge_jpeg(tmp_path / "c.jpg", 60000)
        assert inputs.image_size(tmp_path / "d.tif") == (40000, 40000)

        def no_decoding(*a, **k):
            raise AssertionError("the image was decoded")

        monkeypatch.setattr(cv2, "imread", no_decoding)
        with pytest.raises(ValueError, match="40000x40000 px; at most 8192 px a side"):
            scene.load_depth(tmp_path / "d.tif")
        np.save(tmp_path / "d.npy", np.ones((8, 8), np.float32))
        with pytest.raises(ValueError, match="colour file .* is 60000x60000 px"):
            scene.load_rgbd(tmp_path / "c.jpg", tmp_path / "d.npy")

    def test_colour_and_depth_sizes_agree_before_decoding(self, tmp_path, monkeypatch):
        assert cv2.imwrite(str(tmp_path / "c.png"), np.zeros((64, 48, 3), np.uint8))
        np.save(tmp_path / "d.npy", np.ones((32, 32), np.float32))

        def no_decoding(*a, **k):
            raise AssertionError("the image was decoded")

        monkeypatch.setattr(cv2, "imread", no_decoding)
        monkeypatch.setattr(np, "load", no_decoding)
        with pytest.raises(ValueError, match="depth file .* is 32x32 px but colour file .* is 48x64 px"):
            scene.load_rgbd(tmp_path / "c.png", tmp_path / "d.npy")

    def test_a_png_header_with_a_bad_crc_still_gives_the_claim(self, tmp_path):
        ok, buf = cv2.imencode(".png", np.zeros((8, 8), np.uint8))
        data = bytearray(buf.tobytes())
        data[16:24] = (30000).to_bytes(4, "big") * 2
        data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
        (tmp_path / "x.png").write_bytes(bytes(data))
        assert inputs.image_size(tmp_path / "x.png") == (30000, 30000)


class TestFiniteConfigValues:
    def test_by_key(self):
        inputs.finite_tree({"a": [1, 2.5, {"b": True}], "c": "inf"}, "cfg")
        with pytest.raises(InputError, match=r"cfg: world_camera\.resolution\[0\] is inf"):
            inputs.finite_tree({"world_camera": {"resolution": [float("inf"), 720]}}, "cfg")
        with pytest.raises(InputError, match=r"cfg: decode\.x is nan"):
            inputs.finite_tree({"decode": {"x": float("nan")}}, "cfg")
        with pytest.raises(InputError, match=r"cfg: k\[1\] is 1\d+, too large"):
            inputs.finite_tree({"k": [0, 10**400]}, "cfg")

    def test_the_loaders_refuse_them(self, tmp_path):
        import msgpack

        from gazelayer.align import Calibration
        from gazelayer.tracking.camera import WorldCamera
        from gazelayer.tracking.config import load_tracker_config

        (tmp_path / "t.toml").write_text("[world_camera]\nresolution = [inf, 720]\n")
        with pytest.raises(ValueError, match=r"world_camera\.resolution\[0\] is inf"):
            load_tracker_config(tmp_path / "t.toml")
        (tmp_path / "c.json").write_text('{"front": {"scale_poly": [1.0, NaN]}}')
        with pytest.raises(ValueError, match=r"front\.scale_poly\[1\] is nan"):
            Calibration.from_json(tmp_path / "c.json")
        entry = {
            "camera_matrix": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "dist_coefs": [0.0],
            "resolution": [1e999, 720],
        }
        (tmp_path / "w.intrinsics").write_bytes(msgpack.packb({"version": 1, "(1280, 720)": entry}))
        with pytest.raises(ValueError, match=r"\(1280, 720\)\.resolution\[0\] is inf"):
            WorldCamera.from_pupil_intrinsics(tmp_path / "w.intrinsics")
