"""``python -m mobipi_pipeline.cli``: the ``mobipi`` command."""

from mobipi_pipeline.cli import main

raise SystemExit(main())
