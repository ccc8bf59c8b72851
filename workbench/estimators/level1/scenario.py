"""Scenario mapping: level-1 options from a loaded scenario's ``[level1]`` tables."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from workbench.analysis import designs
from workbench.models import errormodels
from workbench.estimators.level1.config import Level1Config
from workbench.scenario import Scenario, as_scenario

__all__ = ["config_from_scenario"]


def _rad(deg) -> float:
    return float(np.deg2rad(deg))


#: Optional scenario keys -> (Level1Config field, conversion to SI).
_TURN_KEYS = {"lowpass_s": ("turn_tau", float), "release_dps": ("turn_release", _rad),
              "rollback_s": ("turn_rollback", float)}
_GATE_KEYS = {"accel_gate_mps2": ("accel_gate", float), "angle_gate_deg": ("angle_gate", _rad),
              "timeout_s": ("gate_timeout", float), "gate_tau": ("gate_tau", float),
              "gravity_mps2": ("gravity", float)}


def _optional(table: Mapping, keys: dict) -> dict:
    """The fields of ``keys`` present in the scenario ``table``, converted to SI."""
    return {field: conv(table[k]) for k, (field, conv) in keys.items() if k in table}


def config_from_scenario(scenario: Scenario | Mapping, **overrides) -> Level1Config:
    """Level-1 options from a loaded scenario (``[level1]``, ``[level1.calibration]``,
    ``[level1.turns]``, ``[level1.gate]``), with keyword overrides.

    ``[level1.turns]``: ``enabled``, ``yaw_rate_threshold_dps``, ``lowpass_s``
    (``turn_tau``), ``release_dps`` (``turn_release``), ``rollback_s``
    (``turn_rollback``); ``[level1.calibration]``: ``enabled``, ``tau``,
    ``holdoff_s`` (``calibration_holdoff``).
    ``[level1.gate]``: ``enabled``, ``accel_gate_mps2``, ``angle_gate_deg``,
    ``timeout_s``, ``gate_tau`` (s) (each optional; absent = off), ``gravity_mps2``.
    ``level1.filter`` and ``level1.gv_correction`` are read where a scenario has them
    (the shipped schema has neither: ``paper3`` with the GV correction).
    A dict is validated by :func:`workbench.scenario.as_scenario`.
    """
    scenario = as_scenario(scenario)
    l1 = scenario.level1
    cal, turns, gate = l1.calibration, l1.turns, l1.gate
    thr = None
    gkw = {}
    if turns.enabled:
        thr = float(np.deg2rad(turns.yaw_rate_threshold_dps))
        gkw.update(_optional(turns, _TURN_KEYS))
    gkw.update(_optional(cal, {"holdoff_s": ("calibration_holdoff", float)}))
    if gate.enabled:
        gkw.update(_optional(gate, _GATE_KEYS))
    filt = l1.get("filter", "paper3")
    if filt in designs.designed_names():
        filt = designs.level1_filter(filt, errormodels.noise_model(scenario).level1)
    kw = dict(filter=filt, T=float(l1.T),
              gv_correction=bool(l1.get("gv_correction", True)),
              calibration=bool(cal.enabled),
              calibration_tau=float(cal.tau), turn_threshold=thr, **gkw)
    kw.update(overrides)
    return Level1Config(**kw).validated()
