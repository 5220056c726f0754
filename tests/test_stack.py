"""The distributed stack with its real servers (`mobipi stack up`): PostgreSQL, Redis, an MLflow server and two
Celery workers on loopback, started by the test. Steps sent through dagster-celery give the same artifacts as
the embedded default; a worker killed mid-step (its pool child, or the whole worker) hands its step to the
other; a client waiting on a worker stops on SIGTERM / Ctrl-C; concurrent runs on PostgreSQL all succeed; a
queue without workers and a broker that does not answer are one-line errors."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mobipi_pipeline.cluster.services import free_port, pid_alive, read_pid

MOBIPI = str(Path(sys.executable).with_name("mobipi"))
pytestmark = pytest.mark.slow


def _base_env(tmp: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MOBIPI_", "DAGSTER_"))}
    # two added scenes (test-2's and test-3's seeds), partitions of smoke's graph beside its four kitchens: the
    # signal tests stop runs of partitions no other test here materialises
    scenes = tmp / "scenes.json"
    if not scenes.exists():
        scenes.write_text(json.dumps({"sig-a": {"layout_seed": 22, "style_seed": 2002},
                                      "sig-b": {"layout_seed": 23, "style_seed": 2003}}))
    env.update(MUJOCO_GL="egl", OMP_NUM_THREADS="1", MOBIPI_PROFILE="smoke", MOBIPI_CACHE=str(tmp / "cache"),
               MOBIPI_SCENES_FILE=str(scenes))
    return env


def _stack_env(state: Path, tmp: Path) -> dict:
    out = subprocess.run([MOBIPI, "stack", "env", "--state", str(state)], env=_base_env(tmp), capture_output=True,
                         text=True, check=True).stdout
    env = _base_env(tmp)
    for line in out.splitlines():
        k, v = line[len("export "):].split("=", 1)
        env[k] = v.strip("'")
    return env


def _tree_hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from mobipi_pipeline.cluster.stack import Stack

    tmp = tmp_path_factory.mktemp("stack")
    state, lake = tmp / "state", tmp / "lake"
    lake.mkdir()
    ports = [free_port() for _ in range(3)]
    pids = []
    try:
        up = subprocess.run([MOBIPI, "stack", "up", "--state", str(state), "--workers", "2", "--lake", str(lake),
                             "--pg-port", str(ports[0]), "--redis-port", str(ports[1]),
                             "--mlflow-port", str(ports[2])], env=_base_env(tmp), capture_output=True, text=True,
                            timeout=600)
        assert up.returncode == 0, up.stdout + up.stderr
        pids = [read_pid(p) for p in (state / "workers").glob("worker-*.pid")]
        pids += [read_pid(state / "redis" / "redis.pid"), read_pid(state / "mlflow" / "mlflow.pid"),
                 read_pid(Stack(state).postgres_root / "data" / "postmaster.pid")]
        assert len(pids) == 5 and all(pids), pids
        yield {"state": state, "lake": lake, "tmp": tmp, "env": _stack_env(state, tmp)}
    finally:  # servers and workers go, whatever happened above
        down = subprocess.run([MOBIPI, "stack", "down", "--state", str(state), "--purge"], env=_base_env(tmp),
                              capture_output=True, text=True, timeout=300)
    assert down.returncode == 0, down.stderr
    time.sleep(0.5)
    assert not [p for p in pids if p and pid_alive(p)], "stack down left processes running"
    assert not Stack(state).postgres_root.exists() and not state.exists(), "--purge left the stack's data"


def _materialize(env: dict, partition: str, asset: str = "kitchen_scenes", **kw) -> subprocess.Popen:
    return subprocess.Popen([MOBIPI, "materialize", asset, "--partition", partition], env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def _runs(env: dict) -> list:
    """[run id, job, status, partition] of each run of the stack's instance (its home's PostgreSQL storage)."""
    import dagster as dg

    with dg.DagsterInstance.from_config(env["DAGSTER_HOME"]) as instance:
        return [[r.run_id, r.job_name, r.status.value, r.tags.get("dagster/partition")] for r in instance.get_runs()]


def test_concurrent_runs_on_postgres_through_two_workers_match_the_embedded_default(stack):
    env = stack["env"]
    parts = ["train-0", "train-1"]  # two runs at once, one for each worker
    procs = [_materialize(env, p) for p in parts]
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (out, err) in zip(procs, outs):
        assert p.returncode == 0, err
        assert "materialised" in out and not err.strip(), err  # the console: the project's line, no warnings
    runs = {r[3]: r for r in _runs(env) if r[1] == "materialize_kitchen_scenes"}
    assert all(runs[p][2] == "SUCCESS" for p in parts), runs
    workers = set()
    for log in (stack["state"] / "workers").glob("worker-*.log"):
        if "succeeded" in log.read_text():
            workers.add(log.name)
    assert len(workers) == 2, "both workers should have executed steps"

    # the embedded default (sqlite home, in-process) on another lake: the same bytes (one partition: the two
    # stack runs differ only in their key)
    emb = _base_env(stack["tmp"])
    emb.update(DAGSTER_HOME=str(stack["tmp"] / "embedded_home"), MOBIPI_DATA_LAKE=str(stack["tmp"] / "embedded_lake"))
    p = parts[1]
    r = subprocess.run([MOBIPI, "materialize", "kitchen_scenes", "--partition", p], env=emb,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    a = _tree_hashes(stack["tmp"] / "embedded_lake" / "smoke" / "kitchen_scenes" / p)
    b = _tree_hashes(stack["lake"] / "smoke" / "kitchen_scenes" / p)
    assert a and a == b


def _worker_receiving(logs: list[Path], proc: subprocess.Popen, timeout_s: float = 300) -> Path:
    """The log of the worker that receives the next step (``proc`` has just sent it)."""
    seen = {log: log.read_text().count("received") for log in logs}
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for log in logs:
            if log.read_text().count("received") > seen[log]:
                return log
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    raise AssertionError("no worker received the step")


def _step_processes(worker_pid: int) -> list[int]:
    """The step processes (``dagster api execute_step``) under a worker's pool child."""
    out = subprocess.run(["pgrep", "-f", "dagster api execute_step"], capture_output=True, text=True).stdout.split()
    pgid = os.getpgid(worker_pid)
    return [int(p) for p in out if pid_alive(int(p)) and os.getpgid(int(p)) == pgid]


def _wait_step_process(worker_pid: int, timeout_s: float = 120) -> None:
    deadline = time.monotonic() + timeout_s
    while not _step_processes(worker_pid):
        assert time.monotonic() < deadline, "the step process never started on the worker"
        time.sleep(0.2)
    time.sleep(1.0)  # (inside the step)


def _assert_no_temp_folders(lake: Path) -> None:
    tmp = lake / "smoke" / ".tmp"
    assert not tmp.exists() or not any(tmp.iterdir()), "a temp folder was left behind"


def test_worker_killed_mid_step_hands_the_step_to_the_other_worker(stack):
    env, logs = stack["env"], sorted((stack["state"] / "workers").glob("worker-*.log"))
    proc = _materialize(env, "test-0")
    victim = _worker_receiving(logs, proc)
    main = read_pid(victim.with_suffix(".pid"))
    time.sleep(2.0)  # inside the step (it takes ~15 s)
    children = subprocess.run(["pgrep", "-P", str(main)], capture_output=True, text=True).stdout.split()
    assert len(children) == 1, children
    os.kill(int(children[0]), signal.SIGKILL)
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 0, err
    run = next(r for r in _runs(env) if r[3] == "test-0")
    assert run[2] == "SUCCESS"
    assert "WorkerLostError" in victim.read_text()
    part = stack["lake"] / "smoke" / "kitchen_scenes" / "test-0"
    assert (part / "manifest.json").is_file() and (part / "scene.xml").is_file()
    _assert_no_temp_folders(stack["lake"])


def test_a_whole_worker_killed_mid_step_hands_the_step_to_the_other_worker(stack):
    """kill -9 of a worker's whole process group (main process, pool child, step): nothing is left to hand the
    message back, so it waits in Redis' unacked set until the visibility timeout (30 s; the live step's
    heartbeat keeps it from expiring earlier), when the other worker's sweep requeues it and runs the step."""
    from mobipi_pipeline.cluster.queues import RESTORE_SWEEP_S, VISIBILITY_S

    env, logs = stack["env"], sorted((stack["state"] / "workers").glob("worker-*.log"))
    proc = _materialize(env, "test-1")
    victim = _worker_receiving(logs, proc)
    (other,) = [log for log in logs if log != victim]
    before = other.read_text().count("received")
    main = read_pid(victim.with_suffix(".pid"))
    _wait_step_process(main)
    os.killpg(os.getpgid(main), signal.SIGKILL)
    killed = time.monotonic()
    try:
        out, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err
        assert "kitchen_scenes test-1: materialised" in out
        run = next(r for r in _runs(env) if r[3] == "test-1")
        assert run[2] == "SUCCESS"
        taken_over = other.read_text().count("received") - before
        assert taken_over >= 1, "the other worker never received the step"
        assert time.monotonic() - killed > VISIBILITY_S - 5  # (not before the timeout: the heartbeat held it)
        assert time.monotonic() - killed < VISIBILITY_S + RESTORE_SWEEP_S + 240
        part = stack["lake"] / "smoke" / "kitchen_scenes" / "test-1"
        assert (part / "manifest.json").is_file() and (part / "scene.xml").is_file()
        _assert_no_temp_folders(stack["lake"])
    finally:  # the killed worker back, for the tests after this one
        up = subprocess.run([MOBIPI, "stack", "up", "--workers-only", "--state", str(stack["state"])],
                            env=_base_env(stack["tmp"]), capture_output=True, text=True, timeout=300)
        assert up.returncode == 0, up.stderr
    assert sum(pid_alive(read_pid(log.with_suffix(".pid"))) for log in logs) == 2


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)], ids=["SIGTERM", "SIGINT"])
def test_the_client_waiting_on_a_worker_stops_on_a_signal(stack, sig, code):
    """SIGTERM / Ctrl-C while a worker runs the step: the client revokes its tasks and exits within 20 s with
    the signal's code (3 s of them its grace, 5.5-6.3 s alone; 10.3 s once in a full suite beside the LeRobot
    tests), not after the step; the run ends failed (not STARTED) and the worker ends the step process."""
    env, logs = stack["env"], sorted((stack["state"] / "workers").glob("worker-*.log"))
    part = "sig-a" if sig == signal.SIGTERM else "sig-b"
    proc = _materialize(env, part)
    victim = _worker_receiving(logs, proc)
    main = read_pid(victim.with_suffix(".pid"))
    _wait_step_process(main)
    proc.send_signal(sig)
    sent = time.monotonic()
    out, err = proc.communicate(timeout=60)
    took = time.monotonic() - sent
    assert proc.returncode == code, err
    assert took < 20.0, f"the client took {took:.1f} s to stop"
    assert f"stopped by {sig.name}" in err and err.strip().count("\n") == 0, err
    run = next(r for r in _runs(env) if r[3] == part)
    assert run[2] == "FAILURE", run
    deadline = time.monotonic() + 30
    while _step_processes(main) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert not _step_processes(main), "the worker left the stopped run's step running"


def test_the_heartbeat_keeps_a_delivered_message_fresh_in_redis(stack):
    """Against the stack's Redis through kombu's own transport (the layout the heartbeat relies on): a
    delivered, unacknowledged message is found by its task id and its time renewed; once acknowledged the
    heartbeat has nothing left to renew."""
    import redis
    from kombu import Connection, Exchange, Queue

    from mobipi_pipeline.cluster.heartbeat import Heartbeat, find_delivery_tag
    from mobipi_pipeline.cluster.queues import CELERY_SETTINGS, UNACKED_INDEX_KEY, VISIBILITY_S

    url = stack["env"]["MOBIPI_CELERY_BROKER"]
    queue = Queue("heartbeat-check", Exchange("heartbeat-check", type="direct"), routing_key="heartbeat-check")
    with Connection(url, transport_options=CELERY_SETTINGS["broker_transport_options"]) as conn:
        conn.Producer().publish({"x": 1}, exchange=queue.exchange, routing_key="heartbeat-check",
                                declare=[queue], headers={"id": "task-hb-1"})
        message = conn.SimpleQueue(queue).get(timeout=10)
        client = redis.Redis.from_url(url)
        tag = find_delivery_tag(client, "task-hb-1")
        assert tag == message.delivery_tag
        # last seen half a visibility timeout ago: older than any beat, not yet expired (an expired one is the live
        # workers' to restore, and one of their sweeps could take it before the first beat: a loaded run's failure)
        old = time.time() - VISIBILITY_S / 2
        client.zadd(UNACKED_INDEX_KEY, {tag: old})
        with Heartbeat(url, "task-hb-1", every_s=0.2) as hb:
            deadline = time.monotonic() + 10
            while hb.beats < 2 and time.monotonic() < deadline:
                time.sleep(0.1)
        assert hb.beats >= 2 and client.zscore(UNACKED_INDEX_KEY, tag) > old + 5
        message.ack()
        assert client.zscore(UNACKED_INDEX_KEY, tag) is None
        with Heartbeat(url, "task-hb-1", every_s=0.2) as hb:
            time.sleep(0.5)
        assert hb.beats == 0 and client.zscore(UNACKED_INDEX_KEY, tag) is None
        client.close()


def _seed_records(root: Path) -> None:
    """The same stored evaluation records, sweep fit and occupancy in a lake, as the benchmark leaves them."""
    import json

    import numpy as np

    from mobipi_pipeline.io.data_lake import DataLake
    from mobipi_pipeline.scans.occupancy import OccupancyGrid
    from test_report_and_main_job import _records

    lake = DataLake(root / "smoke")
    rates = {"mobipi": 0.6, "policy_default": 0.8, "nav_to_object": 0.3, "random_valid": 0.1}
    for k, scene in enumerate(("test-0", "test-1")):
        with lake.writing("evaluation_runs", f"{scene}|close_door") as tmp:
            _records("close_door", scene, rates, rng=np.random.default_rng(k)).to_parquet(tmp / "records.parquet")
            (tmp / "summary.json").write_text(json.dumps({"visual_feasibility": 0.2}))
        occ = OccupancyGrid(np.zeros((80, 100), bool), np.zeros(2), 0.05, np.array([0, 0, 5.0, 4.0]),
                            np.zeros((80, 100), bool))
        with lake.writing("occupancy_maps", scene) as tmp:
            occ.to_npz(tmp / "occupancy.npz")
    with lake.writing("manipulation_performance", "close_door") as tmp:
        (tmp / "summary.json").write_text(json.dumps({"fit": {"phi": 0.12, "gamma": 3.0, "c0": 0.8}}))


def test_the_report_through_a_worker_matches_the_embedded_default(stack):
    """benchmark_report over the same stored records: built by a worker (MLflow server, PostgreSQL instance) and
    in-process (sqlite), the same report, table and page."""
    emb = _base_env(stack["tmp"])
    emb.update(DAGSTER_HOME=str(stack["tmp"] / "embedded_home"), MOBIPI_DATA_LAKE=str(stack["tmp"] / "report_lake"))
    _seed_records(stack["lake"])
    _seed_records(stack["tmp"] / "report_lake")
    for env in (stack["env"], emb):
        r = subprocess.run([MOBIPI, "materialize", "benchmark_report"], env=env, capture_output=True, text=True,
                           timeout=600)
        assert r.returncode == 0 and "benchmark_report: materialised" in r.stdout, r.stderr
    run = next(r for r in _runs(stack["env"]) if r[1] == "materialize_benchmark_report")
    assert run[2] == "SUCCESS"
    assert any("benchmark_report" in log.read_text() for log in (stack["state"] / "workers").glob("worker-*.log"))
    a = stack["lake"] / "smoke" / "benchmark_report"
    b = stack["tmp"] / "report_lake" / "smoke" / "benchmark_report"
    for name in ("report.md", "success_table.csv", "report.html"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert "| close_door |" in (a / "report.md").read_text()


def test_mlflow_server_keeps_runs_in_postgres(stack):
    import psycopg2

    from mobipi_pipeline.cluster.stack import Stack
    from mobipi_pipeline.resources import MlflowTracking

    st = Stack(stack["state"])
    cfg = st.load()
    tracking = MlflowTracking(tracking_uri=stack["env"]["MOBIPI_MLFLOW_URI"], data_lake_root=str(stack["lake"]))
    with tracking.start_run("stack-check", "one") as run:
        import mlflow

        mlflow.log_metric("x", 1.5)
    con = psycopg2.connect(st.postgres(cfg).dsn("mlflow"))
    try:
        with con.cursor() as cur:
            cur.execute("SELECT value FROM metrics WHERE run_uuid = %s AND key = 'x'", (run.info.run_id,))
            assert cur.fetchone() == (1.5,)
    finally:
        con.close()


def test_a_queue_without_workers_is_a_one_line_error(stack):
    env = {**stack["env"], "MOBIPI_GPU_QUEUE": "1"}  # GPU steps to the gpu queue: this stack has no GPU worker
    proc = _materialize(env, "close_door", asset="dino_feature_banks")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "no Celery worker listens on queue gpu-smoke" in err, err


def test_a_broker_that_does_not_answer_is_a_one_line_error(tmp_path):
    env = _base_env(tmp_path)
    env.update(MOBIPI_EXECUTOR="celery", MOBIPI_CELERY_BROKER=f"redis://127.0.0.1:{free_port()}/0",
               DAGSTER_HOME=str(tmp_path / "home"), MOBIPI_DATA_LAKE=str(tmp_path / "lake"))
    proc = _materialize(env, "train-0")
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "the Celery broker redis://127.0.0.1:" in err and "does not answer" in err, err


def test_a_start_that_fails_stops_what_it_started(tmp_path):
    """The MLflow server's port is taken: `stack up` fails in one line, after it had started PostgreSQL and
    Redis, and stops both again (under load its MLflow wait once timed out and left all three running)."""
    import socket

    from mobipi_pipeline.cluster.services import port_open
    from mobipi_pipeline.cluster.stack import Stack

    state, lake = tmp_path / "state", tmp_path / "lake"
    lake.mkdir()
    pg_port, redis_port = free_port(), free_port()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        try:
            up = subprocess.run([MOBIPI, "stack", "up", "--state", str(state), "--workers", "1", "--lake", str(lake),
                                 "--pg-port", str(pg_port), "--redis-port", str(redis_port),
                                 "--mlflow-port", str(taken.getsockname()[1])], env=_base_env(tmp_path),
                                capture_output=True, text=True, timeout=300)
            assert up.returncode == 2, up.stdout + up.stderr
            err = up.stderr.strip()
            assert err.count("\n") == 0 and "is taken by another program" in err, err
            assert err.endswith("(stopped what this start had started: PostgreSQL, Redis)"), err
            assert not port_open("127.0.0.1", pg_port) and not port_open("127.0.0.1", redis_port)
            assert read_pid(state / "redis" / "redis.pid") is None
            assert read_pid(Stack(state).postgres_root / "data" / "postmaster.pid") is None
        finally:
            subprocess.run([MOBIPI, "stack", "down", "--state", str(state), "--purge"], env=_base_env(tmp_path),
                           capture_output=True, text=True, timeout=300)
