"""The executor of the asset jobs: Dagster's default (in-process / multiprocess) unless ``$MOBIPI_EXECUTOR``
is ``celery``; then dagster-celery's, on the broker ``$MOBIPI_CELERY_BROKER`` names (``mobipi stack env``
prints both), with the project's Celery settings (a worker killed mid-step hands its step back)."""

from __future__ import annotations

import os

from mobipi_pipeline.cluster.queues import CELERY_SETTINGS
from mobipi_pipeline.errors import InputError

EXECUTORS = ("default", "celery")


def executor_name() -> str:
    name = os.environ.get("MOBIPI_EXECUTOR", "") or "default"
    if name not in EXECUTORS:
        raise InputError(f"MOBIPI_EXECUTOR={name!r}: expected one of {', '.join(EXECUTORS)}")
    return name


def job_executor():
    """The executor definition for the asset jobs (None: Dagster's default)."""
    if executor_name() != "celery":
        return None
    broker = os.environ.get("MOBIPI_CELERY_BROKER")
    if not broker:
        raise InputError("MOBIPI_EXECUTOR=celery needs MOBIPI_CELERY_BROKER (the stack's `mobipi stack env` "
                         "prints both)")
    import warnings

    from dagster_celery import celery_executor

    # dagster-celery registers its step task again for every step it sends; celery warns each time
    warnings.filterwarnings("ignore", message="Task name 'execute_plan' is already registered")

    return celery_executor.configured({
        "broker": broker, "backend": os.environ.get("MOBIPI_CELERY_BACKEND", broker),
        "config_source": dict(CELERY_SETTINGS), "retries": {"enabled": {}}})


def job_queues(job_def) -> list[str]:
    """The Celery queues the steps of ``job_def`` are routed to (their ``dagster-celery/queue`` tags)."""
    from mobipi_pipeline.assets.step_kinds import QUEUE_TAG

    return sorted({n.tags[QUEUE_TAG] for n in job_def.nodes if QUEUE_TAG in n.tags})
