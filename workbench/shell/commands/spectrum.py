"""``workbench spectrum``: vibration spectra, predicted vs replayed tilt noise, clipping."""

from __future__ import annotations

NAME = "spectrum"
HELP = ("Welch PSDs of the gyro rates and of the accelerometer-vertical disturbance; the tilt "
        "noise each level-1 filter predicts from it beside the replayed error; vibration and "
        "clipping diagnostics")


def add_arguments(p) -> None:
    from workbench.evaluation.spectrum import FILTER_ESTIMATORS

    p.add_argument("file", metavar="FILE", help="the recording (any kind replay reads)")
    p.add_argument("--kind", default="auto", help="auto|ulog|broad|navego|csv|... (default auto)")
    p.add_argument("--estimator", default=None, metavar="NAME",
                   help=f"only this filter (one of {', '.join(FILTER_ESTIMATORS)}; default all)")
    p.add_argument("--no-replay", action="store_true",
                   help="skip the replay (no measured error, faster)")


def run(args) -> dict:
    from workbench.data import read_recording
    from workbench.evaluation.spectrum import FILTER_ESTIMATORS, spectrum

    rec = read_recording(args.file, kind=args.kind)
    est = [args.estimator] if args.estimator else FILTER_ESTIMATORS
    return spectrum(rec, estimators=est, replay_errors=not args.no_replay).to_dict()


def render(r: dict) -> str:
    from workbench.shell.tables import text_table

    def f(x, spec=".3f"):
        return "—" if x is None else format(x, spec)

    rows = [[n, f(e["T"], ".3g"), f(e["predicted_tilt_rms_deg"]), f(e["replayed_tilt_rms_deg"])]
            for n, e in r["estimators"].items()]
    v = r["vibration"]
    lines = [f"{r['name']} ({r['kind']}) at {r['rate_hz']:.4g} Hz; down from {r['down_source']}",
             "", text_table(["filter", "T s", "predicted tilt RMS deg (AV part)",
                             "replayed RMS deg"], rows), "",
             f"Vibration (specific force minus gravity): peak {v['accel_peak_mps2']:.3g} m/s², "
             f"99th percentile {v['accel_p99_mps2']:.3g} m/s², RMS {v['accel_rms_mps2']:.3g} m/s²; "
             f"clipping: {v['clipping']['accel_samples']} accelerometer, "
             f"{v['clipping']['gyro_samples']} gyro samples flagged"]
    lines += [f"  warning: {w}" for w in v["warnings"]]
    if v["clean"]:
        lines.append("  no clipping flagged and no reading at a common full-scale range")
    return "\n".join(lines)
