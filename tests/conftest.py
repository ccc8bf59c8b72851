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


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")
