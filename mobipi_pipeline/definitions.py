"""The Dagster code location: ``dagster dev`` (workspace.yaml) and ``dagster asset materialize -m`` load this."""

from __future__ import annotations

import os

import dagster as dg

from mobipi_pipeline.io.data_lake import PROJECT_ROOT

os.environ.setdefault("DAGSTER_HOME", str(PROJECT_ROOT / ".dagster_home"))
from mobipi_pipeline.resources.store_init import prepare_dagster_home  # noqa: E402

prepare_dagster_home()  # its dagster.yaml names the locked storage: later processes on this home are safe

from mobipi_pipeline.assets.graph import ASSET_CHECKS, ASSET_JOBS, ASSETS, resources  # noqa: E402
from mobipi_pipeline.schedules import benchmark_rerun, nightly_smoke, weekly_small  # noqa: E402

if os.environ.get("DAGSTER_IS_DEV_CLI"):  # `dagster dev`: the assets' MLflow links open the MLflow UI of its env
    from mobipi_pipeline.resources import MlflowTracking
    from mobipi_pipeline.resources.ui_links import relink_mlflow

    with dg.DagsterInstance.get() as _instance:
        relink_mlflow(_instance, MlflowTracking().ui_base())

defs = dg.Definitions(assets=ASSETS, asset_checks=ASSET_CHECKS, jobs=[benchmark_rerun, *ASSET_JOBS],
                      schedules=[nightly_smoke, weekly_small], resources=resources())
