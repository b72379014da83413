"""Tests of ``gazelayer calibrate`` (issue 7's machine-readable output)."""

from __future__ import annotations

import json

import pytest

from gazelayer.align import Calibration
from gazelayer.cli import build_parser, main


def test_simulate_json_and_calibration_file(tmp_path, capsys):
    out, report = tmp_path / "calib.json", tmp_path / "report.json"
    rc = main(
        [
            "calibrate",
            "--simulate",
            "--seed",
            "1",
            "--positions",
            "4",
            "--calibration",
            str(out),
            "--json",
            str(report),
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "truth" in printed and "recovered" in printed and "back_to_front_rotation_deg" in printed
    d = json.loads(report.read_text())
    assert set(d) == {"holdout_corner_error_px", "layer_alignment_error_px", "truth", "recovered"}
    assert set(d["holdout_corner_error_px"]) == {"front", "back"}
    for stats in (
        d["holdout_corner_error_px"]["front"],
        d["holdout_corner_error_px"]["back"],
        d["layer_alignment_error_px"],
    ):
        assert set(stats) == {"max", "rms"}
        assert 0 <= stats["rms"] <= stats["max"] < 0.5
    assert d["truth"]["back_to_front_rotation_deg"] == pytest.approx(
        d["recovered"]["back_to_front_rotation_deg"], abs=0.05
    )
    calib = Calibration.from_json(out)
    assert calib.front.reference_dpt == d["truth"]["front"]["reference_dpt"]


def test_requires_simulate(tmp_path, capsys):
    assert main(["calibrate", "--out", str(tmp_path / "c.json")]) == 2  # the old spelling, still read
    err = capsys.readouterr().err
    assert "only --simulate" in err and "--out is deprecated" in err
    assert not (tmp_path / "c.json").exists()


def test_invalid_positions(capsys):
    assert main(["calibrate", "--simulate", "--positions", "1"]) == 2
    assert "--positions" in capsys.readouterr().err


def test_help_explains_itself():
    parser = build_parser()
    sub = parser._subparsers._group_actions[0].choices["calibrate"]
    text = sub.format_help()
    for word in ("--simulate", "--seed", "--calibration", "--json", "Sec. 3.7"):
        assert word in text
