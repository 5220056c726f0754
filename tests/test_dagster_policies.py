"""Policy assets through a real Dagster instance: demos -> bet_policy + diffusion_policy -> manipulation_performance."""

import dataclasses
import json

import dagster as dg
import mlflow
import pandas as pd
import pytest

from mobipi_pipeline import profiles
from mobipi_pipeline.assets.kitchen_scenes import kitchen_scenes
from mobipi_pipeline.assets.mimicgen_demos import mimicgen_demos
from mobipi_pipeline.assets.policies import bet_policy, diffusion_policy, manipulation_performance
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.resources import DataLakeResource, MlflowTracking


@pytest.fixture()
def tiny_profile(monkeypatch):
    tiny = dataclasses.replace(profiles.PROFILES["smoke"], name="tiny", train_scenes=("train-0",),
                               test_scenes=("test-0",), demos_per_task=2, camera_size=48, policy_train_steps=25,
                               policy_size="tiny", feasibility_sigmas=(0.0, 0.1), feasibility_episodes=1,
                               eval_episodes=1, eval_seeds=1, eval_horizon_scale=0.1)  # 50-step episodes
    monkeypatch.setitem(profiles.PROFILES, "tiny", tiny)
    return tiny


def test_policy_and_performance_assets(tmp_path, tiny_profile):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    res = {"data_lake": DataLakeResource(root=str(tmp_path), profile="tiny"),
           "mlflow": MlflowTracking(tracking_uri=uri, data_lake_root=str(tmp_path))}
    task = "close_door"
    with dg.instance_for_test() as instance:
        with pytest.raises(InputError, match="mimicgen_demos partition close_door is not materialised"):
            dg.materialize([diffusion_policy], partition_key=task, resources=res, instance=instance)
        for s in ("train-0", "test-0"):
            assert dg.materialize([kitchen_scenes], partition_key=s, resources=res, instance=instance).success
        assert dg.materialize([mimicgen_demos], partition_key=task, resources=res, instance=instance).success
        out = dg.materialize([diffusion_policy, bet_policy], partition_key=task, resources=res, instance=instance)
        assert out.success
        for name in ("diffusion_policy", "bet_policy"):
            md = out.asset_materializations_for_node(name)[0].metadata
            assert md["steps"].value == 25 and md["demos"].value == 2
            assert md["loss_last"].value < md["loss_first"].value
            assert md["mlflow_run"].value.startswith("http://127.0.0.1:5000/#/experiments/") and "data:image/png;base64" in md["loss_curve"].value
        perf = dg.materialize([manipulation_performance], partition_key=task, resources=res, instance=instance)
        assert perf.success
        md = perf.asset_materializations_for_node("manipulation_performance")[0].metadata
        assert md["episodes"].value == 3 and md["algo"].value == "bet"
        assert 0.0 <= md["success_training_pose"].value <= 1.0 and "| 0.10 |" in md["sweep"].value
        assert "data:image/png;base64" in md["feasibility_plot"].value
    root = tmp_path / "tiny" / "manipulation_performance" / task
    df = pd.read_parquet(root / "records.parquet")
    assert len(df) == 3 and sorted(df["split"]) == ["test", "train", "train"]
    assert list(df.loc[df["split"] == "train", "sigma"]) == [0.0, 0.1]
    summary = json.loads((root / "summary.json").read_text())
    assert summary["episodes_test_scenes"] == 1 and summary["max_steps"] == 50
    assert df["steps"].max() <= 50, df["steps"]
    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["mobipi/policies"], output_format="list")
    assert len(runs) == 2
    hist = mlflow.tracking.MlflowClient().get_metric_history(runs[0].info.run_id, "loss")
    assert sorted(m.step for m in hist) == list(range(25))
    assert mlflow.search_runs(experiment_names=["mobipi/manipulation_performance"], output_format="list")
