"""MLflow tracking resource: an embedded sqlite store under the data lake by default; a tracking server (any URI)
by config or ``$MOBIPI_MLFLOW_URI``.

Every run it opens is tagged with the Dagster run id, the asset key and the partition key, so MLflow runs and
Dagster materialisations point at each other. sqlite allows one writer at a time: ``start_run`` retries on
"database is locked". A fresh store is created once under a file lock (``store_init``), and runs that a dead
process left RUNNING are marked FAILED on first use in each process (``stale_state``).
"""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Iterator, Optional

import dagster as dg

from mobipi_pipeline.io.data_lake import DataLake


_SWEPT: set[str] = set()
DEFAULT_DAGSTER_UI = "http://127.0.0.1:3000"
DEFAULT_UI = "http://127.0.0.1:5000"
# MLflow 3's UI opens an experiment on its GenAI (traces) page unless told the experiment holds model runs:
# the experiment's kind tag, and (MLflow 3.18 prefers the browser's workflow setting, GenAI by default) the
# ``workflowType`` parameter of every link the project gives
EXPERIMENT_KIND = {"mlflow.experimentKind": "custom_model_development"}
UI_WORKFLOW = "workflowType=machine_learning"


class MlflowTracking(dg.ConfigurableResource):
    tracking_uri: Optional[str] = None     # default: $MOBIPI_MLFLOW_URI (a stack's server), else sqlite:///<lake>/mlflow/mlflow.db
    data_lake_root: Optional[str] = None
    experiment_prefix: str = "mobipi"
    ui_url: Optional[str] = None           # where the MLflow UI is served (links in Dagster's metadata)

    def resolved_uri(self) -> str:
        if self.tracking_uri or os.environ.get("MOBIPI_MLFLOW_URI"):
            return self.tracking_uri or os.environ["MOBIPI_MLFLOW_URI"]
        root = DataLake(self.data_lake_root).root / "mlflow"
        root.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{root / 'mlflow.db'}"

    def artifact_root(self) -> Path:
        return DataLake(self.data_lake_root).root / "mlflow" / "artifacts"

    def _client(self):
        import mlflow

        from mobipi_pipeline.resources.stale_state import sweep_mlflow_runs
        from mobipi_pipeline.resources.store_init import prepare_mlflow_store

        uri = self.resolved_uri()
        if uri not in _SWEPT:  # first use in this process: a fresh store is created once, under a lock
            from mobipi_pipeline.environment_check import require_mlflow_server

            require_mlflow_server(uri)  # a dead server: one line now, not MLflow's minutes of retries
            prepare_mlflow_store(uri)
            sweep_mlflow_runs(uri)  # runs left RUNNING by a dead process
            _SWEPT.add(uri)
        mlflow.set_tracking_uri(uri)
        return mlflow

    def experiment_id(self, name: str) -> str:
        mlflow = self._client()
        full = f"{self.experiment_prefix}/{name}"
        for attempt in range(5):
            try:
                exp = mlflow.get_experiment_by_name(full)
                if exp is not None:
                    for k, v in EXPERIMENT_KIND.items():
                        if exp.tags.get(k) != v:  # an experiment made before the tag
                            mlflow.MlflowClient().set_experiment_tag(exp.experiment_id, k, v)
                    return exp.experiment_id
                return mlflow.create_experiment(full, artifact_location=(self.artifact_root() / name).as_uri(),
                                                tags=EXPERIMENT_KIND)
            except Exception as e:  # sqlite contention or a concurrent create
                if attempt == 4 or ("locked" not in str(e) and "already exists" not in str(e) and "UNIQUE" not in str(e)):
                    raise
                time.sleep(0.5 * (attempt + 1))
        raise AssertionError("unreachable")

    @contextlib.contextmanager
    def start_run(self, experiment: str, run_name: str, context: dg.AssetExecutionContext | None = None,
                  tags: dict | None = None, nested: bool = False) -> Iterator[object]:
        """An MLflow run tagged with the Dagster run id, asset and partition of ``context``."""
        mlflow = self._client()
        from mobipi_pipeline.process_control import owner
        from mobipi_pipeline.resources.stale_state import MLFLOW_OWNER_TAG

        all_tags = {**(tags or {}), MLFLOW_OWNER_TAG: owner()}
        if context is not None:
            all_tags["dagster.run_id"] = context.run.run_id
            all_tags["dagster.asset"] = context.asset_key.to_user_string()
            if context.has_partition_key:
                all_tags["dagster.partition"] = context.partition_key
            all_tags["dagster.run_url"] = dagster_run_url(context.run.run_id)
            if "mlflow.note.content" not in all_tags:  # the run's description in MLflow: what made it, a link back
                what = context.assets_def.descriptions_by_key.get(context.asset_key) or ""
                part = f", partition `{context.partition_key}`" if context.has_partition_key else ""
                all_tags["mlflow.note.content"] = (
                    f"{what}\n\nMade by Dagster run [{context.run.run_id[:8]}]({all_tags['dagster.run_url']}) "
                    f"of asset `{all_tags['dagster.asset']}`{part}.").strip()
        exp_id = self.experiment_id(experiment)
        for attempt in range(5):
            try:
                run = mlflow.start_run(experiment_id=exp_id, run_name=run_name, tags=all_tags, nested=nested)
                break
            except Exception as e:
                if attempt == 4 or "locked" not in str(e):
                    raise
                time.sleep(0.5 * (attempt + 1))
        try:
            yield run
        except BaseException:
            mlflow.end_run(status="FAILED")
            raise
        mlflow.end_run()

    @staticmethod
    def log_file_as(path, name: str, artifact_path: str | None = None) -> None:
        """Log the file ``path`` to the active run as ``name``, so that runs which hold the same kind of file
        under different local names (per seed, per scene) line up in MLflow's compare view."""
        import shutil
        import tempfile

        import mlflow

        with tempfile.TemporaryDirectory(prefix="mobipi-artifact-") as d:
            dst = Path(d) / name
            shutil.copyfile(path, dst)
            mlflow.log_artifact(str(dst), artifact_path=artifact_path)

    def ui_base(self) -> str:
        """The MLflow UI's address: the tracking server itself, else ``ui_url``, ``$MOBIPI_MLFLOW_UI`` or the
        ``mlflow ui`` address ``mobipi run`` prints (http://127.0.0.1:5000)."""
        uri = self.resolved_uri()
        if uri.startswith("http"):
            return uri.rstrip("/")
        return (self.ui_url or os.environ.get("MOBIPI_MLFLOW_UI") or DEFAULT_UI).rstrip("/")

    def run_url(self, run, tab: str = "") -> str:
        """The run's page in the MLflow UI (``tab``: a path under it, e.g. ``artifacts/report.html``)."""
        return (f"{self.ui_base()}/#/experiments/{run.info.experiment_id}/runs/{run.info.run_id}"
                f"{'/' + tab if tab else ''}?{UI_WORKFLOW}")

    def artifact_url(self, run, path: str) -> str:
        """The run's artifact ``path`` opened in the MLflow UI's artifact view (it renders HTML and images)."""
        return self.run_url(run, f"artifacts/{path}")

    def experiment_url(self, name: str) -> str:
        """The runs table of experiment ``name`` (without the prefix) in the MLflow UI."""
        return f"{self.ui_base()}/#/experiments/{self.experiment_id(name)}/runs?{UI_WORKFLOW}"

    def run_link(self, run) -> dg.MetadataValue:
        """The run's page as a Dagster URL metadata value (a link in the asset's page)."""
        return dg.MetadataValue.url(self.run_url(run))


class StepMetricLogger:
    """Per-step metrics for an active MLflow run, sent in batches (one sqlite transaction per ``every`` steps)."""

    def __init__(self, run, every: int = 200, prefix: str = ""):
        from mlflow.tracking import MlflowClient

        self.client = MlflowClient()
        self.run_id = run.info.run_id
        self.every, self.prefix = every, prefix
        self.buffer: list = []

    def __call__(self, step: int, metrics: dict) -> None:
        from mlflow.entities import Metric

        ts = int(time.time() * 1000)
        self.buffer.extend(Metric(self.prefix + k, float(v), ts, int(step)) for k, v in metrics.items())
        if len(self.buffer) >= self.every * max(1, len(metrics)):
            self.flush()

    def flush(self) -> None:
        while self.buffer:  # MLflow caps a batch at 1,000 metrics
            chunk, self.buffer = self.buffer[:1000], self.buffer[1000:]
            self.client.log_batch(self.run_id, metrics=chunk)


def dagster_run_url(run_id: str) -> str:
    """A Dagster run's page: ``$MOBIPI_DAGSTER_UI`` or the ``dagster dev`` address ``mobipi run`` prints."""
    return f"{(os.environ.get('MOBIPI_DAGSTER_UI') or DEFAULT_DAGSTER_UI).rstrip('/')}/runs/{run_id}"
