"""``python -m workbench ...``: the same command line as the ``workbench`` script."""

from workbench.shell.cli import main

raise SystemExit(main())
