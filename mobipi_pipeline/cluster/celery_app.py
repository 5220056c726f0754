"""The Celery app the workers run (``celery -A mobipi_pipeline.cluster.celery_app worker``): dagster-celery's
step task on the broker and result store that ``$MOBIPI_CELERY_BROKER`` / ``$MOBIPI_CELERY_BACKEND`` name.

Each queue a worker listens on is declared with the routing key dagster-celery publishes to, so the broker
routes a step of queue ``cpu-smoke`` to the workers of that queue."""

from __future__ import annotations

import os

from dagster_celery.make_app import make_app
from dagster_celery.tasks import create_task
from kombu import Exchange, Queue

from mobipi_pipeline.cluster.queues import CELERY_SETTINGS, routing_key

_broker = os.environ.get("MOBIPI_CELERY_BROKER")
if not _broker:
    raise SystemExit("mobipi worker: MOBIPI_CELERY_BROKER is not set (start workers with `mobipi stack up`)")
_lake = os.environ.get("MOBIPI_DATA_LAKE", "")
if not _lake or not os.path.isdir(_lake) or not os.access(_lake, os.W_OK):
    raise SystemExit(f"mobipi worker: data lake {_lake or '(MOBIPI_DATA_LAKE unset)'} is not a writable folder on "
                     "this machine: mount the stack's shared lake there")
app = make_app({"broker": _broker, "backend": os.environ.get("MOBIPI_CELERY_BACKEND", _broker)})
app.conf.update(CELERY_SETTINGS)
_queues = [q for q in os.environ.get("MOBIPI_CELERY_QUEUES", "").split(",") if q]
app.conf.task_queues = [Queue(q, Exchange(q, type="direct"), routing_key=routing_key(q)) for q in _queues]
execute_plan = create_task(app)
