"""Partition definitions shared by the assets."""

from __future__ import annotations

import dagster as dg

from mobipi_pipeline.profiles import ALL_TASKS
from mobipi_pipeline.scene_registry import scene_keys

scene_partitions = dg.StaticPartitionsDefinition(scene_keys())
task_partitions = dg.StaticPartitionsDefinition(list(ALL_TASKS))
# searches and evaluation episodes run in rooms the policy was not trained in: every scene but the training
# layouts (test-0..4 and any scene added with `mobipi scenes add`)
evaluation_scene_partitions = dg.StaticPartitionsDefinition([k for k in scene_keys() if not k.startswith("train-")])
task_scene_partitions = dg.MultiPartitionsDefinition({"scene": evaluation_scene_partitions, "task": task_partitions})
# a scene x task partition reads its scene's partition of the per-scene assets (scans, occupancy, splats);
# Dagster's MultiToSingleDimensionPartitionMapping needs the very same scene definition on both sides
SCENE_OF_TASK_SCENE = dg.StaticPartitionMapping(
    {scene: [str(k) for k in task_scene_partitions.get_partition_keys() if k.keys_by_dimension["scene"] == scene]
     for scene in evaluation_scene_partitions.get_partition_keys()})
