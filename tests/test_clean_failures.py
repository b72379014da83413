"""Clean failures (issue 18, items 2, 7-9): each defect the issue lists, at the boundary where it
was found -- one line and exit status 2 (or a ``ValueError`` naming the argument in the library),
never a traceback, a signal or a silently wrong result."""

from __future__ import annotations

import json
import math
import socket
import zlib

import cv2
import numpy as np
import pytest
import torch

from gazelayer import decompose, layers, render, scene
from gazelayer.cli import main
from gazelayer.planner import gaze_in_field


def _one_line_error(capsys, words: str) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err, err
    lines = [l for l in err.strip().splitlines() if ": error: " in l]
    assert len(lines) == 1 and words in lines[0], err
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rgbd")
    rng = np.random.default_rng(0)
    cv2.imwrite(str(d / "c.png"), rng.integers(0, 255, (32, 32, 3), dtype=np.uint8))
    cv2.imwrite(str(d / "d8.png"), np.full((32, 32), 40, np.uint8))  # 8-bit depth
    np.save(d / "d.npy", np.full((32, 32), 1.5, np.float32))
    z = np.full((32, 32), 1.5, np.float32)
    z[3, 4] = np.inf
    np.save(d / "dinf.npy", z)
    cv2.imwrite(str(d / "c1.png"), np.zeros((1, 1, 3), np.uint8))
    np.save(d / "d1.npy", np.ones((1, 1), np.float32))
    return d


class TestDepthUnitsExplicit:
    """An 8-bit depth image is refused by every command, with the formats and units accepted."""

    @pytest.mark.parametrize(
        "argv",
        [
            ["render", "--focus-dpt", "1", "--out", "{d}/o"],
            ["simulate"],
            ["demo", "--out", "{d}/o"],
            ["run", "--frames", "1"],
            ["serve", "--port", "1"],
        ],
        ids=lambda a: a[0],
    )
    def test_8_bit_depth_refused_everywhere(self, files, argv, capsys):
        argv = [a.format(d=files) for a in argv]
        assert main([*argv, "--color", str(files / "c.png"), "--depth", str(files / "d8.png")]) == 2
        line = _one_line_error(capsys, "is an 8-bit image")
        assert (
            "accepted depth files: .npy arrays (diopters" in line and "16-bit PNG/TIFF (millimetres" in line
        )

    def test_focus_too(self, files, capsys):
        assert main(["focus", "--depth", str(files / "d8.png")]) == 2
        _one_line_error(capsys, "is an 8-bit image")
        assert main(["focus", "--depth", str(files / "d.npy"), "--real-depth", str(files / "d8.png")]) == 2
        _one_line_error(capsys, "is an 8-bit image")

    def test_8_bit_npy_too(self, tmp_path):
        np.save(tmp_path / "d.npy", np.full((4, 4), 7, np.uint8))
        with pytest.raises(ValueError, match="8-bit values"):
            scene.load_depth(tmp_path / "d.npy")

    def test_inf_diopters_named_as_such(self, files):
        """Not "got minimum 1.5" for a map whose trouble is an infinite value."""
        with pytest.raises(ValueError, match=r"1 infinite value\(s\)"):
            scene.load_depth(files / "dinf.npy")


class TestSizes:
    def test_a_1x1_image_is_refused_before_any_work(self, files, capsys, monkeypatch):
        import gazelayer.planner as planner

        monkeypatch.setattr(planner, "steps", None)  # any decomposition would fail loudly
        for cmd in (["simulate"], ["demo", "--out", str(files / "o")]):
            assert main([*cmd, "--color", str(files / "c1.png"), "--depth", str(files / "d1.npy")]) == 2
            _one_line_error(capsys, "the images are 1x1 px; this command needs at least 16 px")

    def test_size_limit_named(self, capsys):
        assert main(["simulate", "--size", "100000"]) == 2  # was "fov_rad ... got None"
        _one_line_error(capsys, "--size must lie in 16..8192 px")
        with pytest.raises(
            ValueError, match="n_px=5000 at the prototype.s pitch spans 159.7 deg.*at most 3756 px"
        ):
            scene.builtin("hall", 5000)

    def test_a_huge_image_is_refused_before_it_is_decoded(self, tmp_path, monkeypatch):
        ok, buf = cv2.imencode(".png", np.zeros((8, 8), np.uint16))
        data = bytearray(buf.tobytes())
        data[16:24] = (30000).to_bytes(4, "big") * 2  # IHDR: 30000 x 30000 (a few bytes on disk)
        data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
        (tmp_path / "huge.png").write_bytes(bytes(data))

        def no_decoding(*a, **k):  # decoding it would take 1.8 GB
            raise AssertionError("the image was decoded")

        monkeypatch.setattr(cv2, "imread", no_decoding)
        with pytest.raises(ValueError, match="30000x30000 px; at most 8192 px a side"):
            scene.load_depth(tmp_path / "huge.png")


class TestBoundaryOSErrors:
    def test_serial_port_that_is_not_one(self, capsys):
        assert main(["run", "--frames", "1", "--size", "16", "--drives", "tic:/dev/null"]) == 2
        _one_line_error(capsys, "--drives tic:/dev/null:")

    def test_missing_serial_port(self, capsys):
        assert main(["run", "--frames", "1", "--size", "16", "--drives", "tic:/dev/gazelayer-none"]) == 2
        _one_line_error(capsys, "--drives tic:/dev/gazelayer-none:")

    def test_replay_of_a_folder(self, tmp_path, capsys):
        assert main(["run", "--frames", "1", "--size", "16", "--tracker", f"replay:{tmp_path}"]) == 2
        _one_line_error(capsys, "is a directory")

    @pytest.mark.parametrize("cmd", [["report", "--out", "{tmp}/r"], ["evaluate", "quality", "--tiny"]])
    def test_unreachable_scheduler_refused_before_any_work(self, cmd, tmp_path, capsys, monkeypatch):
        import distributed

        def no_client(*a, **k):  # Dask's own client would wait 30 s, then fail mid-study
            raise AssertionError("a Dask client was made")

        monkeypatch.setattr(distributed, "Client", no_client)
        with socket.socket() as s:  # a port where nothing listens
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        argv = [a.format(tmp=tmp_path) for a in cmd] + ["--scheduler", f"tcp://127.0.0.1:{port}"]
        assert main(argv) == 2
        _one_line_error(capsys, "no Dask scheduler answers there")
        assert main([*argv[:-1], "tcp://nowhere"]) == 2
        _one_line_error(capsys, "--scheduler must be an address tcp://HOST:PORT")

    def test_threads_capped(self, capsys):
        assert main(["--threads", "100000", "focus"]) == 0  # was a segfault
        err = capsys.readouterr().err
        assert "--threads 100000 is more than the" in err and "CPU(s) here; using" in err
        assert torch.get_num_threads() <= 128
        torch.set_num_threads(1)


def test_silent_tracker_is_reported(tmp_path, capsys):
    """A pupil:// address where nothing listens: a warning after 2 s, also in the JSON."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "r.json"
    argv = ["run", "--tracker", f"pupil://127.0.0.1:{port}", "--frames", "150", "--size", "16", "--quiet"]
    assert main([*argv, "--json", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"warning: tracker pupil://127.0.0.1:{port} silent for 2.0 s" in err and "Pupil Capture" in err
    warnings = json.loads(out.read_text())["warnings"]
    assert len(warnings) == 1 and "nothing arrived yet" in warnings[0]


class TestLibrary:
    def test_requires_grad_refused_by_name(self):
        front = torch.rand(3, 8, 8, requires_grad=True)
        back = torch.rand(3, 16, 16)
        # perceive is differentiable (its backward pass the exact adjoint; tests/test_gradients.py)
        assert layers.perceive(front, back, layers.LayerGeometry(1.3, 1.0, 0.01), 1.1).requires_grad
        stack = torch.rand(2, 3, 16, 16, requires_grad=True)
        args = (torch.tensor([1.0, 1.2]), torch.tensor([0.5, 0.5]), layers.LayerGeometry(1.3, 1.0, 0.01), 8)
        with pytest.raises(ValueError, match="ntf: stack requires grad"):
            decompose.ntf(stack, *args, decompose.NTFSettings(1))
        with pytest.raises(ValueError, match="ntf: init_front requires grad"):
            decompose.ntf(stack.detach(), *args, decompose.NTFSettings(1), init=(front, back))
        with torch.no_grad():  # not recording: fine
            out = layers.perceive(front, back, layers.LayerGeometry(1.3, 1.0, 0.01), 1.1)
        assert out.shape == (3, 16, 16) and not out.requires_grad

    def test_focus_as_a_string_refused(self):
        sc = scene.builtin("candle", 16)
        with pytest.raises(ValueError, match="the string '12'"):
            render.focal_stack(sc, "12")  # was: 1 and 2 dpt

    def test_numpy_and_tensor_scalars_are_fields(self):
        c, d = torch.rand(3, 4, 4), torch.ones(4, 4)
        for fov in (np.float32(0.1), np.float64(0.1), torch.tensor(0.1)):
            sc = scene.Scene(c, d, fov)
            assert type(sc.fov_rad) is float and math.isclose(sc.fov_rad, 0.1, rel_tol=1e-6)
        with pytest.raises(ValueError, match="fov_rad"):
            scene.Scene(c, d, True)

    def test_nan_gaze_is_not_in_the_field(self):
        assert gaze_in_field((math.nan, 0.0), 0.1, (16, 16), 1.0) is None
        assert gaze_in_field((0.0, math.inf), 0.1, (16, 16), 1.0) is None
