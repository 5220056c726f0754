"""Dagster resource over :class:`mobipi_pipeline.io.data_lake.DataLake`."""

from __future__ import annotations

from typing import Optional

import dagster as dg

from mobipi_pipeline.io.data_lake import DataLake

_REPAIRED: set = set()


def repair_stale_state(instance, lake_base, log=None) -> None:
    """Sweep the stale Dagster runs of ``instance`` and the orphan temp folders under ``lake_base``, once per
    process and store; ``log`` gets one line where something was repaired."""
    from mobipi_pipeline.resources.stale_state import sweep_dagster_runs, sweep_temp_folders

    key = (id(instance), str(lake_base))
    if key in _REPAIRED:
        return
    _REPAIRED.add(key)
    runs = sweep_dagster_runs(instance) if instance is not None else []
    folders = sweep_temp_folders(lake_base)
    if log is not None and (runs or folders):
        log(f"repaired stale state: {len(runs)} Dagster run(s) of dead processes marked failed, "
            f"{len(folders)} orphan temp folder(s) removed")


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

    def setup_for_execution(self, context) -> None:
        """At the start of each run's step: name the run's owner process (so a later start can tell a dead run
        from a live one), and repair what dead processes left (``stale_state``), once per process."""
        from mobipi_pipeline.process_control import OWNER_TAG, run_owner

        instance, run = context.instance, context.run
        if instance is not None and run is not None and OWNER_TAG not in run.tags:
            instance.add_run_tags(run.run_id, {OWNER_TAG: run_owner()})
        repair_stale_state(instance, DataLake(self.root).root)

    def asset_path(self, context, asset: str):
        """The folder of the asset partition being materialised in ``context``."""
        return self.lake().path(asset, context.partition_key if context.has_partition_key else None)
