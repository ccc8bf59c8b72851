"""One module per CLI subcommand.

Each module defines ``NAME`` (the subcommand), ``HELP`` (one line),
``add_arguments(parser)``, ``run(args) -> dict`` (JSON-ready, SI units, keys of
``shared/CLI.md``) and ``render(result) -> str`` (the readable summary).
:mod:`workbench.shell.cli` discovers the modules in this package.
"""
