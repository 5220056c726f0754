"""mobipi_pipeline: a reproducible pipeline for policy mobilization (Mobi-pi).

The science lives in plain library modules (``sim``, ``demos``, ...) that never import Dagster or MLflow;
``assets`` and ``resources`` are the thin Dagster layer on top.
"""

__version__ = "0.1.0"
