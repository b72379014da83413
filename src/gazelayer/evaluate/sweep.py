"""Sweeps of independent cases: a local process pool, or a Dask cluster, with a per-case cache.

The studies of Sec. 5 are grids of independent cases (scene x focus x uncertainty x offset x
architecture). :func:`run_cases` evaluates a module-level function on each case (a JSON-able
``dict``) and returns the results (JSON-able ``dict`` s) in the order of the cases:

* ``scheduler=None`` and ``workers <= 1`` (the default): in this process, where torch's own
  intra-op threads use the cores; ``workers > 1``: a local
  :class:`concurrent.futures.ProcessPoolExecutor` (``spawn`` start method). Each worker process
  starts torch's default thread pool, so set ``OMP_NUM_THREADS`` to ``cores / workers`` in the
  environment: oversubscribed cores run a sweep several times slower (measured: 4x for two
  workers on two cores);
* ``scheduler="tcp://HOST:PORT"``: the cases are submitted to that ``dask.distributed`` scheduler
  (its workers must be able to import ``gazelayer``);
* ``cache_dir``: each finished case is written at once (atomically: a temporary file, renamed)
  to ``cache_dir/<key>.json``, ``key`` the SHA-256 of the function's name, a version tag, the
  case and the fingerprint of the numerics' source (:func:`code_fingerprint`), so an interrupted
  sweep resumes where it stopped, a rerun with the same cases costs nothing, and a result computed
  by other code (a changed default, a fixed bug) is never returned from the cache. An entry that
  cannot be read back (truncated, not JSON, not a result) is named in a ``RuntimeWarning``,
  removed and recomputed.

Results go through JSON in every path (``inf`` allowed), so a cached, a local and a Dask run give
identical numbers.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import multiprocessing
import os
import pathlib
import warnings
from collections.abc import Callable, Sequence
from typing import Any

from tqdm.auto import tqdm

from gazelayer import atomic

__all__ = ["case_key", "code_fingerprint", "run_cases"]

Case = dict[str, Any]


def _name(fn: Callable) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


_NOT_NUMERICS = ("cli", "web")  # sub-packages whose code cannot change a case's result


def code_fingerprint() -> str:
    """SHA-256 hex of the source of every ``gazelayer`` module that can change a study's numbers
    (all but the command line and the web viewer), read once per call (about 1 MB)."""
    root = pathlib.Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if rel.parts[0] in _NOT_NUMERICS:
            continue
        digest.update(str(rel.as_posix()).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def case_key(fn: Callable, case: Case, version: str = "1", code: str | None = None) -> str:
    """The cache key of ``case`` for ``fn``: SHA-256 hex of its canonical JSON with the function's
    qualified name, ``version`` and ``code`` (the numerics' fingerprint; :func:`code_fingerprint`
    when ``None``)."""
    code = code_fingerprint() if code is None else code
    blob = json.dumps({"fn": _name(fn), "version": version, "code": code, "case": case}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _roundtrip(result: Any) -> Any:
    return json.loads(json.dumps(result))


def _read_cached(path: pathlib.Path) -> dict | None:
    """The result cached at ``path``; ``None`` if there is none. A corrupt entry is named in a
    ``RuntimeWarning`` and removed (the case is then recomputed)."""
    if not path.exists():
        return None
    try:
        value = json.loads(path.read_text())
        if not isinstance(value, dict):
            raise ValueError(f"holds a {type(value).__name__}, not a result")
    except (OSError, ValueError) as exc:  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        warnings.warn(
            f"cache entry {str(path)!r} is corrupt ({exc}); it is discarded and the case recomputed",
            RuntimeWarning,
            stacklevel=3,
        )
        path.unlink(missing_ok=True)
        return None
    return value


def run_cases(
    fn: Callable[[Case], dict],
    cases: Sequence[Case],
    *,
    cache_dir: str | os.PathLike | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    version: str = "1",
    desc: str = "cases",
    progress: bool = True,
) -> list[dict]:
    """Evaluate ``fn(case)`` for every case, reusing cached results.

    Args:
        fn: a module-level (picklable) function of one JSON-able ``dict`` returning a JSON-able
            ``dict``.
        cases: the cases.
        cache_dir: directory of the per-case cache (created); ``None`` disables caching.
        scheduler: address ``tcp://HOST:PORT`` of a ``dask.distributed`` scheduler, or ``None``
            for the local pool.
        workers: local processes (default ``None``: 1, in this process); ``<= 1`` runs in this process.
        version: a tag that is part of every cache key (bump it when ``fn``'s results change).
        desc: the progress bar's label (tqdm, to stderr).
        progress: show the progress bar.

    Returns:
        The results in the order of ``cases``.
    """
    if not callable(fn):
        raise ValueError("fn must be callable")
    cases = [dict(c) for c in cases]
    for i, c in enumerate(cases):
        try:
            json.dumps(c)
        except TypeError as exc:
            raise ValueError(f"cases[{i}] is not JSON-serialisable: {exc}") from None
    if scheduler is not None and not (isinstance(scheduler, str) and "://" in scheduler):
        raise ValueError(f"scheduler must be an address like tcp://HOST:PORT, got {scheduler!r}")
    if workers is not None and (not isinstance(workers, int) or workers < 0):
        raise ValueError(f"workers must be a non-negative int, got {workers!r}")

    cache = pathlib.Path(cache_dir) if cache_dir is not None else None
    keys: list[str | None] = [None] * len(cases)  # only a cache needs them (and the source's hash)
    if cache is not None:
        cache.mkdir(parents=True, exist_ok=True)
        code = code_fingerprint()
        keys = [case_key(fn, c, version, code) for c in cases]
    results: list[Any] = [None] * len(cases)
    todo = []
    for i, k in enumerate(keys):
        cached = _read_cached(cache / f"{k}.json") if cache is not None else None
        if cached is not None:
            results[i] = cached
        else:
            todo.append(i)

    bar = tqdm(
        total=len(cases),
        initial=len(cases) - len(todo),
        desc=desc,
        disable=not progress,
        leave=False,
        dynamic_ncols=True,
    )

    def done(i: int, value: Any) -> None:
        results[i] = _roundtrip(value)
        if cache is not None:
            atomic.write_text(cache / f"{keys[i]}.json", json.dumps(results[i]))
        bar.update(1)

    try:
        if not todo:
            pass
        elif scheduler is not None:
            _run_dask(fn, cases, todo, scheduler, done)
        else:
            n = 1 if workers is None else workers
            n = min(n, len(todo))
            if n <= 1:
                for i in todo:
                    done(i, fn(cases[i]))
            else:
                ctx = multiprocessing.get_context("spawn")
                with cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx) as pool:
                    futures = {pool.submit(fn, cases[i]): i for i in todo}
                    try:
                        for fut in cf.as_completed(futures):
                            done(futures[fut], fut.result())
                    except BaseException:  # a stop (Ctrl-C, --max-seconds) or a case that failed
                        for fut in futures:
                            fut.cancel()
                        _stop_workers(pool)  # a running case would otherwise hold the exit for its duration
                        raise
    finally:
        bar.close()
    return results


def _stop_workers(pool: cf.ProcessPoolExecutor) -> None:
    """Terminate ``pool``'s worker processes (their cases' results are not wanted any more: the
    sweep is stopping); the pool's exit then joins them at once. The cache holds only finished
    cases, each written atomically, so nothing half-written is left."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.terminate()


def _run_dask(fn, cases, todo, scheduler, done) -> None:
    from dask.distributed import Client, as_completed

    with Client(scheduler, set_as_default=False) as client:
        futures = [
            client.submit(fn, cases[i], pure=False, key=f"gazelayer-case-{i}-{os.getpid()}-{id(cases)}")
            for i in todo
        ]
        index = {f.key: i for f, i in zip(futures, todo)}
        for fut in as_completed(futures, loop=client.loop):
            done(index[fut.key], fut.result())
