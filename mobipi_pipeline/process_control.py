"""Which process owns a piece of state, whether it still lives, and how worker processes follow their parent.

An *owner* string ``<host>:<pid>:<start>`` names one process for good: ``start`` is its start time in clock
ticks since boot (``/proc/<pid>/stat``), so a recycled pid never passes for the process that died. Runs and
temp folders carry their owner; a later start repairs what a dead owner left (``resources.stale_state``).

Worker processes (the main job's pool, simulation pools) call :func:`follow_parent`: they leave Ctrl-C to
their parent, and exit within a second once the parent is gone (killed with -9 included), so no worker is
ever re-parented to PID 1 and left running.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import sys
import threading
from pathlib import Path

OWNER_TAG = "mobipi/owner"  # the Dagster run tag / MLflow run tag that names a run's owner
_HOST = re.sub(r"[^A-Za-z0-9_.\-]", "-", socket.gethostname())[:40] or "host"


def _stat_fields(pid: int) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` after the command name (field 3 on), None where there is none."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) may hold spaces and parentheses: the fields after it follow its last ')'
    return stat[stat.rindex(")") + 2:].split()


def _start_ticks(pid: int) -> int | None:
    """The start time of ``pid`` in clock ticks since boot, None where it does not exist (or no /proc)."""
    fields = _stat_fields(pid)
    return None if fields is None else int(fields[19])  # field 22 of the whole line


def owner(pid: int | None = None) -> str:
    """The owner string of ``pid`` (default: this process)."""
    pid = os.getpid() if pid is None else int(pid)
    return f"{_HOST}:{pid}:{_start_ticks(pid) or 0}"


def parse_owner(text: str) -> tuple[str, int, int] | None:
    m = re.fullmatch(r"([A-Za-z0-9_.\-]+):(\d+):(\d+)", str(text))
    return (m.group(1), int(m.group(2)), int(m.group(3))) if m else None


def owner_alive(text: str) -> bool:
    """False only where ``text`` names a process of this host that has ended (a zombie included: it runs nothing
    more); a process of another host, or a string that names no process, counts as alive (nothing here can tell)."""
    parsed = parse_owner(text)
    if parsed is None or parsed[0] != _HOST:
        return True
    _, pid, start = parsed
    fields = _stat_fields(pid)
    if fields is None:
        if Path("/proc/self/stat").exists():
            return False
        try:  # no /proc (macOS): only whether the pid exists
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    if fields[0] in ("Z", "X"):  # ended, not yet reaped: an orphan waits for init, which may reap it seconds later
        return False
    return start == 0 or int(fields[19]) == start  # (field 22: the start time, as _start_ticks reads it)


def run_owner() -> str:
    """The owner of the Dagster run executing this code: this process, or, in a step process that Dagster's
    multiprocess executor spawned, the run's coordinating process (its parent)."""
    import multiprocessing

    return owner(os.getppid() if multiprocessing.parent_process() is not None else None)


def follow_parent(poll_s: float = 1.0) -> None:
    """In a worker process: ignore SIGINT (the parent stops the workers), and exit once the parent is gone.

    The parent is the process that started this one: for a ``multiprocessing`` child, the pid its parent gave
    it, not ``getppid()`` now, so a worker whose parent was killed while it started (a pool spawns its workers
    as tasks come) exits here instead of taking the tasks already in its queue and running them as an orphan."""
    import multiprocessing

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    started_by = multiprocessing.parent_process()
    parent = started_by.pid if started_by is not None else os.getppid()
    if os.getppid() != parent:
        os._exit(1)

    def watch():
        import time

        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="mobipi-follow-parent", daemon=True).start()


_WORKING = threading.Event()


@contextlib.contextmanager
def working():
    """Marks a worker's task in progress, for :func:`term_interrupts_work`."""
    _WORKING.set()
    try:
        yield
    finally:
        _WORKING.clear()


def term_interrupts_work() -> None:
    """In a worker: SIGTERM (and SIGINT) during a task (:func:`working`) raises KeyboardInterrupt in the main
    thread, so the task records its failure before the worker ends; while idle they end the worker at once,
    quietly. Dagster swaps these handlers for its own while it executes a run (SIGTERM mapped to SIGINT's)
    and restores them after, which is why both signals get this one handler and not SIG_IGN. An interrupt
    that lands in a garbage-collector callback (Python prints it as "Exception ignored" and drops it) is
    delivered again a moment later instead."""
    def _stop(_sig, _frame):
        if not _WORKING.is_set():
            os._exit(143)
        raise KeyboardInterrupt("SIGTERM")

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    _redeliver_dropped_interrupts()


def _redeliver_dropped_interrupts() -> None:
    """An interrupt raised inside a garbage-collector callback or a finaliser (Python prints it as "Exception
    ignored" and drops it, and the run goes on as if no signal had come) is sent again 50 ms later, as SIGINT:
    the handler then in place (ours, Python's, or Dagster's while it executes a run) raises it where it can be
    handled. SIGINT, not SIGTERM: a main process's SIGTERM handler has put SIGTERM back to its default (kill)
    by then; which signal it was stays known (``stop_reason``)."""
    default_hook = sys.unraisablehook
    if getattr(default_hook, "_mobipi_redeliver", False):
        return

    def _redeliver(unraisable):
        exc = unraisable.exc_value
        if isinstance(exc, KeyboardInterrupt) or type(exc).__name__ == "DagsterExecutionInterruptedError":
            # a process started with SIGINT ignored (a shell's background job, a parent's SIG_IGN inherited)
            # would ignore the re-sent one too: Python's own handler goes in first (the hook runs in the main
            # thread, where the handler raised the dropped interrupt)
            if (threading.current_thread() is threading.main_thread()
                    and not callable(signal.getsignal(signal.SIGINT))):
                signal.signal(signal.SIGINT, signal.default_int_handler)
            # to the main thread itself: a signal sent to the process may land on the timer's own thread, and a
            # main thread blocked in a system call (a sleep, a wait) would not wake to handle it
            threading.Timer(0.05, signal.pthread_kill, (threading.main_thread().ident, signal.SIGINT)).start()
            return
        default_hook(unraisable)

    _redeliver._mobipi_redeliver = True
    sys.unraisablehook = _redeliver


_SIGNALLED: list[str] = []
_WAKEUP: list[int] = []  # the read end of the pipe the interpreter writes each signal's number to


def terminate_interrupts() -> None:
    """In a command's main process: SIGTERM raises KeyboardInterrupt as Ctrl-C does, so the same cleanup runs
    (Dagster records the run's failure, pools stop); :func:`stop_reason` then says which signal it was.

    While Dagster executes a run in this process it puts its own handler on SIGTERM (SIGINT's, which fails the
    run as interrupted), so this handler does not see that signal; the interpreter's wakeup pipe does, whatever
    Python handler runs, and :func:`stop_reason` reads it."""
    def _term(_sig, _frame):
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        _SIGNALLED.append("SIGTERM")
        raise KeyboardInterrupt("SIGTERM")

    signal.signal(signal.SIGTERM, _term)
    _redeliver_dropped_interrupts()  # (``--jobs 1``: Dagster's handler raises inside the step, wherever it is)
    if not _WAKEUP:
        r, w = os.pipe()
        os.set_blocking(r, False)
        os.set_blocking(w, False)
        signal.set_wakeup_fd(w, warn_on_full_buffer=False)
        _WAKEUP.append(r)


def stop_reason() -> tuple[str, int]:
    """(signal name, exit code) of the interrupt being handled: SIGTERM 143, else SIGINT 130."""
    if _WAKEUP and not _SIGNALLED:
        try:
            if signal.SIGTERM in os.read(_WAKEUP[0], 4096):
                _SIGNALLED.append("SIGTERM")
        except BlockingIOError:  # (no signal came through the pipe)
            pass
    return ("SIGTERM", 143) if _SIGNALLED else ("SIGINT", 130)
