"""First use of a Dagster home and of an MLflow sqlite store, safe under any number of concurrent processes.

Both libraries create their sqlite schema on first connect and stamp it with an alembic revision; two
processes that both find an empty store both create and stamp it, and the loser fails (``UNIQUE constraint
failed: alembic_version.version_num``), or leaves the store with two alembic rows that every later command
fails on. Here the first use happens once, under an exclusive file lock next to the store:

- :func:`prepare_dagster_home` writes the home's ``dagster.yaml`` where it has none (telemetry off, and
  :class:`MobipiInstance` as the instance class, whose storage is :class:`LockedSqliteStorage`, so the
  ``dagster`` command line and ``dagster dev`` take the same lock), repairs a store left with several alembic
  rows, and opens the instance once. The file names no path: the storage lives in whatever folder the home is
  opened from, so a home copied or moved elsewhere writes there, not into the original.
- :func:`prepare_mlflow_store` opens an MLflow sqlite store once under its lock, so its migration runs once.

``mobipi`` commands and the code location call these before they touch either store.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import sqlite3
from pathlib import Path
from typing import Iterator

import dagster as dg
from dagster._core.storage.sqlite_storage import DagsterSqliteStorage

LOCK_NAME = ".mobipi-init.lock"
_OLD_DEFAULT_YAML = "telemetry:\n  enabled: false\n"  # what setup.sh wrote before the lock existed
DAGSTER_YAML = """\
# Written by mobipi (resources/store_init.py). The instance keeps Dagster's sqlite storage in this folder,
# wherever it is (no path here: a copied or moved home writes where it is), opened under a file lock so that
# concurrent first uses of this home cannot race on its schema. The freshness daemon (which `dagster dev`
# runs) judges the scheduled benchmark report's freshness policy.
telemetry:
  enabled: false
instance_class:
  module: mobipi_pipeline.resources.store_init
  class: MobipiInstance
run_monitoring:
  enabled: true
  start_timeout_seconds: 180
  poll_interval_seconds: 30
freshness:
  enabled: true
"""
_HEADER = "# Written by mobipi (resources/store_init.py)."
_prepared: set[str] = set()


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``path`` (created if absent), held for the body."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


class LockedSqliteStorage(DagsterSqliteStorage):
    """Dagster's sqlite storage (the default layout: ``history/``, ``schedules/`` under ``base_dir``), whose
    opening, where the schema is created and stamped, holds the home's init lock."""

    @classmethod
    def from_config_value(cls, inst_data, config_value):  # noqa: D102 (Dagster's ConfigurableClass hook)
        return cls.from_local(inst_data=inst_data, **config_value)

    def __init__(self, base_dir: str, inst_data=None):
        with file_lock(Path(base_dir) / LOCK_NAME):
            super().__init__(base_dir, inst_data=inst_data)


class MobipiInstance(dg.DagsterInstance):
    """Dagster's instance, its storage by default :class:`LockedSqliteStorage` in the home it is opened from
    (Dagster hands an instance class's ``config_defaults`` the home's folder; a ``storage`` key in the file
    would have to name a fixed path)."""

    @classmethod
    def config_schema(cls):  # noqa: D102 (Dagster's custom instance class hook: no settings of its own)
        return {}

    @staticmethod
    def config_defaults(base_dir):  # noqa: D102
        from dagster._core.instance.ref import InstanceRef
        from dagster._serdes import ConfigurableClassData

        defaults = dict(InstanceRef.config_defaults(base_dir))
        defaults["storage"] = ConfigurableClassData(__name__, "LockedSqliteStorage",
                                                    f"base_dir: {json.dumps(str(base_dir))}\n")
        return defaults


def _store_dbs(home: Path) -> list[Path]:
    return [p for p in (home / "history" / "runs.db", home / "history" / "runs" / "index.db",
                        home / "schedules" / "schedules.db") if p.is_file()]


def _repair_alembic(db: Path) -> bool:
    """Where a race left several alembic rows, keep the newest revision the store's own migrations know
    (one stamp by the process that created the schema: each race stamps the same head). True if repaired."""
    con = sqlite3.connect(db, timeout=30)
    try:
        try:
            rows = [r[0] for r in con.execute("SELECT version_num FROM alembic_version")]
        except sqlite3.OperationalError:
            return False
        if len(rows) <= 1:
            return False
        keep = _newest_revision(rows)
        con.execute("DELETE FROM alembic_version WHERE version_num != ?", (keep,))
        con.commit()
        return True
    finally:
        con.close()


def _newest_revision(revisions: list[str]) -> str:
    """The revision of ``revisions`` that descends from the others in Dagster's migration scripts."""
    from alembic.script import ScriptDirectory
    from dagster._core.storage.sql import get_alembic_config
    from dagster._core.storage.runs.sqlite import sqlite_run_storage

    script = ScriptDirectory.from_config(get_alembic_config(sqlite_run_storage.__file__))
    order = {rev.revision: i for i, rev in enumerate(script.walk_revisions())}  # head first
    return min(revisions, key=lambda r: order.get(r, len(order)))


def prepare_dagster_home(home: str | Path | None = None) -> Path:
    """Make ``home`` (default ``$DAGSTER_HOME``) ready for concurrent use; idempotent, once per process. A write
    the storage refuses (full disk, file size limit) is one line naming the home."""
    from mobipi_pipeline.io.storage_errors import naming_refused_writes

    home = Path(home or os.environ["DAGSTER_HOME"]).expanduser().resolve()
    if str(home) in _prepared:
        return home
    with naming_refused_writes("Dagster home", home):
        return _prepare_dagster_home(home)


def _prepare_dagster_home(home: Path) -> Path:
    home.mkdir(parents=True, exist_ok=True)
    yaml = home / "dagster.yaml"
    with file_lock(home / LOCK_NAME):
        text = yaml.read_text() if yaml.is_file() else ""
        if text in ("", _OLD_DEFAULT_YAML) or (text.startswith(_HEADER) and text != DAGSTER_YAML):
            # (a home of ours from an earlier release: written with its storage's absolute path, it wrote into
            # the original once moved; or without the settings of today's file)
            tmp = yaml.with_name(f".dagster.yaml.tmp-{os.getpid()}")
            tmp.write_text(DAGSTER_YAML)
            os.replace(tmp, yaml)
        for db in _store_dbs(home):
            _repair_alembic(db)
        ours = "MobipiInstance" in yaml.read_text()
        if not ours:  # a home configured by hand: open it once under this lock
            _open_instance(home)
    if ours:  # the storage takes the lock itself (a second flock of this process would wait on the first)
        _open_instance(home)
    _prepared.add(str(home))
    return home


def _open_instance(home: Path) -> None:
    with _env("DAGSTER_HOME", str(home)):
        instance = dg.DagsterInstance.get()  # creates and stamps the schema
        instance.get_runs(limit=1)
        instance.dispose()


@contextlib.contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def prepare_mlflow_store(uri: str) -> None:
    """Open the MLflow store at ``uri`` once (schema created / migrated) under a lock next to a sqlite file;
    other stores (a server) need nothing here. Idempotent, once per process."""
    if uri in _prepared:
        return
    import logging

    for name in ("mlflow.store.db.utils", "alembic.runtime.migration"):  # "Creating initial MLflow database tables"
        logging.getLogger(name).setLevel(logging.WARNING)
    if uri.startswith("sqlite:///"):
        from mobipi_pipeline.io.storage_errors import naming_refused_writes

        db = Path(uri[len("sqlite:///"):])
        with file_lock(db.with_name(db.name + ".init.lock")):
            from mlflow.tracking import MlflowClient

            def remove_begun_store():  # a store this call began: half its schema would fail every later start
                for f in (db, db.with_name(db.name + "-journal")):
                    f.unlink(missing_ok=True)

            with naming_refused_writes("MLflow store", db, None if db.exists() else remove_begun_store):
                MlflowClient(tracking_uri=uri).search_experiments(max_results=1)
    _prepared.add(uri)
