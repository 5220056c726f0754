"""A running step's heartbeat on a Redis broker: while the step runs, its message's "last seen" time in the
broker's unacked index is renewed every ``HEARTBEAT_S``, so the short visibility timeout (``queues.py``) only
ever expires for a message whose worker is gone. A live worker's periodic sweep then puts that message back on
its queue and another worker runs the step (same task id: the waiting client gets its result).

Kombu's Redis transport keeps a delivered, unacknowledged message in two places: the hash ``unacked`` (delivery
tag -> ``[message, exchange, routing key]``) and the sorted set ``unacked_index`` (delivery tag -> time). The
task does not see its delivery tag (Celery passes it no further than the worker's main process), so the
heartbeat finds it once in the hash by the task's id. On other brokers (AMQP) a dead worker's connection
closes and the broker itself redelivers: no heartbeat is needed there."""

from __future__ import annotations

import json
import threading
import time

from mobipi_pipeline.cluster.queues import HEARTBEAT_S, UNACKED_INDEX_KEY

UNACKED_KEY = "unacked"


def _task_id(raw: dict) -> str | None:
    headers = raw.get("headers") or {}
    return headers.get("id") or (raw.get("properties") or {}).get("correlation_id")


def find_delivery_tag(client, task_id: str, key: str = UNACKED_KEY) -> str | None:
    """The delivery tag of the unacknowledged message of ``task_id``, None where the broker holds none."""
    for tag, value in client.hscan_iter(key):
        try:
            raw = json.loads(value)[0]
        except (ValueError, IndexError, TypeError):
            continue
        if isinstance(raw, dict) and _task_id(raw) == task_id:
            return tag.decode() if isinstance(tag, bytes) else str(tag)
    return None


def renew(client, tag: str, now: float | None = None) -> bool:
    """Mark the message ``tag`` seen now; False where the broker no longer holds it (acknowledged, restored)."""
    return bool(client.zadd(UNACKED_INDEX_KEY, {tag: time.time() if now is None else now}, xx=True, ch=True))


class Heartbeat:
    """``with Heartbeat(broker_url, task_id):`` renews the task's message while the block runs (a daemon thread;
    a no-op for brokers other than Redis). Broker hiccups are retried at the next beat, never raised."""

    def __init__(self, broker_url: str, task_id: str, every_s: float = HEARTBEAT_S):
        self.url, self.task_id, self.every_s = broker_url, task_id, every_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.tag: str | None = None
        self.beats = 0

    def __enter__(self) -> "Heartbeat":
        if self.url.startswith(("redis://", "rediss://", "unix://")):
            self._thread = threading.Thread(target=self._run, name="mobipi-step-heartbeat", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def _run(self) -> None:
        import redis

        client = redis.Redis.from_url(self.url, socket_timeout=5.0, socket_connect_timeout=5.0)
        try:
            while not self._stop.is_set():
                try:
                    self.tag = self.tag or find_delivery_tag(client, self.task_id)
                    if self.tag is not None:
                        if renew(client, self.tag):
                            self.beats += 1
                        else:  # acknowledged or handed back: nothing left to keep alive
                            return
                except redis.RedisError:
                    pass
                self._stop.wait(self.every_s)
        finally:
            client.close()
