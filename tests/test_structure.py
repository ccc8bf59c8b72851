"""Structure of the package: no function takes more than :data:`MAX_PARAMETERS` parameters,
no module is longer than :data:`MAX_LINES` lines, and beside ``api.py`` at most
:data:`MAX_LOOSE` modules sit loose in ``workbench/`` (the rest is in the layer folders).

Long argument lists are grouped into frozen settings records (``DoubleDeckConfig``,
``AlignmentSettings``, ``SchemeSettings``, ``Level1Config``, ...) instead.  The check walks
every module of ``workbench/`` with :mod:`ast` (nothing is imported): positional,
positional-only and keyword-only parameters count one each, ``*args`` and ``**kwargs``
one each too (a long list cannot hide behind them), a leading ``self``/``cls`` does not.
"""

from __future__ import annotations

import ast
from pathlib import Path

import workbench

MAX_PARAMETERS = 12
MAX_LINES = 800
MAX_LOOSE = 6
PACKAGE = Path(workbench.__file__).resolve().parent


def parameter_count(args: ast.arguments) -> int:
    """Parameters of one signature: named ones (minus a leading self/cls), *args, **kwargs."""
    names = [a.arg for a in args.posonlyargs + args.args]
    if names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names) + len(args.kwonlyargs) + (args.vararg is not None) + \
        (args.kwarg is not None)


def long_signatures(root: Path = PACKAGE, limit: int = MAX_PARAMETERS) -> list[str]:
    """``path:line name (count)`` of every function or lambda under ``root`` with more than
    ``limit`` parameters."""
    out = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                n = parameter_count(node.args)
                if n > limit:
                    name = getattr(node, "name", "<lambda>")
                    out.append(f"{path.relative_to(root.parent)}:{node.lineno} {name} ({n})")
    return out


def test_the_count_sees_every_kind_of_parameter():
    fn = ast.parse("def f(self, a, /, b, *c, d, **e): pass").body[0]
    assert parameter_count(fn.args) == 5
    lam = ast.parse("lambda cls, x: x").body[0].value
    assert parameter_count(lam.args) == 1


def test_the_walk_finds_a_long_signature(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "m.py").write_text("def short(a, b):\n    pass\n\n"
                              "class K:\n    def long(self, " +
                              ", ".join(f"a{i}" for i in range(13)) + "):\n        pass\n")
    assert long_signatures(pkg) == ["pkg/m.py:5 long (13)"]


def test_no_function_takes_more_than_twelve_parameters():
    bad = long_signatures()
    assert not bad, (f"{len(bad)} function(s) take more than {MAX_PARAMETERS} parameters; "
                     "group related settings into a frozen record:\n  " + "\n  ".join(bad))


def long_modules(root: Path = PACKAGE, limit: int = MAX_LINES) -> list[str]:
    """``path (lines)`` of every module under ``root`` with more than ``limit`` lines."""
    out = []
    for path in sorted(root.rglob("*.py")):
        n = len(path.read_text(encoding="utf-8").splitlines())
        if n > limit:
            out.append(f"{path.relative_to(root.parent)} ({n})")
    return out


def test_the_line_count_finds_a_long_module(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "short.py").write_text("x = 1\n" * 800)
    (pkg / "long.py").write_text("x = 1\n" * 801)
    assert long_modules(pkg) == ["pkg/long.py (801)"]


def test_no_module_is_over_800_lines():
    bad = long_modules()
    assert not bad, f"split by what each part is for: {', '.join(bad)}"


def test_few_modules_sit_loose_beside_the_layer_folders():
    loose = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in ("api.py",))
    assert len(loose) <= MAX_LOOSE, loose
