"""The README: short, its commands real (the same as CI's, parsed by the CLI), its links live,
its dependency table complete."""

import re
import shlex
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _block(name: str) -> list[str]:
    block = README.split(f"<!-- {name} -->")[1].split(f"<!-- /{name} -->")[0]
    return [line.strip() for line in block.splitlines()
            if line.strip() and not line.strip().startswith("```")]


def test_readme_is_short():
    assert len(README.splitlines()) <= 200


def test_quickstart_has_exactly_two_commands():
    assert len(_block("quickstart")) == 2


def test_ci_installs_and_tests_as_readme_says():
    install, test = _block("quickstart")
    ci = (ROOT / ".ci" / "run").read_text()
    # CI runs the install part of the first command (the main job itself is run by the tests)
    install_part = install.split(" && .venv/bin/workbench")[0]
    assert install_part in ci
    assert test in ci


def test_ci_builds_the_docs_as_readme_says():
    (docs,) = _block("docs")
    assert docs in (ROOT / ".ci" / "run").read_text().splitlines()
    assert "-W" in docs.split()                      # warnings are errors


def _workflow() -> list[list[str]]:
    return [shlex.split(line.split("#")[0]) for line in _block("workflow")]


def test_workflow_is_six_commands():
    cmds = _workflow()
    assert len(cmds) == 6
    assert [c[1] for c in cmds] == ["compare", "simulate", "replay", "identify", "report",
                                    "export"]


@pytest.mark.parametrize("argv", _workflow(), ids=lambda a: a[1])
def test_every_readme_command_parses(argv):
    from workbench.shell.cli import build_parser

    assert argv[0] == "workbench"
    args = build_parser().parse_args(argv[1:])       # argparse exits 2 on anything unknown
    assert args.command == argv[1]


def test_main_command_of_the_quickstart_parses():
    from workbench.shell.cli import build_parser

    install, _ = _block("quickstart")
    main = shlex.split(install.split(" && ")[-1])
    assert main[0].endswith("workbench")
    assert build_parser().parse_args(main[1:]).command == "report"


def test_findings_table_has_five_short_rows():
    part = README.split("## What it found")[1].split("\n## ")[0]
    rows = [ln for ln in part.splitlines() if ln.startswith("|")][2:]
    assert len(rows) == 5
    assert all(len(cell.strip()) <= 70 for r in rows for cell in r.strip("|").split("|"))


def test_every_link_target_exists():
    links = re.findall(r"\]\(([^)]+)\)", README)
    assert len(links) >= 10
    for target in links:
        if "://" in target:
            continue
        assert (ROOT / target.split("#")[0]).exists(), target


def _requirement_names() -> set[str]:
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = list(meta["dependencies"])
    for extra in meta["optional-dependencies"].values():
        reqs += [r for r in extra if not r.startswith("workbench[")]
    return {re.split(r"[<>=\[ ;]", r)[0] for r in reqs}


def test_readme_says_what_each_dependency_is_for():
    part = README.split("## Dependencies and what each is for")[1].split("\n## ")[0]
    first_cells = " ".join(ln.strip("|").split("|")[0] for ln in part.splitlines()
                           if ln.startswith("|"))
    names = set(re.findall(r"[A-Za-z0-9_.\-]+", first_cells.replace("…", " ")))
    missing = {n for n in _requirement_names() if n not in names}
    assert not missing, missing
