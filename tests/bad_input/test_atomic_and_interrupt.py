"""Nothing lost, nothing half-written.

* ``report`` and ``replay --export`` render everything in memory and write it
  with :func:`workbench.shell.report.write.write_atomic` (temporary file beside
  the target, fsync, ``os.replace``): a failure while rendering or writing
  leaves the previous files byte-identical and no ``.*.tmp`` behind.
* An ``--out``/``--export`` path that cannot be created (under a regular file:
  the tests run as root, so permission bits would not stop a write) is exit 2
  with one line naming the folder.
* SIGINT during a Monte Carlo or during a report (whose real-recordings section
  runs in a worker process) is exit 130, one line saying it was interrupted and
  nothing was written, no traceback, the previous ``report.html`` untouched, no
  process left running — whether the signal reaches only the main process
  (``kill -INT pid``) or the whole process group (Ctrl-C in a terminal).

The in-process report runs patch ``SECTION_BUILDERS`` to the level-1 filter
section (~2 s) and run nothing in a worker.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import _synth as S
from workbench.shell import cli
from workbench.shell.cli import main

FAST = ("workbench.shell.report.build:_section_level1_filters",)
OLD_HTML, OLD_PDF = b"<html>previous report</html>\n", b"%PDF-previous\n"


@pytest.fixture
def fast_report(monkeypatch):
    import workbench.shell.report.build as b
    monkeypatch.setattr(b, "SECTION_BUILDERS", FAST)
    for name in ("PARALLEL_BUILDERS", "SPLIT_BUILDERS"):  # whichever this build.py has
        monkeypatch.setattr(b, name, (), raising=False)


def _previous(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    (d / "report.html").write_bytes(OLD_HTML)
    (d / "report.pdf").write_bytes(OLD_PDF)
    return d


def _assert_untouched(d: Path, names=("report.html", "report.pdf")):
    assert (d / "report.html").read_bytes() == OLD_HTML
    if "report.pdf" in names:
        assert (d / "report.pdf").read_bytes() == OLD_PDF
    assert sorted(p.name for p in d.iterdir()) == sorted(names), list(d.iterdir())
    assert not list(d.glob(".*.tmp"))


def _one_line(err: str) -> str:
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _report_lines(err: str) -> list[str]:
    """stderr without the report's progress lines."""
    return [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("[report")]


# ------------------------------------------------------------------ atomic writes, in-process
def test_successful_report_replaces_the_previous_files(tmp_path, capsys, fast_report):
    """Positive control: the fast report does write, atomically, both files."""
    d = _previous(tmp_path / "r")
    assert main(["report", "--out", str(d), "--runs", "1"]) == 0
    assert (d / "report.html").read_bytes().lstrip().lower().startswith(b"<!doctype html")
    assert (d / "report.pdf").read_bytes().startswith(b"%PDF-")
    assert sorted(p.name for p in d.iterdir()) == ["report.html", "report.pdf"]
    assert capsys.readouterr().out.split() == [str(d / "report.html"), str(d / "report.pdf")]


def test_pdf_render_failure_leaves_previous_report_intact(tmp_path, capsys, monkeypatch,
                                                          fast_report):
    import workbench.shell.report.pdf as pdf

    def boom(doc):
        raise RuntimeError("simulated PDF failure")
    monkeypatch.setattr(pdf, "render_pdf", boom)
    d = _previous(tmp_path / "r")
    assert main(["report", "--out", str(d), "--runs", "1"]) == 1
    cap = capsys.readouterr()
    assert cap.out == ""
    assert "simulated PDF failure" in _one_line("\n".join(_report_lines(cap.err)))
    # the HTML had been rendered already, but nothing is written before every part is ready
    _assert_untouched(d)


def test_failure_while_writing_leaves_previous_files_and_no_temp(tmp_path, capsys, monkeypatch,
                                                                 fast_report):
    """The second temporary file's fsync fails: the first temp is removed, no rename done."""
    import workbench.shell.report.write as w

    calls = []
    real = os.fsync

    def flaky(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(28, "No space left on device")
        return real(fd)
    monkeypatch.setattr(w.os, "fsync", flaky)
    d = _previous(tmp_path / "r")
    assert main(["report", "--out", str(d), "--runs", "1"]) != 0
    assert len(calls) == 2
    assert "No space left" in _one_line("\n".join(_report_lines(capsys.readouterr().err)))
    _assert_untouched(d)


def test_unwritable_report_folder_is_one_clear_line(tmp_path, capsys, fast_report):
    f = tmp_path / "afile"
    f.write_text("x")
    out = f / "reports"
    assert main(["report", "--out", str(out), "--runs", "1"]) == 2
    line = _one_line("\n".join(_report_lines(capsys.readouterr().err)))
    assert "error" in line and str(f) in line
    assert f.read_text() == "x"


@pytest.fixture(scope="module")
def static_csv(tmp_path_factory):
    t, g, a, d = S.static_recording(duration_s=10.0, noise=0.01)
    return S.write_csv(tmp_path_factory.mktemp("rec") / "static.csv", t, g, a, down=d)


def _replay_export(csv, target):
    return main(["replay", str(csv), "--peers", "none", "--no-level2", "--estimator", "paper3",
                 "--export", str(target), "--json"])


def test_replay_export_written_atomically(tmp_path, capsys, monkeypatch, static_csv):
    import workbench.shell.report.write as w

    target = tmp_path / "out.csv"
    target.write_bytes(b"previous export\n")

    def fail(fd):
        raise OSError(5, "Input/output error")
    monkeypatch.setattr(w.os, "fsync", fail)
    assert _replay_export(static_csv, target) != 0
    cap = capsys.readouterr()
    assert cap.out == "" and "Input/output error" in _one_line(cap.err)
    assert target.read_bytes() == b"previous export\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]
    # positive control: without the failure the export replaces the file completely
    monkeypatch.undo()
    assert _replay_export(static_csv, target) == 0
    capsys.readouterr()
    lines = target.read_text().splitlines()
    assert lines[0].startswith("time_s,down_x,down_y,down_z")
    assert len(lines) == 1 + 1000  # 10 s at 100 Hz, one row per IMU sample
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


def test_unwritable_export_path_is_one_clear_line(tmp_path, capsys, static_csv):
    f = tmp_path / "afile"
    f.write_text("x")
    assert _replay_export(static_csv, f / "out.csv") == 2
    cap = capsys.readouterr()
    line = _one_line(cap.err)
    assert cap.out == "" and "error" in line and str(f) in line


def test_ctrl_c_while_loading_the_commands_is_exit_130(monkeypatch, capsys):
    """Importing the command modules takes seconds; a Ctrl-C then is no traceback either."""
    def interrupted():
        raise KeyboardInterrupt
    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert main(["analyze"]) == 130
    assert "interrupted" in _one_line(capsys.readouterr().err)


def _interrupt_inside_compiled_code():
    """What CPython raises when SIGINT lands while a C/numba function is returning:
    ``SystemError: <function> returned a result with an exception set``, caused by
    the KeyboardInterrupt (the defect CI met once in the subprocess test below)."""
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as ki:
        raise SystemError("<function kernel> returned a result with an exception set") from ki


def test_caused_by_interrupt_follows_the_chain():
    from workbench.core.processes import caused_by_interrupt
    with pytest.raises(SystemError) as info:
        _interrupt_inside_compiled_code()
    assert caused_by_interrupt(info.value)
    assert caused_by_interrupt(KeyboardInterrupt())
    assert not caused_by_interrupt(ValueError("bad T"))
    a, b = RuntimeError("a"), RuntimeError("b")
    a.__context__, b.__context__ = b, a          # a cycle must not hang
    assert not caused_by_interrupt(a)


def test_ctrl_c_inside_compiled_code_is_exit_130_not_internal_error(monkeypatch, capsys):
    from workbench.shell.commands import analyze
    monkeypatch.setattr(analyze, "run", lambda args: _interrupt_inside_compiled_code())
    assert main(["analyze"]) == 130
    line = _one_line(capsys.readouterr().err)
    assert "interrupted" in line and "internal error" not in line


@pytest.mark.parametrize("reader, target, rel", [
    ("workbench.data.broad:read_broad", "h5py:File", "broad/02_undisturbed_slow_rotation_B.hdf5"),
    ("workbench.data.navego:read_navego", "scipy.io:loadmat", "navego/imu1.mat"),
    ("workbench.data.ulog:read_ulog", "pyulog:ULog", "px4/sample.ulg"),
], ids=["broad", "navego", "ulog"])
def test_readers_pass_ctrl_c_through_not_as_bad_input(monkeypatch, data_dir, reader,
                                                        target, rel):
    """A reader turns its library's exceptions into ValueError (exit 2), but a Ctrl-C
    inside h5py/scipy/pyulog must stay an interruption (exit 130)."""
    import importlib
    mod_name, attr = target.split(":")
    monkeypatch.setattr(importlib.import_module(mod_name), attr,
                        lambda *a, **k: _interrupt_inside_compiled_code())
    rmod, rfun = reader.split(":")
    read = getattr(importlib.import_module(rmod), rfun)
    with pytest.raises(KeyboardInterrupt):
        read(data_dir / rel)


# ------------------------------------------------------------------ SIGINT, subprocess
class _Child:
    """The console script in its own session, stderr collected by a thread."""

    def __init__(self, argv, cwd):
        self.p = subprocess.Popen(
            [sys.executable, "-m", "workbench.shell.cli", *argv], cwd=cwd,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
            # a test runner started in the background may ignore SIGINT, and Python then
            # installs no KeyboardInterrupt handler: restore the default in the child
            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.err: list[str] = []
        self.out: list[str] = []
        self._t = [threading.Thread(target=lambda s=s, b=b: b.extend(iter(s.readline, "")),
                                    daemon=True)
                   for s, b in ((self.p.stderr, self.err), (self.p.stdout, self.out))]
        for t in self._t:
            t.start()

    def wait_for(self, needle: str, timeout: float = 90.0) -> None:
        t0 = time.monotonic()
        while not any(needle in ln for ln in self.err):
            assert self.p.poll() is None, ("ended before", needle, self.err)
            assert time.monotonic() - t0 < timeout, ("no", needle, self.err)
            time.sleep(0.05)

    def interrupt(self, group: bool) -> float:
        if group:
            os.killpg(self.p.pid, signal.SIGINT)
        else:
            self.p.send_signal(signal.SIGINT)
        return time.monotonic()

    def finish(self, timeout: float = 60.0) -> tuple[int, str, str]:
        try:
            self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.p.pid, signal.SIGKILL)
            pytest.fail(f"no exit {timeout} s after SIGINT: {''.join(self.err)}")
        for t in self._t:
            t.join(5)
        return self.p.returncode, "".join(self.out), "".join(self.err)

    def live_processes(self) -> list[int]:
        """Processes of the child's session still running (zombies excluded)."""
        left = []
        for st in Path("/proc").glob("[0-9]*/stat"):
            try:
                f = st.read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(f[3]) == self.p.pid and f[0] != "Z":
                left.append(int(st.parent.name))
        return left


def _no_survivors(child: _Child) -> None:
    t0 = time.monotonic()
    while child.live_processes() and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    assert not child.live_processes(), child.live_processes()


def _assert_clean_interrupt(code, out, err, t_signal):
    assert code == 130, (code, err)
    assert out == ""
    assert "Traceback" not in err, err
    last = err.strip().splitlines()[-1]
    assert "interrupted" in last and "nothing was written" in last, err
    assert time.monotonic() - t_signal < 15.0, "took too long to stop"


def test_sigint_during_monte_carlo_exits_130_and_writes_nothing(tmp_path):
    c = _Child(["simulate", "level1", "--runs", "40", "--json"], tmp_path)
    c.wait_for("level1")          # the progress bar: the Monte Carlo has started
    time.sleep(1.0)
    t = c.interrupt(group=False)
    code, out, err = c.finish()
    _assert_clean_interrupt(code, out, err, t)
    assert " 40/40" not in err    # it was interrupted, not finished
    assert list(tmp_path.iterdir()) == []
    _no_survivors(c)


@pytest.mark.parametrize("group", [False, True], ids=["kill-pid", "ctrl-c-group"])
def test_sigint_during_report_leaves_previous_report_intact(tmp_path, group):
    d = tmp_path / "rep"
    d.mkdir()
    (d / "report.html").write_bytes(OLD_HTML)
    c = _Child(["report", "--out", str(d), "--runs", "2"], tmp_path)
    c.wait_for("[report")         # building: the recordings worker has been started
    time.sleep(3.0)
    t = c.interrupt(group)
    code, out, err = c.finish()
    _assert_clean_interrupt(code, out, err, t)
    _assert_untouched(d, names=("report.html",))
    _no_survivors(c)
