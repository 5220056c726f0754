"""Partition definitions shared by the assets: the scenes and tasks of the profile the code location loads
with (``MOBIPI_PROFILE``, as its code versions are), plus every scene added with ``mobipi scenes add``.

Each profile keeps its own part of the lake (``<lake>/<profile>/...``), so a partition another profile owns
would only ever show as missing here: smoke's UI lists its 4 kitchens and 2 searches, not 10 and 25."""

from __future__ import annotations

import dagster as dg

from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.scene_registry import profile_scene_keys

PROFILE = get_profile()
SCENES = profile_scene_keys(PROFILE)
TASKS = list(PROFILE.tasks)
TRAIN_SCENES = [s for s in SCENES if s in PROFILE.train_scenes]

scene_partitions = dg.StaticPartitionsDefinition(SCENES)
task_partitions = dg.StaticPartitionsDefinition(TASKS)
# searches and evaluation episodes run in rooms the policy was not trained in: the profile's test layouts and
# any scene added with `mobipi scenes add`
evaluation_scene_partitions = dg.StaticPartitionsDefinition([k for k in SCENES if k not in PROFILE.train_scenes])
task_scene_partitions = dg.MultiPartitionsDefinition({"scene": evaluation_scene_partitions, "task": task_partitions})
# a scene x task partition reads its scene's partition of the per-scene assets (scans, occupancy, splats);
# Dagster's MultiToSingleDimensionPartitionMapping needs the very same scene definition on both sides
SCENE_OF_TASK_SCENE = dg.StaticPartitionMapping(
    {scene: [str(k) for k in task_scene_partitions.get_partition_keys() if k.keys_by_dimension["scene"] == scene]
     for scene in evaluation_scene_partitions.get_partition_keys()})
# every task's demos read all of the profile's training kitchens; a task's policy performance all its kitchens
TRAIN_SCENE_MAPPING = dg.StaticPartitionMapping({s: TASKS for s in TRAIN_SCENES})
ALL_SCENE_MAPPING = dg.StaticPartitionMapping({s: TASKS for s in SCENES if s in (*PROFILE.train_scenes, *PROFILE.test_scenes)})
