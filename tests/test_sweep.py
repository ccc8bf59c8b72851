"""Parameter sweeps: grid, seeds, scenario overrides; same numbers locally, on 2 processes
and on a Dask LocalCluster."""

from __future__ import annotations

import json

import numpy as np
import pytest

from workbench.tools import sweep
from workbench.scenario import flatten, load_scenario
from workbench.shell.cli import main

SHORT = """
[imu]
rate_hz = 100.0
[flight]
segments = [
  { label = "ground", duration_s = 5.0, speed_mps = 0.0, turbulence = false },
  { label = "takeoff", duration_s = 10.0, speed_mps = 20.0, transition_s = 10.0 },
  { label = "cruise-stationary", duration_s = 100.0, stationary = true },
  { label = "turn", duration_s = 15.0, bank_deg = 20.0, transition_s = 3.0 },
  { label = "roll-out", duration_s = 15.0, bank_deg = 0.0, transition_s = 3.0 },
]
[flight.turbulence]
components = 4
[gnss]
gm_position_sigma_m = 0.0     # white GNSS errors: the sweep varies their sigma
"""


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    p = tmp_path_factory.mktemp("sweep") / "short.toml"
    p.write_text(SHORT)
    return str(p)


def _spec(scenario, **kw):
    base = dict(grid={"level1.T": [0.5, 1.0], "gnss.position_sigma_m": [1.0, 2.5]}, runs=2,
                seed=3, scenario=scenario, outage_s=20.0, seed_mode="per_point")
    base.update(kw)
    return sweep.SweepSpec(**base).validated()


@pytest.fixture(scope="module")
def local_result(short_scenario):
    return sweep.run_sweep(_spec(short_scenario), workers=1)


def test_grid_is_the_cartesian_product_first_parameter_slowest():
    pts = sweep.grid_points({"a": [1, 2], "b": [10, 20, 30]})
    assert pts == [{"a": 1, "b": 10}, {"a": 1, "b": 20}, {"a": 1, "b": 30},
                   {"a": 2, "b": 10}, {"a": 2, "b": 20}, {"a": 2, "b": 30}]


def test_sensor_grade_scales_every_imu_error_figure_and_nothing_else():
    base = load_scenario()
    sc = sweep.point_scenario(base, {"sensor_grade": 0.3, "level1.T": 2.0})
    f0, f1 = flatten(base), flatten(sc)
    for k in sweep.SENSOR_ERROR_KEYS:
        assert f1[k] == pytest.approx(0.3 * f0[k], rel=1e-15)
    assert f1["level1.T"] == 2.0
    changed = {k for k in f0 if f0[k] != f1[k]}
    assert changed == set(sweep.SENSOR_ERROR_KEYS) | {"level1.T"}
    assert flatten(base) == f0                      # base untouched
    assert sweep.SweepSpec(grid={"sensor_grade": ["tactical"]}).validated().grid == \
        {"sensor_grade": (sweep.GRADES["tactical"],)}


def test_bad_specs_are_rejected_with_the_field_named():
    with pytest.raises(ValueError, match="level1.T"):
        sweep.SweepSpec(grid={"level1.TT": [1.0]}).validated()
    with pytest.raises(ValueError, match="empty"):
        sweep.SweepSpec(grid={}).validated()
    with pytest.raises(ValueError, match="repeats"):
        sweep.SweepSpec(grid={"level1.T": [1.0, 1.0]}).validated()
    with pytest.raises(ValueError, match="runs"):
        sweep.SweepSpec(grid={"level1.T": [1.0]}, runs=0).validated()
    with pytest.raises(ValueError, match="sensor_grade"):
        sweep.SweepSpec(grid={"sensor_grade": ["militray"]}).validated()


def test_point_seed_depends_on_the_values_only():
    p = {"level1.T": 1.0, "sensor_grade": 0.3}
    assert sweep.point_seed(5, p, "common") == 5
    s = sweep.point_seed(5, p, "per_point")
    assert s == sweep.point_seed(5, dict(reversed(list(p.items()))), "per_point")
    assert s != sweep.point_seed(6, p, "per_point")
    assert s != sweep.point_seed(5, {**p, "level1.T": 2.0}, "per_point")
    assert 0 <= s < 2**63


def test_result_table_and_its_values(local_result):
    r = local_result
    assert [row["point"] for row in r["rows"]] == sweep.grid_points(r["grid"])
    assert len({row["seed"] for row in r["rows"]}) == 4            # per_point seeds differ
    csv = sweep.to_csv(r).splitlines()
    assert len(csv) == 5 and csv[0].startswith("level1.T,gnss.position_sigma_m,seed,")
    for row in r["rows"]:
        m = row["metrics"]
        assert m["level1.paper3.rms_roll_deg"] > 0 and np.isfinite(m["level1.paper3.rms_roll_deg"])
        assert m["level2.mc.rms_x_m"] > 0
    # with fixed time constants, the cascade's position error grows with the GNSS position
    # noise (it passes F1(p) Z1)
    by = {(row["point"]["level1.T"], row["point"]["gnss.position_sigma_m"]): row["metrics"]
          for row in r["rows"]}
    for T in (0.5, 1.0):
        assert by[(T, 2.5)]["level2.mc.rms_x_m"] > 1.5 * by[(T, 1.0)]["level2.mc.rms_x_m"]
    fig = sweep.heatmap(r, "level2.kf_full.rms_x_m")
    assert len(fig.axes) == 2                                   # one panel + colour bar


def test_two_local_processes_give_byte_identical_json(short_scenario, local_result):
    r2 = sweep.run_sweep(_spec(short_scenario), workers=2)
    assert sweep.to_json(r2).encode() == sweep.to_json(local_result).encode()


def test_dask_local_cluster_gives_the_local_numbers(short_scenario, local_result):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        rd = sweep.run_sweep(_spec(short_scenario), scheduler=cluster.scheduler_address)
    assert rd["rows"] == local_result["rows"]
    assert sweep.to_json(rd) == sweep.to_json(local_result)


def test_cli_writes_csv_json_and_heatmap(short_scenario, tmp_path, capsys):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'runs = 1\nseed = 2\nlevels = ["level1"]\nscenario = "{short_scenario}"\n'
                    '[grid]\nsensor_grade = ["consumer", "industrial"]\n')
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--workers", "1", "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert sorted(p.name for p in out.iterdir()) == ["sweep.csv", "sweep.json",
                                                     "sweep_heatmap.svg"]
    saved = json.loads((out / "sweep.json").read_text())
    assert saved["rows"] == doc["rows"] and len(saved["rows"]) == 2
    assert (out / "sweep_heatmap.svg").read_bytes().startswith(b"<?xml")
    # the better grade has the smaller GV error (same noise realisation, scaled)
    gv = [row["metrics"]["level1.gv.rms_roll_deg"] for row in saved["rows"]]
    assert gv[1] < gv[0]


def test_cli_bad_input_exits_2(tmp_path, capsys):
    assert main(["sweep", "--set", "level1.T", "--out", str(tmp_path / "x")]) == 2
    assert "KEY=V1,V2" in capsys.readouterr().err
    assert main(["sweep", "--set", "level1.Tx=1,2", "--out", str(tmp_path / "x")]) == 2
    assert "did you mean" in capsys.readouterr().err
