"""Dagster resources: the data lake and MLflow tracking."""

from mobipi_pipeline.resources.data_lake import DataLakeResource
from mobipi_pipeline.resources.mlflow_tracking import MlflowTracking

__all__ = ["DataLakeResource", "MlflowTracking"]
