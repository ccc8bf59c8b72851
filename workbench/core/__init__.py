"""Innermost layer: geometry, input validation, random processes, physical constants and
shared numerical kernels."""
