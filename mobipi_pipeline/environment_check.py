"""The environment's configuration, checked before a command does any work: the folders named by
``MOBIPI_DATA_LAKE`` and ``DAGSTER_HOME`` (a folder that exists or can be made; none is made here), the scheme of
``MOBIPI_MLFLOW_URI`` and the syntax of the Dagster home's ``dagster.yaml``; with ``servers``, that the MLflow
server and the PostgreSQL of Dagster's storage answer (a TCP connect, then MLflow's ``/health``: nothing
listening fails within a few seconds, a server that accepts but is busy is given 90 s; MLflow's client retries a
dead server for minutes, Dagster's PostgreSQL storage for 20 s). Each problem is an ``InputError`` naming the
variable or file and what is wrong with it, instead of a traceback from the library that trips over it.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from urllib.parse import urlparse

from mobipi_pipeline.errors import InputError

MLFLOW_SCHEMES = ("file", "sqlite", "http", "https", "postgresql", "mysql", "mssql")
_ANSWERED: set[str] = set()  # MLflow servers that answered in this process (the command's check, then first use)


def _folder(var: str) -> Path | None:
    value = os.environ.get(var)
    if not value:
        return None
    path = Path(value).expanduser()
    if path.exists():
        if not path.is_dir():
            raise InputError(f"{var}={value}: not a folder")
        return path
    # not there yet: it must be possible to make it where it would go (checked with a probe folder that is
    # removed at once, so a command refused later for another reason leaves nothing behind)
    ancestor = path.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{var}={value}: {ancestor} is not a folder")
    probe = ancestor / f".mobipi-probe-{os.getpid()}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as e:
        raise InputError(f"{var}={value}: the folder cannot be made in {ancestor} ({e.strerror})") from None
    return path


def _connect_error(host: str, port: int, timeout_s: float) -> str | None:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except OSError as e:
        return e.strerror or type(e).__name__


def require_mlflow_server(uri: str, timeout_s: float = 5.0, busy_s: float = 90.0) -> None:
    """For an http(s) tracking URI: an ``InputError`` unless an MLflow server answers its ``/health`` there.

    Nothing listening fails within ``timeout_s``; a port that accepts is given ``busy_s`` to answer, since a
    server busy with other runs' logging on a loaded machine is there and will answer."""
    import urllib.request

    u = urlparse(uri)
    if u.scheme not in ("http", "https") or uri in _ANSWERED:
        return
    port = u.port or (443 if u.scheme == "https" else 80)
    hint = "start the stack (`mobipi stack up`) or point MOBIPI_MLFLOW_URI at a running server"
    err = _connect_error(u.hostname or "localhost", port, timeout_s)
    if err is None:
        try:
            with urllib.request.urlopen(f"{uri.rstrip('/')}/health", timeout=busy_s) as r:
                if r.status == 200:
                    _ANSWERED.add(uri)
                    return
                err = f"HTTP {r.status} from /health"
        except TimeoutError:
            err = f"no answer from /health within {busy_s:.0f} s"
        except Exception as e:  # (URLError, a server that is not MLflow's)
            err = f"{type(e).__name__} from /health"
    raise InputError(f"MOBIPI_MLFLOW_URI={uri}: no MLflow server answers at {u.hostname}:{port} ({err}); {hint}")


def _postgres_address(config: dict) -> tuple[str, int] | None:
    pg = ((config or {}).get("storage") or {}).get("postgres") or {}
    url = pg.get("postgres_url") if isinstance(pg, dict) else None
    if isinstance(url, str):
        u = urlparse(url)
        return u.hostname or "localhost", u.port or 5432
    db = pg.get("postgres_db") if isinstance(pg, dict) else None
    if isinstance(db, dict) and isinstance(db.get("hostname"), str):
        port = db.get("port", 5432)
        return db["hostname"], int(port) if isinstance(port, (int, str)) and str(port).isdigit() else 5432
    return None


def check_environment(servers: bool = False) -> None:
    _folder("MOBIPI_DATA_LAKE")
    home = _folder("DAGSTER_HOME")
    uri = os.environ.get("MOBIPI_MLFLOW_URI")
    if uri:
        scheme = urlparse(uri).scheme
        if scheme and scheme.split("+")[0] not in MLFLOW_SCHEMES:  # (no scheme: a local path; postgresql+driver)
            raise InputError(f"MOBIPI_MLFLOW_URI={uri}: unsupported scheme {scheme!r}; valid: "
                             + ", ".join(MLFLOW_SCHEMES))
    if home is not None and (home / "dagster.yaml").is_file():
        import yaml

        text = (home / "dagster.yaml").read_text()
        try:
            config = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark is not None else ""
            raise InputError(f"{home / 'dagster.yaml'}: not valid YAML{where}") from None
        if config is not None and not isinstance(config, dict):
            raise InputError(f"{home / 'dagster.yaml'}: expected a mapping of settings, got {type(config).__name__}")
        address = _postgres_address(config) if servers else None
        if address is not None and (err := _connect_error(*address, timeout_s=5.0)) is not None:
            raise InputError(f"{home / 'dagster.yaml'}: PostgreSQL at {address[0]}:{address[1]} (Dagster's storage) "
                             f"does not answer ({err}); start the stack with `mobipi stack up`")
    if servers and uri:
        require_mlflow_server(uri)
