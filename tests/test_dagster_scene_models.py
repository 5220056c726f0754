"""scene_scans -> occupancy_maps and scene_splats through a real Dagster instance and a real MLflow store."""

import dataclasses

import dagster as dg
import mlflow
import pytest

from mobipi_pipeline import profiles
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scene_training_poses, kitchen_scenes
from mobipi_pipeline.assets.scene_models import occupancy_maps, scene_scans, scene_splats
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking


@pytest.fixture()
def tiny(monkeypatch):
    p = dataclasses.replace(profiles.PROFILES["smoke"], name="tiny", scan_positions=6, scan_image_size=40,
                            splat_steps=60, splat_init_points=3000)
    monkeypatch.setitem(profiles.PROFILES, "tiny", p)
    return p


def test_scene_model_assets(tmp_path, tiny):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    res = {"data_lake": DataLakeResource(root=str(tmp_path), profile="tiny"),
           "mlflow": MlflowTracking(tracking_uri=uri, data_lake_root=str(tmp_path))}
    with dg.instance_for_test() as instance:
        assert dg.materialize([kitchen_scenes, kitchen_scene_training_poses], partition_key="test-1", resources=res,
                              instance=instance).success
        out = dg.materialize([scene_scans, occupancy_maps, scene_splats], partition_key="test-1", resources=res,
                             instance=instance)
        assert out.success
        scan_md = out.asset_materializations_for_node("scene_scans")[0].metadata
        assert tiny.scan_base_camera and scan_md["views"].value == 6 * 5  # 4 reference cameras + the base camera
        occ_md = out.asset_materializations_for_node("occupancy_maps")[0].metadata
        assert 0 < occ_md["occupied_fraction"].value < 1
        sp = out.asset_materializations_for_node("scene_splats")[0].metadata
        assert sp["backend"].value == "torch" and sp["gaussians"].value > 0
        assert sp["heldout_psnr"].value > sp["init_psnr"].value
        assert "data:image/png;base64" in sp["heldout_gt_vs_render"].value
    root = tmp_path / "tiny"
    assert (root / "scene_splats" / "test-1" / "splat.ply").exists()
    assert (root / "occupancy_maps" / "test-1" / "occupancy.npz").exists()
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["mobipi/scene_splats"], output_format="list")
    assert len(runs) == 1 and runs[0].data.tags["dagster.partition"] == "test-1"
    assert "heldout_psnr" in runs[0].data.metrics
