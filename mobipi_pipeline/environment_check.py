"""The environment's configuration, checked before a command does any work: the folders named by
``MOBIPI_DATA_LAKE`` and ``DAGSTER_HOME`` (a folder that exists or can be made), the scheme of
``MOBIPI_MLFLOW_URI`` and the syntax of the Dagster home's ``dagster.yaml``. Each problem is an ``InputError``
naming the variable and what is wrong with it, instead of a traceback from the library that trips over it.
"""

from __future__ import annotations

import os
from pathlib import Path
from urllib.parse import urlparse

from mobipi_pipeline.errors import InputError

MLFLOW_SCHEMES = ("file", "sqlite", "http", "https", "postgresql", "mysql", "mssql")


def _folder(var: str) -> Path | None:
    value = os.environ.get(var)
    if not value:
        return None
    path = Path(value).expanduser()
    if path.exists() and not path.is_dir():
        raise InputError(f"{var}={value}: not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{var}={value}: the folder cannot be made ({e.strerror})") from None
    return path


def check_environment() -> None:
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
