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


def _serve(delay_s: float | None):
    """A real HTTP server on 127.0.0.1 whose /health answers 200 after ``delay_s`` (None: never answers)."""
    import http.server
    import threading
    import time

    release = threading.Event()

    class Health(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            if delay_s is None:
                release.wait(30)
                return
            time.sleep(delay_s)
            self.send_response(200)
            self.end_headers()
            self.wfile.write(b"OK")

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Health)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server, release


def test_a_busy_mlflow_server_is_waited_for_and_a_silent_one_named():
    import time

    import pytest

    from mobipi_pipeline.environment_check import require_mlflow_server
    from mobipi_pipeline.errors import InputError

    slow, _ = _serve(1.5)  # answers, but slower than one request's timeout
    try:
        require_mlflow_server(f"http://127.0.0.1:{slow.server_port}", timeout_s=0.5, busy_s=10)
    finally:
        slow.shutdown()
    silent, release = _serve(None)  # accepts connections, never answers
    try:
        t0 = time.monotonic()
        with pytest.raises(InputError, match=rf"127.0.0.1:{silent.server_port} \(no answer from /health within 2 s\)"):
            require_mlflow_server(f"http://127.0.0.1:{silent.server_port}", timeout_s=0.5, busy_s=2)
        assert time.monotonic() - t0 < 4
    finally:
        release.set()
        silent.shutdown()


@dg.asset(partitions_def=parts)
def linked_asset(context: dg.AssetExecutionContext, mlflow: MlflowTracking) -> dg.MaterializeResult:
    with mlflow.start_run("unit", run_name="linked", context=context) as run:
        pass
    return dg.MaterializeResult(metadata={"mlflow_run": mlflow.run_link(run),
                                          "report_page": dg.MetadataValue.url(mlflow.artifact_url(run, "r.html")),
                                          "elsewhere": dg.MetadataValue.url("https://example.org/#/experiments/1")})


def test_stored_mlflow_links_follow_the_ui_address(tmp_path):
    """Links written for the default address, then the UI moves: the event log, the asset's latest-materialisation
    copy and the run's own events all open the new address; other links and the path part stay as written."""
    from mobipi_pipeline.resources.ui_links import relink_mlflow

    res = MlflowTracking(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}", data_lake_root=str(tmp_path),
                         ui_url="http://127.0.0.1:5000")
    (tmp_path / "home").mkdir()
    with dg.instance_for_test(temp_dir=str(tmp_path / "home")) as instance:
        runs = [dg.materialize([linked_asset], partition_key=p, resources={"mlflow": res}, instance=instance)
                for p in ("p1", "p2")]

        def links():
            latest = instance.get_latest_materialization_event(linked_asset.key).asset_materialization.metadata
            stored = [r.asset_materialization.metadata for r in instance.fetch_materializations(
                linked_asset.key, limit=10).records]
            own = [e.asset_materialization.metadata for r in runs for e in instance.all_logs(r.run_id)
                   if e.is_dagster_event and e.dagster_event.is_step_materialization]
            return [(k, v.value) for md in [latest, *stored, *own] for k, v in md.items() if k != "elsewhere"], \
                [md["elsewhere"].value for md in [latest, *stored, *own]]

        before, _ = links()
        assert all(url.startswith("http://127.0.0.1:5000/#/experiments/") for _, url in before)
        assert relink_mlflow(instance, "http://127.0.0.1:5123/") == 2
        after, elsewhere = links()
        assert [(k, u.replace(":5123/", ":5000/")) for k, u in after] == before
        assert all(u.startswith("http://127.0.0.1:5123/#/experiments/") for _, u in after)
        assert set(elsewhere) == {"https://example.org/#/experiments/1"}
        assert relink_mlflow(instance, "http://127.0.0.1:5123") == 0  # nothing new since
        assert relink_mlflow(instance, "http://127.0.0.1:5000") == 2  # and back
