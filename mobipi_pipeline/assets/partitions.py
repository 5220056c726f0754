"""Partition definitions shared by the assets."""

from __future__ import annotations

import dagster as dg

from mobipi_pipeline.profiles import ALL_TASKS
from mobipi_pipeline.scene_registry import scene_keys

scene_partitions = dg.StaticPartitionsDefinition(scene_keys())
task_partitions = dg.StaticPartitionsDefinition(list(ALL_TASKS))
