"""``python -m tests.fuzz [--cases N] [--seed S] [--workers W] [--reader NAME ...]``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import runner  # noqa: E402


def main(argv=None) -> int:
    root = Path(__file__).resolve().parents[2]
    import os

    p = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__)
    p.add_argument("--cases", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--timeout", type=float, default=10.0, help="per-case limit (s)")
    p.add_argument("--as-limit-gb", type=float, default=2.0, help="RLIMIT_AS per worker")
    p.add_argument("--reader", action="append", choices=sorted(runner.readers.READERS))
    p.add_argument("--data", default=os.environ.get("WORKBENCH_DATA",
                                                    str(root.parent / "shared" / "data")))
    a = p.parse_args(argv)
    t0 = time.perf_counter()
    s = runner.run(Path(a.data), a.cases, a.seed, a.workers, a.timeout,
                   int(a.as_limit_gb * 1024**3), a.reader)
    print(s.table())
    print(f"{s.total} cases in {time.perf_counter() - t0:.1f} s; outcomes {dict(s.by(2))}")
    for case, outcome, detail in s.failures[:50]:
        print(f"FAIL {outcome}: {case}: {detail}")
    return 1 if s.failures else 0


if __name__ == "__main__":
    sys.exit(main())
