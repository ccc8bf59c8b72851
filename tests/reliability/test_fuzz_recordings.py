"""Issue 8, item 2: corrupted recordings end in a clean error or an honest partial read.

Copies of the shared ULog, BROAD HDF5 and NaveGo MAT recordings (shortened to
keep each read fast: the ULog cut at a message boundary after ~300 kB, the
HDF5 and MAT rewritten with their first 4000 samples and the same layout) and a
schema CSV made from the NaveGo data are truncated, bit-flipped and spliced
(hypothesis, derandomized: the same cases on every run) and fed to
:func:`workbench.data.read_recording`.  Every case must end in ``ValueError``
or in a valid :class:`Recording` (finite, strictly increasing time, finite
samples: the constructor checks that) that, if it holds fewer samples than the
intact file, says so in ``issues``.  Never another exception, never a hang
(``signal.alarm`` per case), never a crash of the interpreter (one batch runs
in a child process whose exit status is checked).

Cases tried: 4 formats x 150 hypothesis examples in-process (600) plus a batch
of 4 x 15 = 60 deterministic mutations in a child process: 660 in total (about
10 s).  On the last measurement about half of the in-process cases ended in
``ValueError`` and half in a read (many bit flips land in sample values).
"""

from __future__ import annotations

import json
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.data import read_recording

IN_PROCESS_EXAMPLES = 150
BATCH_PER_FORMAT = 15
N_KEEP = 4000
CASE_TIMEOUT_S = 20


# ------------------------------------------------------------------ shortened intact copies
def _ulog_prefix(src: Path, dst: Path, min_bytes: int = 300_000) -> Path:
    """The ULog header, definitions and whole messages up to ``min_bytes`` (no cut message)."""
    data = src.read_bytes()
    pos = 16                                  # file header: magic, version, timestamp
    while pos < min_bytes and pos + 3 <= len(data):
        size, = struct.unpack_from("<H", data, pos)
        pos += 3 + size
    dst.write_bytes(data[:pos])
    return dst


def _hdf5_head(src: Path, dst: Path) -> Path:
    import h5py
    with h5py.File(src, "r") as fi, h5py.File(dst, "w") as fo:
        for k, v in fi.attrs.items():
            fo.attrs[k] = v
        for k, ds in fi.items():
            a = ds[()]
            fo.create_dataset(k, data=a[:N_KEEP] if np.ndim(a) and len(a) > N_KEEP else a)
    return dst


def _mat_head(src: Path, dst: Path):
    import scipy.io
    m = scipy.io.loadmat(src, squeeze_me=True, struct_as_record=False)
    s = m["imu1"]
    out = {}
    for f in s._fieldnames:
        v = getattr(s, f)
        out[f] = v[:N_KEEP] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] > 1000 else v
    scipy.io.savemat(dst, {"imu1": out})
    return dst, out


def _csv_from(imu: dict, dst: Path) -> Path:
    t, fb, wb = imu["t"], imu["fb"], imu["wb"]
    lines = ["# sensor_frame: FRD", "time_s,gyro_x_rad_s,gyro_y_rad_s,gyro_z_rad_s,"
             "accel_x_m_s2,accel_y_m_s2,accel_z_m_s2"]
    lines += [",".join(f"{x:.9g}" for x in (t[i], *wb[i], *fb[i])) for i in range(t.size)]
    dst.write_text("\n".join(lines) + "\n")
    return dst


@pytest.fixture(scope="module")
def intact(data_dir, tmp_path_factory) -> dict[str, tuple[Path, int]]:
    """{format: (shortened intact file, its sample count)}; originals only read."""
    d = tmp_path_factory.mktemp("intact")
    files = {"ulog": _ulog_prefix(data_dir / "px4" / "sample.ulg", d / "sample.ulg"),
             "broad": _hdf5_head(data_dir / "broad" / "02_undisturbed_slow_rotation_B.hdf5",
                                 d / "trial.hdf5")}
    (d / "navego").mkdir()
    files["navego"], imu = _mat_head(data_dir / "navego" / "imu1.mat", d / "navego" / "imu1.mat")
    files["csv"] = _csv_from(imu, d / "log.csv")
    out = {}
    for k, p in files.items():
        out[k] = (p, read_recording(p).n)     # the intact copies read cleanly
        assert out[k][1] > 1000
    return out


# ------------------------------------------------------------------ mutations
def mutate(data: bytes, op: str, a: float, b: float, bits: list[int]) -> bytes:
    """``truncate`` at fraction ``a``; ``flip`` the given bit positions (mod size);
    ``splice``: copy the block at fraction ``a`` (length up to 4 kB) over fraction ``b``;
    ``cut``: remove the block between fractions ``a`` and ``b``; ``shuffle``: swap halves
    of the data section (bytes past the first 5 %)."""
    n = len(data)
    buf = bytearray(data)
    if op == "truncate":
        return bytes(buf[:int(a * n)])
    if op == "flip":
        for k in bits:
            k %= 8 * n
            buf[k // 8] ^= 1 << (k % 8)
        return bytes(buf)
    i, j = sorted((int(a * n), int(b * n)))
    if op == "splice":
        blk = bytes(buf[i:i + 1 + (j - i) % 4096])
        buf[j:j + len(blk)] = blk
        return bytes(buf[:n])
    if op == "cut":
        return bytes(buf[:i] + buf[j:])
    h = n // 20
    mid = h + (n - h) // 2
    return bytes(buf[:h] + buf[mid:] + buf[h:mid])


def check_case(path: Path, n_intact: int) -> str:
    """Read a mutated file; return 'error' or 'read'; raise AssertionError otherwise."""
    try:
        rec = read_recording(path)
    except ValueError as e:
        assert str(e), "empty error message"
        return "error"
    assert rec.n >= 2 and np.all(np.diff(rec.time) > 0)
    assert np.all(np.isfinite(rec.gyro)) and np.all(np.isfinite(rec.accel))
    if rec.n < n_intact:
        assert rec.issues, f"{path.name}: {n_intact - rec.n} samples lost without an issue"
    return "read"


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


mutations = st.tuples(st.sampled_from(["truncate", "flip", "flip", "splice", "cut", "shuffle"]),
                      st.floats(0.0, 1.0), st.floats(0.0, 1.0),
                      st.lists(st.integers(0, 2**40), min_size=1, max_size=16))


@pytest.mark.parametrize("fmt", ["ulog", "broad", "navego", "csv"])
def test_fuzzed_recordings_fail_cleanly_or_say_what_was_lost(intact, tmp_path_factory, fmt):
    src, n_intact = intact[fmt]
    data = src.read_bytes()
    work = tmp_path_factory.mktemp(f"fuzz_{fmt}")
    outcomes = {"error": 0, "read": 0}

    @settings(max_examples=IN_PROCESS_EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    @given(m=mutations)
    def case(m):
        p = work / src.name
        p.write_bytes(mutate(data, *m))
        old = signal.signal(signal.SIGALRM, _alarm)
        signal.alarm(CASE_TIMEOUT_S)
        try:
            outcomes[check_case(p, n_intact)] += 1
        except _Timeout:
            raise AssertionError(f"{fmt}: reader hung > {CASE_TIMEOUT_S} s on mutation {m}")
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, old)

    case()
    assert sum(outcomes.values()) >= IN_PROCESS_EXAMPLES
    # the fuzz exercises both outcomes: not every mutation is fatal, and many are
    assert outcomes["error"] > 0 and outcomes["read"] > 0


_CHILD = textwrap.dedent("""
    import json, random, sys
    from pathlib import Path
    sys.path.insert(0, {testdir!r})
    from test_fuzz_recordings import mutate, check_case
    jobs = json.loads(sys.argv[1])
    rnd = random.Random(8)
    out = {{}}
    for fmt, (src, n_intact, work) in jobs.items():
        data = Path(src).read_bytes()
        res = []
        for k in range({per}):
            op = ["truncate", "flip", "splice", "cut", "shuffle"][k % 5]
            m = (op, rnd.random(), rnd.random(), [rnd.randrange(2**40) for _ in range(8)])
            p = Path(work) / Path(src).name
            p.write_bytes(mutate(data, *m))
            res.append(check_case(p, n_intact))
        out[fmt] = res
    print(json.dumps(out))
""")


def test_fuzz_batch_in_child_process_never_crashes_the_interpreter(intact, tmp_path):
    """A segfault in h5py/scipy.io/pyulog would kill the child: its exit status is checked."""
    jobs = {}
    for fmt, (src, n) in intact.items():
        w = tmp_path / fmt
        w.mkdir()
        jobs[fmt] = (str(src), n, str(w))
    code = _CHILD.format(testdir=str(Path(__file__).parent), per=BATCH_PER_FORMAT)
    p = subprocess.run([sys.executable, "-c", code, json.dumps(jobs)], capture_output=True,
                       text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert {k: len(v) for k, v in res.items()} == {k: BATCH_PER_FORMAT for k in intact}
    assert all(o in ("error", "read") for v in res.values() for o in v)
