"""`gazelayer demo` and `gazelayer simulate` end to end (paper Fig. 2, Sec. 3.1-3.4)."""

from __future__ import annotations

import json
import math

import pytest

from gazelayer import scene as scenes
from gazelayer.cli import _case, main

SIZE = "48"


@pytest.mark.parametrize("name", scenes.builtin_names())
def test_demo_beats_conventional_on_every_builtin_scene(name, tmp_path, capsys):
    out = tmp_path / name
    rc = main(
        [
            "demo",
            "--scene",
            name,
            "--size",
            SIZE,
            "--max-iterations",
            "4",
            "--accuracy-deg",
            "1",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    summary = json.loads((out / "summary.json").read_text())
    ours = summary["architectures"]["ours"]["perceived"]["true_focus"]
    conventional = summary["architectures"]["conventional"]["perceived"]["true_focus"]
    assert ours["psnr_db"] > conventional["psnr_db"]
    assert summary["scene"] == name and summary["accuracy_deg"] == 1.0
    vol = summary["volume"]
    assert vol["far_dpt"] <= summary["estimate"]["focus_dpt"] <= vol["near_dpt"]
    assert summary["mode"] in ("varifocal", "panel_aligned", "layered")
    for f in summary["files"]:
        assert (out / f).is_file()
    for f in (
        "summary.png",
        "ground_truth_true_focus.png",
        "ours_front_pattern.png",
        "ours_back_pattern.png",
        "ours_perceived_true_focus.png",
        "ours_perceived_near_bound.png",
        "ours_perceived_far_bound.png",
        "conventional_perceived_true_focus.png",
    ):
        assert f in summary["files"]
    assert "PSNR" in capsys.readouterr().out


def test_demo_json_and_explicit_gaze(tmp_path, capsys):
    rc = main(
        [
            "demo",
            "--scene",
            "shelf",
            "--size",
            SIZE,
            "--gaze-deg",
            "0.2",
            "-0.1",
            "--focus-dpt",
            "0.9",
            "--max-iterations",
            "2",
            "--out",
            str(tmp_path),
            "--json",
            "-",
        ]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["true_focus_dpt"] == 0.9
    assert result["true_gaze_deg"] == pytest.approx([0.2, -0.1])
    assert result["architectures"]["ours"]["iterations"] <= 2


def test_default_gaze_is_where_depth_varies(tmp_path):
    scene = scenes.builtin("shelf", 64)
    gx, gy = _case.default_gaze_rad(scene, 1.0)
    y, x = scene.pixel_at((gx, gy))
    r = round(math.radians(1.0) / scene.pitch_rad)
    patch = scene.depth_dpt[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1]
    assert float(patch.max() - patch.min()) > 0.01


def test_simulate_json(capsys):
    rc = main(
        [
            "simulate",
            "--scene",
            "candle",
            "--size",
            SIZE,
            "--gaze-deg",
            "0.3",
            "0.2",
            "--vergence-dpt",
            "2.5",
            "--compare",
            "ours",
            "conventional",
            "varifocal",
            "--max-iterations",
            "2",
            "--json",
            "-",
        ]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result["architectures"]) == {"ours", "conventional", "varifocal"}
    assert result["measured"]["vergence_dpt"] == 2.5
    for a in result["architectures"].values():
        for k in ("true_focus", "near_bound", "far_bound"):
            assert math.isfinite(a["perceived"][k]["mse255"])


def test_simulate_own_files(tmp_path, capsys):
    import matplotlib.image
    import numpy as np

    rng = np.random.default_rng(0)
    matplotlib.image.imsave(tmp_path / "rgb.png", rng.random((40, 40, 3)))
    np.save(tmp_path / "depth.npy", np.full((40, 40), 1.5, dtype=np.float32))
    rc = main(
        [
            "simulate",
            "--color",
            str(tmp_path / "rgb.png"),
            "--depth",
            str(tmp_path / "depth.npy"),
            "--gaze-deg",
            "0",
            "0",
            "--out",
            str(tmp_path / "out"),
            "--json",
        ]
    )
    assert rc == 0
    result = json.loads(capsys.readouterr().out)
    assert result["true_focus_dpt"] == pytest.approx(1.5)
    assert (tmp_path / "out" / "summary.png").is_file()


@pytest.mark.parametrize(
    "argv",
    [
        ["demo", "--size", "4"],
        ["demo", "--scene", "nope", "--size", SIZE],
        ["demo", "--accuracy-deg", "0", "--size", SIZE],
        ["demo", "--size", SIZE, "--gaze-deg", "30", "0"],
        ["demo", "--size", SIZE, "--focus-dpt", "-1"],
        ["simulate", "--depth", "x.npy"],
        ["simulate", "--scene", "shelf", "--size", SIZE, "--vergence-dpt", "-2"],
        ["simulate", "--scene", "shelf", "--size", SIZE, "--true-focus-dpt", "nan"],
        ["simulate", "--scene", "shelf", "--size", SIZE, "--gaze-deg", "10", "0"],
        ["demo", "--scene", "middlebury", "--middlebury-scale", "0", "--size", SIZE],
    ],
)
def test_bad_input_is_a_clean_error(argv, tmp_path, capsys):
    assert main(argv + ["--out", str(tmp_path)]) == 2
    assert "error" in capsys.readouterr().err


def test_demo_and_simulate_on_middlebury(tmp_path, capsys):
    """Issue 20 item 3: the Middlebury scene is a scene name like the built-ins, its scale an option."""
    rc = main(
        ["demo", "--scene", "middlebury", "--size", "32", "--max-iterations", "2", "--out", str(tmp_path)]
    )
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["scene"] == "middlebury-x0.25" and 0.7 < summary["true_focus_dpt"] < 2.0
    capsys.readouterr()
    argv = ["simulate", "--scene", "middlebury", "--middlebury-scale", "0.5", "--size", "32", "--json", "-"]
    assert main([*argv, "--max-iterations", "2"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["scene"] == "middlebury-x0.5" and result["true_focus_dpt"] < 1.0


def test_json_file_and_report(tmp_path, capsys):
    out = tmp_path / "res" / "s.json"
    argv = ["simulate", "--size", "32", "--max-iterations", "1", "--json", str(out)]
    assert main(argv) == 0
    assert json.loads(out.read_text())["scene"] == "shelf"
    assert "PSNR" in capsys.readouterr().out  # the text report stays on stdout


def test_help_explains_itself(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = capsys.readouterr().out
    assert "--accuracy-deg" in text and "summary.json" in text


def test_simulate_names_are_the_registry():
    from gazelayer import displays
    from gazelayer.cli import simulate

    assert simulate.options.ARCHITECTURE_NAMES == tuple(k.value for k in displays.DisplayKind)
