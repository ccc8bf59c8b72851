"""Benchmarks of the workbench (``python -m benchmarks.run [--quick]``)."""
