"""``python -m planner_core``: see :mod:`planner_core.cli`."""

from .cli import main

raise SystemExit(main())
