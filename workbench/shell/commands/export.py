"""``workbench export``: the designed estimators as C99 flight code, optionally checked."""

from __future__ import annotations

import math
import sys

NAME = "export"
HELP = ("write the level-1 any-orientation estimator and the level-2 cascade and steady-state "
        "KF, designed for a scenario, as self-contained C99 (workbench_filters.h/.c); "
        "--check compiles them and compares them sample by sample with the Python engines")

#: Targets of the level-1 check (rad): largest angle between C and Python down vectors.
TARGETS_RAD = {"double": 1e-9, "float": 1e-4}


def _default_estimator() -> str:
    from workbench.tools.export import LEVEL1_ESTIMATORS
    from workbench.evaluation.replay import DEFAULT_ESTIMATOR

    return DEFAULT_ESTIMATOR if DEFAULT_ESTIMATOR in LEVEL1_ESTIMATORS else LEVEL1_ESTIMATORS[0]


def add_arguments(p) -> None:
    p.add_argument("--target", required=True, metavar="LANG",
                   help="code to generate: c (the only target)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="folder for workbench_filters.h and workbench_filters.c (created if "
                        "missing; required unless --check)")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario TOML the estimators are designed for (default: shipped)")
    p.add_argument("--estimator", default=None, metavar="NAME",
                   help="level-1 any-orientation form: paper3_inertial_cal (default unless "
                        "replay's default is another supported form) or paper3_inertial")
    p.add_argument("--rate-hz", type=float, default=None, metavar="F",
                   help="IMU rate the level-1 code runs at (Hz; default the scenario's "
                        "imu.rate_hz)")
    p.add_argument("--gnss-rate-hz", type=float, default=None, metavar="F",
                   help="GNSS rate of the level-2 code (Hz; default the scenario's "
                        "gnss.rate_hz)")
    p.add_argument("--precision", default="double", metavar="P", help="double (default) or float")
    p.add_argument("--check", action="store_true",
                   help="compile with cc -std=c99 -Wall -Wextra -Werror and a generated harness, "
                        "run it and the Python engines on the same inputs, report the differences")
    p.add_argument("--recording", default=None, metavar="FILE",
                   help="with --check: run level 1 on this recording (PX4/BROAD/NaveGo/CSV) "
                        "instead of the simulated flight")
    p.add_argument("--seed", type=int, default=1, help="seed of the simulated check flight")
    p.add_argument("--duration-s", type=float, default=600.0, metavar="S",
                   help="length of the simulated check flight (s, at most the mission; "
                        "default 600)")


def run(args) -> dict:
    from workbench.tools.export import LEVEL1_ESTIMATORS, PRECISIONS, generate_c
    from workbench.tools.export.codegen import write_files
    from workbench.tools.export.design import inertial_design, level2_designs
    from workbench.scenario import as_scenario

    if args.target != "c":
        raise ValueError(f"unknown --target {args.target!r}; supported: c")
    if args.precision not in PRECISIONS:
        raise ValueError(f"unknown --precision {args.precision!r}; choose double or float")
    if args.out is None and not args.check:
        raise ValueError("--out DIR is required (or give --check)")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if not (math.isfinite(args.duration_s) and args.duration_s > 0):
        raise ValueError(f"--duration-s must be positive and finite, got {args.duration_s!r}")
    if args.recording is not None and not args.check:
        raise ValueError("--recording is used only with --check")
    est = args.estimator or _default_estimator()
    if est not in LEVEL1_ESTIMATORS:
        raise ValueError(f"estimator {est!r} cannot be exported: the supported any-orientation "
                         f"forms are {', '.join(LEVEL1_ESTIMATORS)}")
    for name, v in (("--rate-hz", args.rate_hz), ("--gnss-rate-hz", args.gnss_rate_hz)):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive and finite, got {v!r}")
    sc = as_scenario(args.scenario)
    l1 = inertial_design(sc, est, args.rate_hz, args.scenario)
    mc, kf = level2_designs(sc, args.gnss_rate_hz, args.scenario)
    out = {"target": "c", "precision": args.precision, "estimator": est,
           "rate_hz": l1.rate_hz, "gnss_rate_hz": mc.rate_hz, "T": l1.T,
           "scenario": l1.provenance.scenario_path,
           "scenario_sha256": l1.provenance.scenario_sha256,
           "level1_features": _features(l1), "files": []}
    if args.out is not None:
        paths = write_files(generate_c(l1, mc, kf, args.precision), args.out)
        out["files"] = [str(p) for p in paths]
    if args.check:
        from workbench.tools.export.check import check_export

        print("export: compiling and running the check ...", file=sys.stderr)
        r = check_export(l1, mc, kf, args.precision, sc, seed=args.seed,
                         duration_s=args.duration_s, recording=args.recording)
        target = TARGETS_RAD[args.precision]
        out = {"compiler": r.compiler, "precision": r.precision,
               "level1": {"max_angle_diff_rad": r.max_angle_diff_rad,
                          "ns_per_sample_c": r.ns_per_sample_c,
                          "ns_per_sample_python": r.ns_per_sample_python,
                          "target_rad": target, "met": r.max_angle_diff_rad <= target,
                          "source": r.source, "samples": r.samples},
               "level2": {"max_abs_diff": r.level2_max_abs_diff,
                          "by_estimator": r.level2_max_abs_diff_by_estimator,
                          "max_abs_value": r.level2_max_abs_value,
                          "epochs": r.level2_epochs},
               "export": out}
    return out


def _features(l1) -> dict:
    """What of level 1 is exported (degrees at display): calibration, turns, gate."""
    deg = lambda x: None if x is None else float(math.degrees(x))  # noqa: E731
    gate = None
    if l1.gated:
        gate = {"accel_gate_mps2": l1.accel_gate, "angle_gate_deg": deg(l1.angle_gate),
                "timeout_s": l1.gate_timeout, "gate_tau_s": l1.gate_tau,
                "gravity_mps2": l1.gravity}
    turns = None
    if l1.turn_threshold is not None:
        turns = {"threshold_dps": deg(l1.turn_threshold),
                 "release_dps": deg(l1.turn_release if l1.turn_release is not None
                                    else l1.turn_threshold),
                 "lowpass_s": l1.turn_tau}
    return {"calibration_tau_s": l1.calibration_tau, "turns": turns, "gate": gate}


def _features_line(f: dict) -> str:
    t, g = f["turns"], f["gate"]
    turns = "off" if t is None else (f"{t['threshold_dps']:g} deg/s on, {t['release_dps']:g} "
                                     f"off, low-pass {t['lowpass_s'] or 0:g} s")
    gate = "off" if g is None else ", ".join(f"{k} {v:g}" for k, v in g.items()
                                             if v is not None)
    cal = "off" if f["calibration_tau_s"] is None else f"tau {f['calibration_tau_s']:g} s"
    return f"level 1: calibration {cal}; turns {turns}; gate {gate}"


def render(r: dict) -> str:
    if "compiler" not in r:
        lines = [f"exported {r['estimator']} (T = {r['T']:g} s at {r['rate_hz']:g} Hz) and the "
                 f"level-2 cascade and KF (at {r['gnss_rate_hz']:g} Hz), {r['precision']}",
                 f"scenario {r['scenario']} (sha256 {r['scenario_sha256'][:16]}...)",
                 _features_line(r["level1_features"])]
        return "\n".join(lines + [f"  {p}" for p in r["files"]])
    l1, l2 = r["level1"], r["level2"]
    by = ", ".join(f"{k} {v:.3g}" for k, v in l2["by_estimator"].items())
    lines = [f"check of the {r['precision']} export ({r['export']['estimator']}) "
             f"with {r['compiler']}",
             _features_line(r["export"]["level1_features"]),
             f"level 1 on {l1['source']} ({l1['samples']} samples):",
             f"  max angle between C and Python down vectors {l1['max_angle_diff_rad']:.3g} rad "
             f"(target {l1['target_rad']:g}: {'met' if l1['met'] else 'MISSED'})",
             f"  {l1['ns_per_sample_c']:.1f} ns/sample C, "
             f"{l1['ns_per_sample_python']:.1f} ns/sample Python compiled core",
             f"level 2 ({l2['epochs']} epochs with an outage): max |C - Python| "
             f"{l2['max_abs_diff']:.3g} ({by}; estimates up to {l2['max_abs_value']:.3g})"]
    lines += [f"  {p}" for p in r["export"]["files"]]
    return "\n".join(lines)
