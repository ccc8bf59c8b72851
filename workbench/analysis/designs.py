"""Level-1 filters designed from the noise of the scenario in use, built at each call.

The registry of :mod:`workbench.models.filters` holds the fixed families F(p)
(``aperiodic``, ``paper3``, ...), whose coefficients depend only on ``T``.
The level-1 steady-state Kalman filter ``kf2`` depends on the noise
intensities instead, so it is designed here, from the :class:`Level1Noise`
passed in, every time it is asked for (:func:`level1_filter`); nothing is
designed or read at import.  A name of this module without a noise model is
a ``ValueError``, never a silent fall-back to the shipped scenario.
"""

from __future__ import annotations

from collections.abc import Callable

from workbench.analysis import riccati
from workbench.models import filters
from workbench.models.errormodels import Level1Noise
from workbench.models.filters import FilterLike, FilterSpec

__all__ = ["DESIGNED", "designed_names", "level1_filter", "level1_filters", "level1_names"]

#: Filters designed from a noise model: name -> ``design(noise) -> FilterSpec``.
DESIGNED: dict[str, Callable[[Level1Noise], FilterSpec]] = {"kf2": riccati.level1_kf_filter}


def designed_names() -> list[str]:
    """Names of the noise-designed level-1 filters (``["kf2"]``)."""
    return list(DESIGNED)


def level1_names() -> list[str]:
    """Every level-1 filter name: the registered families, then the designed filters."""
    return filters.names() + [n for n in DESIGNED if n not in filters.names()]


def level1_filter(f: FilterLike, noise: Level1Noise | None = None) -> FilterSpec:
    """The :class:`FilterSpec` of ``f``, designing it from ``noise`` if it is a designed name.

    Parameters
    ----------
    f : str, FilterSpec or control.TransferFunction
        A registered name, a designed name (``"kf2"``), a spec or a TF.
    noise : Level1Noise, optional
        Level-1 noise of the scenario in use; required for a designed name.

    Raises
    ------
    ValueError
        A designed name without ``noise``, or anything :func:`filters.resolve` refuses.
    """
    if isinstance(f, str) and f in DESIGNED and f not in filters.names():
        if noise is None:
            raise ValueError(f"filter {f!r} is designed from a scenario's noise: pass the "
                             "level-1 noise (Level1Noise) of the scenario in use")
        return DESIGNED[f](noise)
    return filters.resolve(f)


def level1_filters(noise: Level1Noise, names: list[FilterLike] | None = None
                   ) -> dict[str, FilterSpec]:
    """Specs of ``names`` (default :func:`level1_names`), keyed by their names."""
    out: dict[str, FilterSpec] = {}
    for f in (level1_names() if names is None else names):
        spec = level1_filter(f, noise)
        out[spec.name] = spec
    return out
