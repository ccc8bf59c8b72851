"""C99 code generation from the export parameter records (pure functions: text in, text out).

:func:`generate_c` returns ``{"workbench_filters.h": ..., "workbench_filters.c": ...}``
from an :class:`~workbench.tools.export.design.InertialDesign` and the two
:class:`~workbench.tools.export.design.Level2Design` records.  The text depends on
nothing but the records and the precision (no dates, no host names), so the
same scenario gives the same bytes.

Coefficients are written at full precision: ``repr`` of the double (the
shortest decimal that reads back to the same double) inside ``WB_C(...)``, which
appends ``f`` when the code is built with ``WB_FLOAT32``; with
``precision="float"`` they are the float32-rounded values written as float
literals (``repr`` of the float32 value with an ``f`` suffix) and the header
defines ``WB_FLOAT32``.

float32 forms (used whenever ``WB_FLOAT32`` is defined):

* the in-flight calibration forms ``d × Δd`` as ``(x_prev × Δx)/(|x_prev||x|)`` with
  ``Δx`` the increment of the filter output, instead of the difference of two
  nearly equal unit vectors (identical in exact arithmetic);
* level 2 steps in increment form ``x + (Φ − I) x + Γ u`` (``Φ − I`` formed in
  double), which keeps the small increments of states near their steady value
  (used in double as well);
* the attitude quaternion is renormalised every step and the vertical is
  renormalised from the filtered gravity vector every step (as in the engine).
"""

from __future__ import annotations

import os
from fractions import Fraction
from importlib import resources
from pathlib import Path
from string import Template

import numpy as np

from workbench.tools.export.design import InertialDesign, Level2Design, Provenance
from workbench.core.validate import choice

__all__ = ["PRECISIONS", "FILES", "generate_c", "c_literal", "delta_sections",
           "write_files"]

PRECISIONS = ("double", "float")
FILES = ("workbench_filters.h", "workbench_filters.c")


def c_literal(x: float, precision: str) -> str:
    """Full-precision C literal of ``x``: ``WB_C(repr)`` (double) or ``repr(float32)f``.

    Raises ``ValueError`` for a non-finite value (never written into flight code).
    """
    x = float(x)
    if not np.isfinite(x):
        raise ValueError(f"coefficient {x!r} is not finite")
    if precision == "float":
        return repr(float(np.float32(x))) + "f"
    return f"WB_C({x!r})"


def _table(name: str, a: np.ndarray, precision: str, per_line: int = 3) -> str:
    a = np.asarray(a, dtype=float)
    dims = "".join(f"[{n}]" for n in a.shape)
    rows = a.reshape(-1, a.shape[-1])
    lines = []
    for r in rows:
        lits = [c_literal(v, precision) for v in r]
        chunks = [", ".join(lits[i:i + per_line]) for i in range(0, len(lits), per_line)]
        lines.append("    {" + ",\n     ".join(chunks) + "}")
    return f"static const wb_real {name}{dims} = {{\n" + ",\n".join(lines) + "\n};"


def delta_sections(sos: np.ndarray) -> np.ndarray:
    """Second-order sections in the δ (forward-difference) operator ``w = z − 1``.

    Each section ``(b0 z² + b1 z + b2)/(z² + a1 z + a2)`` is rewritten exactly as
    ``n2 + (m1 w + m0)/(w² + d1 w + d0)`` with ``d1 = 2 + a1``, ``d0 = 1 + a1 + a2``,
    ``n2 = b0``, ``m1 = 2b0 + b1 − n2 d1``, ``m0 = b0 + b1 + b2 − n2 d0``, computed in
    exact rational arithmetic from the engine's double coefficients and rounded once.
    For poles near ``z = 1`` (``T ≫ dt``) these coefficients are small numbers known
    to full relative precision, where ``a1 ≈ −2``, ``a2 ≈ 1`` lose the pole distance
    to rounding: the form float32 needs.  Realised as
    ``y = m0 x1 + m1 x2 + n2 u``, ``x1 += x2``, ``x2 += u − d0 x1 − d1 x2``.

    Returns
    -------
    ndarray, shape (n_sections, 5)
        Columns ``n2, m1, m0, d1, d0``.
    """
    out = []
    for row in np.asarray(sos, dtype=float):
        b0, b1, b2, a0, a1, a2 = (Fraction(float(v)) for v in row)
        if a0 != 1:
            b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        d1, d0 = 2 + a1, 1 + a1 + a2
        n2 = b0
        out.append([float(n2), float(2 * b0 + b1 - n2 * d1), float(b0 + b1 + b2 - n2 * d0),
                    float(d1), float(d0)])
    return np.array(out)


def _provenance(prov: Provenance, l1: InertialDesign, l2: tuple[Level2Design, ...],
                precision: str) -> str:
    lines = [
        f"workbench version: {prov.version}",
        f"scenario: {prov.scenario_path}",
        f"scenario sha256 (canonical JSON of the loaded scenario): {prov.scenario_sha256}",
        f"precision: {precision}",
        f"level 1: {l1.name}, F = {l1.filter}, T = {l1.T!r} s, rate = {l1.rate_hz!r} Hz "
        f"(dt = {l1.dt!r} s)",
        "  calibration tau = " + ("off" if l1.calibration_tau is None
                                  else f"{l1.calibration_tau!r} s"),
        "  turn disconnection: " + _turn_text(l1),
        "  acceleration gate: " + _gate_text(l1),
    ] + [f"  {line}" for line in l1.notes] + [
        f"level 2: rate = {l2[0].rate_hz!r} Hz (dt = {1.0 / l2[0].rate_hz!r} s)",
    ] + [f"  {d.name}: {d.description}" for d in l2]
    return "\n".join(f" * {s}" for s in lines)


def _deg(x: float) -> str:
    return f"{float(np.rad2deg(x))!r} deg"


def _turn_text(d: InertialDesign) -> str:
    if d.turn_threshold is None:
        return "off"
    return (f"threshold {d.turn_threshold!r} rad/s ({_deg(d.turn_threshold)}/s), release "
            + ("= threshold (no hysteresis)" if d.turn_release is None else
               f"{d.turn_release!r} rad/s ({_deg(d.turn_release)}/s)")
            + ", low-pass " + ("off (raw rate)" if d.turn_tau is None
                               else f"tau {d.turn_tau!r} s"))


def _gate_text(d: InertialDesign) -> str:
    if not d.gated:
        return "off"
    parts = []
    if d.accel_gate is not None:
        parts.append(f"| |f_lp| - g | > {d.accel_gate!r} m/s^2 (g = {d.gravity!r} m/s^2)")
    if d.angle_gate is not None:
        parts.append(f"angle(AV, estimate) > {d.angle_gate!r} rad ({_deg(d.angle_gate)})")
    return (" or ".join(parts) + ", f low-pass "
            + ("off" if d.gate_tau is None else f"tau {d.gate_tau!r} s")
            + ", timeout " + ("none" if d.gate_timeout is None else f"{d.gate_timeout!r} s"))


def _level1_block(d: InertialDesign, precision: str) -> str:
    lit = lambda v: c_literal(v, precision)  # noqa: E731
    cal = d.calibration_tau is not None and d.calibration_gain > 0.0
    turns = d.turn_threshold is not None
    p = d.params
    out = [
        f"/* {d.name}: F = {d.filter}, T = {d.T!r} s, Tustin at dt = {d.dt!r} s "
        f"({d.rate_hz!r} Hz);",
        " * second-order sections b0 b1 b2 a0 a1 a2 (a0 = 1), run in direct form II transposed",
        " * (workbench.models.discretize.compensation_sos: F_d(1) = F(0) exactly). */",
        "#ifndef WB_FLOAT32",
        _table("wb_l1_sos", d.sos, precision),
        "#else",
        "/* float32 form: the same sections in the delta operator w = z - 1 (n2 m1 m0 d1 d0),",
        " * exact rewrite of the coefficients above"
        " (workbench.tools.export.codegen.delta_sections) */",
        _table("wb_l1_delta", delta_sections(d.sos), precision),
        "#endif",
        f"#define WB_L1_DT {lit(d.dt)}                /* s */",
        f"#define WB_L1_H2 {lit(d.dt * d.dt / 12.0)}  /* dt^2/12, coning term (s^2) */",
        f"#define WB_L1_CALIBRATION {int(cal)}",
    ]
    if cal:
        out.append(f"#define WB_L1_KCAL {lit(d.calibration_gain)}  /* 1 - exp(-dt/tau), "
                   f"tau = {d.calibration_tau!r} s */")
    out += [
        "/* Turn disconnection: " + _turn_text(d) + ".",
        " * r = (w - b) . d, the calibrated rate about the last vertical, is low-passed:",
        " * r_lp = (1 - beta) r_lp + beta r, beta = 1 - exp(-dt/tau); a turn starts when",
        " * |r_lp| > threshold and ends when",
        " * |r_lp| <= release.  In a turn the AV is cut: F(p) held, the vertical on the gyros,",
        " * calibration frozen (workbench.estimators.level1.inertial.estimate_inertial_scheme). */",
        f"#define WB_L1_TURNS {int(turns)}",
    ]
    if turns:
        out += [f"#define WB_L1_TURN_THRESHOLD {lit(p.turn_on)}  /* rad/s "
                f"({_deg(p.turn_on)}/s) about the vertical */",
                f"#define WB_L1_TURN_RELEASE {lit(p.turn_off)}  /* rad/s ({_deg(p.turn_off)}/s) */",
                f"#define WB_L1_TURN_LOWPASS {int(p.turn_beta < 1.0)}"]
        if p.turn_beta < 1.0:
            out.append(f"#define WB_L1_TURN_BETA {lit(p.turn_beta)}  /* 1 - exp(-dt/tau), "
                       f"tau = {d.turn_tau!r} s */")
    out += [
        "/* Acceleration gate: " + _gate_text(d) + ".",
        " * f_lp = (1 - alpha) f_lp + alpha C f in frame I, alpha = 1 - exp(-dt/tau_g); the AV",
        " * is cut while | |f_lp| - g | > gate or -f_lp . d_I < |f_lp| cos(angle gate), for at",
        " * most N consecutive samples of that condition, then reconnected until it clears; the",
        " * calibration is frozen whenever the condition holds. */",
        f"#define WB_L1_GATE {int(d.gated)}",
    ]
    if d.gated:
        out += [f"#define WB_L1_GATE_LOWPASS {int(p.gate_alpha < 1.0)}",
                f"#define WB_L1_ACCEL_GATE {int(p.accel_gate >= 0.0)}",
                f"#define WB_L1_ANGLE_GATE {int(p.cos_angle_gate >= -1.0)}",
                f"#define WB_L1_GATE_TIMEOUT {int(p.gate_max >= 0)}"]
        if p.gate_alpha < 1.0:
            out.append(f"#define WB_L1_GATE_ALPHA {lit(p.gate_alpha)}  /* 1 - exp(-dt/tau_g), "
                       f"tau_g = {d.gate_tau!r} s */")
        if p.accel_gate >= 0.0:
            out += [f"#define WB_L1_ACCEL_GATE_MPS2 {lit(p.accel_gate)}  /* m/s^2 */",
                    f"#define WB_L1_GRAVITY {lit(p.gravity)}  /* m/s^2 */"]
        if p.cos_angle_gate >= -1.0:
            out.append(f"#define WB_L1_COS_ANGLE_GATE {lit(p.cos_angle_gate)}  /* cos of "
                       f"{d.angle_gate!r} rad */")
        if p.gate_max >= 0:
            out.append(f"#define WB_L1_GATE_MAX {p.gate_max}  /* samples: timeout "
                       f"{d.gate_timeout!r} s */")
    return "\n".join(out)


def _level2_block(prefix: str, d: Level2Design, precision: str) -> str:
    n = d.Phi.shape[0]
    eye = np.eye(n)
    return "\n".join([
        f"/* {d.name} ({d.description}); Tustin at dt = {1.0 / d.rate_hz!r} s "
        f"({d.rate_hz!r} Hz), {n} states.",
        " * Phi - I, Gamma (columns Z1, Z2), Phi_coast - I, output rows dX, dV, da. */",
        _table(f"{prefix}_dphi", d.Phi - eye, precision),
        _table(f"{prefix}_gamma", d.Gamma, precision, per_line=2),
        _table(f"{prefix}_dphic", d.Phi_coast - eye, precision),
        _table(f"{prefix}_out", d.output, precision),
    ])


def generate_c(level1: InertialDesign, level2: Level2Design, level2_kf: Level2Design,
               precision: str = "double") -> dict[str, str]:
    """The two C files of the export.

    Parameters
    ----------
    level1 : InertialDesign
        The level-1 estimator (``wb_level1_*``).
    level2, level2_kf : Level2Design
        The cascade (``wb_level2_*``) and the steady-state KF (``wb_level2_kf_*``), same
        GNSS rate.
    precision : {"double", "float"}

    Returns
    -------
    dict
        File name -> text (ASCII, ``\\n`` line ends).
    """
    choice("precision", precision, PRECISIONS)
    if level2.rate_hz != level2_kf.rate_hz:
        raise ValueError("the two level-2 estimators must have the same GNSS rate")
    if level1.sos.ndim != 2 or level1.sos.shape[1] != 6:
        raise ValueError(f"level-1 sos must have shape (n, 6), got {level1.sos.shape}")
    prov = level1.provenance
    common = {"version": prov.version, "provenance": _provenance(prov, level1,
                                                                 (level2, level2_kf), precision)}
    tmpl = resources.files("workbench.tools.export").joinpath("templates")
    h = Template(tmpl.joinpath("workbench_filters.h.tmpl").read_text("utf-8")).substitute(
        common,
        float_define="#ifndef WB_FLOAT32\n#define WB_FLOAT32\n#endif\n" if precision == "float"
        else "",
        l1_rate=repr(level1.rate_hz), l2_rate=repr(level2.rate_hz), l1_name=level1.name,
        l1_nsec=str(level1.sos.shape[0]), l2_n=str(level2.Phi.shape[0]),
        l2kf_n=str(level2_kf.Phi.shape[0]))
    c = Template(tmpl.joinpath("workbench_filters.c.tmpl").read_text("utf-8")).substitute(
        common, l1_coefficients=_level1_block(level1, precision),
        l2_coefficients=_level2_block("wb_l2", level2, precision) + "\n\n"
        + _level2_block("wb_l2kf", level2_kf, precision))
    return {"workbench_filters.h": h, "workbench_filters.c": c}


def write_files(files: dict[str, str], out_dir: str | Path) -> list[Path]:
    """Write the generated files into ``out_dir`` (created if missing), each atomically.

    Raises ``ValueError`` when ``out_dir`` exists and is not a folder or cannot be written.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        paths = []
        for name in sorted(files):
            path = out / name
            tmp = out / f".{name}.tmp"
            with open(tmp, "w", encoding="ascii", newline="\n") as fh:
                fh.write(files[name])
            os.replace(tmp, path)
            paths.append(path)
    except OSError as exc:
        raise ValueError(f"cannot write into {out}: {exc.strerror}") from None
    return paths
