"""Assets ``bet_policy`` and ``diffusion_policy`` (by task), ``bc_with_nav_policy`` (by task: the profile's
algorithm on the mobile demos, 10-D actions) and ``manipulation_performance`` (by task)."""

import json

import dagster as dg

from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.metadata import catalogue, md_images
from mobipi_pipeline.assets.mimicgen_demos import load_training_specs as load_scene_specs
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos
from mobipi_pipeline.assets.nav_demos import mimicgen_nav_demos
from mobipi_pipeline.assets.partitions import ALL_SCENE_MAPPING, task_partitions
from mobipi_pipeline.seeds import partition_seed
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking
from mobipi_pipeline.assets.step_kinds import GPU_POOL, step_tags
from mobipi_pipeline.parallel import step_workers

PROFILE = get_profile()


def _workers() -> int:
    return step_workers(16)


def loss_curve_png(losses: list[float], title: str) -> bytes:
    from mobipi_pipeline.plotting import figure_png, pyplot

    fig, ax = pyplot().subplots(figsize=(5, 3), dpi=100)
    ax.plot(losses, lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("training loss")
    ax.set_title(title)
    fig.tight_layout()
    return figure_png(fig)


def _policy_asset(algo: str, name: str | None = None, demos=mimicgen_demos, description: str | None = None):
    name = name or f"{algo}_policy"
    demos_key = demos.key.to_user_string()
    description = description or (f"{'Behavior Transformer' if algo == 'bet' else 'Diffusion Policy'} trained on the "
                                  "task's demos from the fixed training pose (self-describing checkpoint folder).")

    @dg.asset(**catalogue("pytorch"), op_tags=step_tags("gpu"), pool=GPU_POOL, name=name, partitions_def=task_partitions, deps=[demos], group_name="policies",
              code_version=f"{algo}-v4-{PROFILE.tag}", description=description)
    def _asset(context: dg.AssetExecutionContext, data_lake: DataLakeResource, mlflow: MlflowTracking) -> dg.MaterializeResult:
        import dataclasses

        import mlflow as mlf

        from mobipi_pipeline.policies.config import preset, with_steps
        from mobipi_pipeline.policies.data import load_training_data
        from mobipi_pipeline.policies.pipeline import train_and_save
        from mobipi_pipeline.resources.mlflow_tracking import StepMetricLogger

        task = context.partition_key
        profile = get_profile(data_lake.profile)
        lake = data_lake.lake()
        if name == f"{profile.policy_algo}_policy" and profile.policy_file(task) is not None:
            return _imported(context, lake, mlflow, profile, name, task)
        demos_path = lake.require(demos_key, task, "demos.hdf5")
        cfg = with_steps(preset(algo, profile.policy_size), profile.policy_train_steps)
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, seed=partition_seed(name, task)))
        data = load_training_data(demos_path, cfg.encoder.cameras)
        context.log.info(f"{task}: {algo} ({profile.policy_size}) on {len(data.demo_names)} demos, "
                         f"{data.num_frames} frames, {cfg.train.steps} steps")
        with mlflow.start_run("policies", run_name=f"{name} {task}", context=context,
                              tags={"profile": profile.name, "task": task, "algo": algo, "asset": name}) as run:
            mlf.log_params({"algo": algo, "task": task, "size": profile.policy_size, "steps": cfg.train.steps,
                            "batch_size": cfg.train.batch_size, "demos": len(data.demo_names),
                            "augment": ",".join(cfg.encoder.augment) or "none"})
            logger = StepMetricLogger(run)
            with lake.writing(name, task) as tmp:
                summary = train_and_save(cfg, data, tmp / "checkpoint", on_step=logger, progress=True)
            logger.flush()
            mlf.log_metrics({k: v for k, v in summary.items() if isinstance(v, (int, float))})
            url = mlflow.run_link(run)
        ckpt = lake.path(name, task) / "checkpoint"
        losses = json.loads((ckpt / "policy.json").read_text())["losses_every_10"]
        return dg.MaterializeResult(metadata={
            "path": dg.MetadataValue.path(str(ckpt)), "steps": summary["steps"], "device": summary["device"],
            "train_seconds": summary["seconds"], "steps_per_second": summary["steps_per_second"],
            "loss_first": round(summary["loss_first"], 5), "loss_last": round(summary["loss_last"], 5),
            "demos": summary["demos"], "frames": summary["frames"], "mlflow_run": url,
            "loss_curve": md_images({"training loss (every 10th step)": loss_curve_png(losses, f"{name} {task}")}, 420)})

    return _asset


def _imported(context, lake, mlflow, profile, name: str, task: str) -> dg.MaterializeResult:
    """The task's policy imported from another library's checkpoint (``Profile.policy_files``)."""
    import mlflow as mlf

    from mobipi_pipeline.policies.foreign import import_policy

    source = profile.policy_file(task)
    context.log.info(f"{task}: importing {source} (policy_files) instead of training")
    with mlflow.start_run("policies", run_name=f"{name} {task} (imported)", context=context,
                          tags={"profile": profile.name, "task": task, "asset": name, "imported": "true"}) as run:
        with lake.writing(name, task) as tmp:
            meta = import_policy(source, tmp / "checkpoint", task)
        mlf.log_params({"algo": meta["algo"], "task": task, "source": source, "source_sha256": meta["source_sha256"],
                        "obs_keys": ",".join(meta["obs_keys"]), "frame_stack": meta["frame_stack"]})
        url = mlflow.run_link(run)
    ckpt = lake.path(name, task) / "checkpoint"
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(ckpt)), "algo": meta["algo"],
        "imported_from": dg.MetadataValue.path(source), "source_sha256": meta["source_sha256"],
        "library_version": str(meta.get("library_version")), "obs_keys": ", ".join(meta["obs_keys"]),
        "frame_stack": meta["frame_stack"], "action_dim": meta["action_dim"], "camera_size": meta["camera_size"],
        "mlflow_run": url})


bet_policy = _policy_asset("bet")
diffusion_policy = _policy_asset("diffusion")
POLICY_ASSETS = {"bet": bet_policy, "diffusion": diffusion_policy}
bc_with_nav_policy = _policy_asset(
    PROFILE.policy_algo, "bc_with_nav_policy", mimicgen_nav_demos,
    "The bc_with_nav baseline: the profile's policy algorithm trained on the mobile demos (navigation from a "
    "start pose + manipulation), 10-D actions (arm + base), run from the start pose with horizon 800.")


@dg.asset(**catalogue("mujoco", "pytorch"), op_tags=step_tags("cpu"), partitions_def=task_partitions, group_name="policies", code_version=f"performance-v4-{PROFILE.tag}",
          deps=[POLICY_ASSETS[PROFILE.policy_algo], dg.AssetDep(kitchen_scenes, partition_mapping=ALL_SCENE_MAPPING)],
          description="The profile's policy at its training pose, under N(0, sigma^2) base-pose noise (phi fit) "
                      "and at the training-relative pose of the test scenes; per-episode records as parquet.")
def manipulation_performance(context: dg.AssetExecutionContext, data_lake: DataLakeResource,
                             mlflow: MlflowTracking) -> dg.MaterializeResult:
    import mlflow as mlf

    from mobipi_pipeline.evaluation.performance import measure_performance
    from mobipi_pipeline.benchmark.evaluation import step_limits
    from mobipi_pipeline.evaluation.rollout import write_records

    task = context.partition_key
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    algo = profile.policy_algo
    ckpt = lake.require(f"{algo}_policy", task, "checkpoint/policy.json").parent
    train_specs = load_scene_specs(lake, profile.train_scenes)
    test_specs = load_scene_specs(lake, profile.test_scenes)
    with mlflow.start_run("manipulation_performance", run_name=f"{algo} {task}", context=context,
                          tags={"profile": profile.name, "task": task, "algo": algo}) as run:
        records, summary, png = measure_performance(
            ckpt, task, train_specs, test_specs, profile.feasibility_sigmas, profile.feasibility_episodes,
            profile.feasibility_test_count, seed=partition_seed("manipulation_performance", task),
            workers=_workers(), max_steps=step_limits(profile, task)["policy"])
        with lake.writing("manipulation_performance", task) as tmp:
            write_records(records, tmp / "records.parquet")
            (tmp / "feasibility.png").write_bytes(png)
            (tmp / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
        for row in summary["sweep"]:
            mlf.log_metric("success", row["successes"] / row["episodes"], step=int(round(row["sigma"] * 100)))
        mlf.log_metrics({k: v for k, v in {"phi": summary["fit"]["phi"], "gamma": summary["fit"]["gamma"],
                                           "success_training_pose": summary["success_training_pose"],
                                           "success_test_scenes": summary["success_test_scenes"]}.items()
                         if v is not None})
        mlf.log_artifact(str(lake.path("manipulation_performance", task) / "feasibility.png"))
        url = mlflow.run_link(run)
    table = "| sigma | success | episodes |\n|---|---|---|\n" + "\n".join(
        f"| {r['sigma']:.2f} | {r['successes'] / r['episodes']:.2f} | {r['episodes']} |" for r in summary["sweep"])
    fit = summary["fit"]
    numbers = {"success_training_pose": summary["success_training_pose"],
               "success_test_scenes": summary["success_test_scenes"], "phi": fit["phi"], "gamma": fit["gamma"],
               "c0": fit["c0"]}
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(lake.path("manipulation_performance", task))), "algo": algo,
        **{k: float(v) for k, v in numbers.items() if v is not None}, "phi_defined": fit["phi"] is not None,
        "episodes": len(records), "sweep": dg.MetadataValue.md(table), "mlflow_run": url,
        "feasibility_plot": md_images({"S(sigma) and fit": png}, 420)})
