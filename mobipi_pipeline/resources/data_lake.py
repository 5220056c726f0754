"""Dagster resource over :class:`mobipi_pipeline.io.data_lake.DataLake`."""

from __future__ import annotations

from typing import Optional

import dagster as dg

from mobipi_pipeline.io.data_lake import DataLake


class DataLakeResource(dg.ConfigurableResource):
    """Where artifacts live: ``<root>/<profile>/<asset>/<partition>``.

    ``root`` defaults to ``$MOBIPI_DATA_LAKE`` or ``<project>/data_lake``; ``profile`` to ``$MOBIPI_PROFILE`` or
    ``smoke``, so runs of different profiles never overwrite each other.
    """

    root: Optional[str] = None
    profile: Optional[str] = None

    def lake(self) -> DataLake:
        from mobipi_pipeline.profiles import get_profile

        base = DataLake(self.root).root
        return DataLake(base / get_profile(self.profile).name)

    def asset_path(self, context, asset: str):
        """The folder of the asset partition being materialised in ``context``."""
        return self.lake().path(asset, context.partition_key if context.has_partition_key else None)
