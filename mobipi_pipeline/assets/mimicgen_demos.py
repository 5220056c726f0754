"""Asset ``mimicgen_demos`` (by task): MimicGen-style demos in the profile's training scenes, and a replay check."""

import json
import time

import dagster as dg
import numpy as np

from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.metadata import catalogue, md_images
from mobipi_pipeline.assets.partitions import TRAIN_SCENE_MAPPING, task_partitions
from mobipi_pipeline.seeds import partition_seed
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources.data_lake import DataLakeResource
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.assets.step_kinds import step_tags
from mobipi_pipeline.parallel import step_workers

ASSET = "mimicgen_demos"
PROFILE = get_profile()


def load_training_specs(lake, scenes) -> list[SceneSpec]:
    return [SceneSpec.load(lake.require("kitchen_scenes", s, "spec.json")) for s in scenes]


def first_frame_strip(frames: list[np.ndarray], max_frames: int = 10) -> bytes:
    from mobipi_pipeline.sim.scene_artifacts import png_bytes

    frames = frames[:max_frames]
    return png_bytes(np.concatenate(frames, axis=1))


def materialize_demos(context, data_lake: DataLakeResource, asset: str, num: int,
                      occupancy: dict[str, str] | None = None) -> dg.MaterializeResult:
    """Generate ``num`` demos of the partition's task (mobile ones with ``occupancy``), write them to the lake
    under ``asset`` with a report, and return the asset's metadata (shared by ``mimicgen_demos`` and
    ``mimicgen_nav_demos``)."""
    from mobipi_pipeline.demos.dataset import DemoDataset, write_dataset
    from mobipi_pipeline.demos.mimicgen import generate_demos

    task = context.partition_key
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    specs = load_training_specs(lake, profile.train_scenes)
    workers = step_workers(16)
    seed = partition_seed(asset, task)
    kind = "mobile demos (navigation + manipulation)" if occupancy else "demos"
    context.log.info(f"{task}: generating {num} {kind} over {len(specs)} scenes, {workers} workers")
    report = generate_demos(task, specs, num, seed=seed, workers=workers, camera_size=profile.camera_size,
                            progress=True, occupancy=occupancy)
    if report.successes < num:
        raise RuntimeError(f"{task}: only {report.successes}/{report.attempts} attempts succeeded")
    per_scene = {}
    for ep in report.episodes:
        per_scene[ep.scene] = per_scene.get(ep.scene, 0) + 1
    summary = {"task": task, "attempts": report.attempts, "successes": report.successes,
               "success_rate": report.success_rate, "seconds": report.seconds, "workers": workers, "seed": seed,
               "demos_per_scene": per_scene, "sources": len(report.sources),
               "demos_per_core_hour": report.successes / (report.seconds * workers / 3600.0)}
    if occupancy:
        summary["mean_steps"] = float(np.mean([len(ep.actions) for ep in report.episodes]))
    with lake.writing(asset, task) as tmp:
        write_dataset(tmp / "demos.hdf5", task, report.episodes, camera_size=profile.camera_size,
                      extra_attrs={"generator": "mobipi mimicgen" + (" mobile" if occupancy else ""), "seed": seed})
        (tmp / "report.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    path = lake.path(asset, task) / "demos.hdf5"
    with DemoDataset(path) as ds:
        frames = list(ds.first_frames().values())
        frames_total = int(ds.data.attrs["total"])
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(path)),
        "attempts": report.attempts, "successes": report.successes,
        "success_rate": float(round(report.success_rate, 4)),
        "demos_per_scene": dg.MetadataValue.json(per_scene),
        "frames": frames_total,
        "throughput_demos_per_core_hour": float(round(summary["demos_per_core_hour"], 1)),
        "first_frames": md_images({"first frames (agentview_right)": first_frame_strip(frames)}, width=640),
    })


@dg.asset(**catalogue("mujoco", "hdf5"), op_tags=step_tags("cpu"), partitions_def=task_partitions, group_name="demos", code_version=f"mimicgen-v8-{PROFILE.tag}",
          deps=[dg.AssetDep(kitchen_scenes, partition_mapping=TRAIN_SCENE_MAPPING)],
          description="MimicGen-style demos (robomimic HDF5) of one task in the profile's training scenes.")
def mimicgen_demos(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    return materialize_demos(context, data_lake, ASSET, get_profile(data_lake.profile).demos_per_task)


@dg.asset_check(op_tags=step_tags("cpu"), asset=mimicgen_demos, partitions_def=task_partitions,
                description="Replays a sample of recorded actions from the recorded initial states: success again.")
def mimicgen_demos_replay(context: dg.AssetCheckExecutionContext, data_lake: DataLakeResource) -> dg.AssetCheckResult:
    from mobipi_pipeline.demos.dataset import DemoDataset
    from mobipi_pipeline.demos.replay import replay_demo

    task = context.partition_key
    path = data_lake.lake().path(ASSET, task) / "demos.hdf5"
    t = time.perf_counter()
    with DemoDataset(path) as ds:
        rng = np.random.default_rng(partition_seed("replay", task))
        names = list(rng.choice(ds.demo_names, size=min(3, len(ds)), replace=False))
        results = [replay_demo(ds.demo(n, images=False), task) for n in names]
    ok = all(r["success"] for r in results)
    return dg.AssetCheckResult(passed=ok, metadata={"replayed": dg.MetadataValue.json(results),
                                                   "seconds": float(round(time.perf_counter() - t, 2))})
