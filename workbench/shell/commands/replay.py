"""``workbench replay``: run the estimators on a real recording and score them."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from workbench.evaluation import replay as lib
from workbench.shell.tables import text_table

NAME = "replay"
HELP = ("run the level-1 (and level-2) estimators and peer libraries on a real recording "
        "(PX4 .ulg, BROAD .hdf5, NaveGo .mat, schema CSV, ArduPilot .bin): scored against "
        "its reference where it has one, judged without truth where it has none")


def add_arguments(p) -> None:
    p.add_argument("file", metavar="FILE", help="the recording")
    p.add_argument("--kind", default="auto",
                   help="auto|ulog|broad|navego|csv|ardupilot (default auto)")
    p.add_argument("--imu", type=int, default=None, metavar="N",
                   help="IMU instance of an ArduPilot log (default: the primary EKF core's IMU, "
                        "else 0)")
    p.add_argument("--estimator", default=None, metavar="NAME",
                   help=f"run only this level-1 estimator (one of {', '.join(lib.ESTIMATORS)}); "
                        f"also the one --export writes (default {lib.DEFAULT_ESTIMATOR})")
    p.add_argument("--peers", default=",".join(lib.FAST_PEERS), metavar="LIST",
                   help="comma-separated peer libraries, 'all' or 'none' (default: the fast "
                        f"ones, {','.join(lib.FAST_PEERS)}; mahony/madgwick are slow; pyins, "
                        f"a full INS/GNSS EKF at both levels, takes about a minute on NaveGo)")
    p.add_argument("--no-level2", action="store_true", help="skip level 2 even with GNSS")
    p.add_argument("--export", default=None, metavar="OUT.csv",
                   help="write time_s,down_x,down_y,down_z,... of the chosen estimator")
    p.add_argument("--strict", action="store_true",
                   help="refuse (exit 2) a recording the reader had to repair: gapped, "
                        "duplicate or unsorted IMU/GNSS time stamps, NaN rows, a truncated "
                        "file (default: repair, run, and list each repair under 'issues')")


def _peers(spec: str):
    from workbench.evaluation.peers.attitude import ALL_PEERS

    s = spec.strip().lower()
    if s in ("none", ""):
        return ()
    if s == "all":
        return tuple(ALL_PEERS)
    return tuple(x.strip() for x in s.split(",") if x.strip())


class _Progress:
    """tqdm bar on stderr advanced by the library's progress messages."""

    def __init__(self, total: int):
        from tqdm import tqdm

        self.bar = tqdm(total=total, file=sys.stderr, unit="step", leave=False,
                        disable=None)   # None: off when stderr is not a terminal

    def __call__(self, msg: str) -> None:
        self.bar.set_description(msg[:40])
        self.bar.update(1)

    def close(self):
        self.bar.close()


def run(args) -> dict:
    from workbench.data import read_recording
    from workbench.shell.report.write import write_atomic

    opts = {} if getattr(args, "imu", None) is None else {"imu": args.imu}
    rec = read_recording(args.file, kind=args.kind, **opts)
    if getattr(args, "strict", False) and rec.repairs():
        found = "; ".join(f"{i.series} {i.code}: {i.message}" for i in rec.repairs())
        raise ValueError(f"{args.file}: --strict: the recording is not clean as recorded "
                         f"({found})")
    bad_gnss = lib.gnss_problems(rec)
    if getattr(args, "strict", False) and bad_gnss:
        raise ValueError(f"{args.file}: --strict: unusable GNSS ({'; '.join(bad_gnss)})")
    est = [args.estimator] if args.estimator else None
    peers = _peers(args.peers)
    total = (len(est) if est else len(lib.ESTIMATORS)) + len(peers) + (
        3 if rec.gnss is not None and not args.no_level2 else 0) + 1
    prog = _Progress(total)
    try:
        res = lib.replay(rec, estimators=est, peers=peers, level2=not args.no_level2,
                         progress=prog)
    finally:
        prog.close()
    out = res.to_dict()
    if args.export:
        head, rows = lib.export_columns(res, args.estimator)
        lines = [",".join(head)]
        lines += [",".join("" if not np.isfinite(v) else f"{v:.9g}" for v in row) for row in rows]
        path = Path(args.export)
        write_atomic({path: ("\n".join(lines) + "\n").encode()})
        out["export"] = {"path": str(path), "columns": head, "rows": int(rows.shape[0])}
    return out


def _f(x, spec=".3f"):
    return "—" if x is None else format(x, spec)


def _scored_table(r: dict) -> str:
    rows = [[n, _f(s["rms_inclination_deg"]), _f(s["max_inclination_deg"], ".2f"),
             _f(s.get("rms_roll_deg")), _f(s.get("rms_pitch_deg"))]
            for n, s in r["estimators"].items()]
    rows += [[f"peer {n}", _f(s["rms_inclination_deg"]), _f(s["max_inclination_deg"], ".2f"),
              _f(s.get("rms_roll_deg")), _f(s.get("rms_pitch_deg"))]
             for n, s in r["peers"].items()]
    rows += [[f"oracle {n} (fed with the truth)", _f(s["rms_inclination_deg"]),
              _f(s["max_inclination_deg"], ".2f"), _f(s.get("rms_roll_deg")),
              _f(s.get("rms_pitch_deg"))] for n, s in r.get("oracles", {}).items()]
    return text_table(["estimator", "incl RMS deg", "max deg", "roll RMS deg",
                       "pitch RMS deg"], rows)


def _unscored_lines(r: dict) -> list[str]:
    """What is judged without a truth (the JSON's ``unscored``)."""
    u = r.get("unscored", {})
    lines = []
    ag, av = u.get("agreement_deg", {}), u.get("av_misfit_deg", {})
    if ag or av:
        names = [n for n in av if not n.startswith("peer:")] + \
            [n for n in av if n.startswith("peer:")]
        rows = [[n + (" (default)" if n == r["default_estimator"] else ""),
                 _f(ag.get(n), ".2f"), _f(av.get(n), ".2f")] for n in names]
        lines += [f"Without a truth: each estimator against {u.get('agreement_with')} and "
                  f"against the accelerometer vertical (whole run):",
                  text_table(["estimator", "vs default deg", "vs AV deg"], rows)]
    inn = u.get("innovation")
    if inn and "nis_mean" in inn:
        lo, hi = inn["nis_band"]
        lines.append(f"Level-2 innovations: NIS mean {inn['nis_mean']:.3f} over "
                     f"{inn['epochs']} axis-epochs (95 % band {lo:.3f}-{hi:.3f}: "
                     f"{'consistent' if inn['consistent'] else 'NOT consistent'}); lag-1 "
                     f"autocorrelation {inn['lag1_autocorrelation']:+.3f} (band "
                     f"±{inn['whiteness_band']:.3f}; {'white' if inn['white'] else 'not white'})")
    elif inn:
        lines.append(f"Level-2 innovations: {inn.get('note')}")
    c = u.get("double_deck_channels")
    if c:
        lines.append("Closed double deck: heading observable "
                     f"{100 * (c['heading_observable_fraction'] or 0):.0f} % of the time; final "
                     "gyro bias " + ", ".join(f"{x:.3f}" for x in c["gyro_bias_final_dps"])
                     + " deg/s (SD over the last half " + ", ".join(
                         f"{x:.3f}" for x in c["gyro_bias_sd_last_half_dps"]) + ")")
    return lines


def _streams_lines(r: dict) -> list[str]:
    st = r.get("streams")
    if not st:
        return []
    d = st.get("gnss_delay_s")
    out = ["Streams: GNSS delay " + ("not identified" if d is None else
           f"{1e3 * d:.0f} ± {1e3 * (st.get('gnss_delay_sd_s') or 0):.0f} ms "
           f"({'applied' if st['gnss_delay_applied'] else 'not significant, not applied'})")]
    if st.get("reference_delay_s") is not None:
        rot = st.get("reference_rotation_deg") or [0, 0, 0]
        out[-1] += (f"; reference clock {1e3 * st['reference_delay_s']:+.1f} ms, mounting "
                    f"roll/pitch/yaw {rot[0]:.2f}/{rot[1]:.2f}/{rot[2]:.2f} deg")
    return out


def render(r: dict) -> str:
    lines = [f"{r['name']} ({r['kind']}): {r['duration_s']:.1f} s at {r['rate_hz']:.3f} Hz, "
             f"reference {r['reference']}, {r['scored_samples']} scored samples", ""]
    ap = r.get("ardupilot")
    if ap:
        lines[-1:-1] = [f"IMU {ap['imu_instance']} of {ap['imu_instances']} ({ap['imu_choice']}); "
                        f"reference {ap.get('reference_attitude')}; scored while "
                        f"{ap['phases']['scoring']}"]
    if r.get("scored", True):
        lines.append(_scored_table(r))
    lines += _unscored_lines(r) if not r.get("scored", True) else []
    lines += _streams_lines(r)
    for n, why in r.get("peer_notes", {}).items():
        lines.append(f"  peer {n}: {why}")
    for note in r.get("notes", []):
        lines.append(f"  {note}")
    if "level2" in r:
        lines += ["", "Level 2 (horizontal, against the reference track):"]
        rows = [[n, _f(s["rms_horizontal_m"], ".2f"), _f(s["rms_velocity_mps"], ".3f"),
                 _f(s["max_horizontal_m"], ".2f")] for n, s in r["level2"].items()]
        lines.append(text_table(["estimator", "pos RMS m", "vel RMS m/s", "max m"], rows))
        for k, d in r.get("level2_outages", {}).items():
            lines.append(f"  GNSS outage {k}: " + ", ".join(
                f"{n} {s['rms_horizontal_m']:.1f} m (end {s['outage_end_error_m'][0]:.1f} m)"
                for n, s in d.items() if isinstance(s, dict) and "outage_end_error_m" in s))
    for n, be in r.get("bias_estimates", {}).items():
        lines.append(f"  bias {n}: gyro " + ", ".join(f"{x:.2f}" for x in be["gyro_bias_dps"])
                     + " deg/s; accel " + ", ".join(f"{x:.1f}" for x in be["accel_bias_mg"])
                     + " mg")
    b = r.get("error_budget")
    if b:
        lines += ["", "Error budget: accelerometer-bias floor "
                      f"{b['accel_bias_floor_deg']:.2f} deg; "
                      f"turning {100 * b['turning_fraction']:.0f}% of the time, RMS "
                      f"{b['rms_turning_deg']:.2f} deg turning / {b['rms_straight_deg']:.2f} deg "
                      f"straight; without gyro bias {b['without_gyro_bias_deg']:.2f}, without "
                      f"accel bias {b['without_accel_bias_deg']:.2f}, without both "
                      f"{b['without_both_deg']:.2f} deg"]
    al = r.get("double_deck_alignment")
    if al and "note" in al:
        lines.append(f"Closed double deck {al['note']}")
    elif al:
        def pm(x, s, spec):
            return ", ".join(f"{a:{spec}} ± {b:{spec}}" for a, b in zip(x, s, strict=True))
        lines.append(f"Closed double deck aligned in motion over {al['window_s']:g} s "
                     f"({al['fixes']} GNSS fixes, chi2/n {al['chi2']:.2f}): gyro bias "
                     f"{pm(al['gyro_bias_dps'], al['sd']['gyro_bias_dps'], '.3f')} deg/s; "
                     f"accel bias {pm(al['accel_bias_mg'], al['sd']['accel_bias_mg'], '.1f')} mg")
    c = r.get("closed_deck_budget")
    if c:
        lines += [f"Closed double deck after the first {100 * c['skip_fraction']:.0f} %: "
                  f"{c['as_run_deg']:.3f} deg as run, {c['unaligned_deg']:.2f} without the "
                  f"alignment; unaligned with the realised biases given "
                  f"{c['biases_given_deg']:.3f} (gyro only {c['gyro_bias_given_deg']:.2f}, "
                  f"accel only {c['accel_bias_given_deg']:.2f}); from an accelerometer-levelled "
                  f"start {c['levelled_start_deg']:.2f} deg; first heading change at "
                  + ("none" if c["first_turn_s"] is None else f"{c['first_turn_s']:.0f} s")]
    t = r["tuning"]
    lines += ["", f"Default level-1 estimator: {r['default_estimator']} "
                  f"({r.get('default_reason', '')})",
              f"Settings: T = {t['T']:g} s, tau = {t['calibration_tau']:g} s, threshold "
                  f"{_f(t['turn_threshold_dps'], '.0f')} deg/s"
              + (f", gyro latency {1e3 * t['gyro_delay_s']:.1f} ms removed"
                 if t.get("gyro_delay_s") else "") + f" — {t['source']}"]
    if "export" in r:
        lines.append(f"Wrote {r['export']['rows']} rows to {r['export']['path']}")
    for i in r.get("issues", []):
        lines.append(f"  reader: {i}")
    return "\n".join(lines)
