"""Nothing lost when a command is stopped (issue 18, item 4-5): ``gazelayer run`` finalises its
video and JSON on SIGTERM and says ``"interrupted": true``; a ``render`` killed while it writes
leaves no file under a final name that is not complete; a SIGTERM-ed ``render`` removes its
temporary files. Each test runs the command in a child process and signals it."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from gazelayer import atomic

ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


def _gazelayer(args: list[str], cwd: pathlib.Path, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "gazelayer", *args],
        cwd=cwd,
        env=ENV,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _wait_for(predicate, timeout_s: float, proc: subprocess.Popen) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the command ended early (rc {proc.returncode}):\n{err[-3000:]}")
        time.sleep(0.05)
    proc.kill()
    pytest.fail("the command never reached the state to interrupt")


def _frames(path: pathlib.Path) -> int:
    cap = cv2.VideoCapture(str(path))
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        assert img.shape == (16, 32, 3)  # front (scaled to the back's size) beside the back
        n += 1
    cap.release()
    return n


@pytest.mark.parametrize("suffix", [".mp4", ".avi"])
def test_run_finalises_video_and_json_on_sigterm(tmp_path, suffix):
    video, report, frames = tmp_path / f"run{suffix}", tmp_path / "run.json", tmp_path / "frames"
    args = [
        "run",
        "--size",
        "16",
        "--frames",
        "1000000",
        "--quiet",
        "--video",
        video.name,
        "--json",
        report.name,
    ]
    proc = _gazelayer([*args, "--record", frames.name], tmp_path)
    # mid-run: 30 frames presented (the PNG sink's files say so)
    _wait_for(lambda: (frames / "back_000030.png").exists(), 120, proc)
    assert not video.exists() and len(list(tmp_path.glob(atomic.temp_name_pattern(video)))) == 1
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "SIGTERM after" in err
    data = json.loads(report.read_text())
    assert data["interrupted"] is True and data["frames"] > 0
    # a playable video of every presented frame, and no temporary file left
    assert _frames(video) == data["frames"]
    assert not list(tmp_path.glob(".*tmp*")) and not list(frames.glob(".*"))


def test_run_without_interruption_says_so(tmp_path):
    proc = _gazelayer(["run", "--size", "16", "--frames", "3", "--quiet", "--json", "r.json"], tmp_path)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert json.loads((tmp_path / "r.json").read_text())["interrupted"] is False


# A ``render`` whose second PNG is cut short by a signal in the middle of writing it: the child's
# cv2.imwrite writes half of the encoded file to the path it is given, then signals its own
# process -- a deterministic "killed mid-write".
_DYING_WRITER = """
import os, signal, sys
import cv2
real, count = cv2.imwrite, [0]
def dying(path, img, *args):
    count[0] += 1
    if count[0] == 2:
        ok, buf = cv2.imencode(os.path.splitext(path)[1], img)
        with open(path, "wb") as f:
            f.write(buf.tobytes()[: len(buf) // 2])
        os.kill(os.getpid(), getattr(signal, os.environ["DIE_BY"]))
        return True
    return real(path, img, *args)
cv2.imwrite = dying
from gazelayer.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _complete_png(path: pathlib.Path) -> bool:
    data = path.read_bytes()
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    return img is not None and data.endswith(b"IEND\xaeB`\x82")


def _render_dying(tmp_path, signame: str) -> tuple[subprocess.CompletedProcess, pathlib.Path]:
    out = tmp_path / "out"
    args = ["render", "--scene", "candle", "--size", "16", "--focus-dpt", "0.5,1,2,3", "--out", str(out)]
    res = subprocess.run(
        [sys.executable, "-c", _DYING_WRITER, *args],
        env={**ENV, "DIE_BY": signame},
        capture_output=True,
        text=True,
        timeout=300,
    )
    return res, out


def test_render_killed_mid_write_leaves_no_file_that_looks_complete(tmp_path):
    res, out = _render_dying(tmp_path, "SIGKILL")
    assert res.returncode == -signal.SIGKILL, res.stderr
    finals = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert finals == ["candle_focus_0.50dpt.png"]  # the first slice, complete; not the second
    assert _complete_png(out / finals[0])
    # the cut-short file lies under a temporary name only
    leftovers = list(out.glob(atomic.temp_name_pattern(out / "candle_focus_1.00dpt.png")))
    assert len(leftovers) == 1 and not _complete_png(leftovers[0])


def test_render_sigterm_mid_write_removes_its_temporary_file(tmp_path):
    res, out = _render_dying(tmp_path, "SIGTERM")
    assert res.returncode == 128 + signal.SIGTERM, res.stderr
    assert "Traceback" not in res.stderr and "terminated" in res.stderr
    assert sorted(p.name for p in out.iterdir()) == ["candle_focus_0.50dpt.png"]  # nothing else, no temp
    assert _complete_png(out / "candle_focus_0.50dpt.png")
