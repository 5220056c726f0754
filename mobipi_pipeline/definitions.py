"""The Dagster code location: ``dagster dev`` (workspace.yaml) and ``dagster asset materialize -m`` load this."""

from __future__ import annotations

import os

import dagster as dg

from mobipi_pipeline.io.data_lake import PROJECT_ROOT

os.environ.setdefault("DAGSTER_HOME", str(PROJECT_ROOT / ".dagster_home"))

from mobipi_pipeline.assets.kitchen_scenes import kitchen_scene_training_poses, kitchen_scenes  # noqa: E402
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos, mimicgen_demos_replay  # noqa: E402
from mobipi_pipeline.assets.feature_banks import dino_feature_banks  # noqa: E402
from mobipi_pipeline.assets.nav_demos import mimicgen_nav_demos  # noqa: E402
from mobipi_pipeline.assets.policies import bc_with_nav_policy, bet_policy, diffusion_policy, manipulation_performance  # noqa: E402
from mobipi_pipeline.assets.benchmark import benchmark_report, evaluation_runs  # noqa: E402
from mobipi_pipeline.assets.pose_search import pose_optimisation_runs  # noqa: E402
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_scans, scene_splats  # noqa: E402
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking  # noqa: E402
from mobipi_pipeline.schedules import benchmark_rerun, nightly_smoke, weekly_small  # noqa: E402

defs = dg.Definitions(
    assets=[kitchen_scenes, mimicgen_demos, scene_scans, occupancy_maps, scene_splats, dino_feature_banks,
            bet_policy, diffusion_policy, mimicgen_nav_demos, bc_with_nav_policy, manipulation_performance,
            pose_optimisation_runs,
            evaluation_runs, benchmark_report],
    asset_checks=[kitchen_scene_training_poses, mimicgen_demos_replay],
    jobs=[benchmark_rerun],
    schedules=[nightly_smoke, weekly_small],
    resources={"data_lake": DataLakeResource(), "mlflow": MlflowTracking()},
)
