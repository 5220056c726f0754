"""Storage that refuses a write, with real processes: a file size limit (``ulimit -f``) on a fresh Dagster
home, a full file system (a real tmpfs) under the data lake and under a fresh MLflow store. Each is one line
naming the place and why, and leaves nothing that breaks the next start."""

import errno
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from mobipi_pipeline.io.storage_errors import refused_write, storage_error_line

MOBIPI = str(Path(sys.executable).with_name("mobipi"))


def _env(tmp_path, **extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MOBIPI_", "DAGSTER_"))}
    env.update({"MUJOCO_GL": "egl", "MOBIPI_PROFILE": "smoke", "DAGSTER_HOME": str(tmp_path / "home"),
                "MOBIPI_DATA_LAKE": str(tmp_path / "lake"), **extra})
    return env


def _mobipi(args, env, limit_bytes=None):
    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([MOBIPI, *args], env=env, capture_output=True, text=True, timeout=600,
                          preexec_fn=limit if limit_bytes else None)


def test_what_refused_a_write_is_read_from_the_errno_or_sqlite_words():
    try:
        try:
            raise OSError(errno.ENOSPC, "No space left on device", "/data/x.bin")
        except OSError as e:
            raise RuntimeError("the step failed") from e
    except RuntimeError as wrapped:
        assert refused_write(wrapped) == "no space left on the device"
        assert storage_error_line(wrapped).startswith("writing /data/x.bin: a write was refused (no space left")
    import sqlite3

    assert refused_write(sqlite3.OperationalError("disk I/O error")) == "disk I/O error"
    assert refused_write(sqlite3.OperationalError("no such table: runs")) is None
    assert refused_write(OSError(errno.ENOENT, "No such file or directory")) is None


def test_a_file_size_limit_on_a_fresh_home_is_one_line_and_the_next_start_works(tmp_path):
    env = _env(tmp_path)
    r = _mobipi(["home"], env, limit_bytes=20 * 1024)  # as `ulimit -f 20`
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip()
    assert err.count("\n") == 0, err
    assert err.startswith(f"mobipi: error: Dagster home {tmp_path / 'home'}: a write was refused (")
    assert "file size limit (ulimit -f) 20.0 KiB" in err, err
    again = _mobipi(["home"], env)
    assert again.returncode == 0, again.stderr
    assert "runs {'STARTED': 0" in again.stdout


@pytest.fixture()
def small_tmpfs(tmp_path):
    """A real 40 KiB tmpfs (mounting needs root and CAP_SYS_ADMIN, as on the project's machines)."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=True)


def test_a_full_lake_names_the_partition_and_leaves_no_temp_folder(tmp_path, small_tmpfs):
    env = _env(tmp_path, MOBIPI_DATA_LAKE=str(small_tmpfs / "lake"),
               MOBIPI_MLFLOW_URI=f"sqlite:///{tmp_path / 'mlflow.db'}")
    r = _mobipi(["materialize", "kitchen_scenes", "--partition", "train-0"], env)
    assert r.returncode == 1, r.stderr
    err = r.stderr.strip()
    part = small_tmpfs / "lake" / "smoke" / "kitchen_scenes" / "train-0"
    assert err.count("\n") == 0, err
    assert f"data lake: writing {part}: a write was refused (no space left on the device; " in err, err
    assert "InputError" not in err
    tmp = small_tmpfs / "lake" / "smoke" / ".tmp"
    assert not part.exists() and (not tmp.exists() or not any(tmp.iterdir()))


def test_a_full_disk_under_a_fresh_mlflow_store_leaves_no_half_made_store(tmp_path, small_tmpfs):
    env = _env(tmp_path, MOBIPI_DATA_LAKE=str(small_tmpfs / "lake"))
    r = _mobipi(["home"], env)
    assert r.returncode == 2, r.stderr
    db = small_tmpfs / "lake" / "mlflow" / "mlflow.db"
    assert r.stderr.strip() == (f"mobipi: error: MLflow store {db}: a write was refused (database or disk is "
                                f"full; {r.stderr.split('full; ')[1].strip()}"), r.stderr
    assert not db.exists(), "the half-made store would fail every later start"
