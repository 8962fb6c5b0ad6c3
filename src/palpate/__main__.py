"""``python -m palpate``: the same command line as ``palpate``."""

from palpate.diagrams.exploration.cli import main

raise SystemExit(main())
