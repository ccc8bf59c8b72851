"""The README's quick start and .ci/run must say the same commands."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _quickstart_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- quickstart -->")[1].split("<!-- /quickstart -->")[0]
    return [line.strip() for line in block.splitlines()
            if line.strip() and not line.strip().startswith("```")]


def test_quickstart_has_exactly_two_commands():
    assert len(_quickstart_commands()) == 2


def test_ci_installs_and_tests_as_readme_says():
    install, test = _quickstart_commands()
    ci = (ROOT / ".ci" / "run").read_text()
    # CI runs the install part of the first command (the main job itself is run by the tests)
    install_part = install.split(" && .venv/bin/workbench")[0]
    assert install_part in ci
    assert test in ci
