"""The asset graph: every asset, asset check and resource of the code location, in one place for
``definitions.py`` (which adds the schedules) and the main job (which materialises them step by step).
Import it after ``MOBIPI_PROFILE`` is set: the assets' code versions and partitions follow the profile."""

from __future__ import annotations

from mobipi_pipeline.assets.benchmark import benchmark_report, evaluation_runs
from mobipi_pipeline.assets.feature_banks import dino_feature_banks
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scene_training_poses, kitchen_scenes
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos, mimicgen_demos_replay
from mobipi_pipeline.assets.nav_demos import mimicgen_nav_demos
from mobipi_pipeline.assets.policies import bc_with_nav_policy, bet_policy, diffusion_policy, manipulation_performance
from mobipi_pipeline.assets.pose_search import pose_optimisation_runs
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_scans, scene_splats
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking

ASSETS = [kitchen_scenes, mimicgen_demos, scene_scans, occupancy_maps, scene_splats, dino_feature_banks, bet_policy,
          diffusion_policy, mimicgen_nav_demos, bc_with_nav_policy, manipulation_performance, pose_optimisation_runs,
          evaluation_runs, benchmark_report]
ASSET_CHECKS = [kitchen_scene_training_poses, mimicgen_demos_replay]


def resources() -> dict:
    return {"data_lake": DataLakeResource(), "mlflow": MlflowTracking()}
