"""Scenario mapping: level-1 options from a loaded scenario's ``[level1]`` tables."""

from __future__ import annotations

import numpy as np

from workbench.analysis import designs
from workbench.models import errormodels
from workbench.simulation.level1.config import Level1Config

__all__ = ["config_from_scenario"]


def config_from_scenario(scenario: dict, **overrides) -> Level1Config:
    """Level-1 options from a loaded scenario (``[level1]``, ``[level1.calibration]``,
    ``[level1.turns]``, ``[level1.gate]``), with keyword overrides.

    ``[level1.turns]``: ``enabled``, ``yaw_rate_threshold_dps``, ``lowpass_s``
    (``turn_tau``), ``release_dps`` (``turn_release``), ``rollback_s``
    (``turn_rollback``); ``[level1.calibration]``: ``enabled``, ``tau``,
    ``holdoff_s`` (``calibration_holdoff``).
    ``[level1.gate]``: ``enabled``, ``accel_gate_mps2``, ``angle_gate_deg``,
    ``timeout_s``, ``gate_tau`` (s) (each optional; absent = off), ``gravity_mps2``.
    """
    l1 = scenario.get("level1", {})
    cal = l1.get("calibration", {})
    turns = l1.get("turns", {})
    gate = l1.get("gate", {})
    thr = None
    gkw = {}
    if turns.get("enabled", False):
        thr = float(np.deg2rad(turns["yaw_rate_threshold_dps"]))
        if "lowpass_s" in turns:
            gkw["turn_tau"] = float(turns["lowpass_s"])
        if "release_dps" in turns:
            gkw["turn_release"] = float(np.deg2rad(turns["release_dps"]))
        if "rollback_s" in turns:
            gkw["turn_rollback"] = float(turns["rollback_s"])
    if "holdoff_s" in cal:
        gkw["calibration_holdoff"] = float(cal["holdoff_s"])
    if gate.get("enabled", False):
        if "accel_gate_mps2" in gate:
            gkw["accel_gate"] = float(gate["accel_gate_mps2"])
        if "angle_gate_deg" in gate:
            gkw["angle_gate"] = float(np.deg2rad(gate["angle_gate_deg"]))
        if "timeout_s" in gate:
            gkw["gate_timeout"] = float(gate["timeout_s"])
        if "gate_tau" in gate:
            gkw["gate_tau"] = float(gate["gate_tau"])
        if "gravity_mps2" in gate:
            gkw["gravity"] = float(gate["gravity_mps2"])
    filt = l1.get("filter", "paper3")
    if filt in designs.designed_names():
        filt = designs.level1_filter(filt, errormodels.noise_model(scenario).level1)
    kw = dict(filter=filt, T=float(l1.get("T", 1.0)),
              gv_correction=bool(l1.get("gv_correction", True)),
              calibration=bool(cal.get("enabled", False)),
              calibration_tau=float(cal.get("tau", 20.0)), turn_threshold=thr, **gkw)
    kw.update(overrides)
    return Level1Config(**kw).validated()
