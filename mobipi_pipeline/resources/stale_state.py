"""Repairs what a process killed mid-work (kill -9, a crash, a lost machine) leaves behind, on the next start.

- Dagster runs left STARTING / STARTED / CANCELING whose owner process (the ``mobipi/owner`` tag) has ended
  are reported failed, with a message that names the process, and the concurrency-pool slots they held freed.
- MLflow runs left RUNNING whose owner (the ``mobipi.owner`` tag) has ended are terminated as FAILED.
- Temp folders under ``<lake>/<profile>/.tmp`` whose owner (in the folder's name) has ended are removed;
  unnamed ones from older versions once they are older than the host's boot or a day.

Ownership is exact (host, pid and the pid's start time, ``process_control``): a live run is never touched,
and a run of another host is left to that host.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from mobipi_pipeline.process_control import OWNER_TAG, owner_alive

MLFLOW_OWNER_TAG = "mobipi.owner"
_LIVE = ("STARTING", "STARTED", "CANCELING")


def sweep_dagster_runs(instance) -> list[str]:
    """Mark failed the unfinished runs of ``instance`` whose owner has ended; their run ids."""
    import dagster as dg

    runs = instance.get_runs(filters=dg.RunsFilter(statuses=[dg.DagsterRunStatus[s] for s in _LIVE]))
    swept = []
    for run in runs:
        who = run.tags.get(OWNER_TAG)
        if who and not owner_alive(who):
            instance.report_run_failed(run, f"mobipi: the process that ran this run ({who}) is gone; marked failed "
                                            "on the next start")
            if instance.event_log_storage.supports_global_concurrency_limits:  # its GPU-pool slots, else held forever
                instance.event_log_storage.free_concurrency_slots_for_run(run.run_id)
            swept.append(run.run_id)
    return swept


def sweep_mlflow_runs(uri: str) -> list[str]:
    """Terminate as FAILED the RUNNING runs of the MLflow store at ``uri`` whose owner has ended; their ids."""
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=uri)
    ids = [e.experiment_id for e in client.search_experiments()]
    swept = []
    if not ids:
        return swept
    for run in client.search_runs(ids, filter_string="attributes.status = 'RUNNING'", max_results=5000):
        who = run.data.tags.get(MLFLOW_OWNER_TAG)
        if who and not owner_alive(who):
            client.set_terminated(run.info.run_id, status="FAILED")
            swept.append(run.info.run_id)
    return swept


def _boot_time() -> float:
    try:
        for line in Path("/proc/stat").read_text().splitlines():
            if line.startswith("btime "):
                return float(line.split()[1])
    except OSError:
        pass
    return 0.0


def sweep_temp_folders(lake_base: Path, max_age_s: float = 86400.0) -> list[Path]:
    """Remove the temp folders under ``lake_base/*/.tmp`` (and ``lake_base/.tmp``) whose owner has ended."""
    from mobipi_pipeline.io.data_lake import temp_owner

    removed = []
    roots = [lake_base / ".tmp", *sorted(lake_base.glob("*/.tmp"))]
    boot, now = _boot_time(), time.time()
    for root in roots:
        if not root.is_dir():
            continue
        for folder in root.iterdir():
            who = temp_owner(folder.name)
            if who is not None:
                dead = not owner_alive(who)
            else:
                try:
                    mtime = folder.stat().st_mtime
                except FileNotFoundError:
                    continue
                dead = mtime < boot or now - mtime > max_age_s
            if dead:
                shutil.rmtree(folder, ignore_errors=True)
                removed.append(folder)
    return removed
