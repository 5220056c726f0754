"""Before a step goes to Celery: the broker answers and some worker listens on the step's queue. Without
this, a step sent to a queue no worker serves waits in the broker for ever; here it is a one-line error
naming the queue (or the broker address)."""

from __future__ import annotations

import time
from urllib.parse import urlsplit

from mobipi_pipeline.errors import InputError

_SEEN: dict[str, float] = {}  # queue -> when a worker was last seen on it
_FRESH_S = 60.0
# how long each ask for the workers' queues waits: a broadcast ends only once no reply has come for its timeout
# (kombu's pidbox: it cannot know how many workers there are), so every run through the stack waited a whole
# timeout (5 s) here. The first ask is short (loopback workers answer in milliseconds), the later ones longer, for
# a worker busy on a step that answers late: 15 s in all before "no worker", as before
ASK_S = (1.0, 2.0, 4.0, 8.0)


def _address(url: str) -> str:
    u = urlsplit(url)
    return f"{u.scheme}://{u.hostname}:{u.port}"


def require_workers(broker: str, queues: list[str], timeout_s: float = 5.0) -> None:
    """An InputError unless the broker answers (within ``timeout_s``) and every queue in ``queues`` has a live
    worker (asked for up to ``sum(ASK_S)``)."""
    now = time.monotonic()
    todo = [q for q in queues if now - _SEEN.get(q, -1e9) > _FRESH_S]
    if not todo:
        return
    from celery import Celery

    app = Celery("mobipi-preflight", broker=broker)
    try:
        with app.connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=timeout_s)
    except Exception as e:  # kombu raises the transport's own errors (redis.ConnectionError, OSError, ...)
        raise InputError(f"the Celery broker {_address(broker)} does not answer ({type(e).__name__}): start the "
                         f"stack with `mobipi stack up`, or check MOBIPI_CELERY_BROKER") from None
    served: set[str] = set()
    for wait_s in ASK_S:
        replies = app.control.inspect(timeout=wait_s).active_queues() or {}
        served |= {q["name"] for qs in replies.values() for q in qs}
        if all(q in served for q in todo):
            break
    missing = [q for q in todo if q not in served]
    if missing:
        hint = "--gpu-workers N" if any(q.startswith("gpu-") for q in missing) else "--workers N"
        raise InputError(f"no Celery worker listens on queue {', '.join(missing)} at {_address(broker)}: start "
                         f"one with `mobipi stack up {hint}` (or `--workers-only` on a worker machine)")
    for q in todo:
        _SEEN[q] = now
