"""Asset ``pose_optimisation_runs`` (by task x scene): the seeded Mobi-pi pose searches of one task in one
scene (seeds inside, from the profile), with their histories, plots and one MLflow run per search."""

import dagster as dg

from mobipi_pipeline.assets.feature_banks import dino_feature_banks
from mobipi_pipeline.assets.metadata import md_images
from mobipi_pipeline.assets.partitions import scene_partitions, task_partitions
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_splats
from mobipi_pipeline.seeds import search_seeds
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking

PROFILE = get_profile()
task_scene_partitions = dg.MultiPartitionsDefinition({"scene": scene_partitions, "task": task_partitions})
BY_TASK = dg.MultiToSingleDimensionPartitionMapping(partition_dimension_name="task")
BY_SCENE = dg.MultiToSingleDimensionPartitionMapping(partition_dimension_name="scene")


@dg.asset(partitions_def=task_scene_partitions, group_name="score", code_version=f"pose-search-v9-{PROFILE.name}",
          deps=[dg.AssetDep(dino_feature_banks, partition_mapping=BY_TASK),
                dg.AssetDep(scene_splats, partition_mapping=BY_SCENE),
                dg.AssetDep(occupancy_maps, partition_mapping=BY_SCENE)],
          description="Seeded BoTorch pose searches (K(p) on splat renders) from seeded start poses; histories, "
                      "top-down maps, best-so-far curves and render strips.")
def pose_optimisation_runs(context: dg.AssetExecutionContext, data_lake: DataLakeResource,
                           mlflow: MlflowTracking) -> dg.MaterializeResult:
    import mlflow as mlf
    import numpy as np

    from mobipi_pipeline.features.bank import FeatureBank
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.scans.occupancy import OccupancyGrid
    from mobipi_pipeline.scene_registry import load_scene
    from mobipi_pipeline.search.partition import search_partition
    from mobipi_pipeline.search.pipeline import SearchBudget
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    keys = context.partition_key.keys_by_dimension
    task, scene = keys["task"], keys["scene"]
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    bank = FeatureBank.load(lake.require("dino_feature_banks", task, "bank.pt"))
    splat_dir = lake.require("scene_splats", scene, "splat.json").parent
    occ = OccupancyGrid.from_npz(lake.require("occupancy_maps", scene, "occupancy.npz"))
    spec_path = lake.path("kitchen_scenes", scene) / "spec.json"
    spec = SceneSpec.load(spec_path) if spec_path.exists() else load_scene(scene)
    dino = DenseDino(load_dinov2())
    budget = SearchBudget.of(profile)
    with mlflow.start_run("pose_optimisation_runs", run_name=f"{task} {scene}", context=context,
                          tags={"profile": profile.name, "task": task, "scene": scene}) as parent:
        with lake.writing("pose_optimisation_runs", context.partition_key) as tmp:
            def log_run(run, s):
                seed = run.seed
                context.log.info(f"{task} {scene} seed {seed}: score {s['best_score']:.3f}, {s['distance_cm']} cm, "
                                 f"{s['yaw_error_deg']} deg, {s['evaluations']} evaluations, {s['seconds']} s")
                with mlflow.start_run("pose_optimisation_runs", run_name=f"{task} {scene} seed {seed}",
                                      context=context, nested=True, tags={"seed": str(seed)}):
                    mlf.log_params({"profile": profile.name, "task": task, "scene": scene, "seed": seed, "init": budget.init, "iterations": budget.iterations,
                                    "batch": budget.batch, "refine": budget.refine,
                                    "feasible_init": budget.feasible_init, "method": run.result.method})
                    mlf.log_metrics({k: s[k] for k in ("best_score", "distance_cm", "yaw_error_deg", "evaluations",
                                                       "seconds", "training_pose_score") if s.get(k) is not None})
                    for name in run.plots:  # one name in every seed's run, so compare lines them up
                        mlflow.log_file_as(tmp / f"{name}_seed{seed}.png", f"{name}.png")

            runs = search_partition(spec, task, splat_dir, occ, bank, search_seeds(task, scene, profile.eval_seeds),
                                    budget, tmp, dino=dino, render_size=profile.score_render_size, on_run=log_run)
        url = mlflow.run_link(parent)
    out = lake.path("pose_optimisation_runs", context.partition_key)
    first = runs[0]["seed"]
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(out)), "searches": len(runs),
        "chosen_poses": dg.MetadataValue.json({str(r["seed"]): r["chosen_pose"] for r in runs}),
        "median_distance_cm": float(np.median([r["distance_cm"] for r in runs])),
        "median_yaw_error_deg": float(np.median([r["yaw_error_deg"] for r in runs])),
        "best_score": float(max(r["best_score"] for r in runs)),
        # K at the training-relative pose per seed (0 where the seed's view cone or K_col rejects it): a best
        # score at or above it means the score's optimum, not the search, kept the choice from that pose
        "training_pose_scores": dg.MetadataValue.json({str(r["seed"]): r["training_pose_score"] for r in runs}),
        "evaluations": int(sum(r["evaluations"] for r in runs)),
        "wall_seconds": float(round(sum(r["seconds"] for r in runs), 2)), "mlflow_run": url,
        "plots": md_images({f"top-down map (seed {first})": (out / f"topdown_seed{first}.png").read_bytes(),
                            "best so far": (out / f"best_so_far_seed{first}.png").read_bytes(),
                            "best (top) and worst renders": (out / f"renders_seed{first}.png").read_bytes()}, 480)})
