"""Faults with real processes on real sqlite stores: concurrent first use of a fresh Dagster home and MLflow
store, kill -9 mid-materialisation and the repair on the next start, SIGTERM / SIGINT / kill -9 of
``mobipi run`` (no process left behind, no run left STARTED, no traceback)."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import dagster as dg
import pytest

ROOT = Path(__file__).resolve().parents[1]
MOBIPI = str(Path(sys.executable).with_name("mobipi"))
SCENE_FILES = {"spec.json", "scene.xml", "topdown.png", "views", "manifest.json"}


def _env(tmp_path):
    return dict(os.environ, DAGSTER_HOME=str(tmp_path / "home"), MOBIPI_DATA_LAKE=str(tmp_path / "lake"),
                MOBIPI_PROFILE="smoke", MOBIPI_JOBS="2")


def _runs(home):
    with dg.DagsterInstance.from_config(str(home)) as instance:
        return {r.run_id: r for r in instance.get_runs()}


def _descendants(pid):
    """Every process below ``pid`` (from /proc)."""
    children = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        ppid = int(text[text.rindex(")") + 2:].split()[1])
        children.setdefault(ppid, []).append(int(stat.parent.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _processes_with_env(key: str, value: str) -> list[int]:
    """Live processes whose environment has ``key=value``: every process a command started, re-parented or not
    (a worker that outlived its parent is no one's descendant any more, but it keeps the environment)."""
    want = f"{key}={value}".encode()
    out = []
    for env in Path("/proc").glob("[0-9]*/environ"):
        try:
            if want in env.read_bytes().split(b"\0") and _alive(int(env.parent.name)):
                out.append(int(env.parent.name))
        except (OSError, ValueError):
            continue
    return out


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _process_state(pid) -> str:
    """pid, state, kernel wait channel of each thread, command line: what a process that did not stop was doing."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        chans = sorted({(t / "wchan").read_text() for t in Path(f"/proc/{pid}/task").iterdir()})
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()[:160]
    except OSError:
        return f"{pid}: gone"
    return f"{pid} {state} {chans} {cmd}"


def _wait_for_temp_folder(proc, lake, timeout=240):
    """Until a writer's temp folder exists (the step is mid-write) and, for the main job, its workers run."""
    tmp = lake / "smoke" / ".tmp"
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        assert proc.poll() is None, proc.communicate()
        if tmp.is_dir() and any(tmp.iterdir()):
            return
        time.sleep(0.05)
    raise AssertionError(f"no temp folder under {tmp} after {timeout} s")


def test_four_concurrent_materialisations_on_a_fresh_home(tmp_path):
    env = _env(tmp_path)
    parts = ["train-0", "train-0", "train-1", "test-0"]
    procs = [subprocess.Popen([MOBIPI, "materialize", "kitchen_scenes", "--partition", p], cwd=ROOT, env=env,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for p in parts]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
        assert "Traceback" not in err and "Warning" not in err, err[-3000:]  # no library warnings either
    runs = _runs(tmp_path / "home")
    assert len(runs) == 4 and all(r.status == dg.DagsterRunStatus.SUCCESS for r in runs.values())
    for db in ("history/runs.db", "history/runs/index.db", "schedules/schedules.db"):
        con = sqlite3.connect(tmp_path / "home" / db)
        assert len(con.execute("SELECT * FROM alembic_version").fetchall()) == 1, db
        con.close()
    for p in set(parts):
        assert {f.name for f in (tmp_path / "lake" / "smoke" / "kitchen_scenes" / p).iterdir()} >= SCENE_FILES
    assert not any((tmp_path / "lake" / "smoke" / ".tmp").iterdir())
    # kitchens log nothing to MLflow: no store was made for them (the kill -9 test below: one that exists is
    # still repaired by the next materialisation)
    store = tmp_path / "lake" / "mlflow" / "mlflow.db"
    assert not store.exists()
    # a later command on the same home works (the home of the broken race failed every later command)
    done = subprocess.run([MOBIPI, "home"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "'SUCCESS': 4" in done.stdout, done.stderr[-2000:]
    assert store.is_file()  # `mobipi home` readies both stores


WRITER = """
import sys
from mobipi_pipeline.resources import MlflowTracking
t = MlflowTracking(data_lake_root=sys.argv[1])
with t.start_run("concurrency", run_name="writer " + sys.argv[2]):
    import mlflow
    mlflow.log_metric("x", float(sys.argv[2]))
    if sys.argv[3] == "hang":
        print("started", flush=True)
        import time
        time.sleep(600)
"""


def test_four_concurrent_writers_on_a_fresh_mlflow_store(tmp_path):
    procs = [subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path / "lake"), str(i), "end"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(4)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err[-3000:]
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'lake' / 'mlflow' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("mobipi/concurrency")
    runs = client.search_runs([exp.experiment_id])
    assert len(runs) == 4 and {r.info.status for r in runs} == {"FINISHED"}
    assert sorted(r.data.metrics["x"] for r in runs) == [0.0, 1.0, 2.0, 3.0]


def test_kill9_mid_materialisation_is_repaired_on_the_next_start(tmp_path):
    env = _env(tmp_path)
    lake, home = tmp_path / "lake", tmp_path / "home"
    # an MLflow run whose process dies
    hang = subprocess.Popen([sys.executable, "-c", WRITER, str(lake), "7", "hang"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert hang.stdout.readline().strip() == "started", hang.stderr.read()[-2000:]
    hang.kill()
    hang.wait()
    from mlflow.tracking import MlflowClient

    client = MlflowClient(tracking_uri=f"sqlite:///{lake / 'mlflow' / 'mlflow.db'}")
    exp = client.get_experiment_by_name("mobipi/concurrency")
    assert [r.info.status for r in client.search_runs([exp.experiment_id])] == ["RUNNING"]  # what kill -9 leaves
    # a materialisation killed while it writes its temp folder
    proc = subprocess.Popen([MOBIPI, "materialize", "kitchen_scenes", "--partition", "test-1"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _wait_for_temp_folder(proc, lake)
    proc.kill()
    proc.communicate()
    runs = _runs(home)
    assert [r.status for r in runs.values()] == [dg.DagsterRunStatus.STARTED]  # what kill -9 leaves
    assert len(list((lake / "smoke" / ".tmp").iterdir())) == 1

    rerun = subprocess.run([MOBIPI, "materialize", "kitchen_scenes", "--partition", "test-1"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "repaired stale state: 1 Dagster run(s) of dead processes marked failed, 1 orphan temp folder(s) " \
           "removed" in rerun.stdout
    after = _runs(home)
    assert sorted(r.status.value for r in after.values()) == ["FAILURE", "SUCCESS"]
    assert after[next(iter(runs))].status == dg.DagsterRunStatus.FAILURE
    assert not any((lake / "smoke" / ".tmp").iterdir())
    out = lake / "smoke" / "kitchen_scenes" / "test-1"
    assert {f.name for f in out.iterdir()} >= SCENE_FILES and len(list((out / "views").glob("*.png"))) == 5
    assert [r.info.status for r in client.search_runs([exp.experiment_id])] == ["FAILED"]


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT", "SIGKILL"])
def test_signals_stop_mobipi_run_and_every_worker(tmp_path, how):
    env = _env(tmp_path)
    lake, home = tmp_path / "lake", tmp_path / "home"
    # as a terminal's foreground job: SIGINT at its default (a shell's background job, e.g. a CI script run with
    # `&`, ignores it, and the child would inherit that and ignore the Ctrl-C this test sends)
    proc = subprocess.Popen([MOBIPI, "run"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for_temp_folder(proc, lake)
    family = _descendants(proc.pid)
    assert len(family) >= 2  # the pool's workers (and what Dagster starts below them)
    lake_env = ("MOBIPI_DATA_LAKE", env["MOBIPI_DATA_LAKE"])
    seen = set(_processes_with_env(*lake_env))  # (the check below finds the run and its workers by it)
    assert proc.pid in seen and seen & set(family)
    if how == "SIGINT":  # Ctrl-C: the terminal signals the whole process group
        os.killpg(proc.pid, signal.SIGINT)
    else:
        proc.send_signal(getattr(signal, how))
    t0 = time.monotonic()
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # say what each process was doing, then clean up
        report = "\n".join(_process_state(p) for p in [proc.pid, *_descendants(proc.pid), *family])
        for p in {proc.pid, *family}:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        proc.communicate(timeout=30)
        pytest.fail(f"mobipi run did not stop within 60 s of {how}:\n{report}")
    assert time.monotonic() - t0 < 45
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in family) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [p for p in family if _alive(p)], "processes left behind"
    # and none that started after `family` was taken (a pool worker spawned as the signal came) lives on
    while _processes_with_env(*lake_env) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = _processes_with_env(*lake_env)
    assert not left, "processes left behind:\n" + "\n".join(_process_state(p) for p in left)
    if how == "SIGKILL":
        assert proc.returncode == -9
        repaired = subprocess.run([MOBIPI, "home"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
        assert repaired.returncode == 0 and "marked failed" in repaired.stdout, repaired.stderr[-2000:]
    else:
        assert proc.returncode == {"SIGTERM": 143, "SIGINT": 130}[how]
        assert err.strip().splitlines()[-1].startswith(f"mobipi: stopped by {how}")
        assert "Traceback" not in err and "Error" not in err and "Warning" not in err, err[-3000:]
    runs = _runs(home)
    assert runs and not [r for r in runs.values() if r.status == dg.DagsterRunStatus.STARTED]
    # no temp folder left: removed by the stopped run itself (SIGTERM, SIGINT), or by the repair above (kill -9)
    assert not any((lake / "smoke" / ".tmp").iterdir())


def test_sigterm_stops_mobipi_run_with_one_job_in_process(tmp_path):
    """``--jobs 1`` runs each step in this process, where Dagster holds SIGTERM while it executes the step: the
    run still ends as stopped by SIGTERM (143), not as a failed step, and its Dagster run is marked failed."""
    env = _env(tmp_path)
    lake, home = tmp_path / "lake", tmp_path / "home"
    proc = subprocess.Popen([MOBIPI, "run", "--jobs", "1"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    _wait_for_temp_folder(proc, lake)
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=30)
        pytest.fail("mobipi run --jobs 1 did not stop within 60 s of SIGTERM")
    assert proc.returncode == 143, err[-3000:]
    assert err.strip().splitlines()[-1].startswith("mobipi: stopped by SIGTERM"), err[-3000:]
    assert "Traceback" not in err and "DagsterExecutionInterruptedError" not in err, err[-3000:]
    runs = _runs(home)
    assert runs and not [r for r in runs.values() if r.status == dg.DagsterRunStatus.STARTED]
