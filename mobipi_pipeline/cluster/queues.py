"""The Celery queues steps are routed to: one per kind of step (``cpu``, ``gpu``) and profile, because a
worker imports the asset graph of one profile (its partitions and code versions follow ``MOBIPI_PROFILE``)."""

from __future__ import annotations

KINDS = ("cpu", "gpu")


def queue_name(kind: str, profile: str) -> str:
    if kind not in KINDS:
        raise ValueError(f"queue kind {kind!r}: expected one of {', '.join(KINDS)}")
    return f"{kind}-{profile}"


def routing_key(queue: str) -> str:
    """The routing key dagster-celery publishes a step under (``<queue>.execute_plan``)."""
    return f"{queue}.execute_plan"


# Celery settings shared by the run side (dagster-celery's executor) and the workers
CELERY_SETTINGS = {
    "task_acks_late": True,               # a step's message is acknowledged when it ends, not when it starts ...
    "task_reject_on_worker_lost": True,   # ... so a worker killed mid-step hands it back to the queue
    "worker_prefetch_multiplier": 1,
    "task_track_started": True,
    "broker_connection_retry_on_startup": True,
    "broker_transport_options": {"visibility_timeout": 6 * 3600},  # longer than any step
    "result_expires": 7 * 24 * 3600,
}
