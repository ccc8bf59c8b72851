"""CLI contract: keys of shared/CLI.md, exit codes, one clear line on bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from workbench.shell.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "workbench.shell.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_analyze_json_keys_and_values():
    r = run_cli("analyze", "--T", "0.5", "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["T"] == 0.5
    T = 0.5
    want = {  # (astatism, step, ramp, parabola, NEB Hz) derived by hand
        "aperiodic": (1, 0.0, T, None, 1 / (4 * T)),
        "paper3": (2, 0.0, 0.0, 3 * T**2, 3 / (8 * T)),
        "astatic3": (3, 0.0, 0.0, 0.0, 33 / (32 * T)),
        "butter2": (1, 0.0, math.sqrt(2) * T, None, math.sqrt(2) / (8 * T)),
    }
    for name, (order, s, rmp, par, neb) in want.items():
        f = doc["filters"][name]
        for key in ("num", "den", "astatism_order", "residual", "neb_hz",
                    "bandwidth_3db_hz", "peak_gain_db"):
            assert key in f, (name, key)
        assert f["astatism_order"] == order
        assert f["residual"]["step"] == pytest.approx(s, abs=1e-15)
        for k, v in (("ramp", rmp), ("parabola", par)):
            if v is None:
                assert f["residual"][k] is None
            else:
                assert f["residual"][k] == pytest.approx(v, rel=1e-12, abs=1e-15)
        assert f["neb_hz"] == pytest.approx(neb, rel=1e-10)
    assert doc["filters"]["paper3"]["num"] == [1.5, 1.0]
    assert doc["filters"]["paper3"]["den"] == [0.125, 0.75, 1.5, 1.0]


@pytest.mark.parametrize("value", ["0", "-2", "nan", "inf", "abc"])
def test_analyze_bad_T_exit_2_one_line(value):
    r = run_cli("analyze", "--T", value)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "T" in lines[0] and "Traceback" not in r.stderr


def test_unknown_command_is_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["no-such-command"])
    assert exc.value.code == 2


def test_readable_summary_shows_paper_claim_side_by_side(capsys):
    assert main(["analyze", "--T", "1"]) == 0
    out = capsys.readouterr().out
    assert "paper :" in out and "exact :" in out and "astatic3" in out
