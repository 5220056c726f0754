"""The Dagster code location's names, in one place and without importing Dagster: workspace.yaml loads module
``mobipi_pipeline.definitions`` as location ``mobipi_pipeline``, whose ``Definitions`` make one repository."""

CODE_LOCATION = "mobipi_pipeline"
DEFINITIONS_MODULE = "mobipi_pipeline.definitions"
REPOSITORY = "__repository__"  # the one repository a Definitions object holds
