"""The servers of a scaled-out pipeline, as local processes: PostgreSQL (Debian's), Redis (Debian's
``redis-server``), an MLflow tracking server and Celery workers. Each one is started detached (its own session,
so it outlives the command that started it), writes its log under the stack's state folder, and is found again
by its pid file; ``stop`` ends it and waits. Nothing here imports Dagster or MLflow: the servers are commands."""

from __future__ import annotations

import glob
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from mobipi_pipeline.errors import InputError


class ServiceError(RuntimeError):
    """A server did not start or answer; the message names it, its address and its log."""


def port_open(host: str, port: int, timeout: float = 0.5) -> bool:
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_port(name: str, host: str, port: int, timeout_s: float, log: Path | None = None, proc=None) -> None:
    """Wait until ``host:port`` accepts connections; a ServiceError naming the server (and its log's last line)
    if it does not within ``timeout_s`` or its process ends first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if port_open(host, port):
            return
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.2)
    tail = ""
    if log is not None and log.is_file():
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
        tail = f"; its log {log} ends: {lines[-1][:200]}" if lines else f"; its log {log} is empty"
    raise ServiceError(f"{name} did not answer on {host}:{port} within {timeout_s:.0f} s{tail}")


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a zombie child of ours counts as gone
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return True


def read_pid(pidfile: Path) -> int | None:
    try:
        pid = int(pidfile.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return pid if pid_alive(pid) else None


def stop_pid(pid: int, timeout_s: float = 20.0, sig: int = signal.SIGTERM) -> None:
    """``sig`` to the process group ``pid`` leads (or to ``pid`` alone), then SIGKILL after ``timeout_s``."""
    for s in (sig, signal.SIGKILL):
        try:
            os.killpg(pid, s)
        except (ProcessLookupError, PermissionError):
            try:
                os.kill(pid, s)
            except ProcessLookupError:
                return
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not pid_alive(pid):
                return
            time.sleep(0.1)


def spawn(cmd: list[str], log: Path, pidfile: Path, env: dict | None = None, cwd: Path | None = None):
    """Start ``cmd`` detached (a session of its own, stdin closed, output to ``log``) and record its pid."""
    log.parent.mkdir(parents=True, exist_ok=True)
    with open(log, "ab") as out:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                env=env, cwd=cwd, start_new_session=True)
    pidfile.write_text(f"{proc.pid}\n")
    return proc


# ---------------------------------------------------------------------------------------------- PostgreSQL

def postgres_bin(name: str) -> str:
    """A PostgreSQL server program (``initdb``, ``pg_ctl``): on PATH, else Debian's versioned folder."""
    found = shutil.which(name) or next(iter(sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"), reverse=True)), None)
    if not found:
        raise InputError(f"PostgreSQL's {name} not found: install Debian's postgresql (scripts/setup.sh does)")
    return found


def _as_postgres_user(cmd: list[str]) -> list[str]:
    """PostgreSQL refuses to run as root: as root, run it as Debian's ``postgres`` user."""
    if os.geteuid() != 0:
        return cmd
    return ["runuser", "-u", "postgres", "--", *cmd]


def postgres_can_reach(path: Path) -> bool:
    """Whether the user PostgreSQL runs as can create and enter ``path`` (as root: Debian's ``postgres``, which
    cannot enter a 0700 home or pytest's temp folders)."""
    if os.geteuid() != 0:
        return True
    probe = path
    while not probe.exists():
        probe = probe.parent
    return subprocess.run(["runuser", "-u", "postgres", "--", "test", "-x", str(probe)]).returncode == 0


def _chown_postgres(path: Path) -> None:
    if os.geteuid() == 0:
        import pwd

        pw = pwd.getpwnam("postgres")
        os.chown(path, pw.pw_uid, pw.pw_gid)


class Postgres:
    """One PostgreSQL cluster in ``root`` (created on first start, password authentication), listening on
    ``host:port``, with one database per name in ``databases`` owned by ``user``."""

    label = "PostgreSQL"

    def __init__(self, root: Path, host: str, port: int, user: str, password: str, databases: tuple[str, ...]):
        self.root, self.host, self.port = Path(root), host, int(port)
        self.user, self.password, self.databases = user, password, databases
        self.data, self.log = self.root / "data", self.root / "postgres.log"

    def url(self, database: str) -> str:
        """SQLAlchemy's URL (Dagster, MLflow), with the driver named: SQLAlchemy 2.1 defaults to psycopg 3."""
        return f"postgresql+psycopg2://{self.user}:{self.password}@{self.host}:{self.port}/{database}"

    def dsn(self, database: str) -> str:
        return f"postgresql://{self.user}:{self.password}@{self.host}:{self.port}/{database}"

    def _init(self) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        _chown_postgres(self.root)
        pw = self.root / "pwfile"
        pw.write_text(self.password + "\n")
        pw.chmod(0o600)
        _chown_postgres(pw)
        tmp = self.root / "data.tmp"
        if tmp.exists():
            shutil.rmtree(tmp)
        out = subprocess.run(_as_postgres_user([postgres_bin("initdb"), "-D", str(tmp), "-U", self.user,
                                                f"--pwfile={pw}", "--auth=scram-sha-256", "-E", "UTF8",
                                                "--locale=C"]),
                             capture_output=True, text=True)
        pw.unlink()
        if out.returncode != 0:
            raise ServiceError(f"PostgreSQL initdb in {tmp} failed: {(out.stderr or out.stdout).strip()[-300:]}")
        with open(tmp / "pg_hba.conf", "a") as f:  # other machines of the stack: password-authenticated
            f.write("host all all 0.0.0.0/0 scram-sha-256\nhost all all ::/0 scram-sha-256\n")
        os.replace(tmp, self.data)

    def running(self) -> bool:
        return read_pid(self.data / "postmaster.pid") is not None and port_open(self.host, self.port)

    def start(self, timeout_s: float = 60.0) -> None:
        if not (self.data / "PG_VERSION").is_file():
            self._init()
        if not self.running():
            if port_open(self.host, self.port):
                raise ServiceError(f"PostgreSQL: {self.host}:{self.port} is taken by another program; "
                                   f"choose another port (--pg-port)")
            sock = self.root / "sock"
            sock.mkdir(exist_ok=True)
            _chown_postgres(sock)
            out = subprocess.run(_as_postgres_user([
                postgres_bin("pg_ctl"), "-D", str(self.data), "-l", str(self.log), "-w", "-t", str(int(timeout_s)),
                "-o", f"-c listen_addresses={self.host} -p {self.port} -k {sock} -c max_connections=200",
                "start"]), capture_output=True, text=True)
            if out.returncode != 0:
                raise ServiceError(f"PostgreSQL did not start on {self.host}:{self.port}: "
                                   f"{(out.stderr or out.stdout).strip()[-200:]} (log {self.log})")
        wait_port("PostgreSQL", self.host, self.port, timeout_s, self.log)
        self._create_databases()

    def _create_databases(self) -> None:
        import psycopg2

        con = psycopg2.connect(self.dsn("postgres"))
        con.autocommit = True
        try:
            with con.cursor() as cur:
                for db in self.databases:
                    cur.execute("SELECT 1 FROM pg_database WHERE datname = %s", (db,))
                    if cur.fetchone() is None:
                        cur.execute(f'CREATE DATABASE "{db}"')
        finally:
            con.close()

    def stop(self) -> None:
        if read_pid(self.data / "postmaster.pid") is None:
            return
        subprocess.run(_as_postgres_user([postgres_bin("pg_ctl"), "-D", str(self.data), "-m", "fast", "-w",
                                          "stop"]), capture_output=True, text=True)


class _Detached:
    """A process started by :func:`spawn`, found again by its pid file (``self.pidfile``); a server also answers
    on ``self.host:self.port``."""

    pidfile: Path

    def running(self) -> bool:
        port = getattr(self, "port", None)
        return read_pid(self.pidfile) is not None and (port is None or port_open(self.host, port))

    def stop(self, timeout_s: float = 20.0) -> None:
        pid = read_pid(self.pidfile)
        if pid is not None:
            stop_pid(pid, timeout_s)


# --------------------------------------------------------------------------------------------------- Redis

class Redis(_Detached):
    """A Redis server for Celery's broker and results, in-memory (no snapshots), password-protected."""

    label = "Redis"

    def __init__(self, root: Path, host: str, port: int, password: str):
        self.root, self.host, self.port, self.password = Path(root), host, int(port), password
        self.log, self.pidfile = self.root / "redis.log", self.root / "redis.pid"

    def url(self, db: int) -> str:
        return f"redis://:{self.password}@{self.host}:{self.port}/{db}"

    def start(self, timeout_s: float = 30.0) -> None:
        if self.running():
            return
        exe = shutil.which("redis-server")
        if not exe:
            raise InputError("redis-server not found: install Debian's redis-server (scripts/setup.sh does)")
        if port_open(self.host, self.port):
            raise ServiceError(f"Redis: {self.host}:{self.port} is taken by another program; "
                               f"choose another port (--redis-port)")
        self.root.mkdir(parents=True, exist_ok=True)
        conf = self.root / "redis.conf"  # the password stays off the command line
        conf.write_text(f"bind {self.host}\nport {self.port}\ndir {self.root}\nsave \"\"\nappendonly no\n"
                        f"requirepass {self.password}\nprotected-mode no\n")
        conf.chmod(0o600)
        proc = spawn([exe, str(conf)], self.log, self.pidfile)
        wait_port("Redis", self.host, self.port, timeout_s, self.log, proc)


# -------------------------------------------------------------------------------------------------- MLflow

class MlflowServer(_Detached):
    """``mlflow server`` on a PostgreSQL backend store; artifacts go to ``artifacts`` (a path every worker
    shares), which the server also serves."""

    label = "MLflow server"

    def __init__(self, root: Path, host: str, port: int, backend_uri: str, artifacts: Path):
        self.root, self.host, self.port = Path(root), host, int(port)
        self.backend_uri, self.artifacts = backend_uri, Path(artifacts)
        self.log, self.pidfile = self.root / "mlflow.log", self.root / "mlflow.pid"

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self, timeout_s: float = 120.0) -> None:
        if self.running():
            return
        if port_open(self.host, self.port):
            raise ServiceError(f"MLflow server: {self.host}:{self.port} is taken by another program; "
                               f"choose another port (--mlflow-port)")
        self.root.mkdir(parents=True, exist_ok=True)
        self.artifacts.mkdir(parents=True, exist_ok=True)
        exe = str(Path(sys.executable).with_name("mlflow"))
        env = {**os.environ, "MLFLOW_BACKEND_STORE_URI": self.backend_uri}  # off the command line: a password
        # MLflow's job runner (Huey consumers for its GenAI jobs, which the project has none of) stays off unless
        # asked for: 8 Python processes and ~45 s of CPU at every start, measured beside the suite's stack tests
        env.setdefault("MLFLOW_SERVER_ENABLE_JOB_EXECUTION", "false")
        proc = spawn([exe, "server", "--artifacts-destination", str(self.artifacts), "--host", self.host,
                      "--port", str(self.port), "--workers", "2"], self.log, self.pidfile, env=env)
        wait_port("MLflow server", self.host, self.port, timeout_s, self.log, proc)


# ------------------------------------------------------------------------------------------ Celery workers

class CeleryWorker(_Detached):
    """One Celery worker serving ``queues``: one task at a time, each in a fresh child process (a step's torch
    threads and memory end with it). Its environment names the broker, the Dagster home and the data lake."""

    def __init__(self, root: Path, name: str, queues: list[str], env: dict):
        self.root, self.name, self.queues, self.env = Path(root), name, list(queues), dict(env)
        self.label = f"worker {name}"
        self.log, self.pidfile = self.root / f"worker-{name}.log", self.root / f"worker-{name}.pid"

    def start(self) -> None:
        if self.running():
            return
        self.root.mkdir(parents=True, exist_ok=True)
        exe = str(Path(sys.executable).with_name("celery"))
        spawn([exe, "-A", "mobipi_pipeline.cluster.celery_app", "worker", "--loglevel", "INFO",
               "--hostname", f"{self.name}@%h", "-Q", ",".join(self.queues), "--concurrency", "1",
               "--max-tasks-per-child", "1", "--prefetch-multiplier", "1", "--without-gossip", "--without-mingle"],
              self.log, self.pidfile, env={**os.environ, **self.env})

