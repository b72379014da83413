"""Replay robustness (issue 27): blank lines, confidence 0, an outlier timestamp, the CSV field
limit, streaming with progress, regular files only, and the drive watchdog on the run's clock."""

from __future__ import annotations

import csv
import json
import os
import time

import pytest
import torch

from gazelayer.cli import main
from gazelayer.hardware import DriveMonitor, DriveSpec, FaultKind, SimulatedDrive, VirtualClock
from gazelayer.optics import prototype
from gazelayer.runtime import Patterns, Runtime, RuntimeConfig
from gazelayer.scene import builtin
from gazelayer.tracking.replay import GAZE_POSITIONS_COLUMNS, ReplaySource, read_gaze_positions
from gazelayer.tracking.sources import TrackerConfig

HEADER = list(GAZE_POSITIONS_COLUMNS)


def binocular(ts, z=500.0, conf=0.95):
    c0, c1 = (31.5, 0.0, 0.0), (-31.5, 0.0, 0.0)
    n0 = [-31.5 / (31.5**2 + z**2) ** 0.5, 0.0, z / (31.5**2 + z**2) ** 0.5]
    n1 = [-n0[0], 0.0, n0[2]]
    return [repr(ts), 0, conf, 0.5, 0.5, f"{ts}-0 {ts}-1", 0.0, 0.0, z, *c0, *n0, *c1, *n1]


def write(path, rows, *, leading="", header=True):
    with open(path, "w", newline="") as f:
        f.write(leading)
        w = csv.writer(f)
        if header:
            w.writerow(HEADER)
        w.writerows(rows)
    return path


def drain(src, until_s=60.0, step_s=1 / 60):
    out, t = [], 0.0
    while t <= until_s and not src.exhausted:
        out += src.poll(t)
        t += step_s
    return out


def test_leading_and_inner_blank_lines(tmp_path):
    rows = [binocular(10.0 + k / 200) for k in range(20)]
    plain = write(tmp_path / "plain.csv", rows)
    blank = write(tmp_path / "blank.csv", rows[:10] + [[]] + rows[10:], leading="\n\r\n  \n")
    key = [(d.status, d.sample) for d in read_gaze_positions(plain)]
    assert [(d.status, d.sample) for d in read_gaze_positions(blank)] == key
    src = ReplaySource(blank)
    assert len(drain(src)) == 20 and src.stats.garbage == 0


def test_confidence_zero_is_low_confidence(tmp_path):
    """Pupil exports rows without a pupil as confidence 0 (often with 3-D cells that make no
    sense): low confidence, never garbage."""
    nonsense = binocular(10.01, conf=0.0)
    nonsense[6:9] = ["nan", "nan", "nan"]
    nonsense[3:5] = ["-1e6", "3e5"]
    rows = [binocular(10.0), nonsense, binocular(10.02, conf=0.0), binocular(10.03)]
    src = ReplaySource(write(tmp_path / "g.csv", rows))
    assert len(drain(src)) == 2
    assert (src.stats.low_confidence, src.stats.garbage) == (2, 0)


def test_an_outlier_timestamp_is_dropped_and_the_stream_goes_on(tmp_path):
    """131 rows, one with ``gaze_timestamp = 1e308``: 130 delivered (it used to truncate the
    replay to 10 rows, silently), the dropped row counted and named in the warnings."""
    rows = [binocular(100.0 + k / 200) for k in range(131)]
    rows[9][0] = "1e308"
    src = ReplaySource(write(tmp_path / "g.csv", rows))
    got = drain(src)
    assert len(got) == 130 and src.outliers == 1 and src.exhausted
    assert got[-1].received_s == pytest.approx(130 / 200)  # on time: the schedule did not jump
    (w,) = src.warnings
    assert "1 row(s) dropped" in w and "line 11" in w and "1e+308" in w


@pytest.mark.parametrize("where", ["first", "last"])
def test_outliers_at_either_end(tmp_path, where):
    rows = [binocular(100.0 + k / 200) for k in range(30)]
    rows[0 if where == "first" else -1][0] = "-5e9"
    src = ReplaySource(write(tmp_path / "g.csv", rows))
    assert len(drain(src)) == 29 and src.outliers == 1


def test_a_restart_is_not_an_outlier(tmp_path):
    """A jump back that the following rows keep is Pupil restarting its clock: every row is
    delivered and the intake counts the restart."""
    rows = [binocular(500.0 + k / 200) for k in range(20)] + [binocular(3.0 + k / 200) for k in range(20)]
    src = ReplaySource(write(tmp_path / "g.csv", rows))
    assert len(drain(src)) == 40 and src.outliers == 0 and src.stats.restarts == 1


def test_the_csv_field_limit(tmp_path):
    """A cell over the csv module's field limit: a clear error naming the line when it is among
    the first rows (the run refuses the file, exit 2); later, that row is dropped, counted and
    named in the warnings, and the stream goes on."""
    huge = "x" * (csv.field_size_limit() + 10)
    early = [binocular(10.0), [*binocular(10.005)[:5], huge, *binocular(10.005)[6:]], binocular(10.01)]
    p = write(tmp_path / "early.csv", early)
    with pytest.raises(ValueError, match=r"line 3: a cell is longer than the CSV field limit"):
        ReplaySource(p)
    with pytest.raises(ValueError, match="field limit"):
        read_gaze_positions(p)
    rows = [binocular(10.0 + k / 200) for k in range(40)]
    rows[30][5] = huge
    src = ReplaySource(write(tmp_path / "late.csv", rows))
    assert len(drain(src)) == 39 and src.stats.garbage == 1
    assert any("line 32" in w and "field limit" in w for w in src.warnings)


def test_streams_large_files(tmp_path):
    """Opening reads the header and the first rows only; the replay reads as it plays."""
    rows = [binocular(1000.0 + k / 200) for k in range(20_000)]
    src = ReplaySource(write(tmp_path / "big.csv", rows))
    size = os.path.getsize(tmp_path / "big.csv")
    assert size > 3_000_000 and src.size_bytes == size and src.bytes_read < 70_000
    src.poll(0.0)
    src.poll(10.0)  # 10 s of 100 s
    assert 0.05 < src.bytes_read / size < 0.2
    assert len(drain(src, until_s=200.0, step_s=0.5)) + 2001 >= 20_000 and src.bytes_read == size


def test_loop_restarts_from_the_top(tmp_path):
    src = ReplaySource(write(tmp_path / "g.csv", [binocular(5.0 + k / 200) for k in range(10)]), loop=True)
    got = []
    for i in range(30):
        got += src.poll(i * 0.01)
    assert len(got) > 10 and src.stats.restarts >= 1 and not src.exhausted


def test_regular_files_only(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="not a regular file"):
        ReplaySource(fifo)
    with pytest.raises(ValueError, match="empty"):
        ReplaySource(write(tmp_path / "e.csv", [], header=False))


def test_gazelayer_run_reports_the_outlier_and_the_progress(tmp_path, capsys):
    rows = [binocular(100.0 + k / 200) for k in range(131)]
    rows[9][0] = "1e308"
    p = write(tmp_path / "g.csv", rows)
    out = tmp_path / "run.json"
    argv = ["run", "--tracker", f"replay:{p}", "--scene", "candle", "--size", "16", "--frames", "60"]
    assert main([*argv, "--iterations", "1", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["samples"]["received"] == 130
    assert any("far outside their neighbours" in w for w in r["warnings"])
    err = capsys.readouterr().err
    assert "replay" in err and "warning:" in err and "far outside" in err
    huge = [binocular(10.0), [*binocular(10.005)[:5], "x" * 200_000, *binocular(10.005)[6:]]]
    bad = write(tmp_path / "bad.csv", huge)
    assert main(["run", "--tracker", f"replay:{bad}", "--size", "16", "--frames", "1"]) == 2
    lines = [x for x in capsys.readouterr().err.splitlines() if ": error: " in x]
    assert len(lines) == 1 and "field limit" in lines[0]


# -- the watchdog on the run's clock --------------------------------------------------------------


class SlowDrive(SimulatedDrive):
    """A simulated drive whose every state read takes ``pause_s`` of real time (a busy CPU)."""

    pause_s = 0.03

    def state(self):
        time.sleep(self.pause_s)
        return super().state()


def test_watchdog_measures_the_runs_own_clock():
    """On the virtual clock a call takes no time however busy the computer is: no false
    timeout. Timed by the wall clock (the old default) the same call is a 'timeout'."""
    clock = VirtualClock()
    drive = SlowDrive(DriveSpec(), clock, name="front")
    assert DriveMonitor(drive, clock).update()[1] == []
    _, events = DriveMonitor(drive, clock, wall_timer=time.perf_counter).update()
    assert [e.kind for e in events] == [FaultKind.TIMEOUT]


def test_runtime_on_the_virtual_clock_has_no_false_timeouts():
    n = 16
    display, scene = prototype().window(n), builtin("candle", n_px=n)
    clock = VirtualClock()
    spec = DriveSpec.from_display(display)
    front, back = SlowDrive(spec, clock, name="front"), SlowDrive(spec, clock, name="back")

    def decomposer(job):
        f, b = display.front.n_px, display.back.n_px
        yield Patterns(
            job.job_id,
            1,
            torch.ones(3, f, f),
            torch.ones(3, b, b),
            job.front_dpt,
            job.back_dpt,
            job.mode,
            True,
        )

    from gazelayer.tracking.sources import SyntheticSource, scene_path

    source = SyntheticSource(scene_path(scene.depth_dpt, scene.fov_rad, seed=1), 0.5, config=TrackerConfig())
    with Runtime(
        display, scene.depth_dpt, source, front, back, decomposer, clock, config=RuntimeConfig()
    ) as rt:
        for _ in range(20):
            rt.step()
        faults = rt.report()["drive_faults"]
    assert faults == []
