"""The web API's fuzz under a memory limit (issue 18, "Must hold"): the fuzz of every field of
``/api/compute`` and of the upload form (``tests/test_web_api.py::TestFuzz``: hypothesis bodies
with NaN, infinities, huge integers, strings, lists; numbers on every numeric field; malformed
bodies; upload fields) runs in a child process whose address space is limited (``RLIMIT_AS``)
-- every answer a 2xx or a 4xx, never a 500, and the child's peak memory within
:data:`RSS_BUDGET`."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

MEMORY_LIMIT = 6 * 2**30
"""Address space of the child (bytes): an allocation beyond it fails, and the fuzz with it."""
RSS_BUDGET = 3 * 2**30
"""Peak resident memory of the child (bytes), the test runner and its imports included."""

_CHILD = """
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))
import pytest
rc = pytest.main(["-q", "-p", "no:cacheprovider", "-x", "{tests}::TestFuzz"])
print("peak-rss-kb", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
sys.exit(rc)
"""


def test_web_fuzz_within_a_memory_limit():
    tests = pathlib.Path(__file__).with_name("test_web_api.py")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(
        [sys.executable, "-c", _CHILD.format(limit=MEMORY_LIMIT, tests=tests)],
        cwd=tests.parent.parent,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = res.stdout + res.stderr
    assert res.returncode == 0, out[-4000:]
    assert " passed" in out and "failed" not in out, out[-2000:]
    peak = int(out.rsplit("peak-rss-kb", 1)[1].split()[0]) * 1024
    assert peak <= RSS_BUDGET, f"peak memory {peak / 2**30:.2f} GiB"
