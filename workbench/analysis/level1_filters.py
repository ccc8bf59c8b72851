"""The ``analyze`` result: exact and frequency figures of level-1 compensation filters at one T."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from workbench.analysis import designs, exact, frequency
from workbench.models import filters
from workbench.models.errormodels import Level1Noise
from workbench.models.filters import FilterLike
from workbench.core.validate import positive

__all__ = ["FilterAnalysis", "FiltersAnalysis", "analyze_filter", "analyze_filters"]


def _floats(coeffs) -> list[float]:
    return [float(c) for c in coeffs]


@dataclass(frozen=True)
class FilterAnalysis:
    """Exact and frequency-domain figures of one compensation filter F(p) at one T.

    Attributes
    ----------
    name, formula, description : str
        From the filter's :class:`~workbench.models.filters.FilterSpec`.
    T : float
        Time constant (s) the numbers are evaluated at (ignored by fixed filters).
    parametric : bool
        Whether the coefficients depend on ``T``.
    num, den : ndarray
        Coefficients of F(p), descending powers of p.
    complement_num, complement_den : ndarray
        Coefficients of 1 − F(p) (numerator formed exactly as ``den − num``).
    complement_exact : str or None
        ``1 − F`` factored in ``T`` and ``p`` (parametric filters only).
    astatism_order : int
        Multiplicity of the zero of 1 − F at p = 0 (exact).
    residual : dict
        {"step", "ramp", "parabola"}: final-value error for a GV error 1, t, t²/2
        (units of the error's coefficient × s^k); None if unbounded.
    residual_closed_form : dict or None
        The same in closed form (parametric filters only).
    frequency : FrequencySummary
        NEB, −3 dB bandwidth, peak gain and slopes (Hz and dB are named).
    """

    name: str
    formula: str
    description: str
    T: float
    parametric: bool
    num: np.ndarray
    den: np.ndarray
    complement_num: np.ndarray
    complement_den: np.ndarray
    complement_exact: str | None
    astatism_order: int
    residual: dict
    residual_closed_form: dict | None
    frequency: frequency.FrequencySummary

    def to_dict(self) -> dict:
        """One entry of ``analyze``'s ``filters`` (keys of ``shared/CLI.md`` plus extras)."""
        fs = self.frequency
        return {
            "formula": self.formula,
            "description": self.description,
            "num": _floats(self.num),
            "den": _floats(self.den),
            "complement_num": _floats(self.complement_num),
            "complement_den": _floats(self.complement_den),
            "complement_exact": self.complement_exact,
            "astatism_order": self.astatism_order,
            "residual": dict(self.residual),
            "residual_closed_form": None if self.residual_closed_form is None
            else dict(self.residual_closed_form),
            "neb_hz": fs.neb_hz,
            "bandwidth_3db_hz": fs.bandwidth_3db_hz,
            "peak_gain_db": fs.peak_gain_db,
            "peak_freq_hz": fs.peak_freq_hz,
            "hf_slope_F_db_per_decade": fs.hf_slope_F_db_per_decade,
            "lf_slope_1mF_db_per_decade": fs.lf_slope_1mF_db_per_decade,
        }

    def transfer_function(self):
        """F(p) as a ``control.TransferFunction``."""
        import control

        return control.tf(self.num, self.den)


def analyze_filter(f: FilterLike, T: float = 1.0, noise: Level1Noise | None = None
                   ) -> FilterAnalysis:
    """Exact and frequency-domain analysis of one filter at ``T`` (s).

    Parameters
    ----------
    f : str, FilterSpec or control.TransferFunction
        The filter; ``"kf2"`` is designed from ``noise``.
    T : float
        Time constant (s).
    noise : Level1Noise, optional
        Needed only for a noise-designed filter (``kf2``).
    """
    T = positive("T", T)
    spec = designs.level1_filter(f, noise)
    num, den = filters.coefficients(spec, T)
    comp = filters.complement(spec, T)
    res = exact.residuals(spec, T)
    fs = frequency.summarize(spec, T)
    if spec.parametric:
        num_c, den_c = exact.complement_polynomials(spec)
        comp_exact = sp.sstr(sp.factor(num_c.as_expr() / den_c.as_expr()))
        closed = {k: (sp.sstr(r.expression) if r.bounded else None) for k, r in res.items()}
    else:
        comp_exact, closed = None, None
    return FilterAnalysis(
        name=spec.name, formula=spec.formula, description=spec.description, T=T,
        parametric=spec.parametric, num=num, den=den,
        complement_num=np.asarray(comp.num[0][0], float),
        complement_den=np.asarray(comp.den[0][0], float),
        complement_exact=comp_exact, astatism_order=exact.astatism_order(spec),
        residual={k: r.value for k, r in res.items()}, residual_closed_form=closed, frequency=fs)


@dataclass(frozen=True)
class FiltersAnalysis:
    """The ``analyze`` result: every filter at one ``T`` and the check of the paper's claim.

    Attributes
    ----------
    T : float
        Time constant (s).
    filters : dict
        name -> :class:`FilterAnalysis`.
    paper_claim : dict
        :func:`workbench.analysis.exact.paper_claim_check` (plain-text statements).
    """

    T: float
    filters: dict
    paper_claim: dict

    def __getitem__(self, name: str) -> FilterAnalysis:
        return self.filters[name]

    def to_dict(self) -> dict:
        """The ``workbench analyze`` document (keys of ``shared/CLI.md`` plus extras)."""
        return {"T": self.T, "filters": {n: a.to_dict() for n, a in self.filters.items()},
                "paper_claim": self.paper_claim}

    def table(self):
        """pandas DataFrame, one row per filter: formula, astatism, residuals, NEB, peak."""
        import pandas as pd

        rows = {n: {"formula": a.formula, "astatism_order": a.astatism_order,
                    **{f"residual_{k}": v for k, v in a.residual.items()},
                    "neb_hz": a.frequency.neb_hz, "bandwidth_3db_hz": a.frequency.bandwidth_3db_hz,
                    "peak_gain_db": a.frequency.peak_gain_db,
                    "peak_freq_hz": a.frequency.peak_freq_hz}
                for n, a in self.filters.items()}
        return pd.DataFrame.from_dict(rows, orient="index").rename_axis("filter")

    def plot(self):
        """Bode magnitudes of F and 1 − F and the phase of F (a matplotlib Figure, not shown)."""
        specs = [filters.FilterSpec(a.name, a.formula, a.description,
                                    build=lambda T, a=a: (a.num, a.den), parametric=False)
                 for a in self.filters.values()]
        return frequency.bode_figure(self.T, specs)


def analyze_filters(T: float = 1.0, names: list[FilterLike] | None = None,
                    noise: Level1Noise | None = None) -> FiltersAnalysis:
    """Exact and frequency-domain analysis of level-1 filters at ``T`` (s).

    Parameters
    ----------
    T : float
        Time constant (s).
    names : list, optional
        Filters (names, specs or TFs).  Default: every registered filter and,
        when ``noise`` is given, the filters designed from it (``kf2``).
    noise : Level1Noise, optional
        Level-1 noise of the scenario in use.

    Returns
    -------
    FiltersAnalysis
        Per filter: exact astatism order, final-value residuals, NEB, −3 dB
        bandwidth, peak gain and slopes; and the check of the paper's claim.
        Unbounded residuals are ``None``.
    """
    T = positive("T", T)
    if names is None:
        names = designs.level1_names() if noise is not None else filters.names()
    out: dict[str, FilterAnalysis] = {}
    for f in names:
        a = analyze_filter(f, T, noise)
        out[a.name] = a
    return FiltersAnalysis(T=T, filters=out, paper_claim=exact.paper_claim_check())
