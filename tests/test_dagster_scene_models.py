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


def test_scene_model_assets(tmp_path, tiny, reference_ply):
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
    trained_md = sp

    # a profile whose splat_files names another tool's .ply of test-1 (the trained splat, written as the reference
    # 3DGS code writes it): scene_splats imports it, labels voted from the scan, instead of training
    from mobipi_pipeline.splats.model import load_splat

    params, _ = load_splat(root / "scene_splats" / "test-1")
    ply = reference_ply(params, tmp_path / "room.ply")
    profiles.PROFILES["tiny"] = dataclasses.replace(tiny, splat_files=(f"test-1={ply}",))
    with dg.instance_for_test() as instance:
        out = dg.materialize([scene_splats], partition_key="test-1", resources=res, instance=instance)
        assert out.success
        sp = out.asset_materializations_for_node("scene_splats")[0].metadata
        assert sp["imported_from"].value == str(ply) and sp["labels_from"].value == "scan vote"
        assert sp["sh_degree"].value == 3 and sp["on_surface"].value > 0.8 and "steps" not in sp
        assert sp["gaussians"].value == trained_md["gaussians"].value
        assert abs(sp["heldout_psnr"].value - trained_md["heldout_psnr"].value) < 0.05
        # moved out of the scene's room: the step fails with the file and what is wrong
        reference_ply(params, ply, shift=(40.0, 0.0, 0.0))
        bad = dg.materialize([scene_splats], partition_key="test-1", resources=res, instance=instance,
                             raise_on_error=False)
        assert not bad.success
        err = next(e for e in bad.all_events if e.is_step_failure).step_failure_data.error
        while err.cause is not None:
            err = err.cause
        assert "room.ply: 0% of its Gaussians lie in scene test-1's room" in err.message
    assert load_splat(root / "scene_splats" / "test-1")[1]["imported"]  # (the failed run left the import in place)
    runs = mlflow.search_runs(experiment_names=["mobipi/scene_splats"], output_format="list")
    assert any(r.data.params.get("source") == str(ply) for r in runs)
