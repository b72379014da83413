import json
import pathlib

import pytest
import torch

from gazelayer import metrics
from gazelayer.evaluate.sweep import case_key, code_fingerprint, run_cases


def noisy_psnr(case):
    """A tiny real case: PSNR of a seeded image against a noisy copy; records each call."""
    if case.get("log"):
        pathlib.Path(case["log"], f"{case['seed']}").write_text("x")
    if case.get("fail_on") == case["seed"]:
        raise RuntimeError("interrupted")
    g = torch.Generator().manual_seed(case["seed"])
    a = torch.rand(3, 16, 16, generator=g)
    b = (a + case["sigma"] * (torch.rand(3, 16, 16, generator=g) - 0.5)).clamp(0, 1)
    return {"seed": case["seed"], "psnr": metrics.psnr(b, a), "mse": metrics.mse255(b, a)}


CASES = [{"seed": s, "sigma": 0.1 * (1 + s % 3)} for s in range(6)]


class TestCaseKey:
    def test_stable_and_distinct(self):
        assert case_key(noisy_psnr, {"a": 1, "b": 2}) == case_key(noisy_psnr, {"b": 2, "a": 1})
        assert case_key(noisy_psnr, {"a": 1}) != case_key(noisy_psnr, {"a": 2})
        assert case_key(noisy_psnr, {"a": 1}, "1") != case_key(noisy_psnr, {"a": 1}, "2")
        assert case_key(noisy_psnr, {"a": 1}) == case_key(noisy_psnr, {"a": 1}, "1", code_fingerprint())
        assert case_key(noisy_psnr, {"a": 1}, code="x") != case_key(noisy_psnr, {"a": 1}, code="y")

    def test_results_of_other_code_are_not_reused(self, tmp_path):
        case = CASES[0]
        fake = {"seed": case["seed"], "psnr": -1.0, "mse": -1.0}
        # an entry written by other code (another fingerprint) is ignored ...
        (tmp_path / f"{case_key(noisy_psnr, case, code='older code')}.json").write_text(json.dumps(fake))
        assert run_cases(noisy_psnr, [case], cache_dir=tmp_path, progress=False)[0]["psnr"] > 0
        # ... one written by this code is used as it is
        (tmp_path / f"{case_key(noisy_psnr, case)}.json").write_text(json.dumps(fake))
        assert run_cases(noisy_psnr, [case], cache_dir=tmp_path, progress=False)[0] == fake


class TestRunCases:
    def test_serial_order_and_values(self):
        out = run_cases(noisy_psnr, CASES, workers=1, progress=False)
        assert [r["seed"] for r in out] == list(range(6))
        assert out[0] == noisy_psnr(CASES[0])

    def test_process_pool_matches_serial(self):
        serial = run_cases(noisy_psnr, CASES[:3], workers=1, progress=False)
        pooled = run_cases(noisy_psnr, CASES[:3], workers=2, progress=False)
        assert pooled == serial

    def test_cache_resumes_an_interrupted_sweep(self, tmp_path):
        cache, log = tmp_path / "cache", tmp_path / "log"
        log.mkdir()
        cases = [dict(c, log=str(log)) for c in CASES]
        with pytest.raises(RuntimeError, match="interrupted"):
            run_cases(
                noisy_psnr, [dict(c, fail_on=4) for c in cases], cache_dir=cache, workers=1, progress=False
            )
        assert len(list(cache.glob("*.json"))) == 4  # cases 0..3 were finished and kept
        for p in log.iterdir():
            p.unlink()
        cases = [dict(c, fail_on=-1) for c in cases]
        first = run_cases(noisy_psnr, cases[:4], cache_dir=cache, workers=1, progress=False)
        # the cases differ in fail_on, so they are new: computed once, then cached
        assert len(list(log.iterdir())) == 4
        for p in log.iterdir():
            p.unlink()
        again = run_cases(noisy_psnr, cases, cache_dir=cache, workers=1, progress=False)
        assert sorted(int(p.name) for p in log.iterdir()) == [4, 5]  # only the missing ones ran
        assert again[:4] == first
        stored = json.loads((cache / f"{case_key(noisy_psnr, cases[5])}.json").read_text())
        assert stored == again[5]

    def test_invalid(self):
        with pytest.raises(ValueError, match="scheduler"):
            run_cases(noisy_psnr, CASES, scheduler="localhost:8786")
        with pytest.raises(ValueError, match="JSON"):
            run_cases(noisy_psnr, [{"x": object()}])
        with pytest.raises(ValueError, match="workers"):
            run_cases(noisy_psnr, CASES, workers=-1)


def test_dask_matches_local(tmp_path):
    from dask.distributed import LocalCluster

    local = run_cases(noisy_psnr, CASES, workers=1, progress=False)
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        remote = run_cases(
            noisy_psnr, CASES, scheduler=cluster.scheduler_address, cache_dir=tmp_path / "c", progress=False
        )
    assert remote == local
    assert len(list((tmp_path / "c").glob("*.json"))) == len(CASES)


def sleepy_case(case: dict) -> dict:
    """A case that runs long (module level: the pool's processes import it)."""
    import time

    time.sleep(case["seconds"])
    return {"slept": case["seconds"]}


def test_a_stop_does_not_wait_for_the_workers_running_cases(tmp_path):
    """A stop in the main process (here --max-seconds' deadline) terminates the pool's workers:
    the sweep ends in seconds and leaves no worker running its 60 s case (they once ran on after
    the command had said it stopped), and caches nothing of them."""
    import time

    from gazelayer.cli import _limits
    from gazelayer.errors import OutOfTime

    t0 = time.perf_counter()
    with pytest.raises(OutOfTime), _limits.deadline(3.0):
        run_cases(
            sleepy_case, [{"seconds": 60}, {"seconds": 60}], workers=2, cache_dir=tmp_path, progress=False
        )
    assert time.perf_counter() - t0 < 30
    import multiprocessing

    deadline = time.monotonic() + 10
    while multiprocessing.active_children() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not multiprocessing.active_children()  # the workers were stopped, not left running
    assert not [p for p in tmp_path.rglob("*") if p.is_file()]
