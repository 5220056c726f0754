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


# A step's message stays in the broker until the step ends (late acknowledgement). Where the worker's pool child
# alone dies, the worker hands the message back at once (reject on worker lost). Where the whole worker dies
# (kill -9 of its process group, a lost machine), nothing is left to hand it back: on Redis the message sits in
# the broker's "unacked" set until it is older than the visibility timeout, when any live worker's periodic sweep
# puts it back on its queue. A running step therefore renews its message's timestamp every HEARTBEAT_S (the
# task's heartbeat, cluster/celery_app.py), so the timeout can be short (a dead worker's step is picked up again
# within VISIBILITY_S + RESTORE_SWEEP_S) without a long step ever passing for abandoned.
HEARTBEAT_S = 5
VISIBILITY_S = 30
RESTORE_SWEEP_S = 5
UNACKED_INDEX_KEY = "unacked_index"  # kombu's Redis transport: delivery tag -> time the message was last seen

# Celery settings shared by the run side (dagster-celery's executor) and the workers
CELERY_SETTINGS = {
    "task_acks_late": True,               # a step's message is acknowledged when it ends, not when it starts ...
    "task_reject_on_worker_lost": True,   # ... so a worker whose pool child dies mid-step hands it back
    "worker_prefetch_multiplier": 1,
    "task_track_started": True,
    "broker_connection_retry_on_startup": True,
    "broker_transport_options": {"visibility_timeout": VISIBILITY_S, "unacked_index_key": UNACKED_INDEX_KEY,
                                 "unacked_restore_interval": RESTORE_SWEEP_S, "unacked_restore_throttle": 1},
    "result_expires": 7 * 24 * 3600,
}
