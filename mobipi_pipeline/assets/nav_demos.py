"""Asset ``mimicgen_nav_demos`` (by task): mobile demos for the ``bc_with_nav`` baseline. Each drives the
base from a seeded start pose to the training pose (a path on the layout's occupancy grid, the base velocity
controller), then manipulates as ``mimicgen_demos`` does; 10-D actions (arm + base), horizon 800."""

import dagster as dg

from mobipi_pipeline.assets.metadata import catalogue
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.mimicgen_demos import materialize_demos
from mobipi_pipeline.assets.partitions import TRAIN_SCENE_MAPPING, task_partitions
from mobipi_pipeline.assets.scene_models import occupancy_maps
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources.data_lake import DataLakeResource
from mobipi_pipeline.assets.step_kinds import step_tags

ASSET = "mimicgen_nav_demos"
PROFILE = get_profile()


@dg.asset(**catalogue("mujoco", "hdf5"), op_tags=step_tags("cpu"), partitions_def=task_partitions, group_name="demos", code_version=f"mimicgen-nav-v10-{PROFILE.tag}",
          deps=[dg.AssetDep(kitchen_scenes, partition_mapping=TRAIN_SCENE_MAPPING),
                dg.AssetDep(occupancy_maps, partition_mapping=TRAIN_SCENE_MAPPING)],
          description="Mobile demos (navigation from a seeded start pose + manipulation, 10-D actions) for bc_with_nav.")
def mimicgen_nav_demos(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    occ = {s: str(lake.require("occupancy_maps", s, "occupancy.npz")) for s in profile.train_scenes}
    return materialize_demos(context, data_lake, ASSET, profile.nav_demos_per_task, occupancy=occ)
