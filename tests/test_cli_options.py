"""The command line's shared vocabulary (gazelayer.cli.options; issue 14 item 4, issue 20 item 3):
one spelling and meaning of the shared options in every command, one scene loader, exit status 2
for bad input and 1 for a bug, the old spellings still read with a warning."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

from gazelayer import displays, scene
from gazelayer.cli import build_parser, main, options

COMMANDS = ("bench", "calibrate", "demo", "focus", "render", "report", "run", "serve", "simulate")
REQUIRED = {"render": ["--scene", "hall", "--focus-dpt", "1", "--out", "x"], "report": ["--out", "x"]}
STUDIES = ("contrast", "diffraction", "init-order", "quality", "resolution", "runtime")


def _subparser(name: str) -> argparse.ArgumentParser:
    return build_parser()._subparsers._group_actions[0].choices[name]


def _study(name: str) -> argparse.ArgumentParser:
    from gazelayer.cli.evaluate import build_study_parser

    return build_study_parser()._subparsers._group_actions[0].choices[name]


def _options(parser) -> dict[str, argparse.Action]:
    return {s: a for a in parser._actions for s in a.option_strings}


def _help_lines(parser, flag: str) -> list[str]:
    """The help lines of ``flag`` (its entry, up to the next option)."""
    lines = parser.format_help().splitlines()
    start = next(i for i, l in enumerate(lines) if l.strip().startswith(flag + " ") or l.strip() == flag)
    out = [lines[start]]
    for line in lines[start + 1 :]:
        if not line.startswith(" " * 24) or line.strip().startswith("-"):
            break
        out.append(line)
    return out


class TestNamesMirrorTheRegistries:
    def test_scene_and_architecture_names(self):
        assert options.SCENE_NAMES == scene.names() and options.BUILTIN_SCENES == scene.builtin_names()
        assert options.MIDDLEBURY_SCALE == scene.MIDDLEBURY_SCALE
        assert options.ARCHITECTURE_NAMES == tuple(k.value for k in displays.DisplayKind)

    def test_report_study_names(self):
        from gazelayer.cli.report import STUDIES as names
        from gazelayer.evaluate.report import _STUDIES

        assert names == tuple(s[0] for s in _STUDIES)


class TestEveryCommandSpeaksTheSameWay:
    @pytest.mark.parametrize("name", COMMANDS + STUDIES)
    def test_json_file_or_stdout(self, name):
        parser = _study(name) if name in STUDIES else _subparser(name)
        action = _options(parser)["--json"]
        assert isinstance(action, options._Json)
        required = REQUIRED.get(name, [])
        assert parser.parse_args([*required, "--json", "-"]).json == "-"
        assert parser.parse_args([*required, "--json", "r.json"]).json == "r.json"
        assert "--json FILE" in parser.format_help()

    def test_shared_options_have_one_help_text(self):
        """The scene source and --accuracy-deg read the same in every command that has them
        (their defaults aside); --gaze-deg (true or measured gaze) has one form and convention."""
        seen: dict[str, dict[str, list[str]]] = {}
        for name in COMMANDS:
            parser = _subparser(name)
            if "--gaze-deg" in _options(parser):
                text = " ".join(l.strip() for l in _help_lines(parser, "--gaze-deg"))
                assert text.startswith("--gaze-deg X Y") and "x right, y down" in text, name
            for flag in ("--color", "--depth-unit", "--middlebury-scale", "--accuracy-deg"):
                if flag in _options(parser):
                    seen.setdefault(flag, {})[name] = [
                        l.split("(default")[0] for l in _help_lines(parser, flag)
                    ]
        assert {"demo", "simulate", "render", "run", "serve"} <= set(seen["--color"])
        assert {"demo", "simulate", "focus", "run"} <= set(seen["--accuracy-deg"])
        for flag, by_command in seen.items():
            texts = {tuple(t) for t in by_command.values()}
            assert len(texts) == 1, (flag, by_command)

    @pytest.mark.parametrize("name", ["demo", "simulate", "render", "run", "serve", "focus"])
    def test_scene_names_include_middlebury(self, name):
        text = _subparser(name).format_help()
        assert "scene source:" in text and "hall, shelf, candle, middlebury" in text


class TestExitStatus:
    def test_bad_input_is_one_line_and_2(self, capsys):
        assert main(["simulate", "--scene", "atlantis"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("gazelayer simulate: error: --scene must be one of")

    def test_a_bug_is_reported_as_one_with_its_traceback(self, capsys, monkeypatch):
        from gazelayer.cli import _case

        def broken(*args, **kwargs):
            raise ValueError("an internal inconsistency")  # a ValueError, but not the user's input

        monkeypatch.setattr(_case, "run_case", broken)
        assert main(["simulate", "--size", "16", "--gaze-deg", "0", "0"]) == 1
        err = capsys.readouterr().err
        assert "internal error" in err and "Traceback" in err and "an internal inconsistency" in err


class TestSceneSource:
    def _parse(self, *argv, **kwargs):
        p = argparse.ArgumentParser()
        options.add_scene_source(p, **kwargs)
        return p.parse_args(list(argv))

    def test_names_and_files(self, tmp_path):
        sc = options.load_scene(self._parse(default="candle"), 16)
        assert sc.name == "candle" and sc.width == 16
        m = options.load_scene(self._parse("--scene", "middlebury", "--middlebury-scale", "0.5"), 16)
        assert m.name == "middlebury-x0.5" and m.pitch_rad == pytest.approx(sc.pitch_rad)
        import cv2

        assert cv2.imwrite(str(tmp_path / "c.png"), np.zeros((4, 6, 3), np.uint8))
        np.save(tmp_path / "d.npy", np.full((4, 6), 2.0, np.float32))
        own = options.load_scene(
            self._parse("--color", str(tmp_path / "c.png"), "--depth", str(tmp_path / "d.npy")), 16
        )
        assert own.width == 6 and float(own.depth_dpt[0, 0]) == 2.0

    @pytest.mark.parametrize(
        "argv, message",
        [
            ((), "give a scene"),
            (("--scene", "x"), "--scene must be one of hall, shelf, candle, middlebury"),
            (("--color", "c.png"), "--color needs --depth"),
            (("--depth", "d.npy"), "--depth goes with --color"),
            (("--scene", "hall", "--depth-unit", "m"), "--depth-unit"),
            (("--scene", "middlebury", "--middlebury-scale", "-1"), "--middlebury-scale"),
            (("--scene", "hall", "--fov-deg", "0"), "--fov-deg"),
            (
                ("--color", "nope.png", "--depth", "nope.npy"),
                "--color/--depth: colour file 'nope.png' does not exist",
            ),
        ],
    )
    def test_one_set_of_messages(self, argv, message):
        with pytest.raises(options.InputError, match=message.replace("(", r"\(")):
            options.load_scene(self._parse(*argv), 16)


class TestOldSpellings:
    def test_each_still_works_with_a_warning(self, tmp_path, capsys):
        p = argparse.ArgumentParser()
        options.add_size(p, 64)
        options.add_gaze(p, default=None, help="")
        options.add_json(p)
        options.add_architectures(p, default=["ours"], help="")
        args = p.parse_args(["--n-px", "32", "--gaze-deg=1.5,-2", "--json", "--compare", "static"])
        assert (args.size, args.gaze_deg, args.json, args.compare) == (32, (1.5, -2.0), "-", ["static_lf"])
        err = capsys.readouterr().err
        for old in ("--n-px", "--gaze-deg=X,Y", "--json without FILE", "'static'"):
            assert f"{old} is deprecated" in err, old
        new = p.parse_args(
            ["--size", "32", "--gaze-deg", "1.5", "-2", "--json", "x.json", "--compare", "static_lf"]
        )
        assert (new.size, new.gaze_deg, new.json, new.compare) == (32, (1.5, -2.0), "x.json", ["static_lf"])
        assert capsys.readouterr().err == ""

    def test_bad_gaze(self):
        p = argparse.ArgumentParser()
        options.add_gaze(p, default=None, help="")
        for argv in (
            ["--gaze-deg", "1"],
            ["--gaze-deg", "1", "2", "3"],
            ["--gaze-deg", "a", "b"],
            ["--gaze-deg", "nan", "0"],
        ):
            with pytest.raises(SystemExit):
                p.parse_args(argv)


class TestOutputs:
    def test_json_to_a_file_or_stdout(self, tmp_path, capsys):
        options.write_json(str(tmp_path / "sub" / "r.json"), {"a": 1})
        assert json.loads((tmp_path / "sub" / "r.json").read_text()) == {"a": 1}
        assert [p.name for p in (tmp_path / "sub").iterdir()] == ["r.json"]  # no temporary left
        options.write_json("-", {"b": 2})
        assert json.loads(capsys.readouterr().out) == {"b": 2}

    def test_paths_are_checked(self, tmp_path):
        with pytest.raises(options.InputError, match="is a folder"):
            options.output_path(tmp_path, "--json")
        (tmp_path / "f").write_text("")
        with pytest.raises(options.InputError, match="not a folder"):
            options.out_dir(tmp_path / "f")
        assert options.out_dir(tmp_path / "new" / "dir").is_dir()

    def test_json_stdout_moves_the_report_to_stderr(self, capsys):
        assert main(["focus", "--example", "two-planes", "--json", "-"]) == 0
        captured = capsys.readouterr()
        assert json.loads(captured.out)["mode"] == "layered" and "interval" in captured.err


class TestMiddleburyEverywhere:
    """Issue 20 item 3: ``middlebury`` is a scene name wherever a built-in is, its scale an option."""

    def test_the_viewer_offers_it(self):
        import math

        from gazelayer.web import SceneStore

        store = SceneStore(16, math.radians(2.0), middlebury_scale=0.5)
        assert store.names()[:4] == list(scene.names())
        m = store.full("middlebury")
        assert m.name == "middlebury-x0.5" and m.width == 16 and m.fov_rad == pytest.approx(math.radians(2.0))
        assert store.at_size("middlebury", 8).width == 8

    def test_the_studies_carry_its_scale(self):
        from gazelayer.evaluate import quality, windows
        from gazelayer.optics import prototype

        pitch = prototype().back.pitch_rad
        quarter = windows.full_field_scene("middlebury", 1440, pitch)
        half = windows.full_field_scene("middlebury", 1440, pitch, 0.5)
        assert torch.allclose(half.depth_dpt, quarter.depth_dpt / 2)
        base = quality.case_base(quality.QualityConfig(middlebury_scale=0.5), prototype())
        assert base["middlebury_scale"] == 0.5
        with pytest.raises(ValueError, match="middlebury_scale"):
            quality.QualityConfig(middlebury_scale=0.0)
        args = _study("quality").parse_args(["--middlebury-scale", "0.5"])
        assert options.middlebury_scale(args) == 0.5
        args = _study("init-order").parse_args(["--scene", "middlebury"])
        assert options.scene_name(args) == "middlebury"


class TestOneDefinition:
    """Each shared option is defined once (issue 29 item 8)."""

    def test_one_default_size(self):
        for name in ("demo", "simulate", "render", "serve", "bench"):
            assert _options(_subparser(name))["--size"].default == options.DEFAULT_SIZE_PX == 256, name

    def test_vergence_defined_once(self):
        texts = {
            " ".join(l.strip() for l in _help_lines(_subparser(n), "--vergence-dpt"))
            for n in ("focus", "simulate")
        }
        assert len(texts) == 1 and "measured vergence distance in dpt" in texts.pop()

    def test_bench_uses_the_global_threads(self, capsys):
        parser = build_parser()
        assert parser.parse_args(["--threads", "3", "bench"]).torch_threads == 3
        assert parser.parse_args(["bench"]).torch_threads is None
        assert parser.parse_args(["bench", "--threads", "2"]).torch_threads == 2  # the old spelling
        assert "--threads is deprecated" in capsys.readouterr().err
        assert "--threads" not in _subparser("bench").format_help().split("Threads:")[0]

    def test_full_effort_names_the_eye_used(self):
        text = " ".join(l.strip() for l in _help_lines(_subparser("serve"), "--full-effort"))
        assert "accurate eye" in text and "Eq. 1" not in text
