"""What each step needs, as op tags: ``mobipi/step_kind`` (cpu or gpu, shown on the run's page) and the Celery
queue dagster-celery routes the step to (``dagster-celery/queue``; read only by the Celery executor).

GPU steps go to the profile's ``gpu`` queue only where the stack has GPU workers (``$MOBIPI_GPU_QUEUE=1``,
which ``mobipi stack up --gpu-workers N`` sets); otherwise every step goes to the ``cpu`` queue, whose workers
run the CPU paths (the torch rasteriser, the CPU GP).

GPU steps also belong to Dagster's concurrency pool ``gpu`` (``GPU_POOL``). The pool has no limit until one is set
on the instance (``mobipi run`` sets one on a machine with a GPU; the UI's Concurrency page shows and changes it);
with a limit, the executor of every run on the instance starts a GPU step only when a slot is free."""

from __future__ import annotations

import os

from mobipi_pipeline.cluster.queues import queue_name
from mobipi_pipeline.profiles import get_profile

QUEUE_TAG = "dagster-celery/queue"
KIND_TAG = "mobipi/step_kind"
GPU_POOL = "gpu"


def gpu_queue_enabled() -> bool:
    return os.environ.get("MOBIPI_GPU_QUEUE", "") == "1"


def step_tags(kind: str) -> dict[str, str]:
    routed = kind if kind == "cpu" or gpu_queue_enabled() else "cpu"
    return {KIND_TAG: kind, QUEUE_TAG: queue_name(routed, get_profile().name)}
