"""The ``analyze`` result: every registered filter's exact and frequency figures at one T."""

from __future__ import annotations

import sympy as sp

from workbench.analysis import exact, frequency
from workbench.models import filters
from workbench.validate import positive

__all__ = ["analyze_filters"]


def _floats(coeffs) -> list[float]:
    return [float(c) for c in coeffs]


def analyze_filters(T: float = 1.0, names: list[str] | None = None) -> dict:
    """Exact and frequency-domain analysis of the registered filters at ``T`` (s).

    Returns
    -------
    dict
        JSON-ready, with the keys of ``shared/CLI.md`` (``T``, ``filters`` →
        ``num``, ``den``, ``astatism_order``, ``residual``, ``neb_hz``,
        ``bandwidth_3db_hz``, ``peak_gain_db``) plus closed forms, the complement,
        the peak frequency, the asymptotic slopes and the check of the paper's
        claim (``paper_claim``).  Unbounded residuals are ``None``.
    """
    T = positive("T", T)
    names = list(names) if names is not None else filters.names()
    out: dict = {"T": T, "filters": {}}
    for name in names:
        spec = filters.get(name)
        num, den = filters.coefficients(name, T)
        comp = filters.complement(name, T)
        res = exact.residuals(name, T)
        fs = frequency.summarize(name, T)
        num_c, den_c = exact.complement_polynomials(name)
        out["filters"][name] = {
            "formula": spec.formula,
            "description": spec.description,
            "num": _floats(num),
            "den": _floats(den),
            "complement_num": _floats(comp.num[0][0]),
            "complement_den": _floats(comp.den[0][0]),
            "complement_exact": sp.sstr(sp.factor(num_c.as_expr() / den_c.as_expr()))
            if spec.parametric else None,
            "astatism_order": exact.astatism_order(name),
            "residual": {k: r.value for k, r in res.items()},
            "residual_closed_form": {k: (sp.sstr(r.expression) if r.bounded else None)
                                     for k, r in res.items()} if spec.parametric else None,
            "neb_hz": fs.neb_hz,
            "bandwidth_3db_hz": fs.bandwidth_3db_hz,
            "peak_gain_db": fs.peak_gain_db,
            "peak_freq_hz": fs.peak_freq_hz,
            "hf_slope_F_db_per_decade": fs.hf_slope_F_db_per_decade,
            "lf_slope_1mF_db_per_decade": fs.lf_slope_1mF_db_per_decade,
        }
    out["paper_claim"] = exact.paper_claim_check()
    return out
