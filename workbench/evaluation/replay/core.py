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
from workbench.data.sensor import realised_biases
from workbench.evaluation.replay.levels import (
    interp_rows,
    track_scores,
    gnss_problems,
    level2_replay,
)
from workbench.evaluation.replay.settings import DEFAULT_ESTIMATOR, ESTIMATORS, FAST_PEERS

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

    @property
    def pyins(self):
        """The python-ins peer's (reference start) PyinsResult, or None."""
        return self.nav.get("pyins")

    def error_deg(self, name: str) -> np.ndarray:
        """Inclination error (deg) of one estimator or peer at every sample, shape (n,)."""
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

    def to_dict(self) -> dict:
        """The CLI.md ``replay`` document (plus extras)."""
        rec = self.recording
        out = {"kind": rec.kind, "name": rec.name, "duration_s": rec.duration_s,
               "rate_hz": rec.rate_hz, "time_origin_s": rec.time_origin_s,
               "reference": None if rec.reference is None else rec.reference.source,
               "samples": rec.n, "scored_samples": int(rec.scored_mask.sum()),
               "default_estimator": self.default_estimator,
               "estimators": self.estimators, "peers": self.peers}
        if self.peer_notes:
            out["peer_notes"] = self.peer_notes
        if self.level2:
            out["level2"] = self.level2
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


def _scores(rec: Recording, d: np.ndarray) -> dict:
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
    try:
        p = peers_pyins.run_pyins(rec, start="levelled" if name == "pyins_levelled"
                                  else "reference")
    except ValueError as e:
        res.peer_notes[name] = f"failed: {e}"
        return
    res.nav[name] = p
    res.down[f"peer:{name}"] = p.down
    res.peers[name] = {**_scores(rec, p.down), "initialisation": p.initialisation,
                       "run_s": p.run_s, "sensor_model": p.sensor_model["source"]}
    if l2_ok:
        tr = rec.reference.track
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
        out = peerlib.run_peers(rec, [p])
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


def replay(rec: Recording, estimators: Iterable[str | Estimator] | None = None,
           peers: Iterable[str] | None = FAST_PEERS, level2: bool = True,
           outages_s: Iterable[float] = (30.0, 60.0), budget: bool = True,
           progress: Callable[[str], None] = lambda msg: None) -> ReplayResult:
    """Run the estimators (and peers, level 2) on one recording and score them.

    Parameters
    ----------
    rec : Recording
        Any reader's output; scoring needs ``rec.reference``.
    estimators : iterable of str or Estimator, optional
        Names of :data:`ESTIMATORS` or :class:`Estimator` objects (default: every
        registered one whose inputs the recording has).
    peers : iterable of str or None
        Peer libraries (:data:`workbench.evaluation.peers.attitude.PEERS` and ``pyins``);
        None or empty: none.
    level2 : bool
        Run level 2 when usable GNSS and a reference trajectory exist.
    outages_s : iterable of float
        GNSS outage lengths (s) inserted, centred at mid-recording, for level 2.
    budget : bool
        Compute :func:`error_budget` when the recording has a full truth.
    progress : callable
        Called with a short message before each step.

    Raises
    ------
    ValueError
        No reference to score against, unknown estimator or peer, an estimator
        asked for whose inputs the recording lacks.
    """
    if rec.reference is None:
        raise ValueError(f"{rec.name}: the recording has no reference attitude to score against")
    if not rec.scored_mask.any():
        raise ValueError(f"{rec.name}: no sample has both a score flag and a reference")
    res = ReplayResult(rec, tuning=Tuning.for_recording(rec))
    bad = gnss_problems(rec)
    if rec.gnss is None:
        res.notes.append("no GNSS in the recording: level 1 only")
    elif bad:
        res.notes.append("GNSS unusable (" + "; ".join(bad) + "): level 1 only")
    ests = _resolve(rec, estimators, res.notes)
    ctx = Context(rec, res.tuning.config, res.tuning.gyro_delay)
    for e in ests:
        progress(f"level 1: {e.name}")
        o = ctx.output(e)
        res.outputs[e.name] = o
        res.down[e.name] = o.down
        res.estimators[e.name] = _scores(rec, o.down)
        if e.name == DEFAULT_ESTIMATOR:
            res.turning = o.turning
    _level1_peers(rec, res, peers, progress)
    l2_ok = level2 and rec.gnss is not None and not bad and rec.reference.track is not None \
        and rec.reference.track.position_ned is not None and rec.reference.yaw is not None
    if l2_ok:
        _level2(rec, res, ctx, outages_s, progress)
    from workbench.evaluation.peers.attitude import NAV_PEERS

    for name in NAV_PEERS:
        if name in (peers or ()):
            progress(f"peer: {name} (INS/GNSS EKF, both levels)")
            _run_pyins_peer(rec, res, l2_ok, name)
    if budget and rec.kind == "navego":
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


def _level2(rec, res, ctx, outages_s, progress) -> None:
    """Level 2 with the best attitude run (closed double deck > open > default)."""
    att = next((n for n in ("double_deck", "paper3_cal_dd") if n in res.down), DEFAULT_ESTIMATOR)
    if att not in res.down:
        res.down[att] = ctx.output(ESTIMATOR_OBJECTS[att]).down
    ab = res.outputs[att].accel_bias if att in res.outputs else None
    progress(f"level 2 (attitude from {att})")
    res.level2, noise = level2_replay(rec, res.down[att], accel_bias=ab)
    res.level2_noise = {**noise, "attitude_from": att,
                        "accel_bias_removed": ab is not None}
    mid = 0.5 * (rec.time[0] + rec.time[-1])
    for L in outages_s:
        L = positive("outage length", L)
        if not rec.gnss.time[0] < mid - L / 2 < mid + L / 2 < rec.gnss.time[-1]:
            res.notes.append(f"GNSS outage of {L:g} s not run: longer than the GNSS record "
                             "allows (fixes needed on both sides)")
            continue
        progress(f"level 2 with a {L:g} s GNSS outage")
        d, _ = level2_replay(rec, res.down[att], [(mid - L / 2, mid + L / 2)], accel_bias=ab)
        d["window_s"] = [mid - L / 2, mid + L / 2]
        res.level2_outages[f"{L:g}s"] = d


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
    t_cut = rec.time[0] + skip_fraction * (rec.time[-1] - rec.time[0])
    m = rec.scored_mask & (rec.time >= t_cut)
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
                                      accel_bias=None if o is None else o.accel_bias)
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


def export_columns(res: ReplayResult, estimator: str | None = None) -> tuple[list, np.ndarray]:
    """Columns and rows of ``--export``: ``time_s, down_x, down_y, down_z`` then extras.

    ``estimator`` defaults to :data:`DEFAULT_ESTIMATOR`.  Extras: ``ref_down_x/y/z``
    (NaN where no reference), ``inclination_error_deg``, ``av_down_x/y/z``,
    ``scored`` (0/1) and, when the estimator disconnects its AV, ``turning`` (0/1).
    Returns ``(header, array of shape (n, k))``.
    """
    estimator = DEFAULT_ESTIMATOR if estimator is None else estimator
    if estimator not in res.down or estimator.startswith("peer:"):
        raise ValueError(f"estimator {estimator!r} was not run (ran: "
                         f"{', '.join(k for k in res.down if not k.startswith('peer:'))})")
    rec = res.recording
    ref = rec.reference_down_imu
    cols = [rec.time[:, None], res.down[estimator], ref, res.error_deg(estimator)[:, None],
            rec.accel_down, rec.scored_mask[:, None].astype(float)]
    head = ["time_s", "down_x", "down_y", "down_z", "ref_down_x", "ref_down_y", "ref_down_z",
            "inclination_error_deg", "av_down_x", "av_down_y", "av_down_z", "scored"]
    o = res.outputs.get(estimator)
    if o is not None and o.turning is not None:
        cols.append(o.turning[:, None].astype(float))
        head.append("turning")
    return head, np.hstack(cols)
