"""Compute the design-review report's content from the library.

Each ``_section_*`` function returns a :class:`Section` and the findings rows it
supports; :func:`build_document` assembles them, findings first.  Numbers come
from the library only; the verdicts are computed from those numbers.
"""

from __future__ import annotations

import importlib.metadata
import platform
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from workbench.shell.report.content import (VERDICTS, Document, Equation, Figure, Paragraph,
                                            Section, Table, verdict_category)

__all__ = ["ReportOptions", "build_document", "Finding"]

#: The first page: the answer (verdicts counted, the design and the recordings at a glance).
SUMMARY_TITLE = "Summary"
#: Section titles after the summary, in report order.
SECTION_TITLES = [
    "Claims",
    "Level-1 filter analysis",
    "Riccati gains and poles",
    "Covariance analysis",
    "Simulation",
    "GNSS-outage autonomy",
    "Real recordings",
    "Reproducibility",
]


@dataclass(frozen=True)
class ReportOptions:
    """What the report is computed with."""

    runs: int = 20
    seed: int = 1
    scenario: str | None = None
    T: float = 1.0
    #: Reuse per-recording replay results from the user's cache folder.
    cache: bool = True


@dataclass(frozen=True)
class Finding:
    """One row of the findings table."""

    claim: str
    paper_words: str
    figure: str
    verdict: str
    #: The figure in a few words, for the claims table (the whole ``figure`` goes in the
    #: note under the row).
    short: str = ""


def _g(x, spec=".4g") -> str:
    return "unbounded" if x is None else format(x, spec)


# --------------------------------------------------------------------------- level 1 filters

def _section_level1_filters(opts: ReportOptions, progress) -> tuple[Section, list[Finding]]:
    from workbench.analysis.exact import pretty
    from workbench.analysis.level1_filters import analyze_filters

    from workbench.models.errormodels import noise_model
    from workbench.scenario import as_scenario

    progress("level-1 filter analysis")
    result = analyze_filters(opts.T, noise=noise_model(as_scenario(opts.scenario)).level1)
    a = result.to_dict()
    s = Section(SECTION_TITLES[1])
    s.add(Paragraph(
        "The compensation scheme x̂ = x_GV − F(p)(x_GV − x_AV) has the estimation error "
        "e = [1 − F(p)]·ξ_GV + F(p)·ξ_AV. The astatism order is the multiplicity of the zero of "
        "1 − F(p) at p = 0, computed with exact (rational/symbolic) polynomial arithmetic; the "
        "residuals follow from the final-value theorem for GV errors 1, t and t²/2."))
    s.add(Equation("1 − F(p) = [D(p) − N(p)] / D(p),   "
                   "e∞(tᵏ/k!) = lim p→0 [D(p) − N(p)] / (pᵏ·D(p))"))
    rows = []
    for name, f in a["filters"].items():
        cf = f.get("residual_closed_form") or {}
        rows.append([name, f["formula"], pretty(f.get("complement_exact") or "—"),
                     str(f["astatism_order"]),
                     *(f"{_g(f['residual'][k])}"
                       + (f" = {pretty(cf[k])}" if cf.get(k) not in (None, "0") else "")
                       for k in ("step", "ramp", "parabola"))])
    s.add(Table(["filter", "F(p)", "1 − F(p) exact", "astatism", "step", "ramp", "parabola t²/2"],
                rows, caption=f"Astatism and steady-state residuals at T = {opts.T:g} s "
                              "(residual per unit coefficient of the GV error)."))
    rows = [[name, _g(f["neb_hz"]), _g(f["bandwidth_3db_hz"]),
             f"{f['peak_gain_db']:+.3f}", _g(f["peak_freq_hz"]),
             f"{f['hf_slope_F_db_per_decade']:+.0f}", f"{f['lf_slope_1mF_db_per_decade']:+.0f}"]
            for name, f in a["filters"].items()]
    s.add(Table(["filter", "NEB (Hz)", "−3 dB (Hz)", "peak |F| (dB)", "at (Hz)",
                 "HF slope F (dB/dec)", "LF slope 1−F (dB/dec)"], rows,
                caption="One-sided noise-equivalent bandwidth ∫₀^∞|F(j2πf)|²df = ½‖F‖₂² "
                        "(Lyapunov), "
                        "half-power bandwidth, peak gain and asymptotic slopes."))
    s.add(Figure.of(result.plot(),
                 caption=f"Bode diagrams of F and 1 − F of every filter (kf2 designed from the "
                         f"scenario's noise), T = {opts.T:g} s."))

    c = a["paper_claim"]
    s.add(Paragraph("The paper's claim about filter (1), side by side with the exact result:"))
    s.add(Table(["", "1 − F(p) for F = (3Tp+1)/(Tp+1)³", "astatism", "residual of t²/2"],
                [["paper", "≈ T³p³/(T³p³+3T²p²+3Tp+1)", "3", "0"],
                 ["exact", pretty(c["exact_complement"]), str(c["exact_astatism_order"]),
                  pretty(c["parabola_residual"])]]))
    findings = [Finding(
        "Filter (1) gives third-order astatism",
        "“Such a filter, providing an astaticism of third order, no longer passes … "
        "the errors that vary according to the laws of the first and second order.”",
        f"1 − F = {pretty(c['exact_complement'])}: order {c['exact_astatism_order']}; a GV error "
        f"t²/2 leaves {pretty(c['parabola_residual'])} "
        f"(= {_g(a['filters']['paper3']['residual']['parabola'])} at T = "
        f"{opts.T:g} s). Exactly T³p³/(Tp+1)³ is the complement of "
        f"{', '.join(c['filters_with_exact_T3p3_complement'])}.",
        "wrong" if c["exact_astatism_order"] < 3 else "confirmed",
        short=f"order {c['exact_astatism_order']}; t²/2 leaves "
              f"{pretty(c['parabola_residual'])}")]

    p3, ap = a["filters"]["paper3"], a["filters"]["aperiodic"]
    ratio = p3["neb_hz"] / ap["neb_hz"]
    amp = 10 ** (p3["peak_gain_db"] / 20)
    findings.append(Finding(
        "The forcing link only slightly amplifies the HF AV error; filtering is tripled",
        "“… due to the presence of forcing link (3Tp+1) slightly amplifies the high-frequency "
        "component of the AV error, but this is successfully compensated by a triple increase in "
        "its filtering properties.”",
        f"peak |F| = {p3['peak_gain_db']:+.2f} dB (×{amp:.3f}) at {p3['peak_freq_hz']:.3g} Hz = "
        f"1/(2π√3·T); roll-off {p3['hf_slope_F_db_per_decade']:+.0f} dB/dec vs "
        f"{ap['hf_slope_F_db_per_decade']:+.0f} for 1/(Tp+1); but white-noise NEB is "
        f"{ratio:.2f}× the aperiodic filter's at equal T (3/(8T) vs 1/(4T)).",
        "partly: the amplification is small and the roll-off steeper, but for white AV noise "
        f"filter (1) passes {ratio:.2f}× the variance of 1/(Tp+1) at the same T",
        short=f"peak {p3['peak_gain_db']:+.2f} dB; noise bandwidth {ratio:.2f}× 1/(Tp+1)"))
    return s, findings


# --------------------------------------------------------------------------- reproducibility

def _git_revision() -> str:
    root = Path(__file__).resolve().parents[3]
    try:
        out = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, timeout=5)
        rev = out.stdout.strip()
        if out.returncode == 0 and rev:
            dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain"],
                                   capture_output=True, text=True, timeout=5).stdout.strip()
            return rev + (" (with uncommitted changes)" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return "unknown (not a git checkout)"


def _section_reproducibility(opts: ReportOptions, elapsed_s: float) -> Section:
    from workbench.scenario import as_scenario, flatten

    import workbench

    s = Section(SECTION_TITLES[7])
    pkgs = ["numpy", "scipy", "control", "sympy", "matplotlib", "fpdf2", "jinja2",
            "pyulog", "h5py", "numba", "vqf", "ahrs", "imufusion"]
    rows = [["workbench", workbench.__version__]]
    for p in pkgs:
        try:
            rows.append([p, importlib.metadata.version(p)])
        except importlib.metadata.PackageNotFoundError:
            rows.append([p, "not installed"])
    rows.append(["python", platform.python_version()])
    s.add(Table(["package", "version"], rows))
    s.add(Table(["item", "value"], [
        ["seed", str(opts.seed)], ["Monte Carlo runs", str(opts.runs)],
        ["scenario", opts.scenario or "default (workbench/scenario/default.toml)"],
        ["source revision", _git_revision()], ["run time", f"{elapsed_s:.1f} s"]]))
    sc = flatten(as_scenario(opts.scenario))
    records = {k: v for k, v in sc.items()
               if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
    s.add(Table(["scenario key", "value"],
                [[k, value_text(v)] for k, v in sc.items() if k not in records],
                caption="The scenario the report was computed with (units as named in the keys)."))
    for k, v in records.items():
        cols = list(dict.fromkeys(c for x in v for c in x))
        s.add(Table(cols, [[value_text(x.get(c)) for c in cols] for x in v],
                    caption=f"Scenario key {k}: one row per entry; — where the entry does "
                            "not set that key."))
    return s


def value_text(v) -> str:
    """A scenario value as text: numbers by ``g``, lists joined, nothing raw."""
    if v is None or v == "" or v == []:
        return "—"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return format(v, "g")
    if isinstance(v, dict):
        return ", ".join(f"{k} = {value_text(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return ", ".join(value_text(x) for x in v)
    return str(v)


# --------------------------------------------------------------------------- assembly

#: Section builders in report order, as "module:function" (picklable, so that a slow
#: section can run in a worker process).  Each returns ``(Section, [Finding])``.
SECTION_BUILDERS: tuple[str, ...] = (
    "workbench.shell.report.build:_section_level1_filters",
    "workbench.shell.report.sections_analysis:section_riccati",
    "workbench.shell.report.sections_analysis:section_covariance",
    "workbench.shell.report.sections_simulation:section_simulation",
    "workbench.shell.report.sections_simulation:section_autonomy",
    "workbench.shell.report.sections_recordings:section_recordings",
    "workbench.shell.report.sections_sensor:section_sensor",   # None unless identified
)
#: Builders whose module splits the work into independent jobs (``jobs(opts)``,
#: ``run_job(arg)``, ``assemble(opts, results, progress, why)``): the jobs run in worker
#: processes while the other sections are computed here (the machine has 2 cores).
SPLIT_BUILDERS = ("workbench.shell.report.sections_recordings:section_recordings",)
#: Worker processes for the split jobs.
WORKERS = 2
#: Measured cost (s, cold, one core) of the sections the workers compute, for the
#: submission order.
SECTION_COST_S = {
    "workbench.shell.report.sections_analysis:section_riccati": 0.1,
    "workbench.shell.report.sections_analysis:section_covariance": 7.0,
    "workbench.shell.report.sections_simulation:section_simulation": 16.4,
    "workbench.shell.report.sections_simulation:section_autonomy": 12.0,
    "workbench.shell.report.sections_sensor:section_sensor": 0.1,
}
#: Sections cheaper than this (s) are queued after every split job.
FILLER_S = 8.0


def _resolve(ref: str) -> Callable:
    import importlib

    mod, fn = ref.split(":")
    return getattr(importlib.import_module(mod), fn)


def _stderr_progress(msg: str) -> None:
    import sys

    sys.stderr.write(f"[report worker] {msg}\n")
    sys.stderr.flush()


def _run_builder(ref: str, opts: "ReportOptions", progress=_stderr_progress):
    if not opts.cache:
        return _resolve(ref)(opts, progress)
    import dataclasses

    from workbench.shell.report import cache

    key = cache.section_key(ref, dataclasses.asdict(opts))
    return cache.cached(key, lambda: _resolve(ref)(opts, progress))


def build_document(opts: ReportOptions,
                   progress: Callable[[str], None] = lambda msg: None,
                   parallel: bool = True) -> Document:
    """Compute every section of the report.

    Parameters
    ----------
    opts : ReportOptions
        Run count, seed, scenario file and level-1 time constant.
    progress : callable
        Called with a short message as each part starts (the CLI prints it on stderr).
    parallel : bool
        Run the sections (all but the first, which the main process computes while
        the workers start) and the jobs of :data:`SPLIT_BUILDERS` in :data:`WORKERS`
        worker processes.  The content does not depend on it.
    """
    import importlib

    from workbench.core.processes import spawn_pool

    t0 = time.perf_counter()
    results: dict[str, tuple] = {}
    split = {ref: importlib.import_module(ref.split(":")[0])
             for ref in SECTION_BUILDERS if ref in SPLIT_BUILDERS} if parallel else {}
    pool = None
    pending: dict[str, tuple] = {}
    whole: dict[str, object] = {}
    # the tasks are queued the costliest first (``job_cost``, SECTION_COST_S: the one
    # long replay starts at once instead of after everything else), the cheap sections
    # last; the main process runs the first section itself while the workers start,
    # assembles the split jobs as they finish (overlapping the cheap sections still
    # computed by the workers), then collects the other sections
    to_pool = [ref for ref in SECTION_BUILDERS[1:] if ref not in split] if parallel else []
    try:
        if split or to_pool:
            pool = spawn_pool(WORKERS)
            # (cheap section, cost, section, job argument or None): the longest first,
            # the cheap sections after every split job, so that assembling the jobs
            # here overlaps them (the sort is stable: ties keep this order)
            tasks = []
            for ref, mod in split.items():
                args, why = mod.jobs(opts)
                cost = getattr(mod, "job_cost", lambda a: 1.0)
                tasks += [(False, cost(a), ref, (i, a)) for i, a in enumerate(args)]
                pending[ref] = ({}, len(args), why)
            for ref in to_pool:
                c = SECTION_COST_S.get(ref, 1.0)
                tasks.append((c < FILLER_S, c, ref, None))
            for _, _, ref, job in sorted(tasks, key=lambda x: (x[0], -x[1])):
                if job is None:
                    whole[ref] = pool.submit(_run_builder, ref, opts)
                else:
                    pending[ref][0][job[0]] = pool.submit(split[ref].run_job, job[1])
        for ref in SECTION_BUILDERS:
            if ref not in whole and ref not in pending:
                results[ref] = _run_builder(ref, opts, progress)
        # the cheap sections were queued after the split jobs: assembling these here
        # (figures, in this process) overlaps them
        for ref, (futs, n, why) in pending.items():
            progress(f"waiting for the {n} jobs of {ref.split(':')[1]}")
            results[ref] = split[ref].assemble(opts, [futs[i].result() for i in range(n)],
                                               progress, why)
        for ref in SECTION_BUILDERS:
            if ref in whole:
                progress(f"waiting for {ref.split(':')[1]} (worker)")
                results[ref] = whole[ref].result()
    except BaseException:
        # Ctrl-C or a failing section: stop the workers now rather than wait for their
        # running jobs (shutdown(wait=True) would finish them first).
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    sections = [results[ref][0] for ref in SECTION_BUILDERS
                if results[ref][0] is not None]        # "Your sensor" only when identified
    findings = [f for ref in SECTION_BUILDERS for f in results[ref][1]]
    claims = _claims_section(findings)
    progress("reproducibility")
    tail = _section_reproducibility(opts, time.perf_counter() - t0)
    summary = _summary_section(findings, sections)
    return Document(
        title="Double-deck estimator: design review",
        subtitle=("Level-1 attitude compensation (GV/AV) and level-2 INS/GNSS error estimation "
                  "of Filyashkin et al., reproduced, checked and extended by the workbench."),
        sections=[summary, claims, *sections, tail])


# --------------------------------------------------------------------------- summary, claims

def _claims_section(findings: list[Finding]) -> Section:
    """One short row per claim; the paper's words and the whole figure in a note under it."""
    s = Section(SECTION_TITLES[0], new_page=True)
    s.add(Paragraph(
        "Each claim of the paper with the workbench's figure and a verdict computed from that "
        "figure; under each row, the paper's words and the reasoning. Matching the paper is not "
        "the goal: being right is. Scores on recordings are whole-run (every scored sample) "
        "unless marked settled (after the first 10 % of the run)."))
    s.add(Table(["claim", "workbench's figure", "verdict"],
                [[f.claim, f.short or f.figure, verdict_category(f.verdict)] for f in findings],
                notes=[f"Paper: {f.paper_words}\nWorkbench: {f.figure}\nVerdict: {f.verdict}."
                       for f in findings],
                verdict_col=2))
    return s


def _facts(sections: list[Section], key: str):
    return next((s.facts[key] for s in sections if key in s.facts), None)


def _summary_section(findings: list[Finding], sections: list[Section]) -> Section:
    """Page 1: the verdicts counted, the design and the recordings at a glance, one figure."""
    s = Section(SUMMARY_TITLE)
    counts = {v: 0 for v in VERDICTS}
    for f in findings:
        counts[verdict_category(f.verdict)] += 1
    s.add(Paragraph(
        f"The workbench checked {len(findings)} claims of the paper and its own targets against "
        "exact analysis, seeded Monte Carlo and real recordings; every verdict below is computed "
        "from the numbers (the claims table follows on the next page)."))
    s.add(Table(["verdict", "claims"], [[v, str(counts[v])] for v in VERDICTS],
                caption="Verdicts counted.", verdict_col=0))
    design = _facts(sections, "design")
    if design:
        a, b = design["level1"], design["level2"]
        ct = b["T_s"]
        s.add(Table(
            ["level", "tuned design", "its error", "optimum", "ratio"],
            [["level 1 (attitude)", f"filter (1) {a['name']}, T = {a['T_s']:.3g} s",
              f"{_g(a['rms_deg'], '.3g')}°", f"{a['optimum']} {_g(a['optimum_rms_deg'], '.3g')}°",
              f"{a['rms_deg'] / a['optimum_rms_deg']:.2f}×"],
             ["level 2 (INS errors)",
              f"cascade {b['name']}, T, T2, T1 = {ct['T']:.3g}, {ct['T2']:.3g}, {ct['T1']:.3g} s",
              f"x {b['rms_x_m']:.3g} m, v {b['rms_v_mps']:.3g} m/s",
              f"{b['optimum']} x {b['optimum_rms_x_m']:.3g} m, v {b['optimum_rms_v_mps']:.3g} m/s",
              f"{b['rms_x_m'] / b['optimum_rms_x_m']:.2f}×, "
              f"{b['rms_v_mps'] / b['optimum_rms_v_mps']:.2f}×"]],
            caption="The design at a glance: analytic steady-state RMS errors at the scenario's "
                    "noise, each design at its tuned time constants beside the optimum, the "
                    "Kalman filter designed for the same noise."))
    recs = _facts(sections, "recordings")
    if recs:
        rows = []
        for r in recs:
            ratio = (f"{r['default_deg'] / r['best_peer_deg']:.2f}×"
                     if r["default_deg"] is not None and r["best_peer_deg"] else "—")
            rows.append([r["label"], f"{r['default']} {_g(r['default_deg'], '.3g')}°",
                         (f"{r['best_peer']} {r['best_peer_deg']:.3g}°" if r["best_peer"]
                          else "—"), ratio,
                         f"{r['best_own']} {r['best_own_deg']:.3g}°" if r.get("best_own")
                         else "—"])
        s.add(Table(["recording", "default (the log's)", "best peer", "default / peer",
                     "best workbench estimator"], rows,
                    caption="The recordings at a glance: whole-run inclination RMS of the default "
                            "level-1 estimator, the one the replay chooses for each log (the "
                            "closed double deck where the log has GNSS velocity), against the "
                            "best peer library on each, and the workbench's best estimator "
                            "there."))
        for f in _facts(sections, "settled") or []:
            s.add(Paragraph(
                f"{f['name']}, settled (after the first 10 %): the closed double deck "
                f"{f['double_deck_deg']:.3f}° against python-ins {f['pyins_deg']:.3f}° "
                f"({f['double_deck_deg'] / f['pyins_deg']:.2f}×)."))
        s.add(Figure.of(_glance_figure(recs),
                        caption="Whole-run inclination RMS on each recording (log scale): the "
                                "estimator the replay chooses for the log and the best peer."))
    return s


def _glance_figure(recs: list[dict]):
    """Default estimator against the best peer, one pair of bars per recording."""
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(7.0, 2.4))
    x = np.arange(len(recs))
    ours = [r["default_deg"] or np.nan for r in recs]
    peer = [r["best_peer_deg"] or np.nan for r in recs]
    ax.bar(x - 0.2, ours, 0.4, label="default (the log's)", color="#1f77b4")
    ax.bar(x + 0.2, peer, 0.4, label="best peer", color="#bbbbbb")
    ax.set_yscale("log")
    ax.set_ylabel("inclination RMS (°)")
    ax.set_xticks(x, [r["label"] for r in recs], fontsize=7)
    ax.tick_params(axis="y", labelsize=7)
    ax.legend(fontsize=7, frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return fig
