"""Report section "Real recordings": every estimator and peer on every shared recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from workbench.evaluation import replay as lib
from workbench.shell.report.content import Figure, Paragraph, Section, Table

__all__ = ["section_recordings"]

_SHOWN = ("paper3_cal", "paper3_cal_dd", "av", "peer:vqf")


def _fig(results):
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(results), 1, figsize=(8, 1.9 * len(results)), squeeze=False)
    for ax, res in zip(axes[:, 0], results, strict=True):
        rec = res.recording
        m = rec.scored_mask
        for name in _SHOWN:
            if name in res.down:
                e = np.where(m, res.error_deg(name), np.nan)
                k = slice(None, None, max(1, rec.time.size // 4000))  # thinned for drawing
                ax.plot(rec.time[k], e[k], lw=0.6, label=name.replace("peer:", ""))
        ax.set_ylabel("deg")
        ax.set_yscale("log")
        ax.set_ylim(1e-2, 90)
        ax.set_title(f"{rec.kind}: {rec.name}", fontsize=8)
        ax.legend(fontsize=6, ncol=4, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return fig


def _fig_flight(res):
    """Tilt error over time (double deck, pyins, VQF) and bias estimates against the truth."""
    import matplotlib.pyplot as plt

    from workbench.core.constants import G0

    rec = res.recording
    fig, ax = plt.subplots(3, 1, figsize=(8, 6.2), sharex=True)
    k = slice(None, None, max(1, rec.time.size // 4000))
    for name in ("double_deck", "peer:pyins", "peer:vqf"):
        if name in res.down:
            ax[0].plot(rec.time[k], res.error_deg(name)[k], lw=0.6,
                       label=name.replace("peer:", ""))
    ax[0].set_yscale("log")
    ax[0].set_ylim(1e-3, 90)
    ax[0].set_ylabel("tilt error (deg)")
    ax[0].legend(fontsize=6, ncol=3, loc="upper right")
    try:
        bg, ba = lib.realised_biases(rec)
    except ValueError:
        bg = ba = None
    dd = res.outputs.get("double_deck")
    p = res.pyins
    for i, c in enumerate("xyz"):
        col = f"C{i}"
        if dd is not None:
            ax[1].plot(rec.time[k], np.rad2deg(dd.gyro_bias[k, i]), color=col, lw=0.8,
                       label=f"double deck {c}")
            ax[2].plot(rec.time[k], dd.accel_bias[k, i] / G0 * 1e3, color=col, lw=0.8)
        if p is not None:
            ax[1].plot(p.bias_time, np.rad2deg(p.gyro_bias[:, i]), color=col, lw=0.8, ls=":",
                       label=f"pyins {c}")
            ax[2].plot(p.bias_time, p.accel_bias[:, i] / G0 * 1e3, color=col, lw=0.8, ls=":")
        if bg is not None:
            ax[1].axhline(np.rad2deg(bg[i]), color=col, lw=0.5, ls="--")
            ax[2].axhline(ba[i] / G0 * 1e3, color=col, lw=0.5, ls="--")
    t_al = None if dd is None else dd.info.get("alignment_time_s")
    if t_al is not None and dd.info.get("alignment") is not None:
        for a in ax:
            a.axvline(t_al, color="0.4", lw=0.6, ls="-.")
        ax[0].text(t_al, 40, " aligned", fontsize=6, color="0.3", va="top")
    ax[1].set_ylabel("gyro bias (deg/s)")
    ax[2].set_ylabel("accel bias (mg)")
    ax[1].legend(fontsize=6, ncol=6, loc="lower right")
    ax[2].set_xlabel("time (s)")
    ax[0].set_title(f"{rec.name}: closed double deck vs python-ins (full INS/GNSS EKF); "
                    "dashed: truth", fontsize=8)
    fig.tight_layout()
    return fig


#: What the flight verdict compares, after the first 10 % (:func:`_flight_finding`).
FLIGHT_SCORES = ("double_deck", "peer:pyins", "peer:pyins_oracle", "gnss_alone")


def _flight_finding(res, Finding):
    """The verdict "double deck vs a full INS/GNSS Kalman filter on a flight".

    The double deck's level 2 is the compensation cascade designed from the flight's
    identified noise (``mc_tuned``); the cascade at the scenario's time constants
    (``mc``) and the full steady-state KF (``kf_full``) are given beside it."""
    s = res.settled_scores(FLIGHT_SCORES)
    dd, py, gn = s["double_deck"], s["peer:pyins"], s["gnss_alone"]
    orc = s.get("peer:pyins_oracle", {})
    l2, mc, kf = dd["level2"]["mc_tuned"], dd["level2"]["mc"], dd["level2"]["kf_full"]
    tilt = dd["tilt_rms_rad"] / py["tilt_rms_rad"]
    pos = l2["position_rms_m"] / py["position_rms_m"]
    vel = l2["velocity_rms_mps"] / py["velocity_rms_mps"]
    speed = res.pyins.run_s / res.outputs["double_deck"].info["run_s"]
    met = tilt <= 2 and pos <= 1.5 and vel <= 1.5 and \
        l2["velocity_rms_mps"] < gn["velocity_rms_mps"]

    def ratio(x, key, unit):
        return f"{x[key]:.3g} {unit} ({x[key] / py[key]:.2f}×)"
    return Finding(
        "double deck vs a full INS/GNSS Kalman filter on a flight",
        "“… the proposed compensation scheme … is not inferior to the scheme of optimal "
        "Kalman filtering” (here against python-ins, a full feedback EKF with bias states, "
        "both started only from what the aircraft has: GNSS, the IMU's own levelling and "
        "heading search, the log's own noise figures)",
        f"{res.recording.name}, settled (after the first 10 %): tilt RMS "
        f"{np.rad2deg(dd['tilt_rms_rad']):.3f}° vs {np.rad2deg(py['tilt_rms_rad']):.3f}° "
        f"({tilt:.2f}×); level 2 designed from the flight's identified noise (mc_tuned): "
        f"horizontal position {l2['position_rms_m']:.2f} m vs {py['position_rms_m']:.2f} m "
        f"({pos:.2f}×), velocity {l2['velocity_rms_mps']:.3f} vs "
        f"{py['velocity_rms_mps']:.3f} m/s ({vel:.2f}×; GNSS alone "
        f"{gn['velocity_rms_mps']:.3f} m/s); the cascade at the scenario's time constants "
        f"(mc) {ratio(mc, 'position_rms_m', 'm')}, {ratio(mc, 'velocity_rms_mps', 'm/s')}, "
        f"kf_full {ratio(kf, 'position_rms_m', 'm')}, {ratio(kf, 'velocity_rms_mps', 'm/s')}; "
        f"level 1 runs {speed:.0f}× faster" + _oracle_words(orc)
        + _closed_budget_words(res, py["tilt_rms_rad"]),
        "confirmed" if met else "not confirmed",
        short=f"settled: tilt {tilt:.2f}×, position {pos:.2f}×, velocity {vel:.2f}× "
              f"python-ins (both from the aircraft's data)")


def _oracle_words(orc: dict) -> str:
    """python-ins started from the truth: the upper anchor, shown beside, never judged."""
    if "tilt_rms_rad" not in orc:
        return ""
    return (f". Upper anchor (not in the verdict): python-ins started from the truth's "
            f"initial state and the file's own error model, tilt "
            f"{np.rad2deg(orc['tilt_rms_rad']):.3f}°, position {orc['position_rms_m']:.2f} m, "
            f"velocity {orc['velocity_rms_mps']:.3f} m/s")


def _closed_budget_words(res, pyins_tilt_rad: float) -> str:
    """What the closed deck's tilt gap is made of (:func:`closed_deck_budget`), in words."""
    c = res.closed_budget
    if not c:
        return ""
    py = np.rad2deg(pyins_tilt_rad)
    turn = "" if c["first_turn_s"] is None else \
        f"; before the first heading change ({c['first_turn_s']:.0f} s) the horizontal " \
        "accelerometer bias is not observable to the deck's channels"
    aligned = "" if "alignment_s" not in c else \
        (f". The in-motion alignment over the first {c['alignment_s']:.0f} s is what "
         f"closes the gap: without it the deck reaches {c['unaligned_deg']:.2f}°")
    return (f"{aligned}; without the alignment but with the file's realised biases "
            f"given, {c['biases_given_deg']:.3f}° ({c['biases_given_deg'] / py:.2f}× "
            f"python-ins): the unaligned gap is the convergence of the bias channels "
            f"(gyro bias given {c['gyro_bias_given_deg']:.2f}°, accelerometer bias given "
            f"{c['accel_bias_given_deg']:.2f}°){turn}")


def _settings(c) -> str:
    """One-line description of a Level1Config's time constants, threshold and gates."""
    out = [f"T = {c.T:g} s", f"tau = {c.calibration_tau:g} s",
           "no yaw-rate threshold" if c.turn_threshold is None
           else f"threshold {np.rad2deg(c.turn_threshold):.0f} deg/s"]
    if c.accel_gate is None and c.angle_gate is None:
        out.append("no acceleration gate")
    else:
        g = []
        if c.accel_gate is not None:
            g.append(f"| |f| - g | > {c.accel_gate:g} m/s²")
        if c.angle_gate is not None:
            g.append(f"AV-estimate angle > {np.rad2deg(c.angle_gate):.0f} deg")
        out.append("AV cut while " + " or ".join(g) +
                   ("" if c.gate_tau is None else f" (f low-passed, {c.gate_tau:g} s)") +
                   ("" if c.gate_timeout is None else f", at most {c.gate_timeout:g} s"))
    return ", ".join(out)


def jobs(opts) -> tuple[list[tuple[str, bool]], str | None]:
    """The recordings to replay, as ``(path, use_cache)`` jobs, or ``[]`` and the reason."""
    try:
        folder = lib.data_dir()
    except ValueError as e:
        return [], str(e)
    use_cache = getattr(opts, "cache", True)
    return [(str(p), use_cache) for p in lib.recordings_in(folder)], None


def run_job(job: tuple[str, bool]):
    """Replay one recording with every estimator and peer; None if it has no reference.

    With ``use_cache`` the result comes from (or goes to) the report cache
    (:mod:`workbench.shell.report.cache`), keyed by the file's hash, the replay
    configuration and code, and the package versions.
    """
    from workbench.data import read_recording
    from workbench.evaluation.peers.attitude import PEERS
    from workbench.shell.report import cache

    path, use_cache = job

    def compute():
        rec = read_recording(path)
        if rec.reference is None:
            return None
        # pyins from the aircraft's data, and from the truth (the oracle, shown beside)
        nav = ("pyins", "pyins_oracle") if rec.gnss is not None and rec.kind == "navego" \
            else ()
        res = lib.replay(rec, peers=tuple(PEERS) + nav)
        if res.pyins is not None and "double_deck" in res.outputs:
            res.settled_scores(FLIGHT_SCORES)    # here, in the worker, not in assemble
        return res

    if not use_cache:
        return compute()
    config = {"estimators": list(lib.ESTIMATORS), "peers": list(PEERS),
              "navego_peers": ["pyins", "pyins_oracle"], "call": "replay"}
    return cache.cached(cache.replay_key(path, config), compute)


def job_cost(job: tuple[str, bool]) -> float:
    """Rough cost (s, cold, one core) of a job, for submitting the long ones first
    (measured: NaveGo with python-ins twice about 90 s, a BROAD trial 6-11 s, the PX4,
    ArduPilot and CSV logs 3-4 s)."""
    suffix = Path(job[0]).suffix.lower()
    return {".mat": 90.0, ".hdf5": 9.0, ".h5": 9.0}.get(suffix, 3.0)


def section_recordings(opts, progress):
    """Replay every recording of the shared data folder; table, figures, findings."""
    todo, why = jobs(opts)
    results = []
    for job in todo:
        progress(f"real recordings: {job[0]}")
        results.append(run_job(job))
    return assemble(opts, results, progress, why)


#: Recordings per table of the inclination comparison (keeps every table on the page).
RECORDINGS_PER_TABLE = 5


def recording_labels(results) -> list[str]:
    """Short column labels: "BROAD 02" from the trial number, else the kind; unique."""
    kinds = {"broad": "BROAD", "navego": "NaveGo", "ulog": "PX4", "ardupilot": "ArduPilot",
             "csv": "CSV"}
    out = []
    for r in results:
        k = kinds.get(r.recording.kind, r.recording.kind)
        lab = f"{k} {r.recording.name.split('_')[0]}" if r.recording.kind == "broad" else k
        n = sum(o == lab or o.startswith(lab + " (") for o in out)
        out.append(lab if n == 0 else f"{lab} ({n + 1})")
    return out


def _glance(label: str, r) -> dict:
    """The estimator the replay chose for this log (``default_estimator``: the closed deck
    where the log has GNSS velocity) against the best peer on it (whole-run)."""
    d = r.default_estimator
    ours = r.estimators.get(d, {}).get("rms_inclination_deg")
    scored = {n: v["rms_inclination_deg"] for n, v in r.peers.items()
              if v.get("rms_inclination_deg") is not None and n != "vqf_aligned"}
    best = min(scored, key=scored.get) if scored else None
    own = {n: v["rms_inclination_deg"] for n, v in r.estimators.items()
           if v.get("rms_inclination_deg") is not None and not n.endswith("_oracle")}
    best_own = min(own, key=own.get) if own else None
    return {"label": label, "name": r.recording.name, "default": d, "default_deg": ours,
            "best_peer": best, "best_peer_deg": scored.get(best),
            "best_own": best_own, "best_own_deg": own.get(best_own)}


def _inclination_tables(s, results, names, peers) -> list[str]:
    """The recordings' key table, then estimators as rows and at most
    :data:`RECORDINGS_PER_TABLE` recordings as columns per table; returns the labels."""
    labels = recording_labels(results)
    s.add(Table(["label", "recording", "kind", "reference"],
                [[labels[i], r.recording.name + (" *" if r.tuning.is_training_data else ""),
                  r.recording.kind,
                  r.recording.reference.source if r.recording.reference is not None else "—"]
                 for i, r in enumerate(results)],
                caption="The recordings, by the labels the tables below use (* tuning data)."))
    # estimators as rows, recordings as columns, at most RECORDINGS_PER_TABLE per table
    for k in range(0, len(results), RECORDINGS_PER_TABLE):
        part = list(range(k, min(k + RECORDINGS_PER_TABLE, len(results))))
        rows = []
        for n in [*names, *peers]:
            is_peer = n in peers and n not in names
            cells = [(results[i].peers if is_peer else results[i].estimators).get(n)
                     for i in part]
            if all(c is None for c in cells):
                continue
            rows.append([n + (" (peer)" if is_peer else ""),
                         *("—" if c is None else f"{c['rms_inclination_deg']:.2f}"
                           for c in cells)])
        s.add(Table(["estimator", *(labels[i] for i in part)], rows,
                    caption="Whole-run inclination RMS (deg, every scored sample) of every "
                            "estimator and peer."))
    return labels


def _share_verdict(wins: int, of: int) -> str:
    """Confirmed on every trial, partly on some, not confirmed on none."""
    if wins == of:
        return "confirmed"
    return f"{'partly' if wins else 'not confirmed'} ({wins}/{of})"


def _broad_default_finding(broad, Finding) -> list:
    """The default estimator against VQF over the BROAD trials not used for tuning."""
    d = lib.DEFAULT_ESTIMATOR
    test = [r for r in broad if not r.tuning.is_training_data and "vqf" in r.peers
            and d in r.estimators]
    if not test:
        return []

    def mean(key, peer=False):
        return float(np.mean([(r.peers if peer else r.estimators)[key]["rms_inclination_deg"]
                              for r in test]))

    ours, vqf = mean(d), mean("vqf", True)
    aligned = ""
    if all("vqf_aligned" in r.peers for r in test):
        va = mean("vqf_aligned", True)
        aligned = f"; VQF fed the same latency-compensated gyro {va:.3f}° ({ours / va:.2f}×)"
    delay = test[0].tuning.gyro_delay
    return [Finding(
        "The default level-1 estimator is as good as VQF on the BROAD test trials",
        "(a workbench target, not the paper's claim)",
        f"{d}: mean inclination RMS {ours:.3f}° over the {len(test)} trials not used for "
        f"tuning, VQF {vqf:.3f}° ({ours / vqf:.2f}×){aligned}; the gyro's latency "
        f"({1e3 * delay:.1f} ms, identified on the training trials) is removed before the "
        f"workbench's estimators",
        "confirmed" if ours <= vqf else "not confirmed",
        short=f"{ours:.3f}° against VQF's {vqf:.3f}° (whole-run)")]


def _recording_support(rec):
    """:func:`workbench.analysis.claims.recording_support` of a recording: airborne = its
    scored samples (ArduPilot: flying and armed, before an impact), a crash = an impact."""
    from workbench.analysis.claims import recording_support

    phases = (rec.metadata.get("ardupilot") or {}).get("phases") or {}
    return recording_support(rec.time, rec.scored_mask,
                             None if rec.gnss is None else rec.gnss.time,
                             crashed=phases.get("impact_s") is not None)


def _budget_tables(s, r) -> None:
    """The error-budget tables of one recording with truth (default estimator, closed deck)."""
    if r.budget:
        b = r.budget
        s.add(Table(["error-budget item", "value"], [
            ["realised gyro bias (deg/s)", ", ".join(f"{x:.2f}" for x in b["gyro_bias_dps"])],
            ["realised accel bias (mg)", ", ".join(f"{x:.1f}" for x in b["accel_bias_mg"])],
            ["accelerometer-bias floor of the AV (deg)", f"{b['accel_bias_floor_deg']:.2f}"],
            ["time turning", f"{100 * b['turning_fraction']:.0f} %"],
            [f"{b['estimator']} RMS turning / straight (deg)",
             f"{b['rms_turning_deg']:.2f} / {b['rms_straight_deg']:.2f}"],
            ["AV RMS turning / straight (deg)",
             f"{b['av_rms_turning_deg']:.2f} / {b['av_rms_straight_deg']:.2f}"],
            [f"{b['estimator']} without gyro bias (deg)", f"{b['without_gyro_bias_deg']:.2f}"],
            [f"{b['estimator']} without accel bias (deg)",
             f"{b['without_accel_bias_deg']:.2f}"],
            [f"{b['estimator']} without both (deg)", f"{b['without_both_deg']:.2f}"]],
            caption=f"{r.recording.name}: whole-run error budget (biases realised in the "
                    f"file, estimated against the truth)."))
    if r.closed_budget:
        c = r.closed_budget
        rows = [["as run", f"{c['as_run_deg']:.3f}"],
                ["without the in-motion alignment", f"{c['unaligned_deg']:.2f}"],
                ["unaligned, realised biases given (bias channels frozen)",
                 f"{c['biases_given_deg']:.3f}"],
                ["unaligned, gyro bias given", f"{c['gyro_bias_given_deg']:.2f}"],
                ["unaligned, accelerometer bias given", f"{c['accel_bias_given_deg']:.2f}"],
                ["accelerometer-levelled start", f"{c['levelled_start_deg']:.2f}"]]
        if "alignment_s" in c:
            def pm(e, sd, spec):
                return ", ".join(f"{a:{spec}} ({b:{spec}})" for a, b in zip(e, sd, strict=True))
            rows += [["alignment's gyro-bias error (SD), deg/s",
                      pm(c["alignment_gyro_bias_error_dps"], c["alignment_gyro_bias_sd_dps"],
                         ".3f")],
                     ["alignment's accel-bias error (SD), mg",
                      pm(c["alignment_accel_bias_error_mg"], c["alignment_accel_bias_sd_mg"],
                         ".1f")]]
        s.add(Table(["closed double deck, settled (after the first "
                     f"{100 * c['skip_fraction']:.0f} %)", "inclination RMS (deg)"], rows,
                    caption=f"{r.recording.name}: what the closed double deck's tilt error "
                            f"is made of; first heading change at "
                            + ("none" if c["first_turn_s"] is None
                               else f"{c['first_turn_s']:.0f} s")
                            + ". Bias errors against the biases realised in the file; the "
                              "SDs are the alignment's own posterior."))


def assemble(opts, results, progress, why: str | None = None):
    """The section from the replay results of :func:`run_job` (in :func:`jobs` order)."""
    from workbench.evaluation.peers.attitude import PEERS
    from workbench.shell.report.build import SECTION_TITLES, Finding

    s = Section(SECTION_TITLES[6])
    if why is not None:
        s.add(Paragraph(f"Not computed: {why}."))
        return s, []
    results = [r for r in results if r is not None]
    s.add(Paragraph(
        "Inclination error (angle between the estimated and the reference gravity direction, "
        "heading excluded), RMS over the scored samples (BROAD: 'movement' with optical truth; "
        "NaveGo: simulator truth; PX4: the flight controller's EKF2, not ground truth; "
        "ArduPilot: the flight controller's EKF3 attitude of the IMU board (XKQ), again not "
        "ground truth, scored while flying (the autopilot's STAT.isFlying), before the impact "
        "and while the EKF is the active AHRS). "
        f"Level-1 settings: BROAD {_settings(lib.BROAD_CONFIG)}, tuned on the rotation trials "
        f"{', '.join(lib.BROAD_TRAINING)} only (marked *); the translation and disturbed trials "
        f"are test data. BROAD's gyro lags its accelerometer and the optical reference by "
        f"{1e3 * lib.BROAD_GYRO_DELAY_S:.1f} ms (one sample period, identified on the same "
        f"training trials): every workbench estimator gets the gyro advanced by that much "
        f"(causal linear extrapolation), the peers get the samples as recorded, and "
        f"vqf_aligned is VQF on the compensated gyro. "
        f"Flight recordings: {_settings(lib.FLIGHT_CONFIG)}, a priori. "
        "paper3_cal_nogate is paper3_cal with the acceleration gate off (the AV is then cut "
        "only by the yaw rate, as in the paper). paper3_inertial is the paper's formula "
        "x̂ = x_GV − F(p)(x_GV − x_AV) with the same F and T, applied to gravity vectors in the "
        "frame of the first sample propagated by the gyros, where the GV is constant — the "
        "linear filter then never mixes components as the sensor turns; start-up rest gyro "
        "bias removed, no turn disconnection, no calibration. paper3_inertial_cal is the paper's "
        "whole level 1 in that frame: the same plus turn disconnection (filter frozen, vertical "
        "carried by the gyros) and in-flight calibration (the bias across the vertical from the "
        "rate of the filtered vertical), with paper3_cal's threshold and τ."))
    names = [n for n in lib.ESTIMATORS if any(n in r.estimators for r in results)]
    peers = [n for n in (*PEERS, "vqf_aligned") if any(n in r.peers for r in results)]
    labels = _inclination_tables(s, results, names, peers)
    s.facts["recordings"] = [_glance(labels[i], r) for i, r in enumerate(results)]
    for r in results:
        for n, why in r.peer_notes.items():
            s.add(Paragraph(f"{r.recording.name}: peer {n} did not run ({why})."))
    findings = []
    for r in results:
        if r.level2:
            l2 = dict(r.level2)
            rows = [[k, f"{v['rms_horizontal_m']:.2f}", f"{v['rms_velocity_mps']:.3f}",
                     *(f"{r.level2_outages[o][k]['rms_horizontal_m']:.1f}"
                       if k in r.level2_outages[o] else "—"
                       for o in r.level2_outages)] for k, v in l2.items()]
            s.add(Table(["level 2", "pos RMS (m)", "vel RMS (m/s)",
                         *(f"pos RMS with {o} outage (m)" for o in r.level2_outages)], rows,
                        caption=f"{r.recording.name}: whole-run horizontal errors against the "
                                f"reference "
                                f"track (S_a {r.level2_noise['S_a']:.2g} m²/s⁵, "
                                f"{r.level2_noise['S_a_source']}; "
                                f"attitude from {r.level2_noise['attitude_from']}, yaw "
                                f"from the reference)."))
            best = min((k for k in l2 if k not in ("gnss_alone", "ins_alone", "pyins")),
                       key=lambda k: l2[k]["rms_horizontal_m"])
            g = l2["gnss_alone"]["rms_horizontal_m"]
            sup = _recording_support(r.recording)
            findings.append(Finding(
                "Level 2 improves on GNSS alone; compensation cascade vs Kalman (real recording)",
                "“… by the accuracy of the error estimate of the coordinate and velocity, the "
                "proposed compensation scheme … is not inferior to the scheme of optimal Kalman "
                "filtration …”",
                f"{r.recording.name}, whole-run: best {best} "
                f"{l2[best]['rms_horizontal_m']:.2f} m RMS vs "
                f"GNSS alone {g:.2f} m; mc {l2['mc']['rms_horizontal_m']:.2f} m vs kf_full "
                f"{l2['kf_full']['rms_horizontal_m']:.2f} m; {sup.reason}",
                ("confirmed" if l2[best]["rms_horizontal_m"] < g else "not confirmed")
                if sup.judged else f"not judged: {sup.reason}",
                short=f"{r.recording.name}: {best} {l2[best]['rms_horizontal_m']:.2f} m "
                      f"against GNSS {g:.2f} m (whole-run)"))
        _budget_tables(s, r)
    broad = [r for r in results if r.recording.kind == "broad"]
    general = ("mahony", "madgwick", "complementary", "imufusion")
    if broad:
        wins = [r for r in broad if all(r.estimators["paper3_cal"]["rms_inclination_deg"] <
                                        r.peers[p]["rms_inclination_deg"]
                                        for p in general if p in r.peers)]
        findings.append(Finding(
            "The paper's scheme with calibration beats general-purpose filters on BROAD",
            "(a workbench target, not the paper's claim)",
            f"paper3_cal below Mahony, Madgwick, Complementary and imufusion on {len(wins)} of "
            f"{len(broad)} BROAD trials",
            _share_verdict(len(wins), len(broad)),
            short=f"paper3_cal wins {len(wins)} of {len(broad)} trials"))
        if all("paper3_inertial" in r.estimators for r in broad):
            def rms(r, n):
                return r.estimators[n]["rms_inclination_deg"]
            wins_i = [r for r in broad if all(rms(r, "paper3_inertial") <
                                              r.peers[p]["rms_inclination_deg"]
                                              for p in general if p in r.peers)]
            vq = [r for r in broad if "vqf" in r.peers]
            near = [r for r in vq if rms(r, "paper3_inertial") <= 1.25 * r.peers["vqf"][
                "rms_inclination_deg"]]
            findings.append(Finding(
                "The paper's formula in a non-rotating frame beats general-purpose filters "
                "on BROAD",
                "(a workbench target, not the paper's claim)",
                f"paper3_inertial below Mahony, Madgwick, Complementary and imufusion on "
                f"{len(wins_i)} of {len(broad)} trials; within 25 % of VQF on {len(near)} of "
                f"{len(vq)} (" + ", ".join(
                    f"{r.recording.name[:2]} {rms(r, 'paper3_inertial'):.2f}° vs "
                    f"{r.peers['vqf']['rms_inclination_deg']:.2f}°" for r in vq) + ")",
                _share_verdict(len(wins_i), len(broad)),
                short=f"wins {len(wins_i)} of {len(broad)}; within 25 % of VQF on "
                      f"{len(near)} of {len(vq)}"))
        findings.extend(_broad_default_finding(broad, Finding))
    nav = [r for r in results if r.budget]
    for r in nav:
        e = r.estimators
        findings.append(Finding(
            "Turn disconnection keeps the vertical through coordinated turns",
            "“… under certain fixed values of the angular velocity of the turn ψ the "
            "compensation scheme is disconnect.”",
            f"{r.recording.name}, whole-run: AV {e['av']['rms_inclination_deg']:.2f}°, paper3_cal "
            f"{e['paper3_cal']['rms_inclination_deg']:.2f}°, double deck "
            f"{e.get('paper3_cal_dd', {}).get('rms_inclination_deg', float('nan')):.2f}°, "
            f"VQF {r.peers.get('vqf', {}).get('rms_inclination_deg', float('nan')):.2f}°; "
            f"in frame I: formula alone "
            f"{e.get('paper3_inertial', {}).get('rms_inclination_deg', float('nan')):.2f}°, "
            f"whole scheme "
            f"{e.get('paper3_inertial_cal', {}).get('rms_inclination_deg', float('nan')):.2f}°; "
            f"accelerometer-bias floor {r.budget['accel_bias_floor_deg']:.2f}°",
            "confirmed" if e["paper3_cal"]["rms_inclination_deg"] <
            0.6 * e["av"]["rms_inclination_deg"] else "not confirmed",
            short=f"{r.recording.name}: paper3_cal {e['paper3_cal']['rms_inclination_deg']:.2f}° "
                  f"against the AV's {e['av']['rms_inclination_deg']:.2f}° (whole-run)"))
    for r in results:
        if r.pyins is not None and "double_deck" in r.outputs:
            findings.append(_flight_finding(r, Finding))
            sc = r.settled_scores(FLIGHT_SCORES)
            s.facts.setdefault("settled", []).append({
                "name": r.recording.name,
                "double_deck_deg": float(np.rad2deg(sc["double_deck"]["tilt_rms_rad"])),
                "pyins_deg": float(np.rad2deg(sc["peer:pyins"]["tilt_rms_rad"]))})
            s.add(Figure.of(_fig_flight(r), caption=(
                f"{r.recording.name}: tilt error of the closed double deck, python-ins and VQF; "
                "gyro and accelerometer bias estimates of the double deck (solid) and python-ins "
                "(dotted) against the biases realised in the file (dashed).")))
    if results:
        s.add(Figure.of(_fig(results),
                     caption="Inclination error over time (scored samples; log scale)."))
    return s, findings
