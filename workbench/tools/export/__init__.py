"""Designed estimators exported as flight code (C99), and checked against the Python engines.

Modules
-------
design
    Parameter records (:class:`InertialDesign`, :class:`Level2Design`) built from a scenario.
codegen
    Pure text generation: records -> ``workbench_filters.h`` / ``workbench_filters.c``.
check
    Compile the export with the system C compiler and a generated harness, run it and the
    Python engines on the same inputs, compare sample by sample.
"""

from workbench.tools.export.codegen import FILES, PRECISIONS, generate_c
from workbench.tools.export.design import (
    LEVEL1_ESTIMATORS,
    InertialDesign,
    Level2Design,
    inertial_design,
    level2_designs,
)

__all__ = ["FILES", "PRECISIONS", "generate_c", "LEVEL1_ESTIMATORS", "InertialDesign",
           "Level2Design", "inertial_design", "level2_designs"]
