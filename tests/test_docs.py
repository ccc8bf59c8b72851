"""The documentation's sources: the version in one place, every relative link alive, the
site's tools in the ``docs`` extra that CI installs."""

import re
import tomllib
from pathlib import Path

import workbench

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _pages() -> list[Path]:
    return [p for p in DOCS.rglob("*.md")
            if not {"_build", "_generated"} & set(p.relative_to(DOCS).parts)]


def test_version_is_one_number_in_package_pyproject_and_changelog():
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert "version" in meta["project"]["dynamic"]
    assert meta["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "workbench.__version__"}
    released = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d{2}-\d{2}$",
                          (ROOT / "CHANGELOG.md").read_text(), flags=re.M)
    assert released and released[0] == workbench.__version__
    assert re.fullmatch(r"\d+\.\d+\.\d+", workbench.__version__)


def test_changelog_is_keep_a_changelog():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert text.startswith("# Changelog")
    assert "## [Unreleased]" in text
    heads = re.findall(r"^### (\w+)", text, flags=re.M)
    assert set(heads) <= {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}


def test_every_relative_link_of_the_docs_exists():
    pages = _pages()
    assert len(pages) >= 15
    for page in pages:
        text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)   # not inside code
        for target in re.findall(r"\]\(([^)\s]+)\)", text):
            if "://" in target or target.startswith("#"):
                continue
            path = target.split("#")[0]
            if path.startswith("../_generated/") or path.startswith("_generated/"):
                continue                                # written by conf.py at build time
            assert (page.parent / path).exists(), f"{page.relative_to(ROOT)}: {target}"


def test_docs_extra_is_part_of_all_and_names_the_tools():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    names = {re.split(r"[<>=\[]", r)[0].lower() for r in extras["docs"]}
    assert {"sphinx", "numpydoc", "myst-nb"} <= names
    assert "docs" in extras["all"][0]


def test_every_design_choice_has_its_page_in_the_navigation():
    index = (DOCS / "index.md").read_text()
    assert ":glob:" in index and "design/*" in index      # new pages appear by themselves
    assert len(list((DOCS / "design").glob("*.md"))) >= 8
