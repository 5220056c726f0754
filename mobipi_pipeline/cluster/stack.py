"""One command's worth of distributed stack: ``mobipi stack up`` starts PostgreSQL (the Dagster instance's
storage and MLflow's backend store), Redis (Celery's broker and results), an MLflow tracking server and N Celery
workers, all on ``host`` (loopback by default); ``mobipi stack down`` stops them; ``mobipi stack env`` prints the
variables that point ``mobipi`` and ``dagster`` at them.

The stack's state (``stack.json``: addresses, generated passwords; the servers' data and logs; the Dagster
home on PostgreSQL) lives in one folder, by default ``<project>/.stack``. On a second machine, ``mobipi stack up
--workers-only --state <the same folder on a shared path>`` starts workers against the first machine's servers.
"""

from __future__ import annotations

import json
import os
import secrets
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from mobipi_pipeline.cluster.queues import queue_name
from mobipi_pipeline.cluster.services import (CeleryWorker, MlflowServer, Postgres, Redis, ServiceError,
                                              port_open, postgres_can_reach)
from mobipi_pipeline.errors import InputError
from mobipi_pipeline.io.data_lake import PROJECT_ROOT, atomic_write_bytes

DEFAULT_STATE = PROJECT_ROOT / ".stack"
DAGSTER_YAML = """\
# Written by `mobipi stack up` (cluster/stack.py): the Dagster instance of the stack, on PostgreSQL.
telemetry:
  enabled: false
storage:
  postgres:
    postgres_url: "{url}"
run_monitoring:
  enabled: true
  start_timeout_seconds: 180
  poll_interval_seconds: 30
freshness:
  enabled: true
"""


@dataclass
class StackConfig:
    host: str = "127.0.0.1"
    pg_port: int = 15432
    redis_port: int = 16379
    mlflow_port: int = 15000
    workers: int = 2
    gpu_workers: int = 0
    profile: str = "smoke"
    lake: str = ""
    pg_password: str = field(default_factory=lambda: secrets.token_hex(16))
    redis_password: str = field(default_factory=lambda: secrets.token_hex(16))


class Stack:
    def __init__(self, state: Path | str | None = None):
        self.state = Path(state or os.environ.get("MOBIPI_STACK") or DEFAULT_STATE).expanduser().resolve()
        self.config_path = self.state / "stack.json"

    # ------------------------------------------------------------------ configuration
    def load(self) -> StackConfig:
        if not self.config_path.is_file():
            raise InputError(f"no stack in {self.state} (no stack.json): run `mobipi stack up` first")
        try:
            return StackConfig(**json.loads(self.config_path.read_text()))
        except (ValueError, TypeError) as e:
            raise InputError(f"{self.config_path}: not a stack description ({e})") from None

    def save(self, cfg: StackConfig) -> None:
        self.state.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.config_path, (json.dumps(asdict(cfg), indent=2) + "\n").encode())
        self.config_path.chmod(0o600)

    @property
    def postgres_root(self) -> Path:
        """``<state>/postgres``, or where PostgreSQL's user cannot reach the state folder (run as root under a
        0700 folder), a folder of the state's own under /var/tmp."""
        root = self.state / "postgres"
        if postgres_can_reach(root):
            return root
        import hashlib

        return Path("/var/tmp") / f"mobipi-postgres-{hashlib.sha256(str(self.state).encode()).hexdigest()[:12]}"

    def postgres(self, cfg: StackConfig) -> Postgres:
        return Postgres(self.postgres_root, cfg.host, cfg.pg_port, "mobipi", cfg.pg_password, ("dagster", "mlflow"))

    def redis(self, cfg: StackConfig) -> Redis:
        return Redis(self.state / "redis", cfg.host, cfg.redis_port, cfg.redis_password)

    def mlflow(self, cfg: StackConfig) -> MlflowServer:
        return MlflowServer(self.state / "mlflow", cfg.host, cfg.mlflow_port, self.postgres(cfg).url("mlflow"),
                            Path(cfg.lake) / "mlflow" / "server-artifacts")

    @property
    def dagster_home(self) -> Path:
        return self.state / "dagster_home"

    def env(self, cfg: StackConfig) -> dict[str, str]:
        """The variables that point ``mobipi`` / ``dagster`` commands (and the workers) at this stack."""
        redis = self.redis(cfg)
        return {"DAGSTER_HOME": str(self.dagster_home), "MOBIPI_STACK": str(self.state),
                "MOBIPI_EXECUTOR": "celery", "MOBIPI_CELERY_BROKER": redis.url(0),
                "MOBIPI_CELERY_BACKEND": redis.url(1), "MOBIPI_MLFLOW_URI": self.mlflow(cfg).url,
                "MOBIPI_DATA_LAKE": cfg.lake, "MOBIPI_PROFILE": cfg.profile,
                "MOBIPI_GPU_QUEUE": "1" if cfg.gpu_workers else "0"}

    def workers(self, cfg: StackConfig) -> list[CeleryWorker]:
        cores = os.cpu_count() or 1
        out = []
        for kind, n in (("cpu", cfg.workers), ("gpu", cfg.gpu_workers)):
            q = queue_name(kind, cfg.profile)
            env = {**self.env(cfg), "MOBIPI_CELERY_QUEUES": q,
                   "OMP_NUM_THREADS": str(max(1, cores // max(1, cfg.workers + cfg.gpu_workers)))}
            out += [CeleryWorker(self.state / "workers", f"{kind}{i}-{cfg.profile}", [q], env) for i in range(n)]
        return out

    # ------------------------------------------------------------------ up / down / status
    def up(self, cfg: StackConfig | None = None, workers_only: bool = False, log=print) -> StackConfig:
        if workers_only:
            cfg = self.load()
        lake = Path(cfg.lake)  # checked before anything starts
        if not lake.is_dir() or not os.access(lake, os.W_OK):
            raise ServiceError(f"data lake {lake}: not a writable folder on this machine (workers must share it)")
        if workers_only:
            for name, port in (("PostgreSQL", cfg.pg_port), ("Redis", cfg.redis_port), ("MLflow server", cfg.mlflow_port)):
                if not port_open(cfg.host, port, timeout=3.0):
                    raise ServiceError(f"{name} of the stack in {self.state} does not answer on {cfg.host}:{port}: "
                                       f"start it there with `mobipi stack up`")
        else:
            if self.config_path.is_file():  # keep the passwords (and data) of an existing stack
                old = self.load()
                cfg.pg_password, cfg.redis_password = old.pg_password, old.redis_password
            self.save(cfg)
        started = []  # what this call started, stopped again (last first) if the start does not complete
        try:
            if not workers_only:
                pg = self.postgres(cfg)
                log(f"PostgreSQL on {cfg.host}:{cfg.pg_port} ({pg.data})")
                self._start(pg, started)
                log(f"Redis on {cfg.host}:{cfg.redis_port}")
                self._start(self.redis(cfg), started)
                self._write_dagster_home(pg)
                log(f"MLflow server on {self.mlflow(cfg).url} (backend PostgreSQL, artifacts under {cfg.lake})")
                self._start(self.mlflow(cfg), started)
            ws = self.workers(cfg)
            for w in ws:
                self._start(w, started)
            self._wait_workers(ws)
        except BaseException as e:  # (a ServiceError, a timeout under load, Ctrl-C)
            up = [x for x in started if x.running()]
            for service in reversed(started):
                try:
                    service.stop()
                except Exception:  # (stopping the rest matters more than why one would not stop)
                    pass
            if up and isinstance(e, ServiceError):
                names = ", ".join(x.label for x in up)
                raise ServiceError(f"{e} (stopped what this start had started: {names})") from None
            raise
        log(f"{cfg.workers} CPU worker(s) on queue {queue_name('cpu', cfg.profile)}"
            + (f", {cfg.gpu_workers} GPU worker(s) on {queue_name('gpu', cfg.profile)}" if cfg.gpu_workers else ""))
        return cfg

    @staticmethod
    def _start(service, started: list) -> None:
        """Start ``service`` (a no-op where it runs already); remember it in ``started`` if it was not running,
        before asking it to start (a start that fails half-way may leave its process behind)."""
        if not service.running():
            started.append(service)
        service.start()

    def _write_dagster_home(self, pg: Postgres) -> None:
        from mobipi_pipeline.resources.store_init import prepare_dagster_home

        home = self.dagster_home
        home.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(home / "dagster.yaml", DAGSTER_YAML.format(url=pg.url("dagster")).encode())
        (home / "dagster.yaml").chmod(0o600)
        try:  # creates the instance's schema once, before any worker or run opens it
            prepare_dagster_home(home)
        except Exception as e:  # dagster-postgres / SQLAlchemy raise their own errors
            last = (str(e).strip().splitlines() or [""])[-1][:200]
            raise ServiceError(f"the Dagster instance on PostgreSQL ({home}) did not open: {type(e).__name__}: {last}") from None

    def _wait_workers(self, workers: list[CeleryWorker], timeout_s: float = 60.0) -> None:
        """Each worker is alive and has written its 'ready' line, or a ServiceError naming it and its log."""
        deadline = time.monotonic() + timeout_s
        pending = list(workers)
        while pending and time.monotonic() < deadline:
            for w in list(pending):
                text = w.log.read_text(errors="replace") if w.log.is_file() else ""
                if not w.running():
                    last = [ln for ln in text.splitlines() if ln.strip()][-1:] or ["(empty log)"]
                    raise ServiceError(f"worker {w.name} exited at start: {last[0][:200]} (log {w.log})")
                if "ready." in text:
                    pending.remove(w)
            time.sleep(0.3)
        if pending:
            raise ServiceError(f"worker(s) {', '.join(w.name for w in pending)} not ready within {timeout_s:.0f} s "
                               f"(logs in {self.state / 'workers'})")

    def down(self, purge: bool = False, log=print) -> None:
        """Stop this machine's workers and the servers; ``purge`` also deletes the stack's data (the Dagster
        runs and MLflow records in PostgreSQL, logs, passwords), never the data lake."""
        if not self.config_path.is_file():
            log(f"no stack in {self.state}")
            return
        cfg = self.load()
        for w in self.workers_on_disk():
            w.stop(timeout_s=30.0)
        self.mlflow(cfg).stop()
        self.redis(cfg).stop()
        self.postgres(cfg).stop()
        if purge:
            import shutil

            for folder in {self.postgres_root, self.state}:
                shutil.rmtree(folder, ignore_errors=True)
        log(f"stack in {self.state} stopped" + (" and its data deleted" if purge else ""))

    def workers_on_disk(self) -> list[CeleryWorker]:
        """Every worker this machine started from this state folder (by pid file), whatever the current config."""
        folder = self.state / "workers"
        return [CeleryWorker(folder, p.stem[len("worker-"):], [], {}) for p in sorted(folder.glob("worker-*.pid"))]

    def status(self) -> dict[str, str]:
        cfg = self.load()
        out = {"PostgreSQL": (self.postgres(cfg).running(), f"{cfg.host}:{cfg.pg_port}"),
               "Redis": (self.redis(cfg).running(), f"{cfg.host}:{cfg.redis_port}"),
               "MLflow server": (self.mlflow(cfg).running(), self.mlflow(cfg).url)}
        lines = {k: f"{'up' if up else 'down'} {addr}" for k, (up, addr) in out.items()}
        ws = self.workers_on_disk()
        lines["workers"] = f"{sum(w.running() for w in ws)} of {len(ws)} running on this machine"
        return lines
