"""Asset ``pose_optimisation_runs`` (by task x scene): the policy-free placement searches (Mobi-pi and the
ablations that do not read the policy) for every evaluation start pose of one task in one scene, with the
chosen poses the evaluation reads (``placements.json``), each search's summary, Mobi-pi's histories and plots,
and one MLflow run per Mobi-pi search. A new policy does not redo them: they depend on the demos' feature bank
and the scene's splat and occupancy grid only."""

import dagster as dg

from mobipi_pipeline.assets.feature_banks import dino_feature_banks
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.metadata import catalogue, md_images
from mobipi_pipeline.assets.partitions import SCENE_OF_TASK_SCENE, task_scene_partitions
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_splats
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking
from mobipi_pipeline.assets.step_kinds import GPU_POOL, step_tags

PROFILE = get_profile()
BY_TASK = dg.MultiToSingleDimensionPartitionMapping(partition_dimension_name="task")
BY_SCENE = SCENE_OF_TASK_SCENE


@dg.asset(**catalogue("botorch", "pytorch", "parquet"), op_tags=step_tags("gpu"), pool=GPU_POOL, partitions_def=task_scene_partitions, group_name="score", code_version=f"pose-search-v15-{PROFILE.tag}",
          deps=[dg.AssetDep(dino_feature_banks, partition_mapping=BY_TASK),
                dg.AssetDep(scene_splats, partition_mapping=BY_SCENE),
                dg.AssetDep(occupancy_maps, partition_mapping=BY_SCENE),
                dg.AssetDep(kitchen_scenes, partition_mapping=BY_SCENE)],
          description="Seeded BoTorch pose searches (K(p) on splat renders) from the evaluation's start poses, for "
                      "Mobi-pi and its policy-free ablations: the chosen poses evaluation_runs drives to, "
                      "histories, top-down maps, best-so-far curves and render strips.")
def pose_optimisation_runs(context: dg.AssetExecutionContext, data_lake: DataLakeResource,
                           mlflow: MlflowTracking) -> dg.MaterializeResult:
    import json

    import mlflow as mlf
    import numpy as np

    from mobipi_pipeline.benchmark.evaluation import (evaluation_seeds, profile_renderer, profile_splat_dir,
                                                      search_placements)
    from mobipi_pipeline.benchmark.methods import POLICY_FREE_SEARCHES, profile_methods
    from mobipi_pipeline.features.bank import FeatureBank
    from mobipi_pipeline.features.dense import DenseDino
    from mobipi_pipeline.features.dino_weights import load_dinov2
    from mobipi_pipeline.scans.occupancy import OccupancyGrid
    from mobipi_pipeline.search.pipeline import SearchBudget, search_plots
    from mobipi_pipeline.sim.scene_spec import SceneSpec

    keys = context.partition_key.keys_by_dimension
    task, scene = keys["task"], keys["scene"]
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    bank = FeatureBank.load(lake.require("dino_feature_banks", task, "bank.pt"))
    splat_dir = profile_splat_dir(lake, profile, scene)
    occ = OccupancyGrid.from_npz(lake.require("occupancy_maps", scene, "occupancy.npz"))
    spec = SceneSpec.load(lake.require("kitchen_scenes", scene, "spec.json"))
    methods = [m for m in profile_methods(profile) if m in POLICY_FREE_SEARCHES]
    seeds = evaluation_seeds(task, scene, profile.eval_seeds)
    budget = SearchBudget.of(profile)
    searches, plots = [], {}
    with mlflow.start_run("pose_optimisation_runs", run_name=f"{task} {scene}", context=context,
                          tags={"profile": profile.name, "task": task, "scene": scene}) as parent:
        with lake.writing("pose_optimisation_runs", context.partition_key) as tmp:
            def on_search(method, seed, episode, run, scorer):
                if method == "mobipi":  # K at the training-relative pose: did the search reach it?
                    run.score_training_pose(scorer)
                summ = run.summary()  # its "method" names the search (e.g. bo_qucb+refine): kept as "search"
                s = {**summ, "search": summ["method"], "method": method, "eval_seed": seed, "eval_episode": episode}
                searches.append(s)
                if method != "mobipi":
                    return
                run.save(tmp)  # history_seed<seed * 1000 + episode>.npz
                with mlflow.start_run("pose_optimisation_runs", run_name=f"{task} {scene} seed {seed} episode {episode}",
                                      context=context, nested=True, tags={"seed": str(seed), "episode": str(episode)}):
                    mlf.log_params({"profile": profile.name, "task": task, "scene": scene, "seed": seed,
                                    "episode": episode, "init": budget.init, "iterations": budget.iterations,
                                    "batch": budget.batch, "refine": budget.refine,
                                    "feasible_init": budget.feasible_init, "acquisition": budget.acquisition,
                                    "refinement": budget.refinement, "method": run.result.method,
                                    "renderer": profile.score_renderer,
                                    "robot_layer": profile.score_robot_layer})
                    mlf.log_metrics({k: s[k] for k in ("best_score", "distance_cm", "yaw_error_deg", "evaluations",
                                                       "seconds", "training_pose_score") if s.get(k) is not None})
                    if not plots:  # the first search's plots: on the asset's page and in its MLflow run
                        plots.update(search_plots(run, scorer))
                        for name, png in plots.items():
                            (tmp / f"{name}.png").write_bytes(png)
                            mlf.log_artifact(str(tmp / f"{name}.png"))

            with profile_renderer(profile, spec, task) as renderer:
                placements = search_placements(task, spec, occ, splat_dir, bank, DenseDino(load_dinov2()), methods,
                                               seeds, profile.eval_episodes, budget,
                                               render_size=profile.score_render_size, log=context.log.info,
                                               on_search=on_search, robot_layer=profile.score_robot_layer,
                                               renderer=renderer)
            (tmp / "placements.json").write_text(json.dumps(placements, indent=2) + "\n")
            (tmp / "searches.json").write_text(json.dumps(searches, indent=2) + "\n")
        url = mlflow.run_link(parent)
    out = lake.path("pose_optimisation_runs", context.partition_key)
    ours = [s for s in searches if s["method"] == "mobipi"]
    meta = {"path": dg.MetadataValue.path(str(out)), "searches": len(searches), "methods": ", ".join(methods),
            "renderer": profile.renderer_label,
            "chosen_poses": dg.MetadataValue.json(placements),
            "evaluations": int(sum(s["evaluations"] for s in searches)),
            "wall_seconds": float(round(sum(s["seconds"] for s in searches), 2)), "mlflow_run": url}
    if ours:
        reached = [s["reaches_training_k"] for s in ours if s["reaches_training_k"] is not None]
        no_kobj = any(s.get("kobj") == "none" for s in ours)  # (a splat without labels: no target mask)
        meta |= {"score": "K_id x K_col (the splat has no labels: no target mask, no K_obj)" if no_kobj
                 else "K_id x K_obj x K_col",
                 "median_distance_cm": float(np.median([s["distance_cm"] for s in ours])),
                 "median_yaw_error_deg": float(np.median([s["yaw_error_deg"] for s in ours])),
                 "best_score": float(max(s["best_score"] for s in ours)),
                 # K at the training-relative pose less 0.01 reached, of the searches where that pose passes
                 "reaches_training_k": f"{sum(reached)}/{len(reached)}",
                 "plots": md_images({"top-down map (first search)": plots["topdown"], "best so far": plots["best_so_far"],
                                     "best (top) and worst renders": plots["renders"]}, 480)}
    return dg.MaterializeResult(metadata=meta)
