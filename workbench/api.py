"""The workbench's public interface: design, analyse, simulate and replay in a few calls.

Every function returns a result object in SI units (radians, metres, seconds)
with ``.to_dict()``, ``.table()`` (a pandas DataFrame) and, where a figure
belongs, ``.plot()`` (a matplotlib Figure, never shown).  Wherever a filter is
named, a registered name (``"paper3"``), a :class:`FilterSpec` or a
python-control ``TransferFunction`` is accepted; ``"kf2"``, the level-1
steady-state Kalman filter, is designed from the scenario in use at each call.
A scenario is ``None`` (the shipped default, read at the call), the path of a
TOML file overlaid on the default (or a shipped scenario's name), a
:class:`~workbench.scenario.Scenario` from :func:`load_scenario` (immutable; changed
copies by ``.overlay({...})``) or a full nested dict (validated into a Scenario).

Noise intensities are two-sided PSDs, ``E[w(t) w(τ)] = S δ(t − τ)``.

Examples
--------
>>> import control
>>> import workbench.api as wb
>>> wb.analyse_filter("paper3", T=1.0).astatism_order
2
>>> wb.analyse_filter(control.tf([1], [2.0, 1])).astatism_order
1

Functions
---------
Level 1 (compensation filters F(p)):
    filter_spec, analyse_filter, analyse_filters, angle_error, tune
Level 2 (INS error estimation):
    riccati, tune_cascade
Both levels:
    compare, simulate, replay, read_recording, report
Many flights:
    fleet
Scenario:
    load_scenario, noise_model
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from workbench.analysis import designs, level1_filters, level2, tuning
from workbench.analysis import compare as _compare
from workbench.analysis.compare import CompareResult
from workbench.analysis.covariance import AngleErrorRMS, level1_error_rms
from workbench.analysis.level1_filters import FilterAnalysis, FiltersAnalysis
from workbench.analysis.level2 import RiccatiResult
from workbench.analysis.tuning import CascadeTuning, FilterTuning
from workbench.models import errormodels
from workbench.models.errormodels import NoiseModel
from workbench.models.filters import FilterLike, FilterSpec
from workbench.scenario import Scenario, ScenarioLike, as_scenario
from workbench.simulation.results import MonteCarloResult

__all__ = [
    "FilterSpec",
    "load_scenario",
    "noise_model",
    "filter_spec",
    "analyse_filter",
    "analyse_filters",
    "angle_error",
    "tune",
    "riccati",
    "tune_cascade",
    "compare",
    "simulate",
    "read_recording",
    "replay",
    "report",
    "identify",
    "spectrum",
    "design_card",
    "fleet",
]

def load_scenario(path: str | Path | None = None) -> Scenario:
    """The scenario: the shipped default, overlaid with the TOML file ``path`` if given.

    Returns
    -------
    Scenario
        Validated and immutable; tables and keys as in ``workbench/scenario/default.toml``
        (units named in the keys), by attribute (``sc.level1.T``) or, read-only, by key
        (``sc["level1"]["T"]``).  ``sc.overlay({"level1": {"T": 2.0}})`` is a changed copy,
        ``sc.to_dict()`` a mutable plain dict, ``sc.to_toml()`` its TOML text.

    Examples
    --------
    >>> import workbench.api as wb
    >>> wb.load_scenario().level1.T > 0
    True
    >>> wb.load_scenario().overlay({"level1": {"T": 2.0}})["level1"]["T"]
    2.0
    """
    from workbench.scenario import load_scenario as _load

    return _load(path)


def _scenario(scenario: ScenarioLike) -> Scenario:
    return as_scenario(scenario)


def noise_model(scenario: ScenarioLike = None) -> NoiseModel:
    """SI noise intensities (two-sided PSDs) of a scenario.

    Returns
    -------
    NoiseModel
        ``level1``: ``S_g`` (rad²/s), ``S_b`` (rad²/s³), ``S_av`` (rad²·s), ...;
        ``level2``: ``S_a`` (m²/s⁵), ``R_x = σ_x²/f`` (m²·s), ``R_v = σ_v²/f`` (m²/s).

    Examples
    --------
    >>> import workbench.api as wb
    >>> n = wb.noise_model()
    >>> n.level2.R_x > 0 and n.level1.S_av > 0
    True
    """
    return errormodels.noise_model(_scenario(scenario))


def filter_spec(f: FilterLike, scenario: ScenarioLike = None) -> FilterSpec:
    """The :class:`FilterSpec` of a name, a spec or a ``control.TransferFunction``.

    ``"kf2"`` is designed from the scenario's level-1 noise.

    Returns
    -------
    FilterSpec
        For ``"kf2"``: ``F(p) = (k1 p + k2)/(p² + k1 p + k2)`` with ``k2 = √(S_b/S_av)``,
        ``k1 = √(S_g/S_av + 2 k2)`` from the Riccati solution of the level-1 model.

    Examples
    --------
    >>> import workbench.api as wb
    >>> spec = wb.filter_spec("kf2")
    >>> spec.parametric, len(spec.build(1.0)[1])
    (False, 3)
    """
    if isinstance(f, str) and f in designs.designed_names():
        return designs.level1_filter(f, noise_model(scenario).level1)
    return designs.level1_filter(f)


def analyse_filter(f: FilterLike, T: float = 1.0, scenario: ScenarioLike = None) -> FilterAnalysis:
    """Exact and frequency-domain analysis of one compensation filter F(p) at ``T``.

    Parameters
    ----------
    f : str, FilterSpec or control.TransferFunction
        The filter (``F(0) = 1``).
    T : float
        Time constant (s); ignored by fixed filters (``kf2``, a TF).
    scenario : None, path, Scenario or dict
        Used only to design ``kf2``.

    Returns
    -------
    FilterAnalysis
        Astatism order ``r``: the multiplicity of the root ``p = 0`` of
        ``D(p) − N(p)`` (``F = N/D``, exact arithmetic); residuals
        ``e∞ = lim_{p→0} (D − N)/(pᵏ D)`` for GV errors ``tᵏ/k!``; the
        noise-equivalent bandwidth ``∫₀^∞ |F(j2πf)|² df`` (Hz), the −3 dB
        bandwidth (Hz), the peak gain (dB) and the asymptotic slopes.

    Examples
    --------
    >>> import workbench.api as wb
    >>> a = wb.analyse_filter("paper3", T=2.0)
    >>> a.astatism_order, a.residual["parabola"]          # 3 T² for a GV error t²/2
    (2, 12.0)
    >>> round(a.frequency.neb_hz * 2.0, 6)                # 3/(8T)
    0.375
    """
    spec = filter_spec(f, scenario)
    return level1_filters.analyze_filter(spec, T)


def analyse_filters(T: float = 1.0, filters: Iterable[FilterLike] | None = None,
                    scenario: ScenarioLike = None) -> FiltersAnalysis:
    """:func:`analyse_filter` for several filters (default: every registered one and ``kf2``).

    Returns
    -------
    FiltersAnalysis
        Per filter the figures of :func:`analyse_filter`, and the check of the
        paper's claim that ``1 − F ≈ T³p³/(Tp+1)³`` for filter (1); ``.plot()``
        draws the Bode diagrams of F and 1 − F.

    Examples
    --------
    >>> import workbench.api as wb
    >>> res = wb.analyse_filters(T=1.0)
    >>> res.paper_claim["exact_astatism_order"], res["astatic3"].astatism_order
    (2, 3)
    """
    noise = noise_model(scenario).level1
    return level1_filters.analyze_filters(T, None if filters is None else list(filters), noise)


def angle_error(f: FilterLike, T: float | None = None, scenario: ScenarioLike = None,
                calibration_tau: float | None = None) -> AngleErrorRMS:
    """Analytic steady-state RMS angle error of the level-1 scheme with filter ``f``.

    Parameters
    ----------
    f : str, FilterSpec or control.TransferFunction
    T : float, optional
        Time constant (s); default the scenario's ``level1.T`` (ignored by fixed filters).
    scenario : None, path, Scenario or dict
    calibration_tau : float, optional
        In-flight calibration time constant (s).

    Returns
    -------
    AngleErrorRMS
        ``e = [1 − F(p)] ξ1 + F(p) n_a`` with ``ξ̇1 = b + n_g``: the error
        variance per independent source solves ``A X + X Aᵀ + B S Bᵀ = 0``
        (Lyapunov) for the stable part; ``rms`` and ``contrib`` in rad, None if
        unbounded.

    Examples
    --------
    >>> import workbench.api as wb
    >>> e = wb.angle_error("paper3", T=1.0)
    >>> import math
    >>> math.isclose(e.rms ** 2, sum(c ** 2 for c in e.contrib.values()), rel_tol=1e-12)
    True
    """
    sc = _scenario(scenario)
    spec = filter_spec(f, sc)
    if T is None and spec.parametric:
        T = float(sc.level1.T)
    return level1_error_rms(spec, T, errormodels.noise_model(sc).level1, calibration_tau)


def tune(f: FilterLike, scenario: ScenarioLike = None, bounds=tuning.T_BOUNDS) -> FilterTuning:
    """The time constant ``T`` minimising the level-1 RMS angle error of filter ``f``.

    Returns
    -------
    FilterTuning
        ``T* = argmin_T σ²(T)`` over ``bounds`` (s), ``σ`` the RMS of
        :func:`angle_error` (rad); ``T`` is None for fixed filters.

    Examples
    --------
    >>> import workbench.api as wb
    >>> t = wb.tune("paper3")
    >>> t.rms <= wb.angle_error("paper3", T=1.0).rms
    True
    """
    return tuning.tune_filter_T(filter_spec(f, scenario), noise_model(scenario).level1, bounds)


def riccati(S_a: float, R_x: float, R_v: float | None = None) -> RiccatiResult:
    """Steady-state Kalman filter of the level-2 error model, with the paper's reduced gains.

    Model ``ΔẊ = ΔV, ΔV̇ = Δa, Δȧ = ξ`` (``E[ξξ'] = S_a δ``), measurements
    ``Z1 = ΔX − ζx`` (``R_x``) and, if ``R_v`` is given, ``Z2 = ΔV − ζv`` (``R_v``).

    Parameters
    ----------
    S_a : float
        Acceleration-error drive intensity (m²/s⁵).
    R_x : float
        GNSS position noise intensity (m²·s), ``σ_x²/f``.
    R_v : float, optional
        GNSS velocity noise intensity (m²/s), ``σ_v²/f``.

    Returns
    -------
    RiccatiResult
        ``P`` solving ``A P + P Aᵀ − P Hᵀ R⁻¹ H P + G S_a Gᵀ = 0``, the gain
        ``K = P Hᵀ R⁻¹`` and the poles of ``A − K H``; with both measurements the
        reduced gains, variants (a) (entries of ``K``) and (b) (optimised).

    Examples
    --------
    >>> import workbench.api as wb
    >>> r = wb.riccati(S_a=1e-4, R_x=1.0)
    >>> w = (1e-4 / 1.0) ** (1 / 6)                     # closed form K = [2w, 2w², w³]
    >>> bool(abs(r.K[0, 0] - 2 * w) < 1e-9 and abs(r.K[2, 0] - w**3) < 1e-12)
    True
    """
    return level2.riccati_analysis(S_a, R_x, R_v)


def tune_cascade(scenario: ScenarioLike = None) -> CascadeTuning:
    """Time constants ``(T, T2, T1)`` of the level-2 compensation cascade minimising ``J``.

    Returns
    -------
    CascadeTuning
        ``argmin J``, ``J = σ_x²/P*_xx + σ_v²/P*_vv`` with ``P*`` of the full
        steady-state KF (``J ≥ 2``, equality for the KF).

    Examples
    --------
    >>> import workbench.api as wb
    >>> wb.tune_cascade().cost_J >= 2
    True
    """
    from workbench.models.level2 import CascadeSettings

    sc = _scenario(scenario)
    return tuning.tune_cascade(errormodels.noise_model(sc).level2,
                               start=CascadeSettings.from_scenario(sc).as_tuple())


def compare(scenario: ScenarioLike = None, tune: bool = False,
            filters: Iterable[FilterLike] | None = None) -> CompareResult:
    """Analytic steady-state error of every estimator of both levels on one scenario.

    Every estimator (``kf2`` and the level-2 Kalman filters included) is
    designed from the scenario's noise at this call.

    Parameters
    ----------
    scenario : None, path, Scenario or dict
    tune : bool
        Tune each estimator's time constants for its analytic error.
    filters : iterable, optional
        Level-1 filters (names, specs or TFs); default every registered one and ``kf2``.

    Returns
    -------
    CompareResult
        Level 1: ``σ²`` of ``[1 − F]ξ1 + F n_a`` per source (rad); level 2: the
        error covariance of each estimator against the truth model, from
        ``A_z X + X A_zᵀ + B_z S B_zᵀ = 0`` (m, m/s); the paper's claims as ratios.

    Examples
    --------
    >>> import workbench.api as wb
    >>> res = wb.compare()
    >>> res.level2["kf_full"].cost_J < res.level2["mc"].cost_J
    True
    """
    return _compare.compare_estimators(_scenario(scenario), tune=tune,
                                       level1=None if filters is None else list(filters))


def simulate(level: str = "level1", scenario: ScenarioLike = None, runs: int = 20, seed: int = 1,
             keep_traces: bool = False, **options) -> MonteCarloResult:
    """Seeded Monte Carlo of the flight, the sensors and the estimators of one level.

    Parameters
    ----------
    level : {"level1", "level2"}
    scenario : None, path, Scenario or dict
    runs : int
        Monte Carlo runs.
    seed : int
        Seed of every random process.
    keep_traces : bool
        Keep the time histories (needed by ``.plot()``).
    **options
        Passed to :func:`workbench.simulation.montecarlo.simulate_level1` /
        :func:`workbench.simulation.montecarlo_level2.simulate_level2`.

    Returns
    -------
    MonteCarloResult
        RMS errors (rad, m, m/s) over the runs and per run; the frequency-separation
        check compares them with the covariance analysis, ``σ² = C X Cᵀ``, within χ²
        bounds from the run count.

    Examples
    --------
    >>> import workbench.api as wb
    >>> sim = wb.simulate("level1", runs=2, seed=1)         # doctest: +SKIP
    >>> sim.rms_per_run("roll")                             # doctest: +SKIP
    >>> sim.table("separation")["rms_roll_rad"]             # doctest: +SKIP
    """
    from workbench.simulation import montecarlo, montecarlo_level2

    fns = {"level1": montecarlo.simulate_level1, "level2": montecarlo_level2.simulate_level2}
    if level not in fns:
        raise ValueError(f"level must be 'level1' or 'level2', got {level!r}")
    out = fns[level](_scenario(scenario), runs, seed, keep_traces=keep_traces, **options)
    return MonteCarloResult.from_simulation(level, out)


def read_recording(path: str | Path, kind: str = "auto", **options):
    """Read a PX4 ULog, BROAD HDF5, NaveGo MAT, ArduPilot or CSV recording into one type.

    Returns
    -------
    Recording
        Time (s), gyro (rad/s) and specific force (m/s²) in FRD, the reference
        attitude and, where present, GNSS.

    Examples
    --------
    >>> import workbench.api as wb
    >>> rec = wb.read_recording("flight.ulg")                # doctest: +SKIP
    """
    from workbench.data import read_recording as _read

    return _read(path, kind, **options)


def replay(recording, **options):
    """The estimators of both levels (and the peer libraries) on a real recording, scored.

    Parameters
    ----------
    recording : Recording or path
        From :func:`read_recording`, or a file to read.
    **options
        Passed to :func:`workbench.evaluation.replay.replay` (``estimators``, ``peers``,
        ``level2``, ...).

    Returns
    -------
    ReplayResult
        Per estimator the RMS inclination error against the recording's
        reference, ``√mean(arccos²(d̂·d))`` (rad internally, ``_deg`` keys).

    Examples
    --------
    >>> import workbench.api as wb
    >>> res = wb.replay("flight.ulg", peers=("vqf",))       # doctest: +SKIP
    """
    from workbench.evaluation import replay as _replay

    rec = read_recording(recording) if isinstance(recording, (str, Path)) else recording
    return _replay.replay(rec, **options)


def identify(recording, **options):
    """Noise of a recording's gyros and accelerometers from a rest segment (Allan deviation).

    Parameters
    ----------
    recording : Recording or path
        A static recording (any format :func:`read_recording` reads).
    **options
        Passed to :func:`workbench.evaluation.identify.identify` (``segment``, ``tau_range``,
        ``kind``...).

    Returns
    -------
    IdentifyResult
        Per axis the fitted Allan-variance model
        ``σ²_A(τ) = N²/τ + (2 ln2/π) B² + K² τ/3 (+ 3Q²/τ²)``: white density ``N``
        (two-sided convention ``S = N²``), bias instability ``B``, random walk ``K``,
        and the equivalent Gauss–Markov drift; ``.scenario_toml()`` writes it as a scenario.

    Examples
    --------
    >>> import workbench.api as wb
    >>> res = wb.identify("bench_static.ulg")                  # doctest: +SKIP
    >>> res.scenario_toml()                                    # doctest: +SKIP
    """
    from workbench.evaluation.identify import identify as _identify

    return _identify(recording, **options)


def spectrum(recording, **options):
    """Welch PSDs of the gyros and of the accelerometer-vertical disturbance, with each
    level-1 filter's predicted tilt noise beside the replayed error.

    Returns
    -------
    SpectrumResult
        ``predicted = √∫ S_δ(f) |F(j2πf)|² df`` over ``−f_s/2 … f_s/2`` (rad), ``S_δ``
        the two-sided PSD of the AV disturbance across gravity divided by g.

    Examples
    --------
    >>> import workbench.api as wb
    >>> wb.spectrum("flight.ulg").to_dict()["vibration"]     # doctest: +SKIP
    """
    from workbench.evaluation.spectrum import spectrum as _spectrum

    rec = read_recording(recording) if isinstance(recording, (str, Path)) else recording
    return _spectrum(rec, **options)


def design_card(scenario: ScenarioLike = None, tune: bool = True):
    """The design card of a scenario: each filter's (tuned) T, predicted error and its
    share per noise source, and the discrete filters at the sensor's and the GNSS rate.

    Returns
    -------
    DesignCard
        SI: ``level1``: filter -> :class:`~workbench.evaluation.design_card.Level1Card`
        (``T`` s, ``rms_angle`` rad, ``share``, ``sos``, ``rate_hz``); ``level2``: the
        cascade's :class:`~workbench.evaluation.design_card.CascadeCard` (``T``, ``T2``,
        ``T1`` s, ``rms_x`` m, ``rms_v`` m/s, ``share_x``, ``sos``, ``rate_hz``); shares are
        ``c_i² / Σ c_j²`` of the analytic variance; SOS rows ``[b0, b1, b2, 1, a1, a2]``
        (Tustin); ``.to_dict()`` (SI) and ``.table()`` (pandas, one row per filter).

    Examples
    --------
    >>> import workbench.api as wb
    >>> card = wb.design_card(tune=False)
    >>> round(sum(card.level1["paper3"].share.values()), 12)
    1.0
    >>> bool(card.table().loc["paper3", "rms_angle_rad"] > 0)
    True
    """
    from workbench.evaluation.design_card import design_card as _card

    sc = _scenario(scenario)
    return _card(_compare.compare_estimators(sc, tune=tune), sc)


def report(out: str | Path = "reports", formats: Iterable[str] = ("html", "pdf"), runs: int = 20,
           seed: int = 1, scenario: str | Path | None = None) -> list[Path]:
    """Write the design-review report (HTML and/or PDF from one content model, atomically).

    Returns
    -------
    list of Path
        The files written (``report.html``, ``report.pdf``).

    Examples
    --------
    >>> import workbench.api as wb
    >>> wb.report("reports", formats=("html",), runs=4)     # doctest: +SKIP
    """
    from workbench.shell.report.build import ReportOptions, build_document
    from workbench.shell.report.write import write_atomic

    fmts = list(dict.fromkeys(f.strip().lower() for f in formats))
    if not fmts or any(f not in ("html", "pdf") for f in fmts):
        raise ValueError(f"formats must be among html, pdf, got {formats!r}")
    if int(runs) != runs or runs < 1 or int(seed) != seed or seed < 0:
        raise ValueError(f"runs must be >= 1 and seed >= 0, got {runs!r}, {seed!r}")
    if scenario is not None:
        load_scenario(scenario)  # fail early, before any computation
    doc = build_document(ReportOptions(runs=int(runs), seed=int(seed),
                                       scenario=None if scenario is None else str(scenario)),
                         lambda msg: None)
    files = {}
    if "html" in fmts:
        from workbench.shell.report.html import render_html

        files[Path(out) / "report.html"] = render_html(doc)
    if "pdf" in fmts:
        from workbench.shell.report.pdf import render_pdf

        files[Path(out) / "report.pdf"] = render_pdf(doc)
    return write_atomic(files)


def fleet(paths, workers: int | None = None, scheduler: str | None = None, cache: bool = True,
          peers: Iterable[str] | None = None):
    """Every recording under ``paths`` replayed and summarised, one entry per file.

    Parameters
    ----------
    paths : str, Path or sequence of them
        Recordings or folders (searched recursively; files no reader knows are listed
        as ``"skipped"``).
    workers : int or None
        Local processes (1: this process; None, the default: one per CPU, at most one
        per file to compute).
    scheduler : str, optional
        Address of a running Dask distributed scheduler (``tcp://host:8786``).
    cache : bool
        Reuse the entries cached in the user cache folder (by content hash, path,
        settings, library source and versions).
    peers : iterable of str, optional
        Peer libraries of the replay (default: the replay command's fast ones).

    Returns
    -------
    FleetResult
        ``.files`` (dicts: the default estimator's inclination RMS exactly as
        ``replay --json`` gives it, the best peer's, vibration RMS (m/s²), clipped
        samples, GNSS delay (s), noise densities of the longest rest, flags),
        ``.table()`` (pandas), ``.plot()`` (distributions), ``.flagged()``.

    Examples
    --------
    >>> import workbench.api as wb
    >>> res = wb.fleet("logs/")                               # doctest: +SKIP
    >>> res.table()[["path", "rms_inclination_deg", "best_peer"]]  # doctest: +SKIP
    """
    from workbench.tools import fleet as _fleet

    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    settings = None if peers is None else _fleet.FleetSettings(peers=tuple(peers))
    return _fleet.run_fleet(paths, workers=workers, scheduler=scheduler, settings=settings,
                            cache=cache)
