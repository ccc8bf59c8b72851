"""Shared fixtures: the real-recordings folder, figure clean-up, comparison helpers."""

from __future__ import annotations

import os
import random
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import threadpoolctl  # noqa: E402  (sets KMP_DUPLICATE_LIB_OK on import: before any snapshot)
from hypothesis import settings  # noqa: E402

# Property tests draw their examples deterministically (the same examples on every run
# and machine, like every other seeded test); HYPOTHESIS_PROFILE=explore searches anew.
settings.register_profile("seeded", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "seeded"))



def pytest_addoption(parser):
    parser.addoption("--shuffle", type=int, default=None, metavar="SEED",
                     help="run the tests of every file in an order shuffled with SEED (files "
                          "keep the command-line order); default: the order in the file")


def pytest_collection_modifyitems(config, items):
    """With ``--shuffle SEED``: each file's tests in a seeded random order, files contiguous
    (module fixtures are still set up once) and in the order given."""
    seed = config.getoption("--shuffle")
    if seed is None:
        return
    rng = random.Random(seed)
    files: dict = {}
    for item in items:
        files.setdefault(item.path, []).append(item)
    items[:] = [it for group in files.values() for it in rng.sample(group, len(group))]


ROOT = Path(__file__).resolve().parents[1]
#: Real recordings: $WORKBENCH_DATA, default ../shared/data from the project root.
DATA_DIR = Path(os.environ.get("WORKBENCH_DATA", ROOT.parent / "shared" / "data")).resolve()


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The shared recordings; a missing folder is a failure, never a skip."""
    if not DATA_DIR.is_dir():
        pytest.fail(f"real recordings not found at {DATA_DIR} (set WORKBENCH_DATA)")
    return DATA_DIR


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory):
    """The report cache of the test session lives in a temporary folder (never the
    user's), inherited by every worker and child process the tests start."""
    old = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg_cache"))
    yield
    if old is None:
        os.environ.pop("XDG_CACHE_HOME", None)
    else:
        os.environ["XDG_CACHE_HOME"] = old


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _blas_threads() -> dict:
    """``library path -> thread count`` of every loaded BLAS/OpenMP pool (threadpoolctl)."""
    return {(i["filepath"], i["user_api"]): i["num_threads"]
            for i in threadpoolctl.threadpool_info()}


def _numba_threads() -> int | None:
    """numba's thread count, None while its pool is not started (reading it would start it)."""
    import sys

    par = sys.modules.get("numba.np.ufunc.parallel")
    if par is None or not getattr(par, "_is_initialized", False):
        return None
    import numba

    return int(numba.get_num_threads())


def _global_state() -> dict:
    """What a test may change for the tests after it in the same process."""
    from workbench.models import filters

    return {
        "environment variables": {k: v for k, v in os.environ.items()
                                  if k != "PYTEST_CURRENT_TEST"},  # pytest's own
        "working directory": os.getcwd(),
        "numpy error state (np.seterr)": np.geterr(),
        "numpy print options": np.get_printoptions(),
        "matplotlib rcParams": dict(matplotlib.rcParams),
        "matplotlib backend": matplotlib.get_backend(),
        "filter registry": dict(filters._REGISTRY),
        "BLAS/OpenMP thread limits (threadpoolctl)": _blas_threads(),
        "numba thread count": _numba_threads(),
    }


def _leaks(before: dict, after: dict) -> list[str]:
    """One line per piece of global state that differs, naming the keys that changed."""
    out, unset = [], "<unset>"
    for what, a in before.items():
        b = after[what]
        if what.startswith("BLAS"):     # libraries loaded during the test are not a leak
            b = {k: v for k, v in b.items() if k in a}
        elif what == "numba thread count" and (a is None or b is None):
            continue                    # the pool started during the test: nothing to compare
        if a == b:
            continue
        if isinstance(a, dict):
            keys = sorted((k for k in set(a) | set(b) if a.get(k, unset) != b.get(k, unset)),
                          key=str)
            names_only = what.startswith(("environment", "filter"))  # values may be long
            detail = ", ".join(str(k) if names_only else
                               f"{k}: {a.get(k, unset)!r} -> {b.get(k, unset)!r}"
                               for k in keys[:8])
            out.append(f"{what} ({detail})")
        else:
            out.append(f"{what} ({a!r} -> {b!r})")
    return out


@pytest.fixture(autouse=True)
def _no_leaked_global_state():
    """Fail the test that leaves process-wide state changed for the tests after it (the
    same worker runs many test files: a leaked thread limit, error state, registry entry,
    rcParam or environment variable would make later results depend on test order)."""
    before = _global_state()
    yield
    leaked = _leaks(before, _global_state())
    if leaked:
        pytest.fail("the test changed global state without restoring it: " + "; ".join(leaked),
                    pytrace=False)


@pytest.fixture
def filter_registry():
    """The filter registry, restored to its state before the test whatever the test adds."""
    from workbench.models import filters

    saved = dict(filters._REGISTRY)
    yield filters
    filters._REGISTRY.clear()
    filters._REGISTRY.update(saved)


@pytest.fixture(scope="session")
def default_filter():
    """``name -> FilterSpec``: registered filters; ``kf2`` designed from the default scenario."""
    from workbench.analysis import designs
    from workbench.models.errormodels import noise_model
    from workbench.scenario import default_scenario

    noise = noise_model(default_scenario()).level1
    return lambda name: designs.level1_filter(name, noise)


def _tf_coefficients(sys) -> tuple[np.ndarray, np.ndarray]:
    import control

    if isinstance(sys, tuple):
        num, den = (np.trim_zeros(np.atleast_1d(np.asarray(c, float)), "f") for c in sys)
    else:
        tf = control.tf(sys)
        num = np.trim_zeros(np.asarray(tf.num[0][0], float), "f")
        den = np.trim_zeros(np.asarray(tf.den[0][0], float), "f")
    return num / den[0], den / den[0]


def assert_tf_close(a, b, rtol: float = 1e-9, atol: float = 0.0) -> None:
    """Assert two SISO transfer functions are equal coefficient-wise (monic denominators).

    ``a`` and ``b`` are python-control systems or ``(num, den)`` pairs (descending
    powers of p).  Leading zeros are dropped; both are scaled so that the
    denominator's leading coefficient is 1, so ``2/(2p+2)`` equals ``1/(p+1)``.
    """
    na, da = _tf_coefficients(a)
    nb, db = _tf_coefficients(b)
    assert da.shape == db.shape, f"denominator degrees differ: {da} vs {db}"
    np.testing.assert_allclose(da, db, rtol=rtol, atol=atol, err_msg="denominators differ")
    n = max(na.size, nb.size)
    na, nb = np.pad(na, (n - na.size, 0)), np.pad(nb, (n - nb.size, 0))
    np.testing.assert_allclose(na, nb, rtol=rtol, atol=atol, err_msg="numerators differ")


@pytest.fixture(scope="session")
def tf_close():
    """The :func:`assert_tf_close` helper as a fixture."""
    return assert_tf_close
