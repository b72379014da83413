"""``gazelayer focus``: the CLI of Sec. 3.1-3.2."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from gazelayer.cli import main
from gazelayer.cli.focus import EXAMPLES, example_depth_dpt
from gazelayer.scene import load_depth


def run_json(capsys, *args: str) -> dict:
    assert main(["focus", *args, "--json", "-"]) == 0
    return json.loads(capsys.readouterr().out)


def run_error(capsys, *args: str) -> str:
    assert main(["focus", *args]) == 2
    return capsys.readouterr().err


class TestExamples:
    @pytest.mark.parametrize("name", sorted(EXAMPLES))
    def test_every_example_runs(self, name, capsys):
        assert main(["focus", "--example", name, "--vergence-dpt", "2"]) == 0
        out = capsys.readouterr().out
        for key in ("interval", "focus", "source", "view volume", "mode"):
            assert key in out

    def test_default_is_the_wall(self, capsys):
        out = run_json(capsys, "--vergence-dpt", "2")
        assert out["input"]["depth"] == "example 'wall'"
        assert (out["far_dpt"], out["near_dpt"], out["mode"], out["source"]) == (
            2.0,
            2.0,
            "varifocal",
            "both",
        )

    def test_two_planes(self, capsys):
        out = run_json(capsys, "--example", "two-planes")
        assert (out["far_dpt"], out["near_dpt"], out["source"], out["mode"]) == (
            1.0,
            3.0,
            "gaze_only",
            "layered",
        )
        out = run_json(capsys, "--example", "two-planes", "--vergence-dpt", "3")
        assert (out["far_dpt"], out["near_dpt"], out["source"], out["mode"]) == (
            3.0,
            3.0,
            "both",
            "varifocal",
        )

    def test_ramp_gaze_moves_the_focus(self, capsys):
        up = run_json(capsys, "--example", "ramp", "--gaze-deg", "0", "-3", "--accuracy-deg", "0.2")
        down = run_json(capsys, "--example", "ramp", "--gaze-deg", "0", "3", "--accuracy-deg", "0.2")
        assert up["focus_dpt"] < 1.0 < 3.0 < down["focus_dpt"]

    def test_view_volume_clamped_to_the_display(self, tmp_path, capsys):
        path = tmp_path / "near.npy"
        depth = np.full((32, 32), 4.0)
        depth[:, 16:] = 7.0  # nearer than the prototype reaches (5 dpt)
        np.save(path, depth)
        out = run_json(capsys, "--depth", str(path), "--accuracy-deg", "3")  # cone covers both halves
        assert (out["far_dpt"], out["near_dpt"]) == (4.0, 7.0)
        assert out["view_volume"] == {"near_dpt": 5.0, "far_dpt": 4.0, "half_width_dpt": 0.5}

    def test_json_fields(self, capsys):
        out = run_json(capsys, "--example", "two-planes", "--vergence-dpt", "2", "--accuracy-deg", "4")
        assert set(out) >= {
            "near_dpt",
            "far_dpt",
            "focus_dpt",
            "half_width_dpt",
            "source",
            "mode",
            "view_volume",
            "uncertainty_dpt",
            "u",
            "v",
            "w",
            "input",
        }
        assert out["uncertainty_dpt"] == pytest.approx(1.108, abs=1e-3)
        assert sum(out["u"]["weights"]) == pytest.approx(1.0, abs=1e-5)

    def test_thresholds(self, capsys):
        base = ["--example", "two-planes", "--vergence-dpt", "2"]
        assert run_json(capsys, *base)["mode"] == "layered"  # V wins: +-0.28 dpt
        assert run_json(capsys, *base, "--panel-aligned-below-dpt", "0.5")["mode"] == "panel_aligned"

    def test_example_maps(self):
        for name in EXAMPLES:
            d = example_depth_dpt(name)
            assert d.shape == (256, 256) and float(d.min()) >= 0


class TestScenesByName:
    def test_middlebury_and_a_builtin(self, capsys):
        out = run_json(capsys, "--scene", "middlebury", "--middlebury-scale", "0.5")
        assert out["input"]["depth"] == "scene 'middlebury-x0.5" + "'" and 0.4 < out["far_dpt"] < 1.0
        out = run_json(capsys, "--scene", "shelf", "--vergence-dpt", "0.85")
        assert out["input"]["shape"] == [256, 256] and out["input"]["fov_deg"] == pytest.approx(
            46 / 1440 * 256
        )


class TestDepthFiles:
    def test_npy(self, tmp_path, capsys):
        path = tmp_path / "d.npy"
        np.save(path, np.full((32, 32), 2.5))
        out = run_json(capsys, "--depth", str(path), "--vergence-dpt", "2.5")
        # a file is read at the prototype's pitch, as simulate and demo read it (46 deg / 1440 px)
        assert out["focus_dpt"] == 2.5 and out["input"]["fov_deg"] == pytest.approx(46 / 1440 * 32)

    def test_png_16bit_mm(self, tmp_path, capsys):
        mm = np.full((32, 32), 400, dtype=np.uint16)
        mm[:, :16] = 1000
        path = tmp_path / "d.png"
        assert cv2.imwrite(str(path), mm)
        dpt = load_depth(path)  # the one depth loader of every command (gazelayer.scene)
        assert float(dpt[0, 20]) == pytest.approx(2.5) and float(dpt[0, 0]) == pytest.approx(1.0)
        out = run_json(
            capsys, "--depth", str(path), "--fov-deg", "46", "--gaze-deg", "10", "0", "--accuracy-deg", "0.5"
        )
        assert out["focus_dpt"] == pytest.approx(2.5)
        # without --fov-deg the 32 px are read at the prototype's pitch: 1.02 deg, 10 deg is outside
        assert "outside the field" in run_error(capsys, "--depth", str(path), "--gaze-deg", "10", "0")

    def test_zero_millimetres_is_missing_depth_not_infinity(self, tmp_path, capsys):
        mm = np.full((8, 8), 4, dtype=np.uint16)
        mm[:, :4] = 0
        assert cv2.imwrite(str(tmp_path / "z.png"), mm)
        assert "missing depth" in run_error(capsys, "--depth", str(tmp_path / "z.png"))
        out = run_json(capsys, "--depth", str(tmp_path / "z.png"), "--depth-unit", "dpt")  # as diopters
        assert out["near_dpt"] == 4.0
        # as millimetres without the zeros: 250 dpt, nearer than anything can be seen
        mm[:, :4] = 4
        assert cv2.imwrite(str(tmp_path / "z.png"), mm)
        assert (
            "is the file in the unit it was read in"
            in run_error(capsys, "--depth", str(tmp_path / "z.png")).lower()
        )

    def test_real_depth_nearer_wins(self, tmp_path, capsys):
        virt, real = tmp_path / "v.npy", tmp_path / "r.npy"
        np.save(virt, np.full((16, 16), 0.5, dtype=np.float32))
        np.save(real, np.full((16, 16), 1.5, dtype=np.float32))
        out = run_json(capsys, "--depth", str(virt), "--real-depth", str(real))
        assert out["focus_dpt"] == 1.5

    def test_8bit_png_refused(self, tmp_path, capsys):
        path = tmp_path / "d8.png"
        cv2.imwrite(str(path), np.full((8, 8), 100, dtype=np.uint8))
        assert "16-bit" in run_error(capsys, "--depth", str(path))

    def test_colour_png_refused(self, tmp_path, capsys):
        path = tmp_path / "c.png"
        rgb = np.full((8, 8, 3), 100, dtype=np.uint16)
        rgb[..., 1] = 200
        cv2.imwrite(str(path), rgb)
        assert "need one" in run_error(capsys, "--depth", str(path))

    @pytest.mark.parametrize(
        "content,match",
        [
            (np.ones((2, 4, 4)), "2-D"),
            (np.array([[1.0, -1.0]]), ">= 0"),
            (np.array([[1.0, np.nan]]), "NaN"),
            (np.array([["a", "b"]]), "numeric"),
        ],
    )
    def test_bad_npy(self, tmp_path, capsys, content, match):
        path = tmp_path / "bad.npy"
        np.save(path, content)
        assert match in run_error(capsys, "--depth", str(path))

    def test_missing_and_unknown_files(self, tmp_path, capsys):
        assert "does not exist" in run_error(capsys, "--depth", str(tmp_path / "nope.npy"))
        other = tmp_path / "d.txt"
        other.write_text("1 2 3")
        assert "d.txt" in run_error(capsys, "--depth", str(other))
        broken = tmp_path / "broken.png"
        broken.write_bytes(b"not a png")
        assert "could not be read" in run_error(capsys, "--depth", str(broken))


class TestBadArguments:
    def test_gaze_outside_the_field(self, capsys):
        assert "outside the field" in run_error(capsys, "--gaze-deg", "20", "0")
        err = run_error(capsys, "--gaze-deg=20,0")  # the old spelling: still read, with a warning
        assert "outside the field" in err and "deprecated" in err

    @pytest.mark.parametrize(
        "args,match",
        [
            (["--accuracy-deg", "0"], "accuracy-deg"),
            (["--accuracy-deg", "-1"], "accuracy-deg"),
            (["--ipd-mm", "0"], "ipd-mm"),
            (["--fov-deg", "0"], "fov-deg"),
            (["--fov-deg", "200"], "fov-deg"),
            (["--vergence-dpt", "-1"], "--vergence-dpt"),
            (["--vergence-dpt", "nan"], "--vergence-dpt"),
            (["--varifocal-below-dpt", "0.2"], "varifocal_below_dpt"),
        ],
    )
    def test_clear_errors(self, capsys, args, match):
        assert match in run_error(capsys, *args)

    @pytest.mark.parametrize("gaze", ["1", "1,2,3", "a,b", "inf,0"])
    def test_malformed_gaze(self, capsys, gaze):
        with pytest.raises(SystemExit) as exc:
            main(["focus", f"--gaze-deg={gaze}"])
        assert exc.value.code == 2 and "--gaze-deg" in capsys.readouterr().err

    def test_depth_and_example_exclusive(self, capsys):
        with pytest.raises(SystemExit):
            main(["focus", "--example", "wall", "--depth", "x.npy"])
        with pytest.raises(SystemExit):
            main(["focus", "--example", "wall", "--scene", "hall"])


def test_help_is_light():
    """``--help`` must not import torch (the CLI imports numerics inside the handler)."""
    code = (
        "import sys, contextlib, io\n"
        "import gazelayer.cli.focus as f, argparse\n"
        "p = argparse.ArgumentParser(); f.register(p.add_subparsers())\n"
        "with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    p.parse_args(['focus', '--help'])\n"
        "assert 'vergence' in out.getvalue()\n"
        "print('torch' in sys.modules)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "False"
