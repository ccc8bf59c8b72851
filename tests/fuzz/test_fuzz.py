"""The readers never crash or hang on damaged files: a bounded sample of the fuzzer.

``CI_CASES`` structured cases (see :mod:`readers` and :mod:`mutations`: truncation
at every record boundary of each small file, bit flips, byte runs, cut blocks,
length and count fields set to 0 / the maximum / negative, duplicated and
reordered records, NaN/inf/1e308 numbers, wrong HDF5 dtypes, shapes and
attributes, MAT structs with missing, extra or mistyped fields, damaged CSV
fields and headers) run on two worker processes, each under ``RLIMIT_AS`` = 2 GB
and a per-case time limit.  Every case must end in a valid recording (exit 0)
or a one-line ``ValueError`` naming the file (exit 2).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mutations  # noqa: E402
import readers  # noqa: E402
import runner  # noqa: E402

CI_CASES = 2600
SEED = 0


@pytest.fixture(scope="module")
def summary(data_dir):
    return runner.run(data_dir, n_cases=CI_CASES, seed=SEED, workers=2, timeout=10.0)


def test_every_case_ends_in_a_read_or_a_clean_refusal(summary):
    assert not summary.failures, "\n".join(f"{o}: {c}: {d}" for c, o, d in
                                           summary.failures[:20])
    assert summary.total >= 2000
    assert summary.by(2)["skipped"] <= 0.01 * CI_CASES


def test_the_sample_exercises_every_reader_mutation_and_outcome(summary):
    """Each reader sees every mutation that applies to it, and both outcomes occur
    (a fuzz that only ever refuses, or only ever reads, tests little)."""
    for r in readers.READERS:
        seen = {m for (rr, m, _o) in summary.counts if rr == r}
        assert {"truncate", "bitflip", "byterun", "cut", "truncate_mid"} <= seen
        assert {f"semantic:{k}" for k in readers.READERS[r].semantic} <= seen
        outs = {o for (rr, _m, o), n in summary.counts.items() if rr == r and n}
        assert {"read", "refused"} <= outs, (r, outs)


def test_plan_is_deterministic_and_cuts_at_every_record_boundary(data_dir, tmp_path):
    layouts = {}
    for r, spec in readers.READERS.items():
        d = tmp_path / r
        d.mkdir()
        layouts[r] = spec.layout(spec.make(data_dir, d).read_bytes())
    a = runner.plan(layouts, CI_CASES, SEED)
    assert a == runner.plan(layouts, CI_CASES, SEED) and len(a) == CI_CASES
    assert a != runner.plan(layouts, CI_CASES, SEED + 1)
    cuts = {(r, k) for _, r, m, k in a if m == "truncate"}
    every = {(r, k) for r in layouts for k in range(mutations.n_boundaries(layouts[r]))}
    assert cuts == every            # the small files are small enough for all of them
    assert len(layouts["ulog"].records) > 100 and len(layouts["csv"].records) > 100
