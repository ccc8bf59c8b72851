"""Sphinx configuration of the workbench's documentation site.

Build: ``python -m sphinx -W --keep-going -b html docs docs/_build/html`` (warnings are errors).

Every ``docs/*.md`` and ``docs/design/*.md`` page is picked up by glob toctrees in
``index.md``; the notebooks (``notebooks/*.ipynb``) are copied into
``docs/_generated/notebooks`` and rendered without execution (the test suite executes
them); the package reference is generated from the packages found under
``workbench/`` at build time, so moving modules between packages needs no edit here.
"""

from __future__ import annotations

import importlib
import pkgutil
import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT))

import workbench  # noqa: E402

project = "workbench"
author = "the workbench authors"
copyright = "2026, the workbench authors"
release = workbench.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "myst_nb",                      # Markdown pages (MyST) and notebooks
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx.ext.mathjax",
]
# .rst first: autosummary writes its generated pages with the first suffix
source_suffix = {".rst": "restructuredtext", ".md": "myst-nb", ".ipynb": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "README.md",
                    "_generated/cli-options.md"]   # included by reference/cli.md
templates_path = ["_templates"]

# --- MyST -------------------------------------------------------------------------------
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence", "deflist"]
myst_heading_anchors = 3
# GitHub-style ```math blocks render as display maths (pages read well on GitHub too)
myst_fence_as_directive = ["math"]
# a page's heading levels are its own business (pages written for GitHub skip levels), and
# a code block that its lexer cannot parse (JSON with "..." placeholders) is shown plain;
# broken links, missing pages and every other warning stay errors
suppress_warnings = ["myst.header", "misc.highlighting_failure"]

# --- notebooks: rendered as stored, never executed here (the tests execute them) ------
nb_execution_mode = "off"
nb_merge_streams = True

# --- API ----------------------------------------------------------------------------------
autodoc_default_options = {"members": True, "member-order": "bysource"}
autodoc_typehints = "none"          # numpydoc's Parameters sections carry the types
autosummary_generate = True
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks: set[str] = set()

# --- HTML ---------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"workbench {release}"
html_static_path: list[str] = []


def _copy_notebooks() -> None:
    """notebooks/*.ipynb → _generated/notebooks/ (Sphinx reads only inside docs/)."""
    out = DOCS / "_generated" / "notebooks"
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        shutil.copy2(nb, out / nb.name)


def _layer_packages() -> list[str]:
    """The sub-packages of ``workbench`` as they are now (no list kept by hand)."""
    names = []
    for info in pkgutil.iter_modules(workbench.__path__):
        if info.ispkg:
            name = f"workbench.{info.name}"
            importlib.import_module(name)      # nothing is computed at import (a rule)
            names.append(name)
    return names


def _write_package_reference() -> None:
    """_generated/packages.md: an autosummary of every layer package, one page each."""
    pkgs = _layer_packages()
    lines = ["# Packages", "",
             "Every package of the workbench with its modules, from their docstrings. "
             "The stable interface is [`workbench.api`](../reference/api.md); "
             "the packages' own functions may change between versions.", "",
             "```{eval-rst}", ".. autosummary::", "   :toctree: packages",
             "   :template: autosummary/package.rst", "   :recursive:", ""]
    lines += [f"   {p}" for p in pkgs]
    lines += ["```", ""]
    (DOCS / "_generated" / "packages.md").write_text("\n".join(lines))


_copy_notebooks()
_write_package_reference()


def _write_cli_options() -> None:
    """_generated/cli-options.md: every subcommand's ``--help``, from the parser itself."""
    import os

    os.environ["COLUMNS"] = "92"                       # argparse wraps to this width
    from workbench.shell.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    lines = []
    for name, p in sorted(sub.choices.items()):
        lines += [f"### `workbench {name}`", "", "```text", p.format_help().rstrip(), "```", ""]
    (DOCS / "_generated" / "cli-options.md").write_text("\n".join(lines))


_write_cli_options()
