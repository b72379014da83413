"""``gazelayer render`` (issue 3, CLI)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from gazelayer import render, scene
from gazelayer.cli import main


def _read_rgb(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert img is not None, path
    return img[..., ::-1]


class TestRenderCommand:
    def test_builtin_scene_slices_sheet_and_json(self, tmp_path, capsys):
        rc = main(
            [
                "render",
                "--scene",
                "candle",
                "--size",
                "24",
                "--focus-dpt",
                "0.5,3",
                "--out",
                str(tmp_path),
                "--json",
                "-",
            ]
        )
        assert rc == 0
        captured = capsys.readouterr()
        summary = json.loads(captured.out)
        assert summary["scene"] == "candle" and summary["focus_dpt"] == [0.5, 3.0]
        assert len(summary["slices"]) == 2
        sc = scene.builtin("candle", 24)
        for f, path in zip((0.5, 3.0), summary["slices"]):
            png = _read_rgb(path)
            want = scene.linear_to_srgb(render.dof_image(sc, f)).permute(1, 2, 0).numpy() * 255
            assert png.shape == (24, 24, 3) and png.dtype == np.uint8
            assert np.abs(png.astype(float) - want).max() <= 1.0  # sRGB-encoded, rounded
        sheet = _read_rgb(summary["contact_sheet"])
        assert sheet.shape[0] > 100 and sheet.shape[1] > 300
        assert "focal stack" in captured.err  # tqdm progress on stderr

    def test_user_files(self, tmp_path, capsys):
        rgb = np.zeros((10, 30, 3), np.uint8)
        rgb[:, 15:] = 255
        assert cv2.imwrite(str(tmp_path / "c.png"), rgb)
        np.save(tmp_path / "d.npy", np.full((10, 30), 0.5, np.float32))  # 0.5 m = 2 dpt
        rc = main(
            [
                "render",
                "--color",
                str(tmp_path / "c.png"),
                "--depth",
                str(tmp_path / "d.npy"),
                "--depth-unit",
                "m",
                "--focus-dpt",
                "2,1",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        assert rc == 0
        sharp = _read_rgb(tmp_path / "o" / "c_focus_2.00dpt.png")
        assert np.array_equal(sharp, rgb)  # in focus: the image itself
        png = _read_rgb(tmp_path / "o" / "c_focus_1.00dpt.png")  # a disc of 7 px
        assert png[5, 0, 0] == 0 and png[5, -1, 0] == 255  # ends of the blurred edge
        assert 0 < png[5, 14, 0] < png[5, 15, 0] < 255

    def test_middlebury(self, tmp_path, capsys):
        rc = main(
            [
                "render",
                "--scene",
                "middlebury",
                "--n-px",
                "16",
                "--focus-dpt",
                "1",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        assert rc == 0
        captured = capsys.readouterr()
        summary = json.loads(captured.out)
        # the old spellings still work for this release, with a warning each
        assert "--n-px is deprecated" in captured.err and "--json without FILE" in captured.err
        assert summary["scene"] == "middlebury-x0.25"
        assert 0.7 < summary["depth_range_dpt"][0] < summary["depth_range_dpt"][1] < 2.0

    @pytest.mark.parametrize(
        "argv, needle",
        [
            (["--color", "c.png", "--focus-dpt", "1"], "--depth"),
            (["--scene", "hall", "--depth", "d.npy", "--focus-dpt", "1"], "--depth"),
            (["--scene", "hall", "--size", "0", "--focus-dpt", "1"], "--size"),
            (["--scene", "hall", "--depth-unit", "mm", "--focus-dpt", "1"], "--depth-unit"),
            (["--scene", "nowhere", "--focus-dpt", "1"], "middlebury"),
            (["--scene", "middlebury", "--middlebury-scale", "0", "--focus-dpt", "1"], "--middlebury-scale"),
            (["--scene", "hall", "--focus-dpt", "1", "--pupil-mm", "-1"], "--pupil-mm"),
            (["--color", "missing.png", "--depth", "missing.npy", "--focus-dpt", "1"], "missing.png"),
        ],
    )
    def test_errors_exit_2(self, tmp_path, capsys, argv, needle):
        rc = main(["render", *argv, "--out", str(tmp_path)])
        assert rc == 2
        assert needle in capsys.readouterr().err

    @pytest.mark.parametrize("focus", ["a,b", "-1", "nan", ""])
    def test_bad_focus_list_is_a_usage_error(self, tmp_path, focus):
        with pytest.raises(SystemExit) as exc:
            main(["render", "--scene", "hall", f"--focus-dpt={focus}", "--out", str(tmp_path)])
        assert exc.value.code == 2

    def test_help_names_the_scenes(self, capsys):
        with pytest.raises(SystemExit):
            main(["render", "--help"])
        out = capsys.readouterr().out
        assert all(name in out for name in scene.builtin_names()) and "middlebury" in out
