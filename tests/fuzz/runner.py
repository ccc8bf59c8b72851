"""Plan the fuzz cases and run them on worker processes (many cases per process)."""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import mutations
import readers

PASS = ("read", "refused")
WORKER = Path(__file__).resolve().with_name("worker.py")
ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Summary:
    """Outcome counts per reader and mutation, and the failing cases."""

    counts: Counter = field(default_factory=Counter)      # (reader, mutation, outcome)
    failures: list = field(default_factory=list)          # (case, outcome, detail)

    @property
    def total(self) -> int:
        return sum(n for (_, _, o), n in self.counts.items() if o != "skipped")

    def by(self, level: int) -> Counter:
        out = Counter()
        for key, n in self.counts.items():
            out[key[level]] += n
        return out

    def table(self) -> str:
        rows = sorted({(r, m) for r, m, _ in self.counts})
        outs = sorted({o for _, _, o in self.counts})
        lines = ["reader   mutation              " + " ".join(f"{o:>9}" for o in outs)]
        for r, m in rows:
            lines.append(f"{r:8} {m:21} " + " ".join(f"{self.counts[(r, m, o)]:9d}"
                                                      for o in outs))
        return "\n".join(lines)


def plan(layouts: dict, n_cases: int, seed: int) -> list[list]:
    """``n_cases`` cases ``[index, reader, mutation, arg]``, deterministic in ``seed``.

    First, truncation at every record boundary of every reader's small file (evenly
    thinned if they would take more than half the budget); then random cases, the
    readers in turn, each mutation of a reader equally likely, ``arg`` the case's
    own seed.
    """
    names = sorted(layouts)
    trunc = [(r, k) for r in names for k in range(mutations.n_boundaries(layouts[r]))]
    if len(trunc) > n_cases // 2:
        keep = np.linspace(0, len(trunc) - 1, n_cases // 2).astype(int)
        trunc = [trunc[i] for i in np.unique(keep)]
    cases = [[i, r, "truncate", k] for i, (r, k) in enumerate(trunc)]
    kinds = {r: mutations.applicable(layouts[r]) +
             [f"semantic:{k}" for k in readers.READERS[r].semantic] for r in names}
    rng = np.random.default_rng(seed)
    for i in range(len(cases), n_cases):
        r = names[i % len(names)]
        cases.append([i, r, kinds[r][int(rng.integers(len(kinds[r])))],
                      int(rng.integers(2**31))])
    return cases


def _reader_thread(proc, q):
    for line in proc.stdout:
        q.put(line)
    q.put(None)


def _run_worker(job: dict, work: Path, tag: str, timeout: float, results: dict) -> None:
    """Run ``job['cases']``; a worker that dies or hangs is restarted after its case."""
    pending = list(job["cases"])
    attempt = 0
    while pending:
        attempt += 1
        jf = work / f"job_{tag}_{attempt}.json"
        jf.write_text(json.dumps({**job, "cases": pending}))
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1",
               "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        proc = subprocess.Popen([sys.executable, str(WORKER), str(jf)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env, cwd=str(ROOT))
        q: queue.Queue = queue.Queue()
        threading.Thread(target=_reader_thread, args=(proc, q), daemon=True).start()
        done = set()
        hung = False
        while True:
            try:
                line = q.get(timeout=timeout + 30)   # imports + one case at most
            except queue.Empty:
                hung = True
                proc.kill()
                break
            if line is None:
                break
            i, outcome, detail = json.loads(line)
            results[i] = (outcome, detail)
            done.add(i)
        proc.wait()
        rest = [c for c in pending if c[0] not in done]
        if rest and (hung or proc.returncode != 0):
            bad = rest[0]
            why = "hang" if hung else "died"
            results[bad[0]] = (why, f"exit {proc.returncode}: {proc.stderr.read()[-300:]}")
            rest = rest[1:]
        elif rest:
            raise RuntimeError(f"worker stopped early: {proc.stderr.read()[-500:]}")
        pending = rest


def run(data_dir: Path, n_cases: int = 2000, seed: int = 0, workers: int = 2,
        timeout: float = 10.0, as_limit: int = 2 * 1024**3, only=None) -> Summary:
    """Make the small files, plan ``n_cases`` cases and run them on ``workers`` processes.

    Parameters
    ----------
    data_dir : Path
        The shared recordings (read only).
    n_cases, seed : int
        Case count and plan seed.
    workers : int
        Worker processes, each running many cases (one interpreter per worker).
    timeout : float
        Per-case time limit (s).
    as_limit : int
        ``RLIMIT_AS`` of each worker (bytes), set after its imports.
    only : iterable of str, optional
        Reader names to fuzz (default all of :data:`readers.READERS`).
    """
    names = sorted(only or readers.READERS)
    summary = Summary()
    with tempfile.TemporaryDirectory(prefix="wb-fuzz-") as tmp:
        tmp = Path(tmp)
        from workbench.data import read_recording

        job_readers, layouts = {}, {}
        for r in names:
            spec = readers.READERS[r]
            d = tmp / "intact" / r
            d.mkdir(parents=True)
            p = spec.make(Path(data_dir), d)
            job_readers[r] = {"path": str(p), "n": read_recording(p, kind=spec.kind).n}
            layouts[r] = spec.layout(p.read_bytes())
        cases = plan(layouts, n_cases, seed)
        results: dict = {}
        threads = []
        for w in range(workers):
            wd = tmp / f"w{w}"
            wd.mkdir()
            job = {"readers": job_readers, "work": str(wd), "timeout": timeout,
                   "as_limit": as_limit, "cases": cases[w::workers]}
            t = threading.Thread(target=_run_worker, args=(job, tmp, str(w), timeout, results))
            t.start()
            threads.append(t)
        for t in threads:
            t.join()
    for i, r, m, arg in cases:
        outcome, detail = results.get(i, ("lost", "no result"))
        summary.counts[(r, m, outcome)] += 1
        if outcome not in PASS and outcome != "skipped":
            summary.failures.append(([i, r, m, arg], outcome, detail))
    return summary
