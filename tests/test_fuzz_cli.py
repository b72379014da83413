"""A fuzz of every command-line option (issue 18, "Must hold"): every numeric and path option of
every command and study, with absurd, hostile and edge values, must end in exit 0 or in a clear
error with exit 2 -- never a traceback, a crash (a signal), or more than the stated budget.

Each case runs in a child process forked from a server that imported gazelayer once
(``tests/fuzz_server.py``), under a memory limit (``RLIMIT_AS``) and a time limit (``SIGALRM``):

* **budget**: the cost model's limit is :data:`COST_LIMIT` (``$GAZELAYER_MAX_MEMORY`` of the
  children), their address space at most :data:`MEMORY_LIMIT` (an allocation beyond it fails and
  shows as a failure: a computation the cost model let through but that took more), peak
  resident memory at most :data:`RSS_BUDGET`, wall time at most :data:`TIME_LIMIT_S` per case;
* the table (:func:`cases`) covers every option the parsers define -- a test checks that no
  option is left out -- with the values of :data:`INT_VALUES`, :data:`FLOAT_VALUES` and the
  path and string tables;
* the default run takes a representative table (:func:`representative`): for every command, its
  first option of each kind (integer, float, input file, depth file, output file or folder,
  string) with that kind's hostile value of :data:`PICK` (an option several commands share, once),
  and the issue's worst cases (:data:`WORST`); ``pytest -m slow`` runs the whole table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from gazelayer.cli import build_parser
from gazelayer.cli.evaluate import build_study_parser

COST_LIMIT = "2G"
"""The cost model's limit in the fuzzed commands (``$GAZELAYER_MAX_MEMORY``)."""
MEMORY_LIMIT = 6 * 2**30
"""Address space of each case's process (``RLIMIT_AS``), 1 GiB of it the imported libraries."""
RSS_BUDGET = 3 * 2**30
"""Peak resident memory of a case, shared library pages included (bytes)."""
TIME_LIMIT_S = 300
"""Wall time of a case (s): the slowest valid runs (a tiny study with two worker processes) take
40-130 s on this shared 2-core machine."""
PICK = {
    "int": "1000000000",
    "float": "1e300",
    "colour": "{d}/garbage.png",
    "depth": "{d}/d8.png",
    "input": "{d}",
    "output-file": "{d}/afile/x.json",
    "output-folder": "{d}/afile",
}
"""The hostile value of each kind of option in the default run (strings: their first of
:data:`STRINGS`)."""
COSTLY = {"evaluate contrast", "evaluate quality", "evaluate resolution"}
"""Studies whose valid tiny run takes 25-80 s on this shared machine: in the default run their
numbers get ``-1`` (out of every range: refused before the work) instead of :data:`PICK`'s
value; the slow run gives them every value."""
WORST = (
    "render files #1",  # a depth map in mm read as dpt: 24 GB before the cost model
    "simulate files #1",
    "simulate --true-focus-dpt #3",  # 1e300 dpt (1e9 asked for 114 GB)
    "simulate --size #4",  # 10^9 px
    "gazelayer --threads #4",  # 10^9 threads (100000 was a segfault)
    "gazelayer --max-memory #6",  # 99999999T
    "gazelayer --max-memory #7",  # 1K: every computation refused
    "run --tracker #5",  # pupil:// where nothing listens
    "run --drives #0",  # tic:/dev/null
    "serve --size #4",
)
"""Cases of the issue's worst inputs, always in the default run."""

INT_VALUES = ("-1", "0", "1", "2", "1000000000", "9223372036854775808", "1e3", "abc", "")
FLOAT_VALUES = ("-1", "0", "1e-300", "1e300", "nan", "inf", "-inf", "1e400", "abc", "")

# a fast, valid run of each command; a case replaces one option's value in it (or adds it)
BASE = {
    "demo": ["demo", "--size", "16", "--max-iterations", "2", "--out", "out"],
    "simulate": ["simulate", "--size", "16", "--max-iterations", "2"],
    "render": ["render", "--scene", "candle", "--size", "16", "--focus-dpt", "1", "--out", "out"],
    "focus": ["focus"],
    "run": ["run", "--size", "16", "--frames", "3", "--iterations", "2", "--quiet"],
    "calibrate": ["calibrate", "--simulate", "--positions", "2", "--calibration", "c.json"],
    "bench": ["bench", "--size", "8", "--repeats", "1", "--cases", "perceive"],
    "serve": ["serve", "--size", "16", "--preview-size", "16"],
    "report": ["report", "--out", "rep", "--tiny", "--studies", "diffraction"],
    "evaluate diffraction": ["evaluate", "diffraction"],
    "evaluate contrast": ["evaluate", "contrast", "--tiny"],
    "evaluate quality": ["evaluate", "quality", "--tiny"],
    "evaluate resolution": ["evaluate", "resolution", "--tiny"],
    "evaluate runtime": [
        "evaluate",
        "runtime",
        "--resolutions",
        "16",
        "--volumes",
        "0.2",
        "--iterations",
        "1",
    ],
    "evaluate fixations": [
        *("evaluate", "fixations", "--tiny", "--no-quality", "--scenes", "hall", "--fixations", "2"),
    ],
    "evaluate init-order": [
        *("evaluate", "init-order", "--size", "16", "--max-order", "1", "--ntf-iterations", "2"),
        *("--refine-iterations", "1", "--repeats", "1", "--n-eval", "1"),
    ],
}

# path values by the role of the option ({d}: the inputs folder)
INPUT_FILES = (
    "{d}/missing.npy",
    "{d}",  # a folder
    "/dev/null",
    "{d}/empty.npy",
    "{d}/garbage.png",
    "{d}/garbage.npy",
    "",
)
OUTPUT_FILES = ("{d}", "{d}/afile/x.json", "/sys/gazelayer-x.json", "/proc/x/y.json", "", "/dev/null")
OUTPUT_FOLDERS = ("{d}/afile", "{d}/afile/sub", "/sys/gazelayer-x", "")

# the role of every option that is neither numeric nor a flag or a choice
ROLES = {
    "--color": "colour",
    "--depth": "depth",
    "--real-depth": "input",
    "--tracker-config": "input",
    "--json": "output-file",
    "--plot": "output-file",
    "--video": "output-file",
    "--records": "output-file",
    "--markdown": "output-file",
    "--out": "output-folder",
    "--record": "output-folder",
    "--cache": "output-folder",
    "--upload-dir": "output-folder",
}
STRINGS = {
    "--scene": ("atlantis", "", "../../etc/passwd"),
    "--focus-dpt": ("abc", ",", "-1", "nan", "1e3", "1e400", "0,1e9", "0.5,,1", "1" + ",1" * 300),
    "--gaze-deg": (["nan", "0"], ["1e9", "0"], ["1"], ["a", "b"], ["0", "0", "0"], ["inf", "-inf"]),
    "--tracker": (
        "replay:{d}/missing.csv",
        "replay:{d}",
        "replay:{d}/garbage.png",
        "replay:{d}/empty.npy",
        "pupil://",
        "pupil://127.0.0.1:99999",
        "pupil://:1",
        "pupil://127.0.0.1:1/x",
        "nope",
    ),
    "--drives": ("tic:/dev/null", "tic:{d}/missing", "tic:", "tic:{d}", "nope"),
    "--tic-devices": ("x", "1", "200,300", "-1,2", "1,2,3"),
    "--scheduler": ("tcp://127.0.0.1:1", "x", "tcp://:0", "tcp://127.0.0.1:99999"),
    "--compare": (["atlantis"], ["static"], [""]),
    "--studies": (["atlantis"], [""]),
    "--scenes": (["atlantis"], [""], ["hall", "hall"]),
    "--fusion": ("atlantis", "", "PAPER", "posterior"),
    "--strategies": (["atlantis"], [""], ["paper", "paper"]),
    "--cases": ("atlantis", ",", ""),
    "--host": ("256.1.1.1", ""),
    "--calibration": ("{d}", "{d}/afile/c.json", "/sys/c.json", "{d}/garbage.npy", "{d}/missing.json", ""),
    "--device": ("cuda", "tpu", ""),
    "--max-seconds": ("1e-9", "0", "-1", "nan", "inf", "abc", "", "none", "1e400"),
}
SKIP = {"-h"}


def _parsers() -> dict[str, argparse.ArgumentParser]:
    root = build_parser()
    out = dict(root._subparsers._group_actions[0].choices)
    for name, p in build_study_parser()._subparsers._group_actions[0].choices.items():
        out[f"evaluate {name}"] = p
    del out["evaluate"]
    return out


def _kind(action: argparse.Action) -> str | None:
    """``int``, ``float``, a role, ``string`` or ``None`` (nothing to fuzz: a flag, a choice)."""
    flag = action.option_strings[0]
    if flag in SKIP or action.nargs == 0 or action.choices is not None or action.help == argparse.SUPPRESS:
        return None
    if action.type is int:
        return "int"
    if action.type is float:
        return "float"
    return ROLES.get(flag, "string")


def _with(base: list[str], flag: str, value) -> list[str]:
    """``base`` with ``flag`` set to ``value`` (a string or a list of strings)."""
    values = value if isinstance(value, list) else [value]
    argv = list(base)
    if flag in argv:  # replace the option's value(s)
        i = argv.index(flag)
        j = i + 1
        while j < len(argv) and not argv[j].startswith("--"):
            j += 1
        return argv[:i] + [flag, *values] + argv[j:]
    return argv + [flag, *values]


def _source(base: list[str], colour: str, depth: str) -> list[str]:
    argv = list(base)
    if "--scene" in argv:
        i = argv.index("--scene")
        del argv[i : i + 2]
    return argv + ["--color", colour, "--depth", depth]


_KIND: dict[str, str] = {}  # "command --option" -> its kind (filled by cases())


def cases() -> list[tuple[str, list[str]]]:
    """``(case id, argv)`` for every fuzzed value of every option of every command."""
    out = []
    for name, parser in sorted(_parsers().items()):
        base = BASE[name]
        for action in parser._actions:
            if not action.option_strings:
                continue
            flag, kind = action.option_strings[0], _kind(action)
            if kind is None:
                continue
            if kind in ("int", "float"):
                values = INT_VALUES if kind == "int" else FLOAT_VALUES
                argvs = [_with(base, flag, v) for v in values]
            elif kind == "colour":
                argvs = [_source(base, v, "{d}/d.npy") for v in INPUT_FILES]
            elif kind == "depth":
                if name == "focus":
                    argvs = [_with(base, flag, v) for v in (*INPUT_FILES, "{d}/d8.png", "{d}/dinf.npy")]
                else:
                    argvs = [
                        _source(base, "{d}/c.png", v) for v in (*INPUT_FILES, "{d}/d8.png", "{d}/dinf.npy")
                    ]
            elif kind == "input":
                argvs = [_with(base, flag, v) for v in INPUT_FILES]
            elif kind == "output-file":
                argvs = [_with(base, flag, v) for v in OUTPUT_FILES]
            elif kind == "output-folder":
                argvs = [_with(base, flag, v) for v in OUTPUT_FOLDERS]
            else:
                assert flag in STRINGS, f"{name} {flag}: add it to STRINGS or ROLES"
                argvs = [_with(base, flag, v) for v in STRINGS[flag]]
            for i, argv in enumerate(argvs):
                out.append((f"{name} {flag} #{i}", argv))
            _KIND[f"{name} {flag}"] = kind
    for i, v in enumerate(INT_VALUES):  # the global options
        out.append((f"gazelayer --threads #{i}", ["--threads", v, "focus"]))
    for i, v in enumerate(("0", "-1", "x", "", "1", "1e400", "99999999T", "1K", "64M")):
        out.append((f"gazelayer --max-memory #{i}", ["--max-memory", v, *BASE["simulate"]]))
    # the files the scene source reads, at their extremes
    for i, (c, d) in enumerate(
        [("{d}/c1.png", "{d}/d1.npy"), ("{d}/c.png", "{d}/dmm.npy"), ("{d}/c.png", "{d}/dfar.npy")]
    ):
        out.append((f"simulate files #{i}", _source(BASE["simulate"], c, d)))
        out.append((f"render files #{i}", _source(BASE["render"], c, d)))
    return out


def _inputs(d: pathlib.Path) -> None:
    rng = np.random.default_rng(0)
    cv2.imwrite(str(d / "c.png"), rng.integers(0, 255, (32, 32, 3), dtype=np.uint8))
    np.save(d / "d.npy", np.full((32, 32), 1.5, np.float32))
    cv2.imwrite(str(d / "d8.png"), np.full((32, 32), 40, np.uint8))
    z = np.full((32, 32), 1.5, np.float32)
    z[2, 3] = np.inf
    np.save(d / "dinf.npy", z)
    np.save(d / "dmm.npy", np.full((32, 32), 1500.0, np.float32))  # millimetres read as diopters
    np.save(d / "dfar.npy", np.linspace(0, 5, 32 * 32, dtype=np.float32).reshape(32, 32))
    cv2.imwrite(str(d / "c1.png"), np.zeros((1, 1, 3), np.uint8))
    np.save(d / "d1.npy", np.ones((1, 1), np.float32))
    (d / "empty.npy").write_bytes(b"")
    (d / "garbage.png").write_bytes(rng.bytes(3000))
    (d / "garbage.npy").write_bytes(b"\x93NUMPY" + rng.bytes(200))
    (d / "afile").write_text("a file, not a folder")


def run_cases(
    selected: list[tuple[str, list[str]]], tmp: pathlib.Path, env_extra: dict | None = None
) -> list[dict]:
    """Run ``selected`` in the fork server; one outcome per case, in order (``env_extra``: more
    environment for the children)."""
    inputs = tmp / "inputs"
    inputs.mkdir()
    _inputs(inputs)
    _bounds_inputs(inputs, selected)
    lines = []
    for i, (_cid, argv) in enumerate(selected):
        cwd = tmp / f"case{i:04d}"
        cwd.mkdir()
        argv = [a.format(d=inputs) for a in argv]
        lines.append(json.dumps({"id": i, "argv": argv, "cwd": str(cwd)}))
    server = pathlib.Path(__file__).with_name("fuzz_server.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg", "GAZELAYER_MAX_MEMORY": COST_LIMIT}
    env.update(env_extra or {})
    proc = subprocess.run(
        [sys.executable, str(server), "--memory-bytes", str(MEMORY_LIMIT), "--time-s", str(TIME_LIMIT_S)],
        input="\n".join(lines) + "\n",
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=TIME_LIMIT_S * len(selected) + 120,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    results = {r["id"]: r for r in map(json.loads, proc.stdout.splitlines())}
    return [results[i] | {"case": cid, "argv": selected[i][1]} for i, (cid, _) in enumerate(selected)]


def trouble(r: dict) -> str | None:
    """What is wrong with an outcome, or ``None``."""
    err = r["stderr"]
    if r["signal"] is not None:
        return f"killed by signal {r['signal']}" + (" (the time limit)" if r["signal"] == 14 else "")
    if "Traceback" in err:
        return "a traceback"
    if r["rc"] not in (0, 2):
        return f"exit status {r['rc']}"
    if r["rc"] == 2:
        errors = [line for line in err.splitlines() if ": error: " in line]
        if len(errors) != 1 or not errors[0].startswith("gazelayer"):
            return "exit 2 without one 'gazelayer ...: error: ...' line"
    if r["maxrss_kb"] * 1024 > RSS_BUDGET:
        return f"peak memory {r['maxrss_kb'] / 2**20:.2f} GiB"
    if r["wall_s"] > TIME_LIMIT_S:
        return f"{r['wall_s']:.0f} s"
    return None


def _check(selected, tmp_path):
    outcomes = run_cases(selected, tmp_path)
    bad = [(r, t) for r in outcomes if (t := trouble(r))]
    report = "\n\n".join(f"{r['case']}: {t}\n  {' '.join(r['argv'])}\n{r['stderr'][-1500:]}" for r, t in bad)
    assert not bad, f"{len(bad)} of {len(outcomes)} cases failed:\n\n{report}"
    return outcomes


def test_every_option_is_fuzzed():
    covered = {(cid.rsplit(" #", 1)[0]) for cid, _ in cases()}
    for name, parser in _parsers().items():
        for action in parser._actions:
            if action.option_strings and _kind(action) is not None:
                assert f"{name} {action.option_strings[0]}" in covered, (name, action.option_strings)
    assert len(cases()) > 500


def representative(table: list[tuple[str, list[str]]]) -> list[tuple[str, list[str]]]:
    """The default run's cases: :data:`WORST`, and for every command (in :data:`BASE`'s order, the
    cheap ones first) its first option of each kind not already chosen for an earlier command
    (options shared by several commands, such as a study's ``--workers``, are fuzzed once), with
    :data:`PICK`'s value (a string option: its first value)."""
    out = [c for c in table if c[0] in WORST]
    order = {name: i for i, name in enumerate(BASE)}
    by_option: dict[str, list[tuple[str, list[str]]]] = {}
    for cid, argv in table:
        by_option.setdefault(cid.rsplit(" #", 1)[0], []).append((cid, argv))
    seen, flags = set(), set()
    for option in sorted(by_option, key=lambda o: order.get(o.rsplit(" ", 1)[0], len(order))):
        command, flag = option.rsplit(" ", 1)
        kind = _KIND.get(option)
        if kind is None or (command, kind) in seen or flag in flags:
            continue
        wanted = "-1" if command in COSTLY and kind in ("int", "float") else PICK.get(kind)
        for cid, argv in by_option[option]:
            i = int(cid.rsplit(" #", 1)[1])
            if kind in ("int", "float"):
                hit = (INT_VALUES if kind == "int" else FLOAT_VALUES)[i] == wanted
            else:
                hit = i == 0 if wanted is None else wanted in argv
            if hit:
                seen.add((command, kind))
                flags.add(flag)
                if (cid, argv) not in out:
                    out.append((cid, argv))
                break
    # a command all of whose options are shared: its output file, refused before the work
    for command in BASE:
        if not any(kind for c, kind in seen if c == command):
            out.append(next(c for c in by_option[f"{command} --json"] if PICK["output-file"] in c[1]))
    return out


def test_the_default_run_covers_every_command_and_the_worst_cases():
    table = cases()
    chosen = representative(table)
    assert {cid for cid, _ in chosen} >= set(WORST)
    commands = {cid.rsplit(" #", 1)[0].rsplit(" ", 1)[0] for cid, _ in table}
    assert commands == {cid.rsplit(" #", 1)[0].rsplit(" ", 1)[0] for cid, _ in chosen}
    assert len(chosen) < len(table) / 5


def test_fuzz_representative(tmp_path):
    _check(representative(cases()), tmp_path)


@pytest.mark.slow
def test_fuzz_every_case(tmp_path):
    _check(cases(), tmp_path)


# ----------------------------------------------------------------------------------------------
# issue 30: bounded in time as well as memory; every input file; special files; full disks

BOUNDS_MAX_SECONDS = "60"
"""``$GAZELAYER_MAX_SECONDS`` of the children of the bounds table: every command's limit."""
BOUNDS_BUDGET_S = 120
"""The wall time of a case of the bounds table (s): twice its time limit. A case over it fails
the test (a command that neither refused its estimate nor stopped at its deadline)."""

_RUN = ["run", "--size", "16", "--frames", "3", "--iterations", "2", "--quiet"]
BOUNDS = {
    # options each in range that take minutes together (refused by the estimate, or stopped)
    "runaway demo 512 px 10000 iterations": (
        ["demo", "--size", "512", "--max-iterations", "10000", "--out", "o"],
        r"would take about .*iterations 10000|ran past the limit of 60 s",
    ),
    "runaway bench 1000 repeats": (
        ["bench", "--size", "8", "--repeats", "1000"],
        r"would take about .*repeats 1000|ran past the limit of 60 s",
    ),
    "runaway calibrate 100 positions": (
        ["calibrate", "--simulate", "--positions", "100", "--degree", "8", "--calibration", "c.json"],
        r"would take about .*captures 200|ran past the limit of 60 s",
    ),
    "runaway render 200 slices at 256 px": (
        [
            "render",
            "--scene",
            "hall",
            "--size",
            "256",
            "--out",
            "o",
            "--focus-dpt",
            ",".join(f"{0.1 + 0.02 * i:.2f}" for i in range(200)),
        ],
        None,
    ),
    "runaway evaluate fixations 100000": (
        ["evaluate", "fixations", "--tiny", "--no-quality", "--scenes", "hall", "--fixations", "100000"],
        r"would take about|ran past the limit",
    ),
    "runaway focus 8000 px at 45 deg": (
        ["focus", "--depth", "{d}/d8000.png", "--accuracy-deg", "45"],
        r"focus estimate: needs about|would take about|ran past the limit of 60 s",
    ),
    # special files where a file is expected (never blocking, never read without end)
    "fifo as colour": (
        ["render", "--color", "{d}/fifo.png", "--depth", "{d}/d.npy", "--focus-dpt", "1", "--out", "o"],
        r"named pipe \(FIFO\)",
    ),
    "fifo as depth": (["focus", "--depth", "{d}/fifo.npy"], r"named pipe \(FIFO\)"),
    "fifo as calibration": ([*_RUN, "--calibration", "{d}/fifo.json"], r"named pipe \(FIFO\)"),
    "fifo as tracker config": ([*_RUN, "--tracker-config", "{d}/fifo.toml"], r"named pipe \(FIFO\)"),
    "fifo as intrinsics": (
        [*_RUN, "--tracker-config", "{d}/fifo-intrinsics.toml"],
        r"intrinsics file .* named pipe \(FIFO\)",
    ),
    "fifo as replay": ([*_RUN, "--tracker", "replay:{d}/fifo.csv"], r"replay file .* named pipe \(FIFO\)"),
    "dev zero as tracker config": ([*_RUN, "--tracker-config", "/dev/zero"], r"character device"),
    "dev zero as calibration": ([*_RUN, "--calibration", "/dev/zero"], r"character device"),
    "dev zero as replay": ([*_RUN, "--tracker", "replay:/dev/zero"], r"character device"),
    "dev zero as depth": (["focus", "--depth", "/dev/zero"], r"character device"),
    "folder as calibration": ([*_RUN, "--calibration", "{d}"], r"is a directory"),
    # image headers of every format, before decoding
    "tiff header 40000 px": (["focus", "--depth", "{d}/huge.tif"], r"40000x40000 px; at most 8192"),
    "jpeg header 60000 px": (
        ["render", "--color", "{d}/huge.jpg", "--depth", "{d}/d.npy", "--focus-dpt", "1", "--out", "o"],
        r"60000x60000 px; at most 8192",
    ),
    "png header 30000 px": (
        ["render", "--color", "{d}/huge.png", "--depth", "{d}/d.npy", "--focus-dpt", "1", "--out", "o"],
        r"30000x30000 px; at most 8192",
    ),
    "colour 8000 px against depth 32 px": (
        ["render", "--color", "{d}/c8000.png", "--depth", "{d}/d.npy", "--focus-dpt", "1", "--out", "o"],
        r"32x32 px but colour file .* 8000x8000 px",
    ),
    # non-finite numbers in configuration files, by key
    "inf resolution in tracker config": (
        [*_RUN, "--tracker-config", "{d}/inf.toml"],
        r"world_camera\.resolution\[0\] is inf",
    ),
    "nan in tracker config": ([*_RUN, "--tracker-config", "{d}/nan.toml"], r"decode\.min_confidence is nan"),
    "inf in calibration": (
        [*_RUN, "--calibration", "{d}/inf-calibration.json"],
        r"front\.reference_dpt is inf",
    ),
    # a full disk: /dev/full answers every write with ENOSPC
    "full disk json": (
        [
            "render",
            "--scene",
            "candle",
            "--size",
            "16",
            "--focus-dpt",
            "1",
            "--out",
            "o",
            "--json",
            "/dev/full",
        ],
        r"/dev/full.*No space left on device",
    ),
}
"""The bounds table: case -> (argv, expected): a pattern its one error line must match (a refusal,
exit 2: from the estimate, the opener or the deadline), or ``None`` (exit 0 or a refusal)."""
BOUNDS_SLOW = {
    "runaway render 200 slices at 256 px",
    "runaway evaluate fixations 100000",
    "runaway focus 8000 px at 45 deg",
    "colour 8000 px against depth 32 px",
}
"""Cases of the bounds table that take more than a few seconds (large files, or a run that
ends at its deadline): the slow run only."""


def _huge_tiff(path: pathlib.Path, side: int) -> None:
    """A TIFF whose header claims ``side`` x ``side`` 8-bit pixels (and holds a few bytes)."""
    import struct

    tags = [
        (256, 4, side),
        (257, 4, side),
        (258, 3, 8),
        (259, 3, 1),
        (262, 3, 1),
        (273, 4, 8),
        (278, 4, side),
        (279, 4, 16),
    ]
    ifd = (
        struct.pack("<H", len(tags))
        + b"".join(struct.pack("<HHII", t, k, 1, v) for t, k, v in tags)
        + b"\0" * 4
    )
    path.write_bytes(b"II*\0" + struct.pack("<I", 24) + bytes(16) + ifd)


def _huge_jpeg(path: pathlib.Path, side: int) -> None:
    """A JPEG whose frame header (SOF0) claims ``side`` x ``side`` pixels."""
    ok, buf = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
    data = bytearray(buf.tobytes())
    i = data.index(b"\xff\xc0")
    data[i + 5 : i + 9] = side.to_bytes(2, "big") * 2
    path.write_bytes(bytes(data))


def _bounds_inputs(d: pathlib.Path, selected) -> None:
    """The files the bounds table reads (the large ones only when a selected case names them)."""
    import zlib

    used = " ".join(" ".join(argv) for _, argv in selected)
    for name in ("fifo.png", "fifo.npy", "fifo.json", "fifo.toml", "fifo.csv", "fifo.intrinsics"):
        os.mkfifo(d / name)
    (d / "fifo-intrinsics.toml").write_text(f'[world_camera]\nintrinsics_file = "{d}/fifo.intrinsics"\n')
    (d / "inf.toml").write_text("[world_camera]\nresolution = [inf, 720]\n")
    (d / "nan.toml").write_text("[decode]\nmin_confidence = nan\n")
    (d / "inf-calibration.json").write_text('{"schema_version": 1, "front": {"reference_dpt": Infinity}}')
    _huge_tiff(d / "huge.tif", 40000)
    _huge_jpeg(d / "huge.jpg", 60000)
    ok, buf = cv2.imencode(".png", np.zeros((8, 8), np.uint16))
    data = bytearray(buf.tobytes())
    data[16:24] = (30000).to_bytes(4, "big") * 2
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
    (d / "huge.png").write_bytes(bytes(data))
    if "c8000.png" in used:
        cv2.imwrite(str(d / "c8000.png"), np.zeros((8000, 8000, 3), np.uint8))
    if "d8000.png" in used:
        cv2.imwrite(str(d / "d8000.png"), np.full((8000, 8000), 1000, np.uint16))


def _half_written(cwd: pathlib.Path) -> list[str]:
    """Temporary files (``gazelayer.atomic``'s ``.NAME.XXXX.tmp.SUFFIX``) a case left behind."""
    return [str(p) for p in cwd.rglob(".*.tmp*")]


def bounds_trouble(r: dict, expected: str) -> str | None:
    """What is wrong with an outcome of the bounds table, or ``None``: :func:`trouble`, the per-case
    budget, an unexpected success (silent), a file left half-written (data lost)."""
    t = trouble(r)
    if t is not None:
        return t
    if r["wall_s"] > BOUNDS_BUDGET_S:
        return f"{r['wall_s']:.0f} s, over the case's budget of {BOUNDS_BUDGET_S} s"
    if expected is not None and (r["rc"] != 2 or not re.search(expected, r["stderr"])):
        return f"exit {r['rc']}: expected a refusal (exit 2) matching {expected!r}"
    if r.get("half_written"):
        return f"left half-written files {r['half_written']}"
    return None


def run_bounds(names, tmp: pathlib.Path) -> list[dict]:
    """Run the bounds cases ``names`` under :data:`BOUNDS_MAX_SECONDS`; outcomes with their
    trouble (``None`` when clean)."""
    selected = [(n, BOUNDS[n][0]) for n in names]
    env = {"GAZELAYER_MAX_SECONDS": BOUNDS_MAX_SECONDS, "GAZELAYER_CACHE_DIR": str(tmp / "cache")}
    outcomes = run_cases(selected, tmp, env)
    for i, r in enumerate(outcomes):
        r["half_written"] = _half_written(tmp / f"case{i:04d}")
        r["trouble"] = bounds_trouble(r, BOUNDS[r["case"]][1])
    return outcomes


def _check_bounds(names, tmp_path):
    outcomes = run_bounds(names, tmp_path)
    bad = [r for r in outcomes if r["trouble"]]
    report = "\n\n".join(
        f"{r['case']}: {r['trouble']}\n  {' '.join(r['argv'])}\n{r['stderr'][-1500:]}" for r in bad
    )
    assert not bad, f"{len(bad)} of {len(outcomes)} cases failed:\n\n{report}"


def test_fuzz_bounds(tmp_path):
    _check_bounds([n for n in BOUNDS if n not in BOUNDS_SLOW], tmp_path)


@pytest.mark.slow
def test_fuzz_bounds_every_case(tmp_path):
    _check_bounds(list(BOUNDS), tmp_path)
