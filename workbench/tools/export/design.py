"""Parameter records of the estimators the C exporter writes.

A record holds everything the generated code needs and nothing else: the
discrete coefficients (computed here exactly as the Python engines compute
them), the sample period and the provenance.  The exporter never reads a
scenario itself; :func:`inertial_design` and :func:`level2_designs` turn a
loaded scenario into records, and any other record (another estimator
configuration, another rate) can be exported the same way.

Level 1 — the any-orientation estimators of
:mod:`workbench.estimators.level1.inertial` (:data:`LEVEL1_ESTIMATORS`):

* ``paper3_inertial_cal``: :func:`~workbench.estimators.level1.inertial.estimate_inertial_scheme`
  with the scenario's ``F``, ``T``, calibration time constant (``[level1.calibration]``),
  turn disconnection (``[level1.turns]``: ``yaw_rate_threshold_dps``, ``lowpass_s``,
  ``release_dps``) and acceleration gate (``[level1.gate]``: ``accel_gate_mps2``,
  ``angle_gate_deg``, ``timeout_s``, ``gate_tau``, ``gravity_mps2``; exported only when
  the scenario enables it).  The body-frame engine's roll-in rollback
  (``rollback_s``) and calibration hold-off (``holdoff_s``) are not part of this
  engine and are not exported; the record says so (:attr:`InertialDesign.notes`);
* ``paper3_inertial``: the plain formula
  (:func:`~workbench.estimators.level1.inertial.estimate_inertial`), i.e. the same
  recursion with no calibration and no disconnection.

Level 2 — one horizontal channel at the GNSS rate: the compensation cascade
``mc`` at the scenario's ``T_accel``, ``T_velocity``, ``T_position`` and the
steady-state Kalman filter ``kf_full`` of ``ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ``
(two-sided intensities: ``S_a`` from ``level2.accel_error_psd``;
``R_x = σ_x²/f``, ``R_v = σ_v²/f`` from the GNSS one-sigma errors at the GNSS
rate ``f``), both Tustin-discretised by
:func:`workbench.models.level2.discretize` (``x[k+1] = Φ x[k] + Γ(z[k] + z[k+1])``,
coasting ``x[k+1] = Φ_c x[k]``).
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from workbench.core.validate import choice, positive
from workbench.core.constants import G0
from workbench.scenario import Scenario, as_scenario

__all__ = ["InertialDesign", "Level2Design", "Provenance", "LEVEL1_ESTIMATORS",
           "scenario_provenance", "inertial_design", "design_from_config", "level2_designs"]

#: Any-orientation level-1 forms the exporter supports (replay names).
LEVEL1_ESTIMATORS = ("paper3_inertial_cal", "paper3_inertial")


@dataclass(frozen=True)
class Provenance:
    """Where a design came from: scenario path and SHA-256, workbench version."""

    scenario_path: str
    scenario_sha256: str
    version: str


@dataclass(frozen=True)
class InertialDesign:
    """The gyro-propagated-frame level-1 estimator, ready for code generation.

    Attributes
    ----------
    name : str
        Estimator name (one of :data:`LEVEL1_ESTIMATORS` for the scenario designs).
    filter : str
        Registered compensation filter ``F(p)``.
    T : float
        Its time constant (s).
    rate_hz : float
        IMU sample rate the code runs at (Hz); ``dt = 1/rate_hz``.
    sos : ndarray, shape (n_sections, 6)
        Tustin image of ``F(p)`` at ``dt``
        (:func:`workbench.models.discretize.compensation_sos`), DF2T form.
    calibration_tau : float or None
        In-flight calibration time constant ``τ`` (s); None: off.
    calibration_gain : float
        ``κ = 1 − exp(−dt/τ)`` (0 when off), as the engine computes it.
    turn_threshold : float or None
        Disconnection threshold on the (low-passed) calibrated rate about the estimated
        vertical (rad/s); None: never disconnected.
    turn_tau : float or None
        Low-pass time constant of that rate (s); None: raw rate.
    turn_release : float or None
        Rate at or below which a turn ends (rad/s, hysteresis); None: the threshold.
    accel_gate, angle_gate, gate_timeout, gate_tau : float or None
        Acceleration gate (m/s², rad, s, s; as ``estimate_inertial_scheme``); None: off.
    gravity : float
        ``g`` of the magnitude gate (m/s²).
    params : SchemeParameters
        The engine's kernel record at ``dt``
        (:func:`workbench.estimators.level1.inertial.scheme_parameters`): the discrete
        coefficients the C is written from.
    notes : tuple of str
        Lines for the generated comment: where the configuration came from and what
        of it is not exported.
    provenance : Provenance
    """

    name: str
    filter: str
    T: float
    rate_hz: float
    sos: np.ndarray
    calibration_tau: float | None
    calibration_gain: float
    turn_threshold: float | None
    provenance: Provenance = field(compare=False)
    turn_tau: float | None = None
    turn_release: float | None = None
    accel_gate: float | None = None
    angle_gate: float | None = None
    gate_timeout: float | None = None
    gate_tau: float | None = None
    gravity: float = G0
    notes: tuple[str, ...] = field(default=(), compare=False)

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return 1.0 / self.rate_hz

    @property
    def scheme(self):
        """The engine's settings record of this design
        (:class:`~workbench.estimators.level1.inertial.SchemeSettings`)."""
        from workbench.estimators.level1.inertial import SchemeSettings

        return SchemeSettings(**{f.name: getattr(self, f.name) for f in fields(SchemeSettings)})

    def engine_kwargs(self) -> dict:
        """Keyword arguments of ``estimate_inertial_scheme`` that reproduce this design."""
        return {"filter": self.filter, "T": self.T, "scheme": self.scheme,
                "gravity": self.gravity}

    @property
    def params(self):
        """The engine's kernel record at ``dt`` (:class:`SchemeParameters`)."""
        return self.scheme.parameters(self.dt, self.gravity)

    @property
    def gated(self) -> bool:
        """True when an acceleration gate test is exported."""
        return self.accel_gate is not None or self.angle_gate is not None


@dataclass(frozen=True)
class Level2Design:
    """A discretised level-2 estimator of one horizontal channel.

    Attributes
    ----------
    name : str
        ``mc`` (cascade) or ``kf_full``.
    rate_hz : float
        GNSS rate (Hz).
    Phi, Gamma, Phi_coast, output : ndarray
        Of :class:`workbench.models.level2.DiscreteLevel2` (shapes (n, n), (n, 2),
        (n, n), (3, n)).
    description : str
        One line: the continuous design (time constants or noise intensities).
    provenance : Provenance
    """

    name: str
    rate_hz: float
    Phi: np.ndarray
    Gamma: np.ndarray
    Phi_coast: np.ndarray
    output: np.ndarray
    description: str
    provenance: Provenance = field(compare=False)

    def discrete(self):
        """The :class:`~workbench.models.level2.DiscreteLevel2` to run in Python."""
        from workbench.models.level2 import DiscreteLevel2
        return DiscreteLevel2(self.name, 1.0 / self.rate_hz, self.Phi, self.Gamma,
                              self.Phi_coast, self.output)


def scenario_provenance(scenario: Scenario, path: str | Path | None) -> Provenance:
    """Provenance of a loaded scenario.

    The hash is the SHA-256 of the loaded scenario (default overlaid by the user's
    file) as canonical JSON (sorted keys), so it identifies the values that were
    designed for, not the file's formatting.
    """
    from workbench import __version__
    text = json.dumps(scenario.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
    where = "(default scenario)" if path is None else str(Path(path).resolve())
    return Provenance(where, hashlib.sha256(text.encode()).hexdigest(), __version__)


def _rate(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return v


def inertial_design(scenario: Scenario | Mapping, estimator: str = "paper3_inertial_cal",
                    rate_hz: float | None = None, path: str | Path | None = None,
                    ) -> InertialDesign:
    """The level-1 any-orientation estimator designed for a scenario.

    Parameters
    ----------
    scenario : Scenario or dict
        A loaded scenario (:func:`workbench.scenario.load_scenario`; a dict is validated
        by :func:`workbench.scenario.as_scenario`); its ``[level1]``
        tables give the configuration (:func:`workbench.estimators.level1.config_from_scenario`).
    estimator : str
        One of :data:`LEVEL1_ESTIMATORS`.
    rate_hz : float, optional
        Export rate (Hz); default the scenario's ``imu.rate_hz``.
    path : str or Path, optional
        The scenario file (provenance only).
    """
    from workbench.estimators.level1 import config_from_scenario

    scenario = as_scenario(scenario)
    rate = _rate("rate_hz", scenario.imu.rate_hz if rate_hz is None else rate_hz)
    return design_from_config(config_from_scenario(scenario), estimator, rate,
                              scenario_provenance(scenario, path),
                              notes=_scenario_notes(scenario, estimator))


def _scenario_notes(scenario: Scenario, estimator: str) -> tuple[str, ...]:
    """What of the scenario's [level1.turns], [level1.gate], [level1.calibration] is exported."""
    l1 = scenario.level1
    turns, gate, cal = l1.turns, l1.gate, l1.calibration
    if estimator != "paper3_inertial_cal":
        return ("plain formula: no calibration, no turn disconnection, no gate "
                "(whatever the scenario sets)",)
    on = lambda t: "enabled" if t.enabled else "disabled"  # noqa: E731
    notes = [f"scenario [level1.turns] {on(turns)}, [level1.gate] {on(gate)}"
             + ("" if gate.enabled else
                " (gate not exported; enable it in the scenario to export it)")]
    left = []
    if turns.enabled and turns.rollback_s:
        left.append(f"[level1.turns] rollback_s = {turns.rollback_s!r}")
    if cal.enabled and cal.holdoff_s:
        left.append(f"[level1.calibration] holdoff_s = {cal.holdoff_s!r}")
    if left:
        notes.append("not exported (body-frame engine only, not in estimate_inertial_scheme): "
                     + ", ".join(left))
    return tuple(notes)


def design_from_config(config, estimator: str, rate_hz: float,
                       provenance: Provenance, notes: tuple[str, ...] = ()) -> InertialDesign:
    """The any-orientation form ``estimator`` of a level-1 configuration at ``rate_hz``.

    Parameters
    ----------
    config : workbench.estimators.level1.Level1Config
        ``filter``, ``T``, ``calibration``/``calibration_tau``, ``turn_threshold``,
        ``turn_tau``, ``turn_release``, ``accel_gate``, ``angle_gate``, ``gate_timeout``,
        ``gate_tau`` and ``gravity`` are used (what the engine takes; ``paper3_inertial``
        uses only ``filter`` and ``T``).
    estimator : str
        One of :data:`LEVEL1_ESTIMATORS`.
    rate_hz : float
        Export rate (Hz).
    provenance : Provenance
    notes : tuple of str
        Lines for the generated comment (see :func:`inertial_design`).
    """
    from workbench.models import discretize

    choice("estimator", estimator, LEVEL1_ESTIMATORS)
    rate = _rate("rate_hz", rate_hz)
    cfg = config
    dt = 1.0 / rate
    with np.errstate(divide="ignore", invalid="ignore"):
        sos = np.ascontiguousarray(discretize.compensation_sos(cfg.filter, cfg.T, dt))
        dc = np.prod(np.sum(sos[:, :3], axis=1) / np.sum(sos[:, 3:], axis=1))
    if not (np.all(np.isfinite(sos)) and np.isfinite(dc) and abs(dc - 1.0) <= 1e-6):
        raise ValueError(f"rate_hz {rate!r} is too high for T = {cfg.T!r} s: the poles of the "
                         f"discrete F(p) round to z = 1 in double precision")
    scheme = estimator == "paper3_inertial_cal"
    tau = cfg.calibration_tau if scheme and cfg.calibration else None
    thr = cfg.turn_threshold if scheme else None
    kcal = 0.0 if tau is None else -math.expm1(-dt / positive("calibration_tau", tau))
    opt = lambda name: getattr(cfg, name) if scheme else None  # noqa: E731
    d = InertialDesign(estimator, cfg.filter, float(cfg.T), rate, sos, tau, kcal, thr,
                       provenance, turn_tau=opt("turn_tau") if thr is not None else None,
                       turn_release=opt("turn_release") if thr is not None else None,
                       accel_gate=opt("accel_gate"), angle_gate=opt("angle_gate"),
                       gate_timeout=opt("gate_timeout"), gate_tau=opt("gate_tau"),
                       gravity=float(cfg.gravity), notes=tuple(notes))
    _ = d.params                # checked by the engine's own function (ValueError)
    return d


def level2_designs(scenario: Scenario | Mapping, gnss_rate_hz: float | None = None,
                   path: str | Path | None = None) -> tuple[Level2Design, Level2Design]:
    """The cascade ``mc`` and the steady-state KF ``kf_full`` at the GNSS rate.

    Parameters
    ----------
    scenario : Scenario or dict
        A loaded scenario (a dict is validated by :func:`workbench.scenario.as_scenario`).
    gnss_rate_hz : float, optional
        Default the scenario's ``gnss.rate_hz``.  The KF's ``R_x = σ_x²/f`` and
        ``R_v = σ_v²/f`` use this rate.
    path : str or Path, optional
        The scenario file (provenance only).
    """
    from workbench.analysis import riccati
    from workbench.models import level2

    scenario = as_scenario(scenario)
    f = _rate("gnss_rate_hz", scenario.gnss.rate_hz if gnss_rate_hz is None
              else gnss_rate_hz)
    l2 = scenario.level2
    S_a = positive("level2.accel_error_psd", float(l2.accel_error_psd))
    R_x = positive("R_x", float(scenario.gnss.position_sigma_m) ** 2 / f)
    R_v = positive("R_v", float(scenario.gnss.velocity_sigma_mps) ** 2 / f)
    K = riccati.level2_kalman(S_a, R_x, R_v).K
    Ta, Tv, Tp = level2.CascadeSettings.from_scenario(scenario).as_tuple()
    prov = scenario_provenance(scenario, path)
    out = []
    for est, text in (
            (level2.cascade_estimator(Ta, Tv, Tp, name="mc"),
             f"cascade: F = paper3 (T_accel = {Ta!r} s), F2 = butter2 (T_velocity = {Tv!r} s), "
             f"F1 = butter2 (T_position = {Tp!r} s)"),
            (level2.kalman_estimator(K, "kf_full"),
             f"steady-state KF: S_a = {S_a!r} m^2/s^5, R_x = {R_x!r} m^2 s, R_v = {R_v!r} m^2/s")):
        d = level2.discretize(est, 1.0 / f)
        out.append(Level2Design(est.name, f, d.Phi, d.Gamma, d.Phi_coast, d.output, text, prov))
    return out[0], out[1]
