"""Owners of runs and temp folders, the sweep of what dead owners left, the alembic repair, concurrent
replacement of one partition folder, and the warnings a search must not print."""

import os
import sqlite3
import subprocess
import sys
import threading
import time
import warnings

import numpy as np
import pytest

from mobipi_pipeline.io.data_lake import replace_dir, temp_name, temp_owner
from mobipi_pipeline.process_control import owner, owner_alive, parse_owner
from mobipi_pipeline.resources.stale_state import sweep_temp_folders


def _dead_pid():
    p = subprocess.Popen(["sleep", "30"])
    who = owner(p.pid)
    p.kill()
    p.wait()
    return who


def test_owner_names_one_process_for_good():
    me = owner()
    host, pid, start = parse_owner(me)
    assert pid == os.getpid() and start > 0 and owner_alive(me)
    assert not owner_alive(_dead_pid())
    assert not owner_alive(f"{host}:{pid}:{start + 1}")  # a recycled pid: another start time
    assert owner_alive(f"other-host:{pid}:1")            # another host's process: nothing here can tell
    assert owner_alive("not an owner")


def test_an_ended_process_not_yet_reaped_is_no_owner():
    """A process that has exited but is not reaped yet (a zombie: an orphan waits for init, which here reaps it
    ~1 s later, more under load) runs nothing more: a run or temp folder it owned is stale. kill -9 of `mobipi run`
    left a run STARTED once (the sweep after it ran while its pool worker was such a zombie)."""
    p = subprocess.Popen(["sleep", "30"])
    who = owner(p.pid)
    assert owner_alive(who)
    p.kill()
    deadline = time.monotonic() + 10
    state = lambda: open(f"/proc/{p.pid}/stat").read().rsplit(")", 1)[1].split()[0]  # noqa: E731
    while state() != "Z" and time.monotonic() < deadline:  # (not waited for: it stays a zombie)
        time.sleep(0.01)
    assert state() == "Z"
    assert not owner_alive(who)
    p.wait()
    assert not owner_alive(who)


_ORPHAN_WORKER = """
import multiprocessing as mp, os, sys, time
from pathlib import Path

def late_worker(marker):
    parent = mp.parent_process().pid
    t0 = time.monotonic()
    while os.getppid() == parent and time.monotonic() - t0 < 30:  # its parent dies before it is set up
        time.sleep(0.02)
    from mobipi_pipeline.process_control import follow_parent
    follow_parent(poll_s=0.1)
    time.sleep(2)  # (where it would take the tasks already in its queue)
    Path(marker).write_text("ran as an orphan")

if __name__ == "__main__":
    child = mp.get_context("spawn").Process(target=late_worker, args=(sys.argv[1],))
    child.start()
    print(child.pid, flush=True)
    os._exit(0)
"""


def test_a_worker_whose_parent_died_while_it_started_exits(tmp_path):
    """A pool spawns its workers as tasks come: one still starting when its parent is killed (-9) must not
    take the parent's init for its own (its ppid is then the reaper's) and run on as an orphan."""
    script, marker = tmp_path / "spawner.py", tmp_path / "marker"
    script.write_text(_ORPHAN_WORKER)
    out = subprocess.run([sys.executable, str(script), str(marker)], capture_output=True, text=True, timeout=60,
                         cwd=tmp_path)
    pid = int(out.stdout.split()[0])
    from test_fault_tolerance import _alive

    deadline = time.monotonic() + 40
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _alive(pid), "the orphan worker still runs"
    assert not marker.exists(), marker.read_text()


def test_temp_sweep_removes_only_what_dead_owners_left(tmp_path):
    tmp = tmp_path / "smoke" / ".tmp"
    mine = tmp / temp_name()
    dead = tmp / (_dead_pid().replace(":", "+") + "+" + "0" * 32)
    legacy_new, legacy_old = tmp / ("a" * 32), tmp / ("b" * 32)
    for d in (mine, dead, legacy_new, legacy_old):
        (d / "sub").mkdir(parents=True)
    os.utime(legacy_old, (0, 0))  # older than the host's boot
    assert temp_owner(mine.name) == owner() and temp_owner(legacy_new.name) is None
    removed = sweep_temp_folders(tmp_path)
    assert sorted(removed) == sorted([dead, legacy_old])
    assert mine.is_dir() and legacy_new.is_dir()


def test_concurrent_replacements_of_one_folder_all_succeed(tmp_path):
    dest = tmp_path / "asset" / "p"
    errors = []

    def writer(i):
        try:
            for j in range(20):
                src = tmp_path / f"src-{i}-{j}"
                (src / "d").mkdir(parents=True)
                (src / "f").write_text(f"{i} {j}")
                replace_dir(src, dest)
        except Exception as e:  # noqa: BLE001 (collected for the assertion)
            errors.append(e)

    threads = [threading.Thread(target=writer, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert (dest / "f").read_text().split()[1] == "19"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["asset"]  # no src or .old copy left
    assert [p.name for p in dest.parent.iterdir()] == ["p"]


def test_a_home_left_with_two_alembic_rows_is_repaired(tmp_path):
    home = tmp_path / "home"
    code = ("import sys; from mobipi_pipeline.resources.store_init import prepare_dagster_home as p; p(sys.argv[1]);"
            "import dagster as dg, os; os.environ['DAGSTER_HOME'] = sys.argv[1];"
            "print(len(dg.DagsterInstance.get().get_runs()))")
    first = subprocess.run([sys.executable, "-c", code, str(home)], capture_output=True, text=True, timeout=300)
    assert first.returncode == 0 and first.stdout.strip() == "0", first.stderr[-2000:]
    assert "MobipiInstance" in (home / "dagster.yaml").read_text()
    db = home / "history" / "runs.db"
    con = sqlite3.connect(db)
    con.execute("INSERT INTO alembic_version VALUES ('16e3655b4d9b')")  # an older revision, as the race leaves
    con.commit()
    con.close()
    plain = ("import sys, os; os.environ['DAGSTER_HOME'] = sys.argv[1]; import dagster as dg;"
             "dg.DagsterInstance.get().get_runs()")
    broken = subprocess.run([sys.executable, "-c", plain, str(home)], capture_output=True, text=True, timeout=300)
    assert broken.returncode != 0  # what every command on such a home did
    again = subprocess.run([sys.executable, "-c", code, str(home)], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and again.stdout.strip() == "0", again.stderr[-2000:]
    con = sqlite3.connect(db)
    assert len(con.execute("SELECT * FROM alembic_version").fetchall()) == 1
    con.close()


def test_a_copied_or_moved_home_writes_where_it_is(tmp_path):
    """The home's dagster.yaml names no path: a copy opened from its new folder keeps its runs there and the
    original is not touched; a home written with an absolute storage path (as before) is rewritten."""
    from mobipi_pipeline.resources.store_init import prepare_dagster_home

    code = ("import sys, os; from mobipi_pipeline.resources.store_init import prepare_dagster_home as p;"
            "p(sys.argv[1]); os.environ['DAGSTER_HOME'] = sys.argv[1]; import dagster as dg;"
            "i = dg.DagsterInstance.get(); i.add_run(dg.DagsterRun(job_name='j', run_id=sys.argv[2]));"
            "print(len(i.get_runs()))")
    a, b = tmp_path / "a", tmp_path / "b"
    first = subprocess.run([sys.executable, "-c", code, str(a), "11111111-1111-1111-1111-111111111111"],
                           capture_output=True, text=True, timeout=300)
    assert first.returncode == 0 and first.stdout.strip() == "1", first.stderr[-2000:]
    import shutil

    shutil.copytree(a, b)
    before = (a / "history" / "runs.db").read_bytes()
    second = subprocess.run([sys.executable, "-c", code, str(b), "22222222-2222-2222-2222-222222222222"],
                            capture_output=True, text=True, timeout=300)
    assert second.returncode == 0 and second.stdout.strip() == "2", second.stderr[-2000:]
    assert (a / "history" / "runs.db").read_bytes() == before, "the copy wrote into the original"
    assert str(a) not in (b / "dagster.yaml").read_text()
    old = tmp_path / "old"
    old.mkdir()
    (old / "dagster.yaml").write_text("# Written by mobipi (resources/store_init.py). The storage is ...\n"
                                      "storage:\n  custom:\n    module: mobipi_pipeline.resources.store_init\n"
                                      "    class: LockedSqliteStorage\n    config:\n      base_dir: \"/elsewhere\"\n")
    prepare_dagster_home(old)
    assert "/elsewhere" not in (old / "dagster.yaml").read_text() and (old / "history" / "runs.db").is_file()


def test_a_search_over_constant_scores_prints_no_botorch_warning():
    from types import SimpleNamespace

    from mobipi_pipeline.search.bayes_opt import bayes_opt_search

    def zero(poses):  # K = 0 everywhere: every pose fails a check
        n = len(poses)
        return SimpleNamespace(scores=np.zeros(n), codes=np.full(n, 3), k_id=np.zeros(n))

    bounds = np.array([[0.0, 2.0], [0.0, 2.0], [-np.pi, np.pi]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", category=DeprecationWarning)  # torch.jit's, shown only under -W
        res = bayes_opt_search(zero, bounds, 20, 2, 3, seed=0)
    assert res.best_score == 0.0


@pytest.mark.parametrize("sigint", ["handled", "ignored"])
def test_an_interrupt_dropped_in_a_finaliser_is_delivered_again(sigint):
    """A SIGTERM / Ctrl-C that lands while a finaliser or garbage-collector callback runs is dropped by Python
    ("Exception ignored"); the command's handlers send it again, so the command still stops (real process), also
    when it started with SIGINT ignored (as a shell starts a background job, or a parent's SIG_IGN passes on)."""
    import signal
    import subprocess
    import sys
    import time

    code = ("import time\nfrom mobipi_pipeline.process_control import terminate_interrupts\nterminate_interrupts()\n"
            "class Finaliser:\n    def __del__(self):\n        raise KeyboardInterrupt('dropped')\n"
            "t0 = time.monotonic()\ntry:\n    Finaliser()\n    time.sleep(10)\n    print('went on')\n"
            "except KeyboardInterrupt:\n    print(f'stopped after {time.monotonic() - t0:.2f} s')\n")
    t0 = time.monotonic()
    ignore = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if sigint == "ignored" else None
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, preexec_fn=ignore)
    assert r.stdout.startswith("stopped after"), (r.stdout, r.stderr)
    assert float(r.stdout.split()[2]) < 2 and time.monotonic() - t0 < 30
