"""The public facade: its doctests run, its names are the documented ones, filters of every kind."""

from __future__ import annotations

import doctest
import subprocess
import sys

import control
import pytest

import workbench.api as wb


def test_doctests_of_the_facade():
    res = doctest.testmod(wb, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.attempted >= 15 and res.failed == 0


def test_all_names_exist_and_are_documented():
    assert 12 <= len(wb.__all__) <= 19
    for name in wb.__all__:
        obj = getattr(wb, name)
        assert obj.__doc__ and obj.__doc__.strip(), name
        if callable(obj) and name != "FilterSpec":
            assert "Returns" in obj.__doc__ and "Examples" in obj.__doc__, name


def test_help_shows_the_facade():
    out = subprocess.run([sys.executable, "-c", "import workbench.api as wb; help(wb)"],
                         capture_output=True, text=True, check=True,
                         env={"PAGER": "cat", "PATH": "", "PYTHONPATH": ":".join(sys.path)}).stdout
    for name in ("analyse_filter", "compare", "riccati", "simulate", "replay", "report"):
        assert name in out


def test_a_name_a_spec_and_a_transfer_function_give_the_same_analysis(tf_close):
    T = 1.7
    by_name = wb.analyse_filter("paper3", T=T)
    spec = wb.filter_spec("paper3")
    tf = control.tf([3 * T, 1], [T**3, 3 * T**2, 3 * T, 1])
    for other in (wb.analyse_filter(spec, T=T), wb.analyse_filter(tf)):
        assert other.astatism_order == by_name.astatism_order == 2
        assert other.residual["parabola"] == pytest.approx(3 * T**2, rel=1e-12)
        assert other.frequency.neb_hz == pytest.approx(3 / (8 * T), rel=1e-9)
        tf_close(other.transfer_function(), by_name.transfer_function(), rtol=1e-12)
    # the analytic error and the tuning accept the TF too
    assert wb.angle_error(tf).rms == pytest.approx(wb.angle_error("paper3", T=T).rms, rel=1e-9)
    assert wb.tune(tf).T is None                       # a TF has no time constant to tune


def test_kf2_follows_the_scenario():
    sc0 = wb.load_scenario()
    sc = sc0.overlay({"imu": {"accel": {
        "noise_density_ug_rthz": sc0.imu.accel.noise_density_ug_rthz * 10}}})
    quiet, loud = wb.filter_spec("kf2"), wb.filter_spec("kf2", sc)
    k2q, k2l = quiet.build(1.0)[1][2], loud.build(1.0)[1][2]
    assert k2l == pytest.approx(k2q / 10, rel=1e-9)    # k2 = sqrt(S_b/S_av), S_av x 100


def test_results_have_tables_and_figures():
    res = wb.analyse_filters(T=1.0)
    assert list(res.table().index) == list(res.filters)
    fig = res.plot()
    assert len(fig.axes[0].lines) == len(res.filters)
    r = wb.riccati(1e-4, 1.25, 5e-4)
    assert r.table().shape == (3, 4)
    assert r.to_dict()["gain_reduced_stable"] is True


@pytest.mark.parametrize("bad", [3, 1.0, [1, 2]])
def test_bad_scenario_is_a_value_error(bad):
    with pytest.raises(ValueError, match="scenario"):
        wb.noise_model(bad)
