"""``python -m rotorfdi_bench.cli``: same as the ``rotorfdi-bench`` command."""

from .main import main

raise SystemExit(main())
