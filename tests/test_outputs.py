"""Nothing lost (issue 18, items 4-6): atomic writes, outputs checked before the work, a corrupt
report-cache entry named and recomputed, a failed study never replacing a previous report, sinks
that cannot open failing before the run."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from gazelayer import atomic
from gazelayer.cli import main, options
from gazelayer.evaluate import report
from gazelayer.evaluate.sweep import case_key, run_cases
from gazelayer.runtime import PngSink, VideoSink, video_frame_size
from test_evaluate_sweep import CASES, noisy_psnr


class TestAtomic:
    def test_replacing_keeps_the_old_file_when_the_writer_fails(self, tmp_path):
        path = tmp_path / "r.json"
        path.write_text("old")
        with pytest.raises(RuntimeError), atomic.replacing(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
        assert path.read_text() == "old" and os.listdir(tmp_path) == ["r.json"]

    def test_temporary_name_keeps_the_suffix_and_permissions(self, tmp_path):
        path = tmp_path / "sheet.png"
        with atomic.replacing(path) as tmp:
            assert tmp.suffix == ".png" and tmp.name.startswith(".sheet.") and tmp.parent == tmp_path
            assert tmp.match(atomic.temp_name_pattern(path))
            tmp.write_bytes(b"x")
        assert path.read_bytes() == b"x"
        assert path.stat().st_mode & 0o777 == 0o666 & ~atomic._umask()

    def test_nothing_written_replaces_nothing(self, tmp_path):
        path = tmp_path / "fig.png"
        path.write_bytes(b"previous")
        with pytest.raises(FileNotFoundError, match="nothing was written"), atomic.replacing(path):
            pass
        assert path.read_bytes() == b"previous" and os.listdir(tmp_path) == ["fig.png"]

    def test_a_device_is_written_into_not_replaced(self):
        assert atomic.is_special("/dev/null")
        atomic.write_text("/dev/null", "discarded")
        assert atomic.is_special("/dev/null")  # still the device


class TestOutputsCheckedBeforeTheWork:
    """An --out that is a file, a path under a file, an unwritable folder, a --json that is a
    folder: one line and exit 2 at once (before a scene is loaded), never a traceback after the
    work."""

    @pytest.fixture
    def afile(self, tmp_path):
        p = tmp_path / "afile"
        p.write_text("x")
        return p

    CASES = {
        "out is a file": (
            ["render", "--scene", "candle", "--focus-dpt", "1", "--out", "{afile}"],
            "not a folder",
        ),
        "out under a file": (["demo", "--out", "{afile}/sub"], "is a file, not a folder"),
        "out unwritable": (
            ["simulate", "--out", "/sys/gazelayer-out"],
            "cannot write into the folder '/sys'",
        ),
        "json a folder": (["calibrate", "--simulate", "--json", "{tmp}"], "is a folder, not a file"),
        "json unwritable": (["simulate", "--json", "/proc/r.json"], "cannot write into the folder '/proc'"),
        "json under a file": (
            ["run", "--frames", "1", "--json", "{afile}/r.json"],
            "is a file, not a folder",
        ),
        "calibration a folder": (["calibrate", "--simulate", "--calibration", "{tmp}"], "is a folder"),
        "plot unwritable": (["evaluate", "diffraction", "--plot", "/sys/f.png"], "cannot write into"),
        "video a device": (["run", "--frames", "1", "--video", "/dev/null"], "not a regular file"),
        "record under a file": (["run", "--frames", "1", "--record", "{afile}/x"], "is a file"),
        "report out a file": (["report", "--out", "{afile}"], "not a folder"),
    }

    @pytest.mark.parametrize("name", CASES)
    def test_refused_at_once(self, name, tmp_path, afile, capsys, monkeypatch):
        import gazelayer.scene as scene

        def no_scene(*a, **k):  # the check must come first: loading a scene is already work
            raise AssertionError("a scene was loaded before the outputs were checked")

        monkeypatch.setattr(scene, "named", no_scene)
        argv, words = self.CASES[name]
        argv = [a.format(afile=afile, tmp=tmp_path) for a in argv]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1

    def test_json_is_strict(self, tmp_path, capsys):
        """No ``Infinity`` in --json output: non-finite numbers are null."""
        options.write_json(str(tmp_path / "r.json"), {"psnr_db": float("inf"), "x": [float("nan"), 1.0]})
        assert json.loads((tmp_path / "r.json").read_text()) == {"psnr_db": None, "x": [None, 1.0]}
        options.write_json("-", {"a": -float("inf")})
        assert capsys.readouterr().out.strip().replace(" ", "").replace("\n", "") == '{"a":null}'


class TestSinksOpenBeforeTheRun:
    def test_video_that_cannot_be_written_fails_at_once(self, tmp_path):
        with pytest.raises(OSError, match="OpenCV cannot write a video"):
            VideoSink(tmp_path / "run.xyz", frame_size=video_frame_size((16, 16)))
        assert os.listdir(tmp_path) == []

    def test_png_folder_probed(self):
        with pytest.raises(OSError):
            PngSink("/sys/gazelayer-frames")

    def test_run_with_a_bad_video_fails_before_it_starts(self, tmp_path, capsys):
        rc = main(
            [
                "run",
                "--frames",
                "5",
                "--size",
                "16",
                "--video",
                str(tmp_path / "v.xyz"),
                "--json",
                str(tmp_path / "r.json"),
            ]
        )
        err = capsys.readouterr().err
        assert rc == 2 and "OpenCV cannot write a video" in err and "Traceback" not in err
        assert os.listdir(tmp_path) == []  # no JSON: the run never started


class TestReportCache:
    def test_corrupt_entry_is_named_discarded_and_recomputed(self, tmp_path):
        cache = tmp_path / "cache"
        cases = CASES[:3]
        first = run_cases(noisy_psnr, cases, cache_dir=cache, workers=1, progress=False)
        bad = cache / f"{case_key(noisy_psnr, cases[1])}.json"
        bad.write_text(bad.read_text()[:7])  # truncated, as by a killed writer of old
        (cache / f"{case_key(noisy_psnr, cases[2])}.json").write_text("[1, 2]")  # JSON, not a result
        with pytest.warns(RuntimeWarning) as record:
            again = run_cases(noisy_psnr, cases, cache_dir=cache, workers=1, progress=False)
        named = [str(w.message) for w in record]
        assert len(named) == 2 and str(bad) in named[0] and "recomputed" in named[0]
        assert again == first
        assert json.loads(bad.read_text()) == first[1]  # rewritten, whole

    def test_cache_entries_are_written_atomically(self, tmp_path, monkeypatch):
        cache = tmp_path / "cache"

        def crash(path, data):
            raise OSError("disk full")

        monkeypatch.setattr(atomic, "write_bytes", crash)
        with pytest.raises(OSError):
            run_cases(noisy_psnr, CASES[:1], cache_dir=cache, workers=1, progress=False)
        assert os.listdir(cache) == []


class TestFailedStudyKeepsThePreviousReport:
    def _summary(self, failed):
        return {"size": "tiny", "results": {"diffraction": {"x": 1}}, "failed": failed, "seconds": {}}

    def test_failure_beside_a_previous_report(self, tmp_path):
        names = report.write_report(tmp_path, "# good", "<p>good</p>", self._summary({}))
        assert names == list(report.REPORT_FILES)
        names = report.write_report(tmp_path, "# 0 studies", "<p>bad</p>", self._summary({"quality": "boom"}))
        assert names == ["report.partial.md", "report.partial.html", "results.partial.json"]
        assert (tmp_path / "report.md").read_text() == "# good"
        assert json.loads((tmp_path / "results.json").read_text())["failed"] == {}
        assert json.loads((tmp_path / "results.partial.json").read_text())["failed"] == {"quality": "boom"}
        # a later complete run replaces the report and removes the partial files
        report.write_report(tmp_path, "# better", "<p>better</p>", self._summary({}))
        assert sorted(os.listdir(tmp_path)) == sorted(report.REPORT_FILES)
        assert (tmp_path / "report.md").read_text() == "# better"

    def test_first_run_with_a_failure_writes_the_report(self, tmp_path):
        names = report.write_report(tmp_path, "# some failed", "<p/>", self._summary({"quality": "boom"}))
        assert names == list(report.REPORT_FILES)


def test_depth_units_stated(tmp_path, capsys):
    """Every loader says the unit it assumed (here: a .npy in dpt and a 16-bit PNG in mm)."""
    import cv2

    np.save(tmp_path / "d.npy", np.full((20, 20), 1.5, np.float32))
    cv2.imwrite(str(tmp_path / "d.png"), np.full((20, 20), 500, np.uint16))
    cv2.imwrite(str(tmp_path / "c.png"), np.full((20, 20, 3), 128, np.uint8))
    assert main(["focus", "--depth", str(tmp_path / "d.npy")]) == 0
    assert ".npy array read as diopters (the default for .npy arrays)" in capsys.readouterr().err
    assert main(["render", "--color", str(tmp_path / "c.png"), "--depth", str(tmp_path / "d.png"),
                 "--focus-dpt", "2", "--out", str(tmp_path / "o")]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "16-bit image read as millimetres (the default for 16-bit images), 2-2 dpt" in err
    assert main(["focus", "--depth", str(tmp_path / "d.png"), "--depth-unit", "m"]) == 0
    assert "read as metres (as given), 0.002-0.002 dpt" in capsys.readouterr().err
