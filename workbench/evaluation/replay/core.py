"""The replay of one recording: :func:`replay`, its :class:`ReplayResult`, the settled
scores and the export columns."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from workbench.core import geometry
from workbench.evaluation import metrics
from workbench.data.recording import Recording
from workbench.core.validate import choice, positive
from workbench.evaluation.replay.estimators import (
    ESTIMATOR_OBJECTS,
    Estimator,
    Tuning,
    Context,
    closed_deck_budget,
    error_budget,
)
from workbench.core.constants import G0
from workbench.data.sensor import realised_biases
from workbench.evaluation.replay.levels import (
    interp_rows,
    track_scores,
    gnss_problems,
    level2_replay,
    level2_run,
)
from workbench.evaluation.replay.settings import (
    DEFAULT_ESTIMATOR,
    DEFAULT_LEVEL2_ESTIMATOR,
    ESTIMATORS,
    FAST_PEERS,
)

# ------------------------------------------------------------------------------ replay

@dataclass
class ReplayResult:
    """Everything :func:`replay` computed on one recording.

    Attributes
    ----------
    recording : Recording
    down : dict
        Estimator or ``peer:<name>`` -> estimated down vector, shape (n, 3), sensor axes.
    outputs : dict
        Estimator name -> :class:`Level1Output` (biases, turning, settings).
    estimators, peers : dict
        Name -> ``{"rms_inclination_deg": ...}`` (plus roll/pitch RMS on FRD
        recordings with Euler references).  With a gyro latency removed
        (:attr:`Tuning.gyro_delay`), ``peers["vqf_aligned"]`` is VQF on the same
        compensated gyro as the estimators (``vqf`` keeps the samples as recorded).
    peer_notes : dict
        Peer name -> why it did not run.
    level2 : dict
        Estimator (and ``pyins``) -> ``{rms_horizontal_m, rms_velocity_mps}`` (empty
        without GNSS).
    level2_noise : dict
        Noise intensities of level 2 and the level-1 attitude it used.
    level2_outages : dict
        Outage label (``"30s"``, ``"60s"``) -> the :func:`level2_replay` scores.
    budget : dict
        :func:`error_budget` (recordings with a full truth), else empty.
    closed_budget : dict
        :func:`closed_deck_budget` (recordings with a full truth on which the closed
        double deck ran), else empty.
    tuning : Tuning
        Settings used and where they came from.
    turning : ndarray, shape (n,), bool
        Where the default estimator disconnected the AV (None if it never does).
    default_estimator : str
    notes : list of str
        What was not run and why (no GNSS, bad GNSS, estimator unavailable).
    pyins : PyinsResult or None
        The python-ins peer's full output when it ran (``nav["pyins"]``; a property).
    nav : dict
        Navigation peer name (``pyins``, ``pyins_levelled``) -> its PyinsResult.
    settled : dict
        :meth:`settled_scores` results computed so far, by (names, fraction).
    default_reason : str
        Why :attr:`default_estimator` was chosen for this log (:func:`default_for`).
    default_level2_estimator : str or None
        The level-2 estimator whose solution ``--export`` writes (None without level 2).
    oracles : dict
        Diagnostics fed with the truth (``*_oracle``) -> their scores; never a verdict.
    level2_run : Level2Run or None
        Level 2 with the level-2 attitude (navigation solution, innovations).
    unscored : dict
        What is judged without truth: ``innovation`` (level 2's consistency),
        ``agreement_rad`` (each estimator against the default), ``av_misfit_rad``,
        ``double_deck_channels``.
    streams : dict or None
        The stream checks (GNSS delay, reference clock and mounting) when run.
    """

    recording: Recording
    down: dict = field(default_factory=dict)
    outputs: dict = field(default_factory=dict)
    estimators: dict = field(default_factory=dict)
    peers: dict = field(default_factory=dict)
    peer_notes: dict = field(default_factory=dict)
    level2: dict = field(default_factory=dict)
    level2_noise: dict = field(default_factory=dict)
    level2_outages: dict = field(default_factory=dict)
    budget: dict = field(default_factory=dict)
    closed_budget: dict = field(default_factory=dict)
    tuning: Tuning | None = None
    turning: np.ndarray | None = None
    default_estimator: str = DEFAULT_ESTIMATOR
    notes: list = field(default_factory=list)
    nav: dict = field(default_factory=dict)
    settled: dict = field(default_factory=dict, repr=False)
    default_reason: str = ""
    default_level2_estimator: str | None = None
    oracles: dict = field(default_factory=dict)
    level2_run: object = None
    unscored: dict = field(default_factory=dict)
    streams: dict | None = None

    @property
    def scored(self) -> bool:
        """Whether the recording had a reference to score against."""
        return self.recording.reference is not None and bool(self.recording.scored_mask.any())

    @property
    def pyins(self):
        """The python-ins peer's (reference start) PyinsResult, or None."""
        return self.nav.get("pyins")

    def error_deg(self, name: str) -> np.ndarray:
        """Inclination error (deg) of one estimator or peer at every sample, shape (n,);
        NaN where the recording has no reference."""
        return np.rad2deg(metrics.inclination_error(self.down[name],
                                                    self.recording.reference_down_imu))

    def bias_estimates(self) -> dict:
        """Bias estimates of the estimators that have them, and the truth where the
        recording carries it (:func:`bias_estimates`)."""
        return bias_estimates(self)

    def settled_scores(self, names: Iterable[str], skip_fraction: float = 0.1) -> dict:
        """Tilt, position and velocity RMS after the first ``skip_fraction`` of the
        recording (:func:`settled_scores`); computed once per (names, fraction) and
        kept with the result (level 2 is re-run for each estimator named)."""
        key = (tuple(names), float(skip_fraction))
        if key not in self.settled:
            self.settled[key] = settled_scores(self, key[0], key[1])
        return self.settled[key]

    #: Share of the recording left out at its start by the settled-span scores.
    SETTLED_SKIP_FRACTION = 0.1

    def table(self, skip_fraction: float = SETTLED_SKIP_FRACTION):
        """pandas DataFrame of the level-1 scores in SI: one row per estimator (then per
        peer, ``peer:<name>``), oracles left out.

        Columns: ``source`` (``estimator`` | ``peer``), ``rms_inclination_rad_whole_run``
        (every scored sample: the ``rms_inclination_deg`` of :meth:`to_dict`, in rad),
        ``rms_inclination_rad_settled`` (scored samples after the first ``skip_fraction``
        of the recording, as :meth:`settled_scores`), ``is_default`` (the
        :attr:`default_estimator`) and ``is_best_peer`` (the peer of lowest whole-run
        RMS).  NaN scores on a recording without a reference.
        """
        import pandas as pd

        names = [*self.estimators, *(f"peer:{p}" for p in self.peers)]
        scored = self.scored
        rec = self.recording
        ref = rec.reference_down_imu if scored else None
        settled = settled_mask(rec, skip_fraction) if scored else None
        rows = {}
        for n in names:
            d = self.down.get(n)
            ok = scored and d is not None
            rows[n] = {
                "source": "peer" if n.startswith("peer:") else "estimator",
                "rms_inclination_rad_whole_run":
                    metrics.inclination_rms(d, ref, rec.scored_mask) if ok else np.nan,
                "rms_inclination_rad_settled":
                    metrics.inclination_rms(d, ref, settled) if ok else np.nan,
                "is_default": n == self.default_estimator, "is_best_peer": False}
        peers = {n: r["rms_inclination_rad_whole_run"] for n, r in rows.items()
                 if r["source"] == "peer" and np.isfinite(r["rms_inclination_rad_whole_run"])}
        if peers:
            rows[min(peers, key=peers.get)]["is_best_peer"] = True
        cols = ["source", "rms_inclination_rad_whole_run", "rms_inclination_rad_settled",
                "is_default", "is_best_peer"]
        return pd.DataFrame.from_dict(rows, orient="index", columns=cols) \
            .rename_axis("estimator")

    def plot(self, skip_fraction: float = SETTLED_SKIP_FRACTION):
        """Figure (matplotlib, not shown): the RMS inclination error of every estimator and
        peer over the whole run and the settled span (bars, deg), and the error history of
        the default estimator and the best peer (deg against the recording's time)."""
        import matplotlib.pyplot as plt

        t = self.table(skip_fraction)
        fig, axes = plt.subplots(1, 2, figsize=(11.0, max(3.6, 0.28 * len(t) + 1.5)),
                                 gridspec_kw={"width_ratios": [1, 1.4]})
        ax = axes[0]
        y = np.arange(len(t))
        for k, (col, label) in enumerate((("rms_inclination_rad_whole_run", "whole run"),
                                          ("rms_inclination_rad_settled",
                                           f"settled (after {skip_fraction:.0%})"))):
            ax.barh(y + (k - 0.5) * 0.4, np.rad2deg(t[col].to_numpy(float)), height=0.4,
                    label=label)
        ax.set_yticks(y, [n + (" (default)" if t.loc[n, "is_default"] else "")
                          + (" (best peer)" if t.loc[n, "is_best_peer"] else "")
                          for n in t.index], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("RMS inclination error (deg)")
        ax.grid(True, axis="x", alpha=0.3)
        ax.legend(fontsize=7)
        ax = axes[1]
        rec = self.recording
        if self.scored:
            shown = [n for n in t.index if t.loc[n, "is_default"] or t.loc[n, "is_best_peer"]]
            for n in shown:
                e = metrics.inclination_error(self.down[n], rec.reference_down_imu)
                ax.plot(rec.time - rec.time[0], np.rad2deg(e), lw=0.6, label=n)
            ax.axvline(skip_fraction * (rec.time[-1] - rec.time[0]), color="k", lw=0.8, ls=":",
                       label="settled span starts")
            ax.set_ylabel("inclination error (deg)")
            ax.legend(fontsize=7)
        else:
            ax.text(0.5, 0.5, "no reference: not scored", ha="center", va="center",
                    transform=ax.transAxes)
        ax.set_xlabel("time (s)")
        ax.grid(True, alpha=0.3)
        fig.suptitle(f"{rec.name} ({rec.kind}), reference "
                     f"{None if rec.reference is None else rec.reference.source}", fontsize=9)
        fig.tight_layout()
        return fig

    def to_dict(self) -> dict:
        """The CLI.md ``replay`` document (plus extras)."""
        rec = self.recording
        out = {"kind": rec.kind, "name": rec.name, "duration_s": rec.duration_s,
               "rate_hz": rec.rate_hz, "time_origin_s": rec.time_origin_s,
               "reference": None if rec.reference is None else rec.reference.source,
               "scored": self.scored,
               "samples": rec.n, "scored_samples": int(rec.scored_mask.sum()),
               "default_estimator": self.default_estimator,
               "default_reason": self.default_reason,
               "default_level2_estimator": self.default_level2_estimator,
               "estimators": self.estimators, "peers": self.peers}
        extras = {"oracles": self.oracles or None,
                  "unscored": _unscored_doc(self.unscored) if self.unscored else None,
                  "streams": self.streams}
        out.update({k: v for k, v in extras.items() if v is not None})
        if self.peer_notes:
            out["peer_notes"] = self.peer_notes
        if self.level2:
            out["level2"] = self.level2
        if self.level2_noise:
            out["level2_noise"] = self.level2_noise
        if self.level2_outages:
            out["level2_outages"] = self.level2_outages
        be = bias_estimates(self)
        if be:
            out["bias_estimates"] = be
        if self.budget:
            out["error_budget"] = self.budget
        if self.closed_budget:
            out["closed_deck_budget"] = self.closed_budget
        al = alignment_summary(self)
        if al:
            out["double_deck_alignment"] = al
        if "ardupilot" in rec.metadata:
            out["ardupilot"] = rec.metadata["ardupilot"]
        out["tuning"] = None if self.tuning is None else self.tuning.to_dict()
        for o in self.outputs.values():          # the start-up gyro bias of the frame-I forms
            if o.info.get("inertial_gyro_bias_dps") is not None and out["tuning"] is not None:
                out["tuning"]["inertial_gyro_bias_dps"] = o.info["inertial_gyro_bias_dps"]
        if self.notes:
            out["notes"] = list(self.notes)
        out["issues"] = [str(i) for i in rec.issues]
        return out


def alignment_summary(res: ReplayResult) -> dict:
    """The closed double deck's in-motion alignment (deg, deg/s, mg), or why it did not
    run; empty when the closed deck did not run.

    Keys: ``window_s``, ``aligned_at_s`` (from the first sample), ``fixes``, ``chi2``
    (weighted residual square per residual), ``heading_searched`` (no reference gave
    the heading), ``gyro_bias_dps``, ``accel_bias_mg``,
    ``sd`` (posterior SDs: ``attitude_deg`` N/E/D, ``gyro_bias_dps``,
    ``accel_bias_mg``, ``velocity_mps``); or ``note`` alone.
    """
    from workbench.core.constants import G0

    o = res.outputs.get("double_deck")
    if o is None:
        return {}
    al = o.info.get("alignment")
    if al is None:
        return {"note": f"not aligned: {o.info.get('alignment_note')}"}
    sd = np.sqrt(np.diag(al.covariance))
    mg = 1e3 / G0
    return {"window_s": al.window_s,
            "aligned_at_s": float(o.info["alignment_time_s"] - res.recording.time[0]),
            "fixes": al.fixes, "chi2": al.chi2, "heading_searched": al.heading_searched,
            "gyro_bias_dps": np.rad2deg(al.gyro_bias).tolist(),
            "accel_bias_mg": (al.accel_bias * mg).tolist(),
            "sd": {"attitude_deg": np.rad2deg(sd[:3]).tolist(),
                   "gyro_bias_dps": np.rad2deg(sd[3:6]).tolist(),
                   "accel_bias_mg": (sd[6:9] * mg).tolist(),
                   "velocity_mps": sd[9:].tolist()}}


def bias_estimates(res: ReplayResult) -> dict:
    """Final bias estimates (deg/s, mg) of the double deck and pyins, with the truth.

    The truth is the recording's realised constant biases (:func:`realised_biases`)
    where it has a full truth, else absent.
    """
    from workbench.core.constants import G0

    out = {}
    for name, o in res.outputs.items():
        if o.accel_bias is not None:
            out[name] = {"gyro_bias_dps": np.rad2deg(o.gyro_bias[-1]).tolist(),
                         "accel_bias_mg": (o.accel_bias[-1] / G0 * 1e3).tolist()}
    p = res.pyins
    if p is not None:
        out["pyins"] = {"gyro_bias_dps": np.rad2deg(p.gyro_bias[-1]).tolist(),
                        "accel_bias_mg": (p.accel_bias[-1] / G0 * 1e3).tolist()}
    if out:
        try:
            bg, ba = realised_biases(res.recording)
            out["truth"] = {"gyro_bias_dps": np.rad2deg(bg).tolist(),
                            "accel_bias_mg": (ba / G0 * 1e3).tolist()}
        except ValueError:
            pass
    return out


def default_for(rec: Recording) -> tuple[str, str]:
    """The level-1 estimator a log's own flight gets by default, and why.

    GNSS velocity present and usable -> the closed double deck (``double_deck``): it
    corrects the accelerometer vertical for the manoeuvre acceleration GNSS shows and
    calibrates the IMU in flight; otherwise the best any-orientation scheme on the
    BROAD tuning trials (:data:`DEFAULT_ESTIMATOR`).
    """
    g = rec.gnss
    if g is not None and g.velocity_ned is not None and not gnss_problems(rec):
        return "double_deck", ("the log has GNSS velocity: the closed double deck corrects "
                               "the accelerometer vertical for the manoeuvre acceleration "
                               "and calibrates the IMU in flight")
    why = "no GNSS in the log" if g is None else (
        "no GNSS velocity in the log" if g.velocity_ned is None else
        "the GNSS is unusable (" + "; ".join(gnss_problems(rec)) + ")")
    return DEFAULT_ESTIMATOR, (f"{why}: the best any-orientation scheme on the BROAD "
                               f"tuning trials")


def _unscored_doc(u: dict) -> dict:
    """The no-truth judgements for the JSON document (angles in degrees)."""
    out = {}
    if "innovation" in u:
        out["innovation"] = u["innovation"]
    if "agreement_rad" in u:
        out["agreement_with"] = u["agreement_with"]
        out["agreement_deg"] = {k: float(np.rad2deg(v)) for k, v in u["agreement_rad"].items()}
    if "av_misfit_rad" in u:
        out["av_misfit_deg"] = {k: float(np.rad2deg(v)) for k, v in u["av_misfit_rad"].items()}
    if "double_deck_channels" in u:
        c = dict(u["double_deck_channels"])
        for k in ("gyro_bias_final", "gyro_bias_sd_last_half"):
            c[k.replace("final", "final_dps").replace("half", "half_dps")] = \
                np.rad2deg(c.pop(k)).tolist()
        for k in ("accel_bias_final", "accel_bias_sd_last_half"):
            c[k.replace("final", "final_mg").replace("half", "half_mg")] = \
                (np.asarray(c.pop(k)) / G0 * 1e3).tolist()
        out["double_deck_channels"] = c
    return out


def _scores(rec: Recording, d: np.ndarray) -> dict:
    """Inclination (and roll/pitch) RMS against the reference; ``{}`` without one."""
    if rec.reference is None or not rec.scored_mask.any():
        return {}
    ref = rec.reference_down_imu
    m = rec.scored_mask
    s = {"rms_inclination_deg": float(np.rad2deg(metrics.inclination_rms(d, ref, m))),
         "max_inclination_deg": float(np.rad2deg(np.nanmax(
             metrics.inclination_error(d, ref)[m])))}
    if rec.frd and rec.reference.roll is not None:
        r, p = geometry.roll_pitch_from_down(d)
        rr, pr = geometry.roll_pitch_from_down(ref)
        er, ep = metrics.roll_pitch_errors(r, p, rr, pr)
        s["rms_roll_deg"] = float(np.rad2deg(metrics.rms(er, m)))
        s["rms_pitch_deg"] = float(np.rad2deg(metrics.rms(ep, m)))
    return s


def is_oracle(name: str) -> bool:
    """Whether an estimator or peer is a diagnostic fed with the truth (``*_oracle``)."""
    return name.endswith("_oracle")


def _resolve(rec: Recording, estimators, notes: list) -> list[Estimator]:
    """Estimator objects to run: given names/objects (checked), or all that apply."""
    if estimators is None:
        out = []
        for e in ESTIMATOR_OBJECTS.values():
            why = e.unavailable(rec)
            if why is None:
                out.append(e)
            elif e.name == "double_deck":
                notes.append(f"double_deck not run: {why}")
        return out
    out = []
    for e in estimators:
        e = ESTIMATOR_OBJECTS[choice("estimator", e, ESTIMATORS)] if isinstance(e, str) else e
        if not isinstance(e, Estimator):
            raise ValueError(f"estimator must be a name or an Estimator, got {type(e).__name__}")
        why = e.unavailable(rec)
        if why is not None:
            raise ValueError(f"{rec.name}: estimator {e.name!r} {why}")
        out.append(e)
    return out


def _run_pyins_peer(rec: Recording, res: ReplayResult, l2_ok: bool,
                    name: str = "pyins") -> None:
    from workbench.evaluation.peers import pyins as peers_pyins

    why = peers_pyins.pyins_available()
    if why is not None:
        res.peer_notes[name] = why
        return
    if rec.gnss is None or gnss_problems(rec):
        res.peer_notes[name] = "needs GNSS (a full INS/GNSS filter): " + (
            "; ".join(gnss_problems(rec)) or "the recording has none")
        return
    start = "reference" if is_oracle(name) else "aircraft"
    try:
        p = peers_pyins.run_pyins(rec, start=start, notes=res.notes if is_oracle(name)
                                  else None)
    except ValueError as e:
        res.peer_notes[name] = f"failed: {e}"
        return
    res.nav[name] = p
    res.down[f"peer:{name}"] = p.down
    entry = {**_scores(rec, p.down), "initialisation": p.initialisation,
             "run_s": p.run_s, "sensor_model": p.sensor_model["source"]}
    (res.oracles if is_oracle(name) else res.peers)[name] = entry
    tr = None if rec.reference is None else rec.reference.track
    if l2_ok and tr is not None and tr.position_ned is not None and tr.velocity_ned is not None:
        x_ref = interp_rows(p.gnss_time, tr.time, tr.position_ned)
        v_ref = interp_rows(p.gnss_time, tr.time, tr.velocity_ned)
        res.level2[name] = track_scores(p.position_ned, p.velocity_ned, x_ref, v_ref)


def _level1_peers(rec: Recording, res: "ReplayResult", peers, progress) -> None:
    """The attitude peers on the recorded samples, and ``vqf_aligned`` with a latency."""
    import dataclasses

    from workbench.evaluation.peers import attitude as peerlib

    for p in peers or ():
        choice("peer", p, peerlib.ALL_PEERS)
        if p in peerlib.NAV_PEERS:
            continue
        progress(f"peer: {p}")
        try:
            out = peerlib.run_peers(rec, [p])
        except Exception as e:   # a peer's failure is the peer's, never the replay's
            res.peer_notes[p] = f"failed: {type(e).__name__}: {e}"
            continue
        if p in out.down:
            res.down[f"peer:{p}"] = out.down[p]
            res.peers[p] = _scores(rec, out.down[p])
        else:
            res.peer_notes[p] = out.notes[p]
    if not (res.tuning.gyro_delay and "vqf" in res.peers):
        return
    # VQF fed the gyro the workbench's estimators see: the latency's share of a gap
    progress("peer: vqf on the latency-compensated gyro")
    aligned = dataclasses.replace(rec, gyro=geometry.advance_samples(
        rec.time, rec.gyro, res.tuning.gyro_delay))
    out = peerlib.run_peers(aligned, ["vqf"])
    if "vqf" in out.down:
        res.down["peer:vqf_aligned"] = out.down["vqf"]
        res.peers["vqf_aligned"] = _scores(rec, out.down["vqf"])
        res.notes.append(f"vqf_aligned: VQF on the gyro advanced by the identified latency "
                         f"({1e3 * res.tuning.gyro_delay:.1f} ms), as the level-1 "
                         f"estimators see it; vqf has the samples as recorded")


def _level2_ok(rec: Recording, level2: bool) -> bool:
    g = rec.gnss
    return level2 and g is not None and not gnss_problems(rec) and \
        g.position_ned is not None and g.velocity_ned is not None


def replay(rec: Recording, estimators: Iterable[str | Estimator] | None = None,
           peers: Iterable[str] | None = FAST_PEERS, level2: bool = True,
           outages_s: Iterable[float] = (30.0, 60.0), budget: bool = True,
           progress: Callable[[str], None] = lambda msg: None,
           check_streams: bool = True) -> ReplayResult:
    """Run the estimators (and peers, level 2) on one recording; score them where it has
    a reference.

    No estimator reads the reference: heading, initial state, sensor model and noise
    come from the aircraft's own data.  A reference only scores; the diagnostics fed
    with it end in ``_oracle`` and are kept apart (:attr:`ReplayResult.oracles`).
    Without a reference, what can be judged without truth is in
    :attr:`ReplayResult.unscored`.

    Parameters
    ----------
    rec : Recording
        Any reader's output.
    estimators : iterable of str or Estimator, optional
        Names of :data:`ESTIMATORS` or :class:`Estimator` objects (default: every
        registered one whose inputs the recording has).
    peers : iterable of str or None
        Peer libraries (:data:`workbench.evaluation.peers.attitude.PEERS`, ``pyins``,
        ``pyins_oracle``); None or empty: none.
    level2 : bool
        Run level 2 when the recording has usable GNSS position and velocity.
    outages_s : iterable of float
        GNSS outage lengths (s) inserted, centred at mid-recording, for level 2
        (scored only with a reference track).
    budget : bool
        Compute :func:`error_budget` when the recording has a full truth.
    progress : callable
        Called with a short message before each step.
    check_streams : bool
        Identify the GNSS delay (applied when significant) and, with a reference,
        its clock offset and mounting rotation (:mod:`workbench.evaluation.streams`).

    Raises
    ------
    ValueError
        Unknown estimator or peer, an estimator asked for whose inputs the recording
        lacks.
    """
    res = _start(rec, check_streams, progress)
    rec = res.recording
    ests = _resolve(rec, estimators, res.notes)
    ctx = Context(rec, res.tuning.config, res.tuning.gyro_delay)
    for e in ests:
        progress(f"level 1: {e.name}")
        o = ctx.output(e)
        res.outputs[e.name] = o
        res.down[e.name] = o.down
        res.notes += [f"{e.name}: {n}" for n in o.info.get("notes", ())]
        (res.oracles if is_oracle(e.name) else res.estimators)[e.name] = _scores(rec, o.down)
        if e.name == DEFAULT_ESTIMATOR:
            res.turning = o.turning
    if estimators is not None and res.default_estimator not in res.down:
        res.default_estimator = next(iter(n for n in res.outputs if not is_oracle(n)),
                                     res.default_estimator)
        res.default_reason = "the only estimator asked for"
    _level1_peers(rec, res, peers, progress)
    l2_ok = _level2_ok(rec, level2)
    if l2_ok:
        _level2(rec, res, ctx, outages_s, progress)
    from workbench.evaluation.peers.attitude import NAV_PEERS

    for name in NAV_PEERS:
        if name in (peers or ()):
            progress(f"peer: {name} (INS/GNSS EKF, both levels)")
            try:
                _run_pyins_peer(rec, res, l2_ok, name)
            except Exception as e:   # a peer's failure never ends the replay
                res.peer_notes[name] = f"failed: {type(e).__name__}: {e}"
    _unscored(rec, res)
    if budget and rec.kind == "navego" and res.scored:
        progress("error budget")
        est = ESTIMATOR_OBJECTS[DEFAULT_ESTIMATOR]
        if est.name not in res.down:
            res.down[est.name] = ctx.output(est).down
        try:
            res.budget = error_budget(rec, res.down, res.tuning.config, est)
        except ValueError:
            res.budget = {}
        if "double_deck" in res.outputs:
            progress("error budget of the closed double deck")
            try:
                res.closed_budget = closed_deck_budget(rec, as_run=res.outputs["double_deck"])
            except ValueError as e:
                res.notes.append(f"closed double-deck budget not computed: {e}")
    return res


def _start(rec: Recording, check_streams: bool, progress) -> ReplayResult:
    """The result with its notes, the streams checked and the default chosen."""
    res = ReplayResult(rec, tuning=Tuning.for_recording(rec))
    if rec.reference is None:
        res.notes.append("no reference in the recording: nothing is scored; the "
                         "estimators run and are judged without truth (unscored)")
    elif not rec.scored_mask.any():
        res.notes.append("no sample has both a score flag and a reference: nothing is scored")
    if check_streams:
        rec = _streams(rec, res, progress)
        res.recording = rec
    bad = gnss_problems(rec)
    if rec.gnss is None:
        res.notes.append("no GNSS in the recording: level 1 only")
    elif bad:
        res.notes.append("GNSS unusable (" + "; ".join(bad) + "): level 1 only")
    res.default_estimator, res.default_reason = default_for(rec)
    return res


def streams_document(rep) -> dict:
    """The CLI.md ``streams`` section of a :class:`workbench.evaluation.streams.StreamReport`."""
    d, ra = rep.gnss_delay, rep.reference
    notes = list(rep.warnings) + ([] if d is None else list(d.notes)) + (
        [] if ra is None else list(ra.notes))
    if d is None:
        notes.insert(0, "no GNSS in the recording: no delay to identify")
    return {"gnss_delay_s": None if d is None else _finite(d.delay_s),
            "gnss_delay_sd_s": None if d is None else _finite(d.sd_s),
            "gnss_delay_applied": bool(d is not None and d.applied),
            "reference_delay_s": None if ra is None else _finite(ra.reference_delay_s),
            "reference_delay_sd_s": None if ra is None else _finite(ra.reference_delay_sd_s),
            "reference_rotation_deg": None if ra is None else
            [float(np.rad2deg(x)) for x in (ra.roll, ra.pitch, ra.yaw)],
            "notes": notes}


def _finite(x) -> float | None:
    return float(x) if x is not None and np.isfinite(x) else None


def _streams(rec: Recording, res: ReplayResult, progress) -> Recording:
    """Check the streams; returns the recording with a significant GNSS delay removed."""
    from workbench.evaluation import streams
    from workbench.data.sensor_model import sensor_model

    progress("streams")
    sm = {"gyro_noise": sensor_model(rec)["gyro_noise"], "gyro_scale": streams.DEFAULT_GYRO_SCALE}
    try:
        rep = streams.check_streams(rec, sensor_model=sm)
    except ValueError as e:
        res.streams = {"gnss_delay_s": None, "gnss_delay_sd_s": None,
                       "gnss_delay_applied": False, "reference_delay_s": None,
                       "reference_delay_sd_s": None, "reference_rotation_deg": None,
                       "notes": [f"not checked: {e}"]}
        return rec
    res.streams = streams_document(rep)
    d = rep.gnss_delay
    if d is not None and d.applied:
        rec = streams.apply_gnss_delay(rec, d.delay_s)
        res.notes.append(f"GNSS delay {1e3 * d.delay_s:.0f} ± {1e3 * d.sd_s:.0f} ms identified "
                         f"and removed (fix time stamps moved back)")
    for w in rep.warnings:
        res.notes.append(f"streams: {w}")
    return rec


def _unscored(rec: Recording, res: ReplayResult) -> None:
    """What can be judged without truth (:mod:`workbench.evaluation.replay.consistency`)."""
    from workbench.evaluation.replay import consistency

    u = {}
    names = {n: d for n, d in res.down.items() if not is_oracle(n.removeprefix("peer:"))}
    if res.default_estimator in names:
        u["agreement_with"] = res.default_estimator
        u["agreement_rad"] = consistency.agreement(names, res.default_estimator)
    u["av_misfit_rad"] = {n: consistency.av_misfit(d, rec.accel_down) for n, d in names.items()}
    o = res.outputs.get("double_deck")
    if o is not None and o.accel_bias is not None:
        u["double_deck_channels"] = consistency.deck_channel_statistics(
            o.info, o.gyro_bias, o.accel_bias, rec.time)
    r = res.level2_run
    if r is not None:
        n = res.level2_noise
        try:
            u["innovation"] = consistency.innovation_statistics(
                r.gnss_time, r.z, r.valid, n["S_a"], n["sigma_x_m"], n["sigma_v_mps"])
        except ValueError as e:
            u["innovation"] = {"note": f"not checked: {e}"}
    res.unscored = u


def level2_attitude(res: ReplayResult) -> str | None:
    """The level-1 estimator level 2 takes its attitude from: the closed double deck, else
    the open one, else the default (with the GNSS course as heading)."""
    return next((n for n in ("double_deck", "paper3_cal_dd", res.default_estimator)
                 if n in res.down), None)


def _level2(rec, res, ctx, outages_s, progress) -> None:
    """Level 2 with the best attitude run (closed double deck > open > default)."""
    att = level2_attitude(res)
    if att is None:
        att = res.default_estimator
        res.outputs[att] = ctx.output(ESTIMATOR_OBJECTS[att])
        res.down[att] = res.outputs[att].down
    o = res.outputs.get(att)
    ab = None if o is None else o.accel_bias
    yaw = None if o is None else o.yaw
    progress(f"level 2 (attitude from {att})")
    try:
        run = level2_run(rec, res.down[att], accel_bias=ab, yaw=yaw)
    except ValueError as e:
        res.notes.append(f"level 2 not run: {e}")
        return
    res.level2_run = run
    res.level2 = run.scores or {}
    res.default_level2_estimator = DEFAULT_LEVEL2_ESTIMATOR
    res.level2_noise = {**run.noise, "attitude_from": att,
                        "accel_bias_removed": ab is not None,
                        "heading": f"{att}'s own heading" if yaw is not None
                        else run.noise["heading"]}
    if run.scores is None:
        return
    mid = 0.5 * (rec.time[0] + rec.time[-1])
    for L in outages_s:
        L = positive("outage length", L)
        if not rec.gnss.time[0] < mid - L / 2 < mid + L / 2 < rec.gnss.time[-1]:
            res.notes.append(f"GNSS outage of {L:g} s not run: longer than the GNSS record "
                             "allows (fixes needed on both sides)")
            continue
        progress(f"level 2 with a {L:g} s GNSS outage")
        d, _ = level2_replay(rec, res.down[att], [(mid - L / 2, mid + L / 2)], accel_bias=ab,
                             yaw=yaw)
        d["window_s"] = [mid - L / 2, mid + L / 2]
        res.level2_outages[f"{L:g}s"] = d


def settled_start(rec: Recording, skip_fraction: float) -> float:
    """Time (s, the recording's axis) after the first ``skip_fraction`` of the recording."""
    return rec.time[0] + skip_fraction * (rec.time[-1] - rec.time[0])


def settled_mask(rec: Recording, skip_fraction: float) -> np.ndarray:
    """The scored samples after the first ``skip_fraction`` of the recording."""
    return rec.scored_mask & (rec.time >= settled_start(rec, skip_fraction))


def settled_scores(res: ReplayResult, names: Iterable[str], skip_fraction: float = 0.1,
                   ) -> dict:
    """Tilt RMS (rad) and, where available, horizontal position (m) and velocity (m/s)
    RMS after the first ``skip_fraction`` of the recording.

    ``names``: estimators, ``peer:<name>`` entries of ``res.down``; ``"gnss_alone"``
    gives the GNSS fixes' own errors.  Level 2 of an estimator (``level2``: kf_full,
    kf_reduced, mc) is computed with its attitude (and accelerometer-bias estimate)
    through :func:`level2_replay`; pyins uses its own position and velocity.
    """
    rec = res.recording
    if not res.scored:
        raise ValueError(f"{rec.name}: no reference to score against")
    t_cut = settled_start(rec, skip_fraction)
    m = settled_mask(rec, skip_fraction)
    ref = rec.reference_down_imu
    tr = rec.reference.track
    out = {}
    g = rec.gnss
    for n in names:
        s = {}
        if n in res.down:
            s["tilt_rms_rad"] = metrics.inclination_rms(res.down[n], ref, m)
        if tr is not None and g is not None:
            keep = (g.time >= rec.time[0]) & (g.time <= rec.time[-1])
            tg = g.time[keep]
            late = tg >= t_cut
            x_ref = interp_rows(tg, tr.time, tr.position_ned)
            v_ref = interp_rows(tg, tr.time, tr.velocity_ned)
            xv = None
            if n == "gnss_alone":
                xv = g.position_ned[keep], g.velocity_ned[keep]
            elif n.startswith("peer:") and n[5:] in res.nav:
                xv = res.nav[n[5:]].position_ned, res.nav[n[5:]].velocity_ned
            elif n in res.down and not n.startswith("peer:"):
                o = res.outputs.get(n)
                l2, _ = level2_replay(rec, res.down[n], score_after_s=t_cut,
                                      accel_bias=None if o is None else o.accel_bias,
                                      yaw=None if o is None else o.yaw)
                s["level2"] = {k: {"position_rms_m": v["rms_horizontal_m"],
                                   "velocity_rms_mps": v["rms_velocity_mps"]}
                               for k, v in l2.items()
                               if k in ("kf_full", "kf_reduced", "mc", "mc_tuned")}
            if xv is not None:
                sc = track_scores(*xv, x_ref, v_ref, late)
                s["position_rms_m"], s["velocity_rms_mps"] = (sc["rms_horizontal_m"],
                                                              sc["rms_velocity_mps"])
        out[n] = s
    return out
