"""Assets ``evaluation_runs`` (task x scene: every placement method, navigation + the policy) and
``benchmark_report`` (the success table, phi and S_v, the paper's numbers, plots, drift flags; MLflow)."""

from datetime import timedelta

import dagster as dg

from mobipi_pipeline.assets.feature_banks import dino_feature_banks
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.metadata import catalogue, column_schema, md_images, parquet_column_schema
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos
from mobipi_pipeline.assets.policies import POLICY_ASSETS, bc_with_nav_policy, manipulation_performance
from mobipi_pipeline.assets.partitions import task_scene_partitions
from mobipi_pipeline.assets.pose_search import BY_SCENE, BY_TASK, pose_optimisation_runs
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_splats
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking
from mobipi_pipeline.assets.step_kinds import step_tags
from mobipi_pipeline.parallel import step_workers

PROFILE = get_profile()
# the report of a scheduled profile (schedules.py: smoke nightly at 02:00 UTC, small on Saturdays at 03:00 UTC)
# warns once one rerun is missed and fails after two; the other profiles' reports are made by hand
_DAY = timedelta(days=1)
REPORT_FRESHNESS = {"smoke": dg.FreshnessPolicy.time_window(warn_window=_DAY + timedelta(hours=2),
                                                             fail_window=2 * _DAY + timedelta(hours=2)),
                    "small": dg.FreshnessPolicy.time_window(warn_window=7 * _DAY + timedelta(hours=4),
                                                             fail_window=14 * _DAY + timedelta(hours=4))}


@dg.asset(**catalogue("mujoco", "pytorch", "parquet"), op_tags=step_tags("cpu"), partitions_def=task_scene_partitions, group_name="benchmark", code_version=f"evaluation-v15-{PROFILE.tag}",
          deps=[pose_optimisation_runs,  # the policy-free searches' chosen poses, same partition
                dg.AssetDep(POLICY_ASSETS[PROFILE.policy_algo], partition_mapping=BY_TASK),
                dg.AssetDep(bc_with_nav_policy, partition_mapping=BY_TASK),
                dg.AssetDep(dino_feature_banks, partition_mapping=BY_TASK),
                dg.AssetDep(mimicgen_demos, partition_mapping=BY_TASK),
                dg.AssetDep(scene_splats, partition_mapping=BY_SCENE),
                dg.AssetDep(occupancy_maps, partition_mapping=BY_SCENE),
                dg.AssetDep(kitchen_scenes, partition_mapping=BY_SCENE)],
          description="Mobile episodes in one test scene: seeded start poses shared by every placement method "
                      "(Mobi-pi, ablations, baselines), navigation on the occupancy grid, then the policy.")
def evaluation_runs(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    from mobipi_pipeline.benchmark.evaluation import evaluate_partition
    from mobipi_pipeline.benchmark.methods import profile_methods
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2

    keys = context.partition_key.keys_by_dimension
    task, scene = keys["task"], keys["scene"]
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    summary = evaluate_partition(lake, profile, task, scene, profile_methods(profile), DenseDino(load_dinov2()),
                                 workers=step_workers(16), log=context.log.info)
    table = "| method | success | episodes |\n|---|---|---|\n" + "\n".join(
        f"| {m} | {v:.2f} | {summary['episodes'][m]} |" for m, v in summary["success"].items())
    out = lake.path("evaluation_runs", context.partition_key)
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(out)),
        "dagster/column_schema": parquet_column_schema(out / "records.parquet"),
        "episodes": int(sum(summary["episodes"].values())), "success_by_method": dg.MetadataValue.md(table),
        "mobipi_success": float(summary["success"].get("mobipi", 0.0)),
        "visual_feasibility": float(summary["visual_feasibility"]), "unreachable": summary["unreachable"],
        "nav_collisions": summary["nav_collisions"]})


@dg.asset(**catalogue("mlflow", "matplotlib", "markdown"), op_tags=step_tags("cpu"), group_name="benchmark", code_version=f"report-v8-{PROFILE.tag}", deps=[evaluation_runs, manipulation_performance],
          freshness_policy=REPORT_FRESHNESS.get(PROFILE.name),
          description="The benchmark report: success table (successes / episodes, Wilson 95 % intervals), ablations, phi and S_v per task, "
                      "the paper's numbers, bar chart, reached-pose maps, drift flags against the previous report.")
def benchmark_report(context: dg.AssetExecutionContext, data_lake: DataLakeResource,
                     mlflow: MlflowTracking) -> dg.MaterializeResult:
    import mlflow as mlf

    from mobipi_pipeline.benchmark.report import pooled_over_tasks
    from mobipi_pipeline.benchmark.report_build import build_report
    from mobipi_pipeline.search.pipeline import SearchBudget

    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    b = SearchBudget.of(profile)
    params = {"profile": profile.name, "eval_seeds": profile.eval_seeds, "episodes_per_seed": profile.eval_episodes,
              "search_budget": f"{b.init} + {b.iterations} x {b.batch} + {b.refine} x {b.batch}"}
    experiment = f"benchmark-{profile.name}"
    with mlflow.start_run(experiment, run_name=f"benchmark {profile.name}", context=context,
                          tags={"profile": profile.name}) as parent:
        out = build_report(lake, profile)
        tasks = sorted({t for t, _ in out["partitions"]})
        mlf.log_params({**params, "tasks": ",".join(tasks),
                        "scenes": ",".join(sorted({s for _, s in out["partitions"]}))})
        mlf.log_metrics(_success_metrics(pooled_over_tasks(out["table"])))
        for name in ("report.md", "report.html", "bar_chart.png", "success_table.csv"):
            mlf.log_artifact(str(out["report_path"].parent / name))
        # one run per task (pooled over scenes), one per task x scene under it: the same metric, param and
        # artifact names in every run, so MLflow's compare view lines them up
        for task in tasks:
            with mlflow.start_run(experiment, run_name=task, context=context, nested=True, tags={"task": task}):
                mlf.log_params({**params, "task": task})
                mlf.log_metrics(_success_metrics([r for r in out["table"] if r["task"] == task]))
                for t, scene in out["partitions"]:
                    if t != task:
                        continue
                    with mlflow.start_run(experiment, run_name=f"{task} {scene}", context=context, nested=True,
                                          tags={"task": task, "scene": scene}):
                        mlf.log_params({**params, "task": task, "scene": scene})
                        mlf.log_metrics(_success_metrics(out["partition_tables"][f"{task}|{scene}"]))
                        mlflow.log_file_as(out["maps"][f"reached_{task}_{scene}.png"], "reached_poses.png")
        url = mlflow.run_link(parent)
    context.log.info(f"report: {out['html_path']}")
    import pandas as pd

    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(out["report_path"])), "report_html": dg.MetadataValue.path(str(out["html_path"])),
        "report_page": dg.MetadataValue.url(mlflow.artifact_url(parent, "report.html")),
        "dagster/column_schema": column_schema(pd.DataFrame(out["table"])),  # (success_table.csv's rows)
        "report": dg.MetadataValue.md(out["markdown"]),
        "partitions": len(out["partitions"]), "drift_flags": len(out["flags"]), "mlflow_run": url,
        "bar_chart": md_images({"success by task and method": out["bar_chart"]}, 640)})


def _success_metrics(rows: list[dict]) -> dict[str, float]:
    """``success/<method>`` with its Wilson interval and episode count, per success-table row."""
    out = {}
    for r in rows:
        m = r["method"]
        out |= {f"success/{m}": float(r["mean"]), f"success_ci_low/{m}": float(r["ci_low"]),
                f"success_ci_high/{m}": float(r["ci_high"]), f"episodes/{m}": float(r["episodes"])}
    return out
