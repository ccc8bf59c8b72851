"""``workbench`` console script: subcommands discovered in :mod:`workbench.shell.commands`.

Exit codes: 0 success, 2 bad input or usage (one line on stderr, no traceback),
1 internal error, 130 interrupted (previous outputs are left untouched).
Set ``WORKBENCH_DEBUG=1`` to see the traceback of an internal error.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import traceback

from workbench.core.processes import caused_by_interrupt
from workbench.shell import commands as _commands
from workbench.shell.jsonout import dumps

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one clear line, exit 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _modules():
    for info in sorted(pkgutil.iter_modules(_commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{_commands.__name__}.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            yield mod


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="workbench", description=(
        "Navigation-filter design workbench for the double-deck UAV estimator."))
    from workbench import __version__
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for mod in _modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        if not any(a.dest == "json" for a in p._actions):
            p.add_argument("--json", action="store_true",
                           help="print one JSON document on stdout and nothing else")
        p.set_defaults(_module=mod)
    return parser


def _interrupted(prog: str) -> int:
    sys.stderr.write(f"{prog}: interrupted; nothing was written, previous outputs are intact\n")
    return 130


def main(argv: list[str] | None = None) -> int:
    import matplotlib

    matplotlib.use("Agg")  # the CLI writes figures to files and never shows them
    try:  # importing the command modules takes seconds: a Ctrl-C here is no traceback either
        parser = build_parser()
    except KeyboardInterrupt:
        return _interrupted("workbench")
    args = parser.parse_args(argv)
    mod = args._module
    prog = f"workbench {mod.NAME}"
    try:
        result = mod.run(args)
        text = dumps(result) if getattr(args, "json", False) else mod.render(result)
        sys.stdout.write(text.rstrip("\n") + "\n")
        sys.stdout.flush()
        return 0
    except KeyboardInterrupt:
        return _interrupted(prog)
    except ValueError as exc:
        sys.stderr.write(f"{prog}: error: {exc}\n")
        return 2
    except BrokenPipeError:  # pragma: no cover - e.g. `workbench analyze | head`
        return 0
    except Exception as exc:  # noqa: BLE001 - last line of defence: never a bare traceback
        if caused_by_interrupt(exc):  # Ctrl-C while a compiled function was returning
            return _interrupted(prog)
        if os.environ.get("WORKBENCH_DEBUG"):
            traceback.print_exc()
        sys.stderr.write(f"{prog}: internal error: {type(exc).__name__}: {exc} "
                         "(set WORKBENCH_DEBUG=1 for the traceback)\n")
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
