"""The report's "Your sensor" section: only for an identified scenario, with its figure and card."""

from __future__ import annotations

import pytest

from workbench.data import read_recording
from workbench.evaluation.identify import identify
from workbench.shell.report.build import ReportOptions
from workbench.shell.report.content import Figure, Table
from workbench.shell.report.sections_sensor import TITLE, section_sensor


def test_no_section_for_a_datasheet_scenario():
    assert section_sensor(ReportOptions(), lambda m: None) == (None, [])


def test_section_for_an_identified_scenario(data_dir, tmp_path):
    res = identify(read_recording(data_dir / "px4" / "sample.ulg"))
    path = tmp_path / "px4.toml"
    path.write_text(res.scenario_toml())
    sec, findings = section_sensor(ReportOptions(scenario=str(path)), lambda m: None)
    assert sec.title == TITLE and findings == []
    figs = [b for b in sec.blocks if isinstance(b, Figure)]
    tabs = [b for b in sec.blocks if isinstance(b, Table)]
    assert len(figs) == 1 and figs[0].svg.startswith(b"<?xml")
    ident = {r[0]: r[1:] for r in tabs[0].rows}
    z = res.to_dict()["gyro"]["noise_density_dps_rthz"][2]
    assert float(ident["gyro.noise_density_dps_rthz"][2]) == pytest.approx(z, rel=1e-3)
    card = tabs[1]
    assert {r[0] for r in card.rows} == {"aperiodic", "paper3", "astatic3", "butter2"}
    assert "250 Hz" in card.head[-1]          # discrete filters at the sensor's own rate
