"""The asset graph: every asset, asset check and resource of the code location, in one place for
``definitions.py`` (which adds the schedules) and the main job (which materialises them step by step).
Import it after ``MOBIPI_PROFILE`` is set: the assets' code versions and partitions follow the profile."""

from __future__ import annotations

import dagster as dg

from mobipi_pipeline.assets.benchmark import benchmark_report, evaluation_runs
from mobipi_pipeline.assets.feature_banks import dino_feature_banks
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scene_training_poses, kitchen_scenes
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos, mimicgen_demos_replay
from mobipi_pipeline.assets.nav_demos import mimicgen_nav_demos
from mobipi_pipeline.assets.policies import bc_with_nav_policy, bet_policy, diffusion_policy, manipulation_performance
from mobipi_pipeline.assets.pose_search import pose_optimisation_runs
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_scans, scene_splats
from mobipi_pipeline.cluster.executor import job_executor
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking

ASSETS = [kitchen_scenes, mimicgen_demos, scene_scans, occupancy_maps, scene_splats, dino_feature_banks, bet_policy,
          diffusion_policy, mimicgen_nav_demos, bc_with_nav_policy, manipulation_performance, pose_optimisation_runs,
          evaluation_runs, benchmark_report]
ASSET_CHECKS = [kitchen_scene_training_poses, mimicgen_demos_replay]


def job_name(asset: str) -> str:
    """The job that materialises one asset (and its checks): the name a run shows on Dagster's Runs page."""
    return f"materialize_{asset}"


# one job per asset, so that every run of the main job, and every run launched from an asset's own job, says on
# the Runs page what it built (Dagster names ad-hoc asset runs "__ephemeral_asset_job__")
# (executed by dagster-celery's workers where $MOBIPI_EXECUTOR is celery: cluster/executor.py)
ASSET_JOBS = [dg.define_asset_job(job_name(a.key.to_user_string()), selection=dg.AssetSelection.assets(a),
                                  description=f"Materialise {a.key.to_user_string()} (and its checks).",
                                  executor_def=job_executor())
              for a in ASSETS]


def resources() -> dict:
    return {"data_lake": DataLakeResource(), "mlflow": MlflowTracking()}
