"""``python -m vibropower``: the command line."""

from .cli import main

raise SystemExit(main())
