"""Asset ``kitchen_scenes``: one procedural kitchen per scene partition (spec + MJCF + images), and its check."""


import json

import dagster as dg

from mobipi_pipeline.assets.metadata import catalogue, md_images
from mobipi_pipeline.assets.partitions import scene_partitions
from mobipi_pipeline.resources.data_lake import DataLakeResource
from mobipi_pipeline.scene_registry import load_scene
from mobipi_pipeline.sim.scene_artifacts import CHECK_CAMERA, write_scene
from mobipi_pipeline.sim.scene_plan import plan_png
from mobipi_pipeline.assets.step_kinds import step_tags

ASSET = "kitchen_scenes"


@dg.asset(**catalogue("mujoco", "json"), op_tags=step_tags("cpu"), partitions_def=scene_partitions, code_version="kitchen-v2", group_name="simulation",
          description="Procedural kitchen: scene spec JSON, MJCF, top-down image and a robot view per task.")
def kitchen_scenes(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    key = context.partition_key
    spec = load_scene(key)
    lake = data_lake.lake()
    with lake.writing(ASSET, key) as tmp:
        manifest = write_scene(spec, tmp)
    out = lake.path(ASSET, key)
    # the plan, not topdown.png: the simulator's top-down render shows the floor without its fixtures
    images = {"floor plan (fixtures, targets, training poses)": plan_png(spec)}
    images.update({f"{t} ({CHECK_CAMERA})": (out / "views" / f"{t}.png").read_bytes() for t in manifest["checks"]})
    context.log.info(f"scene {key}: {manifest['shape']}, {manifest['fixtures']} fixtures -> {out}")
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(out)),
        "shape": manifest["shape"],
        "floor_m": f"{manifest['floor'][0]:.2f} x {manifest['floor'][1]:.2f}",
        "fixtures": manifest["fixtures"],
        "mjcf_sha256": manifest["mjcf_sha256"],
        "training_poses_ok": sum(c["ok"] for c in manifest["checks"].values()),
        "images": md_images(images),
    })


@dg.asset_check(op_tags=step_tags("cpu"), asset=kitchen_scenes, partitions_def=scene_partitions, blocking=True,
                description="Every task's training pose is collision-free and its target is visible from the right camera.")
def kitchen_scene_training_poses(context: dg.AssetCheckExecutionContext, data_lake: DataLakeResource) -> dg.AssetCheckResult:
    key = context.partition_key
    path = data_lake.lake().path(ASSET, key) / "manifest.json"
    if not path.exists():
        return dg.AssetCheckResult(passed=False, metadata={"error": f"{path} missing"})
    checks = json.loads(path.read_text())["checks"]
    failed = {t: c for t, c in checks.items() if not c["ok"]}
    return dg.AssetCheckResult(passed=not failed, metadata={
        "tasks_checked": len(checks),
        "failed": dg.MetadataValue.json(failed),
        "target_pixels": dg.MetadataValue.json({t: c["target_pixels"] for t, c in checks.items()}),
    })
