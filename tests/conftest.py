"""Shared fixtures: the real-recordings folder, figure clean-up, comparison helpers."""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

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
