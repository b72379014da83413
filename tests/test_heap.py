"""glibc's thresholds for the numerics' temporaries (gazelayer.heap)."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

from gazelayer import heap
from gazelayer.cli import main

glibc = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"

# 48 MiB temporaries from malloc (as the FFTs' are): above glibc's largest dynamic mmap threshold
# (32 MiB), below ours; the page faults of four more after a first one
_FAULTS = """
import resource, sys
import numpy as np
from gazelayer import heap
if sys.argv[1] == "set":
    assert heap.keep_temporaries_in_heap()
n = (48 << 20) // 8
np.ones(n)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(4):
    np.ones(n)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(arm: str) -> int:
    out = subprocess.run([sys.executable, "-c", _FAULTS, arm], capture_output=True, text=True, check=True)
    return int(out.stdout.strip())


@pytest.mark.skipif(not glibc, reason="mallopt's thresholds are glibc's")
def test_freed_temporaries_are_reused_without_page_faults():
    default, kept = _faults("default"), _faults("set")
    assert kept < 64  # reused from the heap: no page faults in again
    # glibc maps each anew and faults its pages in (measured here: 2144 faults; counted per page
    # or per huge page, as the kernel serves them)
    assert default > 8 * max(kept, 16)


def test_the_command_line_sets_them_at_start(monkeypatch):
    calls = []
    monkeypatch.setattr(heap, "keep_temporaries_in_heap", lambda: calls.append(1) or True)
    assert main(["focus", "--gaze-deg", "90", "0"]) == 2  # bad input, after the start-up
    assert calls == [1]
