"""``python -m twinbench``: the same as the ``twinbench`` console script."""

from twinbench.cli import main

raise SystemExit(main())
