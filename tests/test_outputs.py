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


def _unshare_ok() -> bool:
    import shutil
    import subprocess

    if shutil.which("unshare") is None:
        return False
    r = subprocess.run(
        ["unshare", "-rm", "sh", "-c", "mount -t tmpfs -o size=16k tmpfs /mnt 2>/dev/null || exit 3"],
        capture_output=True,
        check=False,
    )
    return r.returncode == 0


class TestFullDisk:
    """Issue 30: ENOSPC anywhere is exit status 2 naming the path, with nothing half-written left."""

    @pytest.mark.skipif(not _unshare_ok(), reason="needs unshare -rm and a tmpfs mount (user namespaces)")
    @pytest.mark.parametrize(
        "command",
        [
            ["render", "--scene", "candle", "--size", "64", "--focus-dpt", "0.5,1,2,3"],
            ["report", "--tiny", "--studies", "diffraction"],
        ],
        ids=["render", "report"],
    )
    def test_a_real_full_disk(self, tmp_path, command):
        import subprocess
        import sys

        mnt = tmp_path / "disk"
        mnt.mkdir()
        src = os.path.join(os.path.dirname(__file__), os.pardir, "src")
        script = (
            f"mount -t tmpfs -o size=24k tmpfs {mnt} && cd {tmp_path} && "
            f"PYTHONPATH={src} {sys.executable} -m gazelayer {' '.join(command)} --out {mnt}/out; "
            f"echo rc=$?; find {mnt} -name '.*tmp*'"
        )
        r = subprocess.run(
            ["unshare", "-rm", "sh", "-c", script], capture_output=True, text=True, check=False
        )
        lines = r.stderr.strip().splitlines()
        assert "rc=2" in r.stdout, r.stderr[-2000:]
        assert "Traceback" not in r.stderr
        assert (
            lines[-1].startswith(f"gazelayer {command[0]}: error: '{mnt}/out/")
            and "no space left on device" in lines[-1]
        )
        assert r.stdout.strip() == "rc=2"  # no temporary file left on the full disk

    def test_an_injected_enospc_names_the_file_and_leaves_nothing(self, tmp_path, capsys, monkeypatch):
        import errno

        from gazelayer.cli import _case

        def full(path, image, *, srgb):
            with atomic.replacing(path) as tmp:
                tmp.write_bytes(b"half a png")
                raise OSError(errno.ENOSPC, "No space left on device")  # as write() raises it: no file

        monkeypatch.setattr(_case, "_png", full)
        out = tmp_path / "out"
        assert main(["demo", "--size", "16", "--max-iterations", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert err.startswith(f"gazelayer demo: error: '{out}/") and err.endswith(
            "no space left on device; nothing half-written was left"
        )
        assert os.listdir(out) == []

    def test_dev_full(self, tmp_path, capsys):
        assert (
            main(
                [
                    "render",
                    "--scene",
                    "candle",
                    "--size",
                    "16",
                    "--focus-dpt",
                    "1",
                    "--out",
                    str(tmp_path),
                    "--json",
                    "/dev/full",
                ]
            )
            == 2
        )
        assert "'/dev/full': No space left on device" in capsys.readouterr().err


class TestTimeLimit:
    """Issue 30: every command takes --max-seconds; an estimate above it is refused before the work,
    and a run past it is stopped like Ctrl-C (exit 2, nothing half-written)."""

    def test_refused_before_the_work(self, tmp_path, capsys):
        out = tmp_path / "out"
        argv = [
            "demo",
            "--size",
            "128",
            "--max-iterations",
            "10000",
            "--out",
            str(out),
            "--max-seconds",
            "30",
        ]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert (
            "the case: would take about" in err
            and "iterations 10000" in err
            and "more than the limit of 30 s" in err
        )
        assert not out.exists() or os.listdir(out) == []

    def test_stopped_past_it(self, tmp_path, capsys, monkeypatch):
        import time

        import matplotlib.image

        from gazelayer import time_cost

        monkeypatch.setattr(
            time_cost, "check_seconds", lambda est, *a, **k: est
        )  # the estimate let it through
        imsave = matplotlib.image.imsave

        def slow_imsave(
            *args, **kwargs
        ):  # the run is still writing when the limit comes, however fast the machine
            imsave(*args, **kwargs)
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < 10:
                time.sleep(0.01)

        monkeypatch.setattr(matplotlib.image, "imsave", slow_imsave)
        out = tmp_path / "out"
        assert main(["demo", "--size", "64", "--out", str(out), "--max-seconds", "0.5"]) == 2
        err = capsys.readouterr().err.strip().splitlines()[-1]
        assert "error: ran past the limit of 0.5 s" in err and "nothing half-written was left" in err
        assert not any(name.startswith(".") for name in (os.listdir(out) if out.exists() else []))

    def test_a_stop_dropped_in_a_finaliser_is_sent_again(self):
        import time

        from gazelayer.cli import _limits
        from gazelayer.errors import OutOfTime

        class SlowToFinalise:
            def __del__(self):  # the first stop lands here, where Python drops exceptions
                time.sleep(0.6)

        t0 = time.perf_counter()
        with pytest.raises(OutOfTime, match="ran past the limit of 0.2 s"), _limits.deadline(0.2):
            SlowToFinalise()  # finalised at once: sleeps through the limit
            while time.perf_counter() - t0 < 10:
                time.sleep(0.01)
        assert time.perf_counter() - t0 < 0.2 + 0.6 + _limits.RESEND_S + 2  # the resend stopped it

    def test_every_command_takes_it_and_the_environment_sets_it(self, monkeypatch):
        from gazelayer.cli import _limits, build_parser

        parser = build_parser()
        commands = parser._subparsers._group_actions[0].choices
        for name, p in commands.items():
            assert any("--max-seconds" in a.option_strings for a in p._actions), name
        args = parser.parse_args(["render", "--scene", "hall", "--focus-dpt", "1", "--out", "o"])
        monkeypatch.delenv(_limits.MAX_SECONDS_ENV, raising=False)
        assert _limits.resolve(args, options.max_seconds_arg) == options.INTERACTIVE_MAX_SECONDS
        assert _limits.resolve(parser.parse_args(["report", "--out", "o"]), options.max_seconds_arg) is None
        monkeypatch.setenv(_limits.MAX_SECONDS_ENV, "42")
        assert _limits.resolve(args, options.max_seconds_arg) == 42.0
        args = parser.parse_args(
            ["render", "--scene", "hall", "--focus-dpt", "1", "--out", "o", "--max-seconds", "none"]
        )
        assert _limits.resolve(args, options.max_seconds_arg) is None
        with pytest.raises(SystemExit):
            parser.parse_args(
                ["render", "--scene", "hall", "--focus-dpt", "1", "--out", "o", "--max-seconds", "-3"]
            )
        from gazelayer import time_cost

        assert _limits.MAX_SECONDS_ENV == time_cost.MAX_SECONDS_ENV  # repeated so that --help stays light


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_studys_own_time_limit_holds(capsys, workers):
    """``gazelayer evaluate STUDY --max-seconds S`` (the option the study's own help lists) stops
    the study like the command's limit does (it once ran on unbounded), and with worker processes
    the stop does not wait for their running cases (it once waited minutes)."""
    import time

    t0 = time.perf_counter()
    code = main(["evaluate", "fixations", "--max-seconds", "0.5", "--tiny", "--workers", workers])
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert code == 2 and ("ran past the limit of 0.5 s" in err or "more than the limit of 0.5 s" in err), err
    assert elapsed < 60
