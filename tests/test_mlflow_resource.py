"""The MLflow resource tags runs with the Dagster run id, asset and partition (real sqlite store, real Dagster)."""

import dagster as dg
import mlflow

from mobipi_pipeline.resources import MlflowTracking

parts = dg.StaticPartitionsDefinition(["p1", "p2"])


@dg.asset(partitions_def=parts)
def tracked_asset(context: dg.AssetExecutionContext, mlflow: MlflowTracking) -> dg.MaterializeResult:
    with mlflow.start_run("unit", run_name="tracked", context=context) as run:
        import mlflow as mlf

        mlf.log_metric("loss", 0.5)
    return dg.MaterializeResult(metadata={"mlflow_run": run.info.run_id})


def test_runs_are_tagged(tmp_path):
    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    res = MlflowTracking(tracking_uri=uri, data_lake_root=str(tmp_path))
    with dg.instance_for_test() as instance:
        result = dg.materialize([tracked_asset], partition_key="p2", resources={"mlflow": res}, instance=instance)
        assert result.success
        mat = result.asset_materializations_for_node("tracked_asset")[0]
        run_id = mat.metadata["mlflow_run"].value
        mlflow.set_tracking_uri(uri)
        run = mlflow.get_run(run_id)
        assert run.data.tags["dagster.run_id"] == result.run_id
        assert run.data.tags["dagster.asset"] == "tracked_asset"
        assert run.data.tags["dagster.partition"] == "p2"
        assert run.data.metrics["loss"] == 0.5
        exp = mlflow.get_experiment(run.info.experiment_id)
        assert exp.name == "mobipi/unit"
        assert exp.artifact_location.startswith("file://") and str(tmp_path) in exp.artifact_location


def test_default_store_is_sqlite_under_the_lake(tmp_path):
    res = MlflowTracking(data_lake_root=str(tmp_path))
    assert res.resolved_uri() == f"sqlite:///{tmp_path.resolve() / 'mlflow' / 'mlflow.db'}"
