"""``workbench robustness``: designs at the scenario against scaled truths."""

from __future__ import annotations

import json
import math

import pytest

from workbench.analysis import robustness as rb
from workbench.scenario import load_scenario
from workbench.shell.cli import main


@pytest.fixture(scope="module")
def doc():
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["robustness", "--scenario", "white_gnss", "--factors", "0.3,1,3",
                     "--json"]) == 0
    return json.loads(buf.getvalue())


def test_layout_of_cli_md(doc):
    assert set(doc["level1"]) >= {"paper3", "astatic3", "aperiodic", "kf2"}
    assert set(doc["level2"]) >= {"kf_full", "kf_reduced_a", "kf_reduced_c", "kf_reduced_d",
                                  "kf_reduced_optimal", "mc"}
    row1 = doc["level1"]["paper3"]["accel_noise"][0]
    assert set(row1) == {"factor", "rms_angle_deg", "ratio_to_optimal"}
    row2 = doc["level2"]["mc"]["accel_error"][0]
    assert set(row2) == {"factor", "rms_x_m", "rms_v_mps", "ratio_to_optimal_x",
                         "ratio_to_optimal_v"}
    assert [r["factor"] for r in doc["level2"]["mc"]["gnss_pos_noise"]] == [0.3, 1.0, 3.0]
    # white scenario: no Gauss-Markov parameters to scale
    assert "gm_position_tau" not in doc["level2"]["kf_full"]


def test_the_kf_designed_for_the_truth_is_the_reference(doc):
    for par, rows in doc["level2"]["kf_full"].items():
        at1 = [r for r in rows if r["factor"] == 1.0][0]
        assert at1["ratio_to_optimal_x"] == pytest.approx(1.0, rel=1e-6), par
        assert at1["ratio_to_optimal_v"] == pytest.approx(1.0, rel=1e-6), par
    for est, pars in doc["level2"].items():
        for par, rows in pars.items():
            for r in rows:   # the reference is optimal for every truth
                assert r["ratio_to_optimal_x"] >= 1 - 1e-6, (est, par, r)
                assert r["ratio_to_optimal_v"] >= 1 - 1e-6, (est, par, r)
    for par, rows in doc["level1"]["kf2"].items():
        at1 = [r for r in rows if r["factor"] == 1.0][0]
        assert at1["ratio_to_optimal"] == pytest.approx(1.0, rel=1e-9), par


def test_verdict_rows_follow_from_the_numbers(doc):
    for lvl, keys in (("level1", ("ratio_to_optimal",)),
                      ("level2", ("ratio_to_optimal_x", "ratio_to_optimal_v"))):
        for est, v in doc["verdicts"][lvl].items():
            worst = max(r[k] for rows in doc[lvl][est].values() for r in rows for k in keys)
            assert v["worst_ratio"] == pytest.approx(worst)
            assert v["robust"] == (worst <= doc["robust_ratio"])


@pytest.mark.parametrize("bad", ["0", "-1", "nan", "inf", "0.1,abc", ""])
def test_bad_factor_exit_2_one_line(bad, capsys):
    assert main(["robustness", "--factors", bad, "--json"]) == 2
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert cap.out == "" and len(lines) == 1 and "--factors" in lines[0]


def test_figure_has_one_heat_map_per_level():
    r = rb.robustness(load_scenario("white_gnss"), (0.5, 2.0))
    fig = rb.figure(r)
    from matplotlib.collections import QuadMesh

    maps = [a for a in fig.axes if a.get_label() != "<colorbar>"
            and any(isinstance(c, QuadMesh) for c in a.collections)]
    assert len(maps) == 2 and not any(a.images for a in fig.axes)   # vector cells, no raster
    n_cells = [next(c for c in a.collections if isinstance(c, QuadMesh)).get_array().size
               for a in maps]
    assert n_cells[0] == len(r.level1) * len(next(iter(r.level1.values()))) * len(r.factors)


@pytest.fixture(scope="module")
def tuned_doc():
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        assert main(["robustness", "--factors", "0.1,1,10", "--tune", "--json"]) == 0
    return json.loads(buf.getvalue())


def test_tune_judges_each_design_at_its_tuned_time_constants(tuned_doc, doc):
    """``--tune``: every compensation filter at the T minimising its own error for the scenario
    (the T of ``compare --tune``, :func:`tuning.tune_filter_T`), the cascade at the time
    constants minimising J; the JSON says which design was judged, and the error at factor 1
    is that of the filter at the T named."""
    from workbench.analysis import tuning
    from workbench.analysis.covariance import estimator_from_tf
    from workbench.models import errormodels, filters

    assert doc["designed_at"] == "scenario" and tuned_doc["designed_at"] == "tuned"
    sc = load_scenario(None)
    noise = errormodels.noise_model(sc).level1
    assert set(doc["design"]["level1"].values()) == {load_scenario("white_gnss")["level1"]["T"]}
    for n, T in tuned_doc["design"]["level1"].items():
        T_tuned = tuning.tune_filter_T(n, noise).T
        assert T_tuned == pytest.approx(T, rel=1e-9), n
        at1 = [r for r in tuned_doc["level1"][n]["gyro_noise"] if r["factor"] == 1.0][0]
        rms = rb._l1_rms(estimator_from_tf(*filters.coefficients(n, T)), noise)
        assert at1["rms_angle_deg"] == pytest.approx(math.degrees(rms), rel=1e-9), n
    mc = tuned_doc["design"]["mc"]
    assert set(mc) == {"T", "T2", "T1"} and all(v > 0 for v in mc.values())
    # paper3 at its tuned T: bounded and within the robust ratio (gyro noise x10 the worst)
    v = tuned_doc["verdicts"]["level1"]["paper3"]
    worst = max(r["ratio_to_optimal"] for rows in tuned_doc["level1"]["paper3"].values()
                for r in rows)
    assert v["worst_ratio"] == pytest.approx(worst) and v["robust"] == (worst <= 2.0)
