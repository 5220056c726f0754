"""Dagster resource over :class:`mobipi_pipeline.io.data_lake.DataLake`."""

from __future__ import annotations

from typing import Optional

import dagster as dg

from mobipi_pipeline.io.data_lake import DataLake


class DataLakeResource(dg.ConfigurableResource):
    """Where artifacts live. ``root`` defaults to ``$MOBIPI_DATA_LAKE`` or ``<project>/data_lake``."""

    root: Optional[str] = None

    def lake(self) -> DataLake:
        return DataLake(self.root)

    def asset_path(self, context, asset: str):
        """The folder of the asset partition being materialised in ``context``."""
        return self.lake().path(asset, context.partition_key if context.has_partition_key else None)
