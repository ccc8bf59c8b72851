"""``workbench report``: the design-review report as HTML and PDF, written atomically."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from workbench.core.validate import positive

NAME = "report"
HELP = "write the design-review report (report.html, report.pdf)"
FORMATS = ("html", "pdf")


def add_arguments(p) -> None:
    p.add_argument("--out", default="reports", metavar="DIR",
                   help="output folder (default reports/)")
    p.add_argument("--format", default="html,pdf", metavar="LIST",
                   help="comma-separated formats among html,pdf (default both)")
    p.add_argument("--runs", type=int, default=20, metavar="N",
                   help="Monte Carlo runs (default 20)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="random seed (default 1)")
    p.add_argument("--scenario", default=None, metavar="FILE",
                   help="scenario TOML (default: shipped)")
    p.add_argument("--no-cache", action="store_true",
                   help="recompute every recording's replay instead of reusing the cached "
                        "results (the cache lives in the user's cache folder)")


def _formats(text: str) -> list[str]:
    fmts = [f.strip().lower() for f in text.split(",") if f.strip()]
    bad = [f for f in fmts if f not in FORMATS]
    if not fmts or bad:
        raise ValueError(f"--format must list html and/or pdf, got {text!r}")
    return list(dict.fromkeys(fmts))


def run(args) -> dict:
    from workbench.shell.report.build import ReportOptions, build_document
    from workbench.shell.report.write import write_atomic

    fmts = _formats(args.format)
    if args.runs < 1:
        raise ValueError(f"--runs must be at least 1, got {args.runs}")
    if args.seed < 0:
        raise ValueError(f"--seed must be non-negative, got {args.seed}")
    if args.scenario is not None:
        from workbench.scenario import as_scenario
        as_scenario(args.scenario)  # fail early, before any computation
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a directory")
    t0 = time.perf_counter()

    def progress(msg: str) -> None:
        sys.stderr.write(f"[report {time.perf_counter() - t0:6.1f} s] {msg}\n")
        sys.stderr.flush()

    doc = build_document(ReportOptions(runs=args.runs, seed=args.seed, scenario=args.scenario,
                                       cache=not getattr(args, "no_cache", False)), progress)
    files = {}
    if "html" in fmts:
        from workbench.shell.report.html import render_html
        progress("rendering HTML")
        files[out / "report.html"] = render_html(doc)
    if "pdf" in fmts:
        from workbench.shell.report.pdf import render_pdf
        progress("rendering PDF")
        files[out / "report.pdf"] = render_pdf(doc)
    written = write_atomic(files)
    positive("elapsed", time.perf_counter() - t0 + 1e-9)
    return {"written": [str(p) for p in written], "seed": args.seed, "runs": args.runs,
            "elapsed_s": time.perf_counter() - t0}


def render(result: dict) -> str:
    return "\n".join(result["written"])
