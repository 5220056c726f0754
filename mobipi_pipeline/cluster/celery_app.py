"""The Celery app the workers run (``celery -A mobipi_pipeline.cluster.celery_app worker``), on the broker and
result store that ``$MOBIPI_CELERY_BROKER`` / ``$MOBIPI_CELERY_BACKEND`` name.

Its one task takes dagster-celery's ``execute_plan`` messages and runs the step in a fresh process through
Dagster's own step entry point (``dagster api execute_step``, as Dagster's multiprocess executor does), returning
the step's events. A fresh process, not Celery's pool child: steps run process pools of their own (demos,
rollouts), which Python refuses to a daemonic pool child, and a step's memory and threads end with it. The step
process dies with the pool child (PR_SET_PDEATHSIG), so a worker killed mid-step leaves no orphan, and the step's
message, acknowledged late, goes back to the queue for another worker: at once where the pool child alone died,
within the visibility timeout where the whole worker did (the step's heartbeat, ``heartbeat.py``, keeps a live
step's message from passing for abandoned). A message that comes back after its run has ended runs nothing.

Each queue is declared with the routing key dagster-celery publishes to (``<queue>.execute_plan``)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

from dagster_celery.config import TASK_EXECUTE_PLAN_NAME
from dagster_celery.make_app import make_app
from kombu import Exchange, Queue

from mobipi_pipeline.cluster.heartbeat import Heartbeat
from mobipi_pipeline.cluster.queues import CELERY_SETTINGS, routing_key

_broker = os.environ.get("MOBIPI_CELERY_BROKER")
if not _broker:
    raise SystemExit("mobipi worker: MOBIPI_CELERY_BROKER is not set (start workers with `mobipi stack up`)")
_lake = os.environ.get("MOBIPI_DATA_LAKE", "")
if not _lake or not os.path.isdir(_lake) or not os.access(_lake, os.W_OK):
    raise SystemExit(f"mobipi worker: data lake {_lake or '(MOBIPI_DATA_LAKE unset)'} is not a writable folder on "
                     "this machine: mount the stack's shared lake there")
app = make_app({"broker": _broker, "backend": os.environ.get("MOBIPI_CELERY_BACKEND", _broker)})
app.conf.update(CELERY_SETTINGS)
_queues = [q for q in os.environ.get("MOBIPI_CELERY_QUEUES", "").split(",") if q]
app.conf.task_queues = [Queue(q, Exchange(q, type="direct"), routing_key=routing_key(q)) for q in _queues]
EVENT_PREFIX = '{"__class__": "DagsterEvent"'


def _die_with_parent() -> None:
    import ctypes

    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


class StepProcessFailed(RuntimeError):
    pass


@app.task(bind=True, name=TASK_EXECUTE_PLAN_NAME)
def execute_plan(self, execute_step_args_packed, executable_dict):
    from dagster._grpc.types import ExecuteStepArgs
    from dagster._serdes import unpack_value

    args = unpack_value(execute_step_args_packed, as_type=ExecuteStepArgs)
    steps = ", ".join(args.step_keys_to_execute or [])
    watch = _RunWatch(args)
    if watch.over():  # (a message handed back after its run was stopped or finished elsewhere)
        print(f"mobipi worker: step {steps} skipped: its run {args.run_id[:8]} has ended", flush=True)
        return []
    env = dict(os.environ)
    for item in args.get_command_env():
        env[item["name"]] = item["value"]
    # this machine's interpreter (the run's may live elsewhere on another machine); output to files, read at the end
    import tempfile

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err, Heartbeat(_broker, self.request.id):
        proc = subprocess.Popen([sys.executable, "-m", "dagster", "api", "execute_step"], env=env,
                                stdin=subprocess.DEVNULL, stdout=out, stderr=err, text=True,
                                preexec_fn=_die_with_parent)
        stopped = _wait_or_stop(proc, watch)
        out.seek(0)
        err.seek(0)
        events = [ln.rstrip("\n") for ln in out if ln.startswith(EVENT_PREFIX)]
        err_tail = ([ln for ln in err.read().splitlines() if ln.strip()] or ["(no output)"])[-1]
    if stopped:
        raise StepProcessFailed(f"step {steps} stopped on "
                                f"{self.request.hostname}: its run ended")
    if proc.returncode != 0 and not events:
        raise StepProcessFailed(f"step process of {steps} exited "
                                f"{proc.returncode} on {self.request.hostname}: {err_tail[:300]}")
    return events


class _RunWatch:
    """Whether a step's Dagster run has ended, or its owner (the process that launched it, on this host) is
    gone; False while the instance cannot say (unreachable for a moment: the step goes on)."""

    def __init__(self, args):
        self.args, self._instance = args, None

    def over(self) -> bool:
        from dagster import DagsterInstance

        from mobipi_pipeline.process_control import OWNER_TAG, owner_alive

        try:
            self._instance = self._instance or DagsterInstance.from_ref(self.args.instance_ref)
            run = self._instance.get_run_by_id(self.args.run_id)
        except Exception:
            return False
        return run is None or run.is_finished or not owner_alive(run.tags.get(OWNER_TAG, ""))


def _wait_or_stop(proc, watch: _RunWatch, poll_s: float = 2.0) -> bool:
    """Wait for the step process; end it (SIGTERM, then SIGKILL) once its run is over: the run was stopped,
    and dagster-celery's revoke does not reach a step already running. True if ended."""
    while True:
        try:
            proc.wait(poll_s)
            return False
        except subprocess.TimeoutExpired:
            pass
        if watch.over():
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            return True
