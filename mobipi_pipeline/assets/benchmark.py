"""Assets ``evaluation_runs`` (task x scene: every placement method, navigation + the policy) and
``benchmark_report`` (the success table, phi and S_v, the paper's numbers, plots, drift flags; MLflow)."""

import json
import os

import dagster as dg

from mobipi_pipeline.assets.feature_banks import dino_feature_banks
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.metadata import md_images
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos
from mobipi_pipeline.assets.policies import POLICY_ASSETS, bc_with_nav_policy, manipulation_performance
from mobipi_pipeline.assets.pose_search import BY_SCENE, BY_TASK, task_scene_partitions
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_splats
from mobipi_pipeline.assets.seeds import partition_seed
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking

PROFILE = get_profile()


def eval_seeds(task: str, scene: str, n: int) -> list[int]:
    return [partition_seed("evaluation_runs", task, scene, str(i)) % 10_000 for i in range(n)]


@dg.asset(partitions_def=task_scene_partitions, group_name="benchmark", code_version=f"evaluation-v1-{PROFILE.name}",
          deps=[dg.AssetDep(POLICY_ASSETS[PROFILE.policy_algo], partition_mapping=BY_TASK),
                dg.AssetDep(bc_with_nav_policy, partition_mapping=BY_TASK),
                dg.AssetDep(dino_feature_banks, partition_mapping=BY_TASK),
                dg.AssetDep(mimicgen_demos, partition_mapping=BY_TASK),
                dg.AssetDep(scene_splats, partition_mapping=BY_SCENE),
                dg.AssetDep(occupancy_maps, partition_mapping=BY_SCENE),
                dg.AssetDep(kitchen_scenes, partition_mapping=BY_SCENE)],
          description="Mobile episodes in one test scene: seeded start poses shared by every placement method "
                      "(Mobi-pi, ablations, baselines), navigation on the occupancy grid, then the policy.")
def evaluation_runs(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    import numpy as np

    from mobipi_pipeline.benchmark.evaluation import run_mobile_evaluation
    from mobipi_pipeline.benchmark.methods import method_names
    from mobipi_pipeline.evaluation.rollout import write_records
    from mobipi_pipeline.evaluation.visual_feasibility import visual_feasibility
    from mobipi_pipeline.features.bank import FeatureBank, demo_first_frames
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.scans.occupancy import OccupancyGrid
    from mobipi_pipeline.search.pipeline import SearchBudget
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    keys = context.partition_key.keys_by_dimension
    task, scene = keys["task"], keys["scene"]
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    ckpt = lake.require(f"{profile.policy_algo}_policy", task, "checkpoint/policy.json").parent
    mobile_ckpt = lake.require("bc_with_nav_policy", task, "checkpoint/policy.json").parent
    bank = FeatureBank.load(lake.require("dino_feature_banks", task, "bank.pt"))
    _, frames, _ = demo_first_frames(lake.require("mimicgen_demos", task, "demos.hdf5"))
    occ_path = lake.require("occupancy_maps", scene, "occupancy.npz")
    splat_dir = lake.require("scene_splats", scene, "splat.json").parent
    spec = SceneSpec.load(lake.require("kitchen_scenes", scene, "spec.json"))
    seeds = eval_seeds(task, scene, profile.eval_seeds)
    records = run_mobile_evaluation(
        task, spec, ckpt, OccupancyGrid.from_npz(occ_path), occ_path, splat_dir, bank, frames, DenseDino(load_dinov2()),
        method_names(), seeds, profile.eval_episodes, SearchBudget.of(profile),
        workers=max(1, min(os.cpu_count() or 1, 16)), log=context.log.info, mobile_checkpoint=mobile_ckpt)
    s_v = visual_feasibility(spec, task, seed=partition_seed("visual_feasibility", task, scene))
    by_method = {}
    for r in records:
        by_method.setdefault(r["method"], []).append(r["success"])
    summary = {"task": task, "scene": scene, "seeds": seeds, "episodes_per_seed": profile.eval_episodes,
               "success": {m: float(np.mean(v)) for m, v in by_method.items()}, "visual_feasibility": s_v,
               "unreachable": int(sum(r.get("nav_unreachable", False) for r in records)),
               "nav_collisions": int(sum(bool(r.get("nav_collision", False)) for r in records))}
    with lake.writing("evaluation_runs", context.partition_key) as tmp:
        write_records(records, tmp / "records.parquet")
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    table = "| method | success | episodes |\n|---|---|---|\n" + "\n".join(
        f"| {m} | {np.mean(v):.2f} | {len(v)} |" for m, v in by_method.items())
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(lake.path("evaluation_runs", context.partition_key))),
        "episodes": len(records), "success_by_method": dg.MetadataValue.md(table),
        "mobipi_success": float(summary["success"].get("mobipi", 0.0)),
        "visual_feasibility": float(s_v), "unreachable": summary["unreachable"],
        "nav_collisions": summary["nav_collisions"]})


@dg.asset(group_name="benchmark", code_version=f"report-v1-{PROFILE.name}", deps=[evaluation_runs, manipulation_performance],
          description="The benchmark report: success table (mean +- std over seeds), ablations, phi and S_v per task, "
                      "the paper's numbers, bar chart, reached-pose maps, drift flags against the previous report.")
def benchmark_report(context: dg.AssetExecutionContext, data_lake: DataLakeResource,
                     mlflow: MlflowTracking) -> dg.MaterializeResult:
    from mobipi_pipeline.benchmark.report_build import build_report

    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    with mlflow.start_run(f"benchmark-{profile.name}", run_name=f"benchmark {profile.name}", context=context,
                          tags={"profile": profile.name}) as parent:
        def nested(task, scene, metrics):
            import mlflow as mlf

            with mlflow.start_run(f"benchmark-{profile.name}", run_name=f"{task} {scene}", context=context, nested=True,
                                  tags={"task": task, "scene": scene}):
                mlf.log_metrics(metrics)

        out = build_report(lake, profile, on_partition=nested)
        import mlflow as mlf

        mlf.log_metrics({f"{r['task']}.{r['method']}": r["mean"] for r in out["table"]})
        mlf.log_artifact(str(out["report_path"]))
        url = mlflow.run_url(parent)
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(out["report_path"])), "report": dg.MetadataValue.md(out["markdown"]),
        "partitions": len(out["partitions"]), "drift_flags": len(out["flags"]), "mlflow_run": url,
        "bar_chart": md_images({"success by task and method": out["bar_chart"]}, 640)})
