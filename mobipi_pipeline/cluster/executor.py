"""The executor of the asset jobs: Dagster's default (in-process / multiprocess) unless ``$MOBIPI_EXECUTOR``
is ``celery``; then dagster-celery's, on the broker ``$MOBIPI_CELERY_BROKER`` names (``mobipi stack env``
prints both), with the project's Celery settings (a worker killed mid-step hands its step back).

dagster-celery's loop, once the run is interrupted (SIGTERM, Ctrl-C), revokes its tasks and then waits for each
to report, which a step already running on a worker (revoke does not stop it) or a worker that died never
does: the client waited forever. Here each task's result stops being waited on ``STOP_GRACE_S`` after its
revoke; the run then ends as interrupted, and the workers end the steps of an ended run themselves
(``celery_app._wait_or_stop``, every 2 s)."""

from __future__ import annotations

import os
import time

from mobipi_pipeline.cluster.queues import CELERY_SETTINGS
from mobipi_pipeline.errors import InputError

EXECUTORS = ("default", "celery")
STOP_GRACE_S = 3.0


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

    # dagster-celery registers its step task again for every step it sends; celery warns each time
    warnings.filterwarnings("ignore", message="Task name 'execute_plan' is already registered")

    return _stoppable_celery_executor().configured({
        "broker": broker, "backend": os.environ.get("MOBIPI_CELERY_BACKEND", broker),
        "config_source": dict(CELERY_SETTINGS), "retries": {"enabled": {}}})


class _StopsWaiting:
    """A Celery result that reads as revoked once ``STOP_GRACE_S`` have passed since it was revoked, unless its
    step succeeded meanwhile (a success that came in time still counts)."""

    def __init__(self, result):
        self._result, self._given_up_at = result, None

    def revoke(self, *args, **kwargs):
        self._given_up_at = time.monotonic() + STOP_GRACE_S
        return self._result.revoke(*args, **kwargs)

    def _abandoned(self) -> bool:
        return self._given_up_at is not None and (time.monotonic() >= self._given_up_at
                                                  or (self._result.ready() and not self._result.successful()))

    def ready(self) -> bool:
        return self._result.ready() or self._abandoned()

    def get(self, *args, **kwargs):
        if self._abandoned():
            from celery.exceptions import TaskRevokedError

            raise TaskRevokedError(f"task {self._result.id} left to its worker: the run was stopped")
        return self._result.get(*args, **kwargs)


def _stoppable_celery_executor():
    from dagster import executor, multiple_process_executor_requirements
    from dagster._core.execution.retries import RetryMode
    from dagster_celery.core_execution_loop import core_celery_execution_loop
    from dagster_celery.executor import CELERY_CONFIG, CeleryExecutor, _submit_task

    def submit(*args):
        return _StopsWaiting(_submit_task(*args))

    class StoppableCeleryExecutor(CeleryExecutor):
        def execute(self, plan_context, execution_plan):
            return core_celery_execution_loop(plan_context, execution_plan, step_execution_fn=submit)

    @executor(name="celery", config_schema=CELERY_CONFIG, requirements=multiple_process_executor_requirements())
    def celery_executor(init_context):
        cfg = init_context.executor_config
        return StoppableCeleryExecutor(broker=cfg.get("broker"), backend=cfg.get("backend"),
                                       config_source=cfg.get("config_source"), include=cfg.get("include"),
                                       retries=RetryMode.from_config(cfg["retries"]))

    return celery_executor


def job_queues(job_def) -> list[str]:
    """The Celery queues the steps of ``job_def`` are routed to (their ``dagster-celery/queue`` tags)."""
    from mobipi_pipeline.assets.step_kinds import QUEUE_TAG

    return sorted({n.tags[QUEUE_TAG] for n in job_def.nodes if QUEUE_TAG in n.tags})
