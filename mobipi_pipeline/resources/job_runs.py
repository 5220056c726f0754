"""One Dagster run of an asset job, created as the UI would create it: with the origin of the code location
that `dagster dev` loads from ``workspace.yaml`` (module ``mobipi_pipeline.definitions``, location
``mobipi_pipeline``), so the run is filed under its job on the Jobs page and drawn on the Overview timeline,
and the UI can re-execute it. ``execute_in_process`` and ``execute_job`` create runs without that origin (the
UI then lists them under no job and leaves them off the timeline).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Mapping

from mobipi_pipeline.code_location import CODE_LOCATION, DEFINITIONS_MODULE, REPOSITORY


@lru_cache(maxsize=1)
def _repository_origin():
    import sys

    from dagster._core.remote_origin import RemoteRepositoryOrigin
    from dagster._core.workspace.load import location_origin_from_module_name

    location = location_origin_from_module_name(DEFINITIONS_MODULE, None, None, CODE_LOCATION, sys.executable)
    return RemoteRepositoryOrigin(code_location_origin=location, repository_name=REPOSITORY)


def reconstructable_job(job_name: str):
    """The job as any process loads it: by name from the code location's module."""
    from dagster._core.definitions.reconstruct import ReconstructableRepository

    return ReconstructableRepository.for_module(DEFINITIONS_MODULE, "defs").get_reconstructable_job(job_name)


def execute_job_run(instance, job_name: str, *, tags: Mapping[str, str], run_config: Mapping[str, object],
                    partition_key=None, in_process: bool = True):
    """Create the run (with its code location's origin) and execute it here; returns Dagster's result
    (``success``, ``run_id``, ``all_events``). ``in_process``: the steps run in this process (Dagster's default
    executor set to its in-process mode); otherwise the job's own executor runs them (dagster-celery's
    workers)."""
    from dagster._core.execution.api import create_execution_plan, execute_run
    from dagster._core.execution.execute_in_process import merge_run_tags

    recon = reconstructable_job(job_name)
    job_def = recon.get_definition()
    # the job's own tags, then ours, then the partition's, as ``execute_in_process`` merges them
    run_tags = dict(merge_run_tags(job_def, partition_key, tags, None, instance, run_config))
    config = dict(run_config)
    if in_process:
        config["execution"] = {"config": {"in_process": {}}}
    plan = create_execution_plan(recon, run_config=config, instance_ref=instance.get_ref(), tags=run_tags)
    run = instance.create_run_for_job(
        job_def=job_def, execution_plan=plan, run_config=config, tags=run_tags,
        remote_job_origin=_repository_origin().get_job_origin(job_name), job_code_origin=recon.get_python_origin())
    return execute_run(recon, run, instance, raise_on_error=False)
