"""All benchmark cases of ``gazelayer bench`` (issue 10) at one or more sizes.

    python benchmarks/bench_all.py                               # 256^2, all cases, CPU
    python benchmarks/bench_all.py --sizes 256 720 1440 --cases panel_aligned,frame_varifocal
    python benchmarks/bench_all.py --device cuda --sizes 1440 --json out/bench.json

Each size prints the table of ``gazelayer bench`` (minimum ms of interleaved repeats with CPU ms,
spread and page faults, baseline ms and ratio, the eyes compared, floor ms and "x floor", device,
threads, dtype, sizes, load); ``--json F`` writes ``F`` for a single size, else
``F`` with ``-<size>`` before its suffix for each size.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

from gazelayer.cli import main as cli_main


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", nargs="+", type=int, default=[256], help="back pixels across (default 256)")
    p.add_argument("--json", default=None, help="JSON file (per size: name-<size>.json)")
    args, rest = p.parse_known_args(argv)
    rc = 0
    for size in args.sizes:
        extra = []
        if args.json:
            path = pathlib.Path(args.json)
            if len(args.sizes) > 1:
                path = path.with_name(f"{path.stem}-{size}{path.suffix}")
            extra = ["--json", str(path)]
        rc = max(rc, cli_main(["bench", "--size", str(size), *extra, *rest]))
    return rc


if __name__ == "__main__":
    sys.exit(main())
