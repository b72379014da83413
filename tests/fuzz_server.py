"""A fork server for the command-line fuzz (tests/test_fuzz_cli.py): imports gazelayer once, then
runs each case in a forked child under a memory and a time limit and reports how it ended.

Protocol: one JSON object per line on standard input, ``{"id", "argv", "cwd"}``; one JSON object
per line on standard output, ``{"id", "rc", "signal", "maxrss_kb", "wall_s", "stderr", "stdout"}``
(``rc`` is ``None`` when the child died by a signal; ``stderr``/``stdout`` are the last 4000
characters). Arguments: ``--memory-bytes N`` (``RLIMIT_AS`` of each child: an allocation beyond it
fails, so a case that would grow past it shows up as a failure rather than a swapping machine),
``--time-s T`` (``SIGALRM`` after T seconds: the child dies by signal 14), ``--jobs J`` (children
at a time).

Each child leads a process group of its own, killed when the child ends (a case that started
worker processes leaves none behind). ``gazelayer serve`` would listen forever: the children's ``uvicorn.run`` returns at once (the
command's checks, its scene store and its app are still built).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

import torch
import uvicorn

import gazelayer.cli
from gazelayer.cli import main

torch.set_num_threads(1)
gazelayer.cli.build_parser()  # imports every command module once, before forking
import gazelayer.cli.evaluate  # noqa: E402

gazelayer.cli.evaluate.build_study_parser()  # and every study
uvicorn.run = lambda *a, **k: None  # serve: build the app, do not listen


def _child(case: dict, memory_bytes: int, time_s: int) -> None:
    os.setpgid(0, 0)  # a process group of its own: whatever it starts is removed with it
    os.chdir(case["cwd"])
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    for fd, name in ((1, "stdout.txt"), (2, "stderr.txt")):
        f = os.open(
            os.path.join(case["cwd"], f".fuzz-{case['id']}-{name}"), os.O_WRONLY | os.O_CREAT | os.O_TRUNC
        )
        os.dup2(f, fd)
    sys.stdout = os.fdopen(1, "w", buffering=1)
    sys.stderr = os.fdopen(2, "w", buffering=1)
    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    signal.alarm(time_s)
    try:
        rc = main(case["argv"])
    except SystemExit as exc:  # argparse
        rc = exc.code if isinstance(exc.code, int) else 2
    except BaseException:
        import traceback

        traceback.print_exc()
        rc = 99
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(int(rc or 0))


def _tail(path: str) -> str:
    try:
        with open(path, errors="replace") as f:
            text = f.read()
        os.unlink(path)
    except OSError:
        return ""
    return text[-4000:]


def main_loop(memory_bytes: int, time_s: int, jobs: int) -> None:
    pending = [json.loads(line) for line in sys.stdin if line.strip()]
    running: dict[int, tuple[dict, float]] = {}
    out = sys.stdout
    while pending or running:
        while pending and len(running) < jobs:
            case = pending.pop(0)
            pid = os.fork()
            if pid == 0:
                _child(case, memory_bytes, time_s)
            try:
                os.setpgid(pid, pid)  # also here, so that it holds before the child runs
            except OSError:
                pass
            running[pid] = (case, time.monotonic())
        pid, status, usage = os.wait4(-1, 0)
        case, t0 = running.pop(pid)
        try:  # the case's own process group: worker processes it left behind
            os.killpg(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        result = {
            "id": case["id"],
            "rc": os.waitstatus_to_exitcode(status) if os.WIFEXITED(status) else None,
            "signal": os.WTERMSIG(status) if os.WIFSIGNALED(status) else None,
            "maxrss_kb": usage.ru_maxrss,
            "wall_s": time.monotonic() - t0,
            "stdout": _tail(os.path.join(case["cwd"], f".fuzz-{case['id']}-stdout.txt")),
            "stderr": _tail(os.path.join(case["cwd"], f".fuzz-{case['id']}-stderr.txt")),
        }
        out.write(json.dumps(result) + "\n")
        out.flush()


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--memory-bytes", type=int, required=True)
    p.add_argument("--time-s", type=int, required=True)
    p.add_argument("--jobs", type=int, default=2)
    a = p.parse_args()
    main_loop(a.memory_bytes, a.time_s, a.jobs)
