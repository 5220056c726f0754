"""Assets ``scene_scans``, ``occupancy_maps`` and ``scene_splats`` (by scene)."""

import json

import dagster as dg

from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.metadata import catalogue, md_images
from mobipi_pipeline.assets.partitions import scene_partitions
from mobipi_pipeline.seeds import partition_seed
from mobipi_pipeline.profiles import get_profile
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking
from mobipi_pipeline.sim.scene_spec import SceneSpec
from mobipi_pipeline.assets.step_kinds import GPU_POOL, step_tags

PROFILE = get_profile()


def _scan_dir(lake, key: str):
    return lake.require("scene_scans", key, "transforms.json").parent


@dg.asset(**catalogue("mujoco", "png"), op_tags=step_tags("cpu"), partitions_def=scene_partitions, deps=[kitchen_scenes], group_name="scene_models",
          code_version=f"scan-v4-{PROFILE.tag}",
          description="Seeded RGB-D + label scan (reference pattern, robot invisible, the room as the profile's tasks "
                      "find it), nerfstudio format + point cloud.")
def scene_scans(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    from mobipi_pipeline.scans.scan import capture_profile_scan
    from mobipi_pipeline.sim.scene_artifacts import png_bytes
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    import numpy as np

    key = context.partition_key
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    spec = SceneSpec.load(lake.require("kitchen_scenes", key, "spec.json"))
    with lake.writing("scene_scans", key) as tmp:
        manifest = capture_profile_scan(spec, profile, tmp, seed=partition_seed("scene_scans", key), progress=True)
        (tmp / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    scan = read_scan(lake.path("scene_scans", key), check_images=False)
    strip = png_bytes(np.concatenate([scan.rgb(i) for i in range(0, min(8, len(scan)))], 1))
    return dg.MaterializeResult(metadata={"path": dg.MetadataValue.path(str(lake.path("scene_scans", key))),
                                          "views": manifest["views"], "image_size": manifest["size"],
                                          "points": manifest["points"], "views_strip": md_images({"first views": strip}, 640)})


@dg.asset(**catalogue("numpy"), op_tags=step_tags("cpu"), partitions_def=scene_partitions, deps=[scene_scans], group_name="scene_models",
          code_version="occupancy-v3", description="2-D occupancy grid from the scan: 0.05-1.0 m obstacles (feet box up to 0.40 m, column above), arm band.")
def occupancy_maps(context: dg.AssetExecutionContext, data_lake: DataLakeResource) -> dg.MaterializeResult:
    from mobipi_pipeline.scans.nerfstudio_format import read_scan
    from mobipi_pipeline.scans.occupancy import build_occupancy, write_occupancy

    key = context.partition_key
    lake = data_lake.lake()
    grid = build_occupancy(read_scan(_scan_dir(lake, key), check_images=False))
    with lake.writing("occupancy_maps", key) as tmp:
        meta = write_occupancy(grid, tmp)
    png = (lake.path("occupancy_maps", key) / "occupancy.png").read_bytes()
    return dg.MaterializeResult(metadata={"path": dg.MetadataValue.path(str(lake.path("occupancy_maps", key))),
                                          "resolution_m": meta["resolution"], "occupied_fraction": round(meta["occupied_fraction"], 4),
                                          "occupancy_map": md_images({"occupancy (north up)": png}, 320)})


@dg.asset(**catalogue("gsplat", "pytorch"), op_tags=step_tags("gpu"), pool=GPU_POOL, partitions_def=scene_partitions, deps=[scene_scans], group_name="scene_models",
          code_version=f"splat-v5-{PROFILE.tag}",
          description="Labelled 3D Gaussian splat (gsplat on CUDA, the torch rasteriser elsewhere), held-out quality; "
                      "or a standard 3DGS .ply of another tool's (the profile's splat_files), labels voted from the scan.")
def scene_splats(context: dg.AssetExecutionContext, data_lake: DataLakeResource, mlflow: MlflowTracking) -> dg.MaterializeResult:
    import mlflow as mlf

    from mobipi_pipeline.splats.import_ply import import_ply
    from mobipi_pipeline.splats.pipeline import train_from_scan
    from mobipi_pipeline.splats.ply import check_frame

    key = context.partition_key
    profile = get_profile(data_lake.profile)
    lake = data_lake.lake()
    scan_dir = _scan_dir(lake, key)
    ply = profile.splat_file(key)
    with mlflow.start_run("scene_splats", run_name=f"splat {key}", context=context,
                          tags={"profile": profile.name, "scene": key}) as run:
        with lake.writing("scene_splats", key) as tmp:
            if ply is not None:
                spec = SceneSpec.load(lake.require("kitchen_scenes", key, "spec.json"))
                mlf.log_params({"source": ply, "scene": key})
                context.log.info(f"importing {ply} (splat_files) instead of training")
                meta = import_ply(ply, scan_dir, tmp, frame_check=lambda p, path: check_frame(p, spec, path))
            else:
                mlf.log_params({"steps": profile.splat_steps, "init_points": profile.splat_init_points, "scene": key})
                meta = train_from_scan(scan_dir, tmp, profile.splat_steps, seed=partition_seed("scene_splats", key),
                                       max_points=profile.splat_init_points, progress=True, densify=profile.splat_densify,
                                       on_log=lambda r: mlf.log_metrics({"loss": r["loss"], "gaussians": r["gaussians"]}, step=r["step"]))
        mlf.log_metrics({f"heldout_{k}": v for k, v in meta["heldout"].items() if isinstance(v, float)})
        url = mlflow.run_link(run)
    grid = (lake.path("scene_splats", key) / "heldout_grid.png").read_bytes()
    h = meta["heldout"]
    source = {"imported_from": dg.MetadataValue.path(meta["source"]), "source_sha256": meta["source_sha256"],
              "sh_degree": meta["sh_degree"], "labels_from": meta["labels_from"], "on_surface": meta["on_surface"],
              "heldout_label_accuracy": round(h["label_accuracy"], 4)} if meta.get("imported") else {
        "steps": meta["steps"], "init_psnr": round(meta["init_heldout"]["psnr"], 2),
        "init_ssim": round(meta["init_heldout"]["ssim"], 4)}
    return dg.MaterializeResult(metadata={
        "path": dg.MetadataValue.path(str(lake.path("scene_splats", key))), "backend": meta["backend"],
        "gaussians": meta["gaussians"], **source, "train_seconds": meta["seconds"],
        "heldout_psnr": round(h["psnr"], 2), "heldout_ssim": round(h["ssim"], 4), "heldout_depth_l1_m": round(h["depth_l1_m"], 4),
        "background": str(meta["background"]), "mlflow_run": url,
        "heldout_gt_vs_render": md_images({"held-out: scan (top) vs splat (bottom)": grid}, 640)})
