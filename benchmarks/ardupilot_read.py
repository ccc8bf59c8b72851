"""Read time of an ArduPilot DataFlash log: ``python -m benchmarks.ardupilot_read [FILE] [--json]``.

Measures, best of ``--repeats`` runs in this process (after one warm-up run):

* ``read_ardupilot`` -- the workbench reader (numpy decoding from the log's FMT
  records, then IMU selection, reference, GNSS, clipping, phases);
* ``dataflash_index`` -- the record walk alone (:func:`read_dataflash`);
* ``pymavlink`` -- ``DFReader_binary`` (with its compiled indexer when
  installed) returning the same messages (IMU, XKF1, XKQ, GPS, GPA, VIBE, ATT,
  PARM, ARM, EV, ORGN) as dicts, the pure-Python alternative;

plus the interpreter start and import of the reader (a fresh process).  The
target is at most 2 s for a 3 MB log.  Default file: the shared
``ardupilot/sample.bin`` (3.3 MB).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

_TYPES = ["IMU", "XKF1", "XKQ", "GPS", "GPA", "VIBE", "ATT", "PARM", "ARM", "EV", "ORGN"]


def _best(fn, repeats: int) -> float:
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _pymavlink(path: Path) -> int:
    from pymavlink import DFReader

    r = DFReader.DFReader_binary(str(path))
    n = 0
    while (m := r.recv_match(type=_TYPES)) is not None:
        m.to_dict()
        n += 1
    return n


def measure(path: Path, repeats: int = 3) -> dict:
    """Seconds per read of ``path`` by each reader (see the module docstring)."""
    from workbench.data.ardupilot import read_ardupilot
    from workbench.data.dataflash import read_dataflash

    out = {"file": str(path), "bytes": path.stat().st_size, "repeats": repeats,
           "read_ardupilot_s": _best(lambda: read_ardupilot(path), repeats),
           "dataflash_index_s": _best(lambda: read_dataflash(path), repeats)}
    try:
        out["pymavlink_s"] = _best(lambda: _pymavlink(path), repeats)
    except ImportError:
        out["pymavlink_s"] = None
    code = ("import time; t = time.perf_counter(); from workbench.data.ardupilot import "
            "read_ardupilot; r = read_ardupilot(%r); print(time.perf_counter() - t)" % str(path))
    t = time.perf_counter()
    child = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True)
    out["fresh_process_s"] = time.perf_counter() - t
    out["fresh_import_and_read_s"] = float(child.stdout.strip())
    out["target_s_per_3MB"] = 2.0
    out["read_ardupilot_s_per_3MB"] = out["read_ardupilot_s"] * 3e6 / out["bytes"]
    return out


def main(argv=None) -> int:
    from workbench.evaluation.replay import data_dir

    ap = argparse.ArgumentParser(prog="python -m benchmarks.ardupilot_read",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("file", nargs="?", default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    path = Path(a.file) if a.file else data_dir() / "ardupilot" / "sample.bin"
    r = measure(path, a.repeats)
    if a.json:
        print(json.dumps(r, indent=2))
        return 0
    print(f"{r['file']} ({r['bytes'] / 1e6:.2f} MB), best of {r['repeats']}:")
    print(f"  read_ardupilot (numpy from FMT)  {r['read_ardupilot_s']:.3f} s "
          f"({r['read_ardupilot_s_per_3MB']:.3f} s per 3 MB; target <= 2 s)")
    print(f"  record walk + index alone        {r['dataflash_index_s']:.3f} s")
    if r["pymavlink_s"] is not None:
        print(f"  pymavlink DFReader, same messages {r['pymavlink_s']:.3f} s "
              f"({r['pymavlink_s'] / r['read_ardupilot_s']:.1f}x)")
    print(f"  fresh interpreter: import + read {r['fresh_import_and_read_s']:.3f} s "
          f"(process {r['fresh_process_s']:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
