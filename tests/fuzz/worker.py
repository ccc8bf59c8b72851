"""Fuzz worker: runs many cases in one interpreter, under an address-space limit.

Usage (by the runner): ``python worker.py JOB.json``.  The job holds the readers'
small intact files and the cases ``[index, reader, mutation, arg]``.  For each
case the worker rebuilds the damaged file from the intact bytes (deterministic in
``arg``), reads it with ``workbench.data.read_recording`` under a per-case time
limit, and prints one JSON line ``[index, outcome, detail]``:

``read``
    A valid Recording: finite samples, its time span within ``span_limit`` (so a
    uniform grid over it is bounded) and, unless the file was cut at a record
    boundary (indistinguishable from a shorter recording), fewer samples than
    the intact file only with issues saying so.
``refused``
    ``ValueError`` with a one-line message naming the file (CLI exit 2).
anything else
    A failure: ``crash`` (any other exception, e.g. MemoryError: CLI exit 1),
    ``timeout``, ``silent_loss``, ``bad_message``.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import sys
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402

import mutations  # noqa: E402
import readers  # noqa: E402


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def damaged(spec, src: Path, intact: bytes, layout, name: str, arg: int, dst: Path) -> bool:
    """Write the damaged file for one case; False if the mutation does not apply."""
    if name == "truncate":
        dst.write_bytes(mutations.truncate_at(intact, layout, arg))
        return True
    rng = np.random.default_rng(arg)
    if name.startswith("semantic:"):
        spec.semantic[name.split(":", 1)[1]](src, dst, rng)
        return True
    out = mutations.GENERIC[name](intact, layout, rng)
    if out is None:
        return False
    dst.write_bytes(out)
    return True


def check(path: Path, kind: str, n_intact: int, boundary_cut: bool) -> tuple[str, str]:
    from workbench.data import read_recording
    from workbench.data.recording import span_limit

    try:
        rec = read_recording(path, kind=kind)
    except ValueError as e:
        msg = str(e)
        if not msg or "\n" in msg.strip() or path.name not in msg:
            return "bad_message", msg[:300]
        return "refused", msg[:200]
    periods = (rec.time[-1] - rec.time[0]) * rec.rate_hz
    if not periods <= span_limit(rec.n):
        return "unbounded", f"{periods:.3g} periods for {rec.n} samples"
    if not (np.all(np.isfinite(rec.gyro)) and np.all(np.isfinite(rec.accel))):
        return "non_finite", ""
    if rec.n < n_intact and not rec.issues and not boundary_cut:
        return "silent_loss", f"{n_intact - rec.n} samples lost without an issue"
    return "read", f"n={rec.n}"


def main(job_path: str) -> None:
    job = json.loads(Path(job_path).read_text())
    work = Path(job["work"])
    specs, intact, layouts = {}, {}, {}
    for name, r in job["readers"].items():
        specs[name] = readers.READERS[name]
        intact[name] = Path(r["path"]).read_bytes()
        layouts[name] = specs[name].layout(intact[name])
    from workbench.data import read_recording

    for name, r in job["readers"].items():   # imports are not under test: one intact read
        read_recording(r["path"], kind=specs[name].kind)   # loads each reader's libraries

    limit = int(job["as_limit"])
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    signal.signal(signal.SIGALRM, _alarm)
    for index, reader, name, arg in job["cases"]:
        r = job["readers"][reader]
        src = Path(r["path"])
        dst = work / reader / src.name
        dst.parent.mkdir(parents=True, exist_ok=True)
        try:
            made = damaged(specs[reader], src, intact[reader], layouts[reader], name, arg, dst)
        except Exception as e:  # noqa: BLE001  (a mutation that cannot be written: not a case)
            made, why = False, f"{type(e).__name__}: {e}"
        else:
            why = "nothing to mutate"
        if not made:
            print(json.dumps([index, "skipped", why[:200]]), flush=True)
            continue
        signal.setitimer(signal.ITIMER_REAL, float(job["timeout"]))
        try:
            cut = name.startswith("truncate") and (
                dst.stat().st_size in {0, *(a for a, _ in layouts[reader].records)})
            out = check(dst, specs[reader].kind, r["n"], cut)
        except _Timeout:
            out = ("timeout", f"> {job['timeout']} s")
        except BaseException as e:  # noqa: BLE001  (the outcome under test)
            if isinstance(e, KeyboardInterrupt):
                raise
            tb = traceback.extract_tb(e.__traceback__)[-1]
            out = ("crash", f"{type(e).__name__}: {str(e)[:200]} at "
                            f"{os.path.basename(tb.filename)}:{tb.lineno}")
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        print(json.dumps([index, *out]), flush=True)


if __name__ == "__main__":
    main(sys.argv[1])
