"""``python -m datr_tools`` is the ``datr`` command line."""

from datr_tools.cli import main

raise SystemExit(main())
