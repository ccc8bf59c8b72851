"""Kernels before/after a change, in one process: ``python -m benchmarks.kernels_ab BEFORE``.

``BEFORE`` is the project root of the earlier version, extracted beside this one, e.g.
``git archive 36c2a8d | tar -x -C /tmp/before``.  Its closed double-deck engine
(``workbench/estimators/double_deck/engine.py``) and level-1 compiled engine
(``workbench/estimators/level1/compiled.py``) are loaded from their files as separate
modules (their imports resolve to this package, so only those two files may differ), and
run on the same data as this version's: the double deck on the whole NaveGo ``imu1``
flight with its default settings, level 1 on the synthetic data of
:func:`workbench.tools.bench.level1_data` (2·10⁵ samples, the benchmark's configuration,
and the same with a 0.2 s turn rollback, the path that saves the state every sample).
Results must agree bit for bit (checked).  ``sosfilt`` (order 3, 3 axes, the same data) is
the baseline measured in the same process.  Each round times every case once, the two
versions in alternating order (ABBA); the best and the median over the rounds are
reported, as samples/s, ratios to ``sosfilt`` and after/before speed ratios.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.signal

ENGINES = {"double_deck": "workbench/estimators/double_deck/engine.py",
           "level1": "workbench/estimators/level1/compiled.py"}


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def run(before: Path, rounds: int = 100, samples: int = 2 * 10**5) -> dict:
    """Best and median samples/s of each case over ``rounds`` interleaved rounds."""
    from workbench.data import read_recording
    from workbench.estimators.double_deck import engine as dd_after
    from workbench.estimators.level1 import compiled as l1_after
    from workbench.estimators.level1 import plan as l1plan
    from workbench.evaluation import replay
    from workbench.evaluation.replay.levels import uniform_imu
    from workbench.models import discretize
    from workbench.tools import bench

    dd_before = _load("_before_dd_engine", before / ENGINES["double_deck"])
    l1_before = _load("_before_l1_compiled", before / ENGINES["level1"])
    rec = read_recording(replay.data_dir() / "navego" / "imu1.mat")
    tu, gu, au, _ = uniform_imu(rec)
    tg, vg = rec.gnss.time, rec.gnss.velocity_ned
    t, gyro, accel = bench.level1_data(samples)
    cfg = bench._level1_config()
    F = discretize.compensation(cfg.filter, cfg.T, float(t[1] - t[0]))
    sos = scipy.signal.tf2sos(F.b, F.a)
    x = np.ascontiguousarray(gyro.T)
    plans = {k: l1plan.make_plan(t, gyro, accel, c, None, None, None, 1e-3)[1] for k, c in (
        ("level1", cfg), ("level1_rollback", replace(cfg, turn_rollback=0.2).validated()))}
    for a, b in zip(vars(dd_before.estimate_double_deck(tu, gu, au, tg, vg)).values(),
                    vars(dd_after.estimate_double_deck(tu, gu, au, tg, vg)).values(),
                    strict=True):
        assert np.array_equal(a, b), "double deck: results differ"
    for p in plans.values():
        for a, b in zip(l1_before.run(p, False), l1_after.run(p, False), strict=True):
            assert (a is None and b is None) or np.array_equal(a, b), "level 1: results differ"
    pairs = {"double_deck": (tu.size,
                             lambda: dd_before.estimate_double_deck(tu, gu, au, tg, vg),
                             lambda: dd_after.estimate_double_deck(tu, gu, au, tg, vg))}
    for k, p in plans.items():
        pairs[k] = (samples, lambda p=p: l1_before.run(p, False),
                    lambda p=p: l1_after.run(p, False))
    times: dict[str, list] = {"sosfilt": []}
    for k in pairs:
        times[f"{k}_before"], times[f"{k}_after"] = [], []

    def timed(key, fn):
        t0 = time.perf_counter()
        fn()
        times[key].append(time.perf_counter() - t0)

    scipy.signal.sosfilt(sos, x, axis=-1)
    for i in range(int(rounds)):
        timed("sosfilt", lambda: scipy.signal.sosfilt(sos, x, axis=-1))
        for k, (_, fb, fa) in pairs.items():
            order = (("before", fb), ("after", fa)) if i % 2 == 0 else \
                (("after", fa), ("before", fb))
            for tag, fn in order:
                timed(f"{k}_{tag}", fn)
    n = {"sosfilt": samples, **{f"{k}_{tag}": v[0] for k, v in pairs.items()
                                for tag in ("before", "after")}}
    out: dict = {"rounds": int(rounds), "level1_samples": samples, "navego_samples": int(tu.size)}
    for stat, f in (("best", np.min), ("median", np.median)):
        rate = {k: n[k] / float(f(v)) for k, v in times.items()}
        out[stat] = {"samples_per_s": rate,
                     "ratio_to_sosfilt": {k: rate[k] / rate["sosfilt"] for k in rate
                                          if k != "sosfilt"},
                     "after_over_before": {k: rate[f"{k}_after"] / rate[f"{k}_before"]
                                           for k in pairs}}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.kernels_ab",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path, help="project root of the earlier version")
    ap.add_argument("--rounds", type=int, default=100)
    a = ap.parse_args(argv)
    print(json.dumps(run(a.before.resolve(), a.rounds), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
