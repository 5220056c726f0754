"""``mobipi run``: materialise the whole graph for a profile through the Dagster instance (runs show in
``dagster dev``), in dependency order, one Dagster run per asset partition, with progress lines.

Re-running reuses what is up to date: after each step a ledger entry (``<lake>/<profile>/.main_job``) records
its inputs (a hash of the asset's code version and the stamps of its upstream partitions), its own stamp
(inputs + the Dagster run id) and its partition's files (size and SHA-256, ``io/manifest.py``). A step whose
inputs are unchanged and whose files are still in the lake as they were made is skipped; a step that runs again
gets a new stamp, so everything downstream of it runs again too.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from dataclasses import dataclass

from mobipi_pipeline.cluster.executor import executor_name
from mobipi_pipeline.code_location import CODE_LOCATION, REPOSITORY
from mobipi_pipeline.errors import InputError, StepFailed
from mobipi_pipeline.io.data_lake import atomic_write_bytes
from mobipi_pipeline.io.manifest import first_change, manifest
from mobipi_pipeline.io.run_lock import exclusive_run
from mobipi_pipeline.process_control import OWNER_TAG, owner
from mobipi_pipeline.profiles import get_profile, profile_ref


@dataclass(frozen=True)
class Step:
    asset: str
    partition: str | None
    upstream: tuple[tuple[str, str | None], ...]


def _subset(kind: str, chosen, valid) -> list[str]:
    if not chosen:
        return list(valid)
    bad = [c for c in chosen if c not in valid]
    if bad:
        raise InputError(f"--{kind} {bad[0]!r}: not a {kind[:-1]} of this profile; valid: {', '.join(valid)}")
    return [v for v in valid if v in chosen]


# the repository label Dagster's own launches put in a run's ``.dagster/repository`` tag (the Jobs page files
# runs by it); runs also carry the code location's origin (resources/job_runs.py) for the Overview timeline
REPOSITORY_LABEL = ".dagster/repository"
CODE_LOCATION_LABEL = f"{REPOSITORY}@{CODE_LOCATION}"


def check_subsets(profile, tasks=None, scenes=None) -> None:
    """``--tasks`` / ``--scenes`` against the profile, before anything heavy is imported (plan's method table
    imports torch: 3-4 s on an idle 2-core machine, far more under load)."""
    _subset("tasks", tasks, profile.tasks)
    _subset("scenes", scenes, profile.test_scenes)


def plan(profile, tasks=None, scenes=None) -> list[Step]:
    """Every step of ``profile``'s graph in dependency order, which is also the order in which ready steps take a
    free slot (so what the evaluations wait on comes first); the mobile demos and BC w/ Nav only where the
    profile's benchmark runs a mobile method, the splats only where the score renders them. ``tasks`` / ``scenes`` (test scenes) keep a part of it: every
    kitchen is still built (the policy's performance sweep reads them all), and the report covers every
    evaluation in the lake. An unknown method, task or scene is an InputError before anything runs."""
    from mobipi_pipeline.benchmark.methods import MOBILE_METHODS, profile_methods

    mobile = any(m in MOBILE_METHODS for m in profile_methods(profile))
    splats = profile.score_renderer == "splat"  # with the simulator renderer no scan is splatted
    scenes_all = list(dict.fromkeys([*profile.train_scenes, *profile.test_scenes]))
    tasks, tests = _subset("tasks", tasks, profile.tasks), _subset("scenes", scenes, profile.test_scenes)
    scenes = [s for s in scenes_all if s in profile.train_scenes or s in tests]
    algo = f"{profile.policy_algo}_policy"
    steps = [Step("kitchen_scenes", s, ()) for s in scenes_all]
    steps += [Step("mimicgen_demos", t, tuple(("kitchen_scenes", s) for s in profile.train_scenes)) for t in tasks]
    for s in scenes:  # test scenes need scans, occupancy and splats; training layouts occupancy for mobile demos
        if s not in tests and not mobile:
            continue
        steps += [Step("scene_scans", s, (("kitchen_scenes", s),)), Step("occupancy_maps", s, (("scene_scans", s),))]
        if s in tests and splats:
            steps.append(Step("scene_splats", s, (("scene_scans", s),)))
    for t in tasks:  # the policies before the bank: the evaluations wait on them longest
        steps += [*(Step(f"{a}_policy", t, (("mimicgen_demos", t),)) for a in profile.policy_algos),
                  Step("dino_feature_banks", t, (("mimicgen_demos", t),))]
        if mobile:
            steps += [Step("mimicgen_nav_demos", t, tuple(x for s in profile.train_scenes
                                                          for x in (("kitchen_scenes", s), ("occupancy_maps", s)))),
                      Step("bc_with_nav_policy", t, (("mimicgen_nav_demos", t),))]
    for t in tasks:
        for s in tests:
            up = (("dino_feature_banks", t), *((("scene_splats", s),) if splats else ()), ("occupancy_maps", s),
                  ("kitchen_scenes", s))
            steps.append(Step("pose_optimisation_runs", f"{s}|{t}", up))
            nav = (("bc_with_nav_policy", t),) if mobile else ()
            steps.append(Step("evaluation_runs", f"{s}|{t}", (*up, ("pose_optimisation_runs", f"{s}|{t}"), (algo, t),
                                                              *nav, ("mimicgen_demos", t))))
    # the sweep last: only the report reads it, so a free slot goes to an evaluation first (on smoke's fresh run
    # the sweep, listed before them, took the slot the second evaluation then waited 57 s for)
    steps += [Step("manipulation_performance", t, ((algo, t), *(("kitchen_scenes", s) for s in scenes_all)))
              for t in tasks]
    steps.append(Step("benchmark_report", None, tuple([("evaluation_runs", f"{s}|{t}") for t in tasks for s in tests]
                                                      + [("manipulation_performance", t) for t in tasks])))
    return steps


class Ledger:
    def __init__(self, root):
        self.root = root
        root.mkdir(parents=True, exist_ok=True)

    def _path(self, asset, partition):
        name = asset + ("" if partition is None else "__" + partition.replace("|", "__"))
        return self.root / f"{name}.json"

    def get(self, asset, partition) -> dict | None:
        p = self._path(asset, partition)
        return json.loads(p.read_text()) if p.is_file() else None

    def put(self, asset, partition, entry: dict) -> None:
        atomic_write_bytes(self._path(asset, partition), (json.dumps(entry, indent=2) + "\n").encode())


def outside_inputs(profile, step: Step) -> list[str]:
    """What a step reads from outside the lake, as stamps: the SHA-256 of the standard 3DGS file a scene's splat is
    imported from (``Profile.splat_files``) or of the checkpoint a task's policy is imported from
    (``Profile.policy_files``), so a file rewritten under the same path makes its asset again."""
    from mobipi_pipeline.io.manifest import tree_sha256

    if step.asset == "scene_splats":
        field, path = "splat_files", profile.splat_file(step.partition)
    elif step.asset == f"{profile.policy_algo}_policy":
        field, path = "policy_files", profile.policy_file(step.partition)
    else:
        return []
    if path is None:
        return []
    if not os.path.exists(path):
        raise InputError(f"profile {profile.name}: {field}' {step.partition} = {path}: no such file")
    return [f"file:{path}:{tree_sha256(path)}"]


def expected_inputs(step: Step, code_version: str, ledger: Ledger, outside: list[str] = ()) -> str | None:
    ups = list(outside)
    for a, p in step.upstream:
        e = ledger.get(a, p)
        if e is None:
            return None
        ups.append(f"{a}/{p}:{e['stamp']}")
    return hashlib.sha256("|".join([code_version, *sorted(ups)]).encode()).hexdigest()[:16]


class _Materializer:
    """Materialises one step through the Dagster instance: in this process, or in a worker of the main job's
    process pool (each worker imports the asset graph once)."""

    def __init__(self, profile, instance_ref=None, tags: dict | None = None):
        import dagster as dg

        os.environ["MOBIPI_PROFILE"] = profile_ref(profile)
        from mobipi_pipeline.assets import graph  # after MOBIPI_PROFILE: code versions and deps follow the profile
        from mobipi_pipeline.assets.partitions import PROFILE as loaded, SCENES, TASKS

        # a graph imported before at another profile keeps that profile's partitions (and code versions)
        if not ({*profile.train_scenes, *profile.test_scenes} <= set(SCENES) and set(profile.tasks) <= set(TASKS)):
            raise InputError(f"profile {profile.name}: this process loaded the asset graph at profile "
                             f"{loaded.name}, whose partitions lack it; run it in a fresh process "
                             "(main_job.run_profile_fresh)")

        self.profile = profile
        self.tags = dict(tags or {})
        self.instance = dg.DagsterInstance.from_ref(instance_ref) if instance_ref is not None else dg.DagsterInstance.get()
        self.assets = {a.key.to_user_string(): a for a in graph.ASSETS}
        self.job_name = graph.job_name
        self.remote = executor_name() != "default"
        self.in_worker = False  # (a worker of the main job's pool: its interrupts are the main process's to report)

    def step_kind(self, asset: str) -> str:
        """``gpu`` for the steps of the GPU pool (policies, splats, banks, searches), else ``cpu``."""
        from mobipi_pipeline.assets.step_kinds import KIND_TAG

        return self.assets[asset].op.tags.get(KIND_TAG, "cpu")

    def code_version(self, asset: str) -> str:
        a = self.assets[asset]
        return a.code_versions_by_key[a.key] or ""

    def __call__(self, asset: str, partition: str | None) -> tuple[bool, str, str]:
        """(success, Dagster run id, the error's text where the step failed)."""
        import dagster as dg

        key = partition
        if key is not None and "|" in key:
            scene, task = key.split("|")
            key = dg.MultiPartitionKey({"scene": scene, "task": task})
        # the repository label the UI files a run under (its Jobs page and timeline): the code location's
        tags = {"mobipi/profile": self.profile.name, "mobipi/main_job": "1", REPOSITORY_LABEL: CODE_LOCATION_LABEL,
                **self.tags, OWNER_TAG: owner()}
        # a step's failure reaches the console as one line of the main job's (its cause); Dagster's ERROR blocks
        # with stack traces stay in the run's log
        run_config = {"loggers": {"console": {"config": {"log_level": "CRITICAL"}}}}
        from mobipi_pipeline.resources.job_runs import execute_job_run, reconstructable_job

        if self.remote:  # the job's own executor (dagster-celery) sends the step to a worker
            from mobipi_pipeline.cluster.executor import job_queues
            from mobipi_pipeline.cluster.preflight import require_workers

            job = reconstructable_job(self.job_name(asset)).get_definition()
            require_workers(os.environ["MOBIPI_CELERY_BROKER"], job_queues(job))
        # the asset's own job (its checks included), so the run is named by what it builds; created with the code
        # location's origin (the UI files it under its job and draws it on the timeline)

        res = execute_job_run(self.instance, self.job_name(asset), tags=tags, run_config=run_config,
                              partition_key=key, in_process=not self.remote)
        error = ""
        if not res.success:
            failures = [e for e in res.all_events if e.is_step_failure]
            err = failures[0].step_failure_data.error if failures else None
            chain = []  # the asset's own exception last, under Dagster's wrappers
            while err is not None:
                chain.append(err)
                err = err.cause
            run_failures = [e.job_failure_data.error for e in res.all_events
                            if e.is_run_failure and e.event_specific_data is not None]
            interrupted = any(e is not None and e.cls_name == "DagsterExecutionInterruptedError"
                              for e in chain + run_failures)
            if not self.in_worker and interrupted:
                # SIGTERM or Ctrl-C to this process while Dagster ran the step here (--jobs 1), or while it
                # waited on a Celery worker (the executor then fails the run, not a step): Dagster has recorded
                # the run's failure; the command stops as interrupted, not as a failed step
                raise KeyboardInterrupt("the step's run was interrupted")
            err = chain[-1] if chain else None
            error = err.message.strip() if err is not None else "the run failed"
            error = re.sub(r"^mobipi_pipeline\.[\w.]+\.(InputError|StepFailed): ", "", error)  # (our own: the line says it)
        return res.success, res.run_id, error


_WORKER: _Materializer | None = None


def _worker_init(profile, instance_ref, threads: int, cpu_jobs: int) -> None:
    global _WORKER
    from mobipi_pipeline import profiles

    from mobipi_pipeline.process_control import follow_parent, term_interrupts_work

    os.setpgid(0, 0)  # a group of its own: a terminal's Ctrl-C reaches the main process only, which stops us
    follow_parent()
    profiles.PROFILES.setdefault(profile.name, profile)  # a profile registered at run time (tests) travels along
    from mobipi_pipeline.parallel import STEP_CORES_ENV

    # a CPU step's episode pool: twice its share of the cores (the steps are seldom all in their pool phase at once)
    os.environ.setdefault(STEP_CORES_ENV, str(max(1, 2 * (os.cpu_count() or 1) // cpu_jobs)))
    import torch

    torch.set_num_threads(threads)
    _WORKER = _Materializer(profile, instance_ref)
    _WORKER.in_worker = True
    term_interrupts_work()  # from now on SIGTERM from the main process fails the step's run, then ends it


def _worker_step(asset: str, partition: str | None) -> tuple[bool, str, str]:
    from mobipi_pipeline.process_control import working

    with working():
        return _WORKER(asset, partition)


def default_jobs() -> int:
    """CPU steps run at once: ``$MOBIPI_JOBS``; else, with the Celery executor, one per worker of the stack; else
    a quarter of the cores, at least 2 where there are at least 2 (a simulation step runs its own pool of
    episode workers, so more would oversubscribe the cores). The CPU stages scale poorly over threads (a tiny
    policy trains only ~1.1x faster on 2 threads than on 1), so two steps at one thread each beat one at two."""
    env = os.environ.get("MOBIPI_JOBS")
    if env:
        if not env.isdigit() or int(env) < 1:
            raise InputError(f"MOBIPI_JOBS={env!r}: expected a positive integer")
        return int(env)
    if executor_name() == "celery":  # the runs only wait on the stack's workers: one in flight per worker
        from mobipi_pipeline.cluster.stack import Stack

        try:
            cfg = Stack().load()
            return max(1, cfg.workers + cfg.gpu_workers)
        except InputError:
            return 4
    return jobs_for_cores(os.cpu_count() or 1)


GPU_SLOTS_PER_GPU = 4


def jobs_for_cores(cores: int) -> int:
    """The CPU steps at once on a machine of ``cores`` cores: a quarter of them, at least 2 where there are 2."""
    return max(2, cores // 4) if cores >= 2 else 1


def gpu_lane(instance, requested: int | None = None) -> int:
    """GPU steps the main job keeps in flight beside its ``jobs`` CPU steps; 0: no lane of their own (GPU steps
    take CPU slots, as on a machine without a GPU, where they run the CPU paths).

    The bound itself is Dagster's: the limit of the instance's concurrency pool ``gpu``, which every run's
    executor honours (a ``mobipi materialize`` or a launch from the UI beside this job too). ``requested``
    (``--gpu-slots``, else ``$MOBIPI_GPU_SLOTS``) sets that limit; otherwise a limit already set on the instance
    (the UI's Concurrency page, ``dagster instance concurrency set gpu N``) stays, and a machine with CUDA gets 4
    slots per GPU: the small profile's splat trainings and searches are launch-bound and share a GPU well."""
    from mobipi_pipeline.assets.step_kinds import GPU_POOL

    env = os.environ.get("MOBIPI_GPU_SLOTS")
    if requested is None and env:
        if not env.isdigit():
            raise InputError(f"MOBIPI_GPU_SLOTS={env!r}: expected a non-negative integer")
        requested = int(env)
    if requested is not None and requested < 0:
        raise InputError(f"--gpu-slots {requested}: expected 0 or more")
    storage = instance.event_log_storage
    if requested is None:
        import torch

        gpus = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if gpus == 0:
            return 0
        held = {p.name: p.limit for p in storage.get_pool_limits()}.get(GPU_POOL) \
            if storage.supports_global_concurrency_limits else None
        if held:
            return int(held)
        requested = GPU_SLOTS_PER_GPU * gpus
    if requested > 0 and storage.supports_global_concurrency_limits:  # (an old home without the table: the lane alone)
        storage.set_concurrency_slots(GPU_POOL, requested)
    return requested


def stop_pool(pool, running, grace_s: float = 20.0) -> None:
    """Stop a failed or interrupted run's workers now: SIGTERM (each worker's Dagster run records its failure),
    then SIGKILL for any still alive after ``grace_s``; their own sub-workers follow them out."""
    for f in running:
        f.cancel()
    procs = list(getattr(pool, "_processes", {}).values())
    for proc in procs:
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + grace_s
    for proc in procs:
        proc.join(max(0.1, deadline - time.monotonic()))
        if proc.is_alive():
            proc.kill()
            proc.join(5)


def _fail_runs_of_stopped_workers(instance) -> None:
    """After :func:`stop_pool`: a worker that did not record its run's failure within the grace (killed, or
    stopped between Dagster's handlers) leaves its Dagster run STARTED and its MLflow run RUNNING; their owner is
    now dead, so they are marked failed here and not only on the next start. Best effort: where a store cannot be
    reached, the next start repairs it."""
    from mobipi_pipeline.resources import MlflowTracking
    from mobipi_pipeline.resources.stale_state import sweep_dagster_runs, sweep_mlflow_runs

    for sweep in (lambda: sweep_dagster_runs(instance), lambda: sweep_mlflow_runs(MlflowTracking().resolved_uri())):
        try:
            sweep()
        except Exception:  # (the interrupt being handled is what the user must see)
            pass


def run_profile(profile_name: str | None = None, printer=print, jobs: int | None = None,
                gpu_slots: int | None = None, tasks=None, scenes=None) -> dict:
    """Every step of the profile's plan (or of its ``tasks`` x test ``scenes``), as soon as its upstream steps
    are done: ``jobs`` CPU steps at a time (default ``default_jobs()``; 1, on a machine without a GPU lane, runs
    them one after another in this process) and, beside them, the GPU lane's steps (``gpu_lane``).

    Dagster runs one job per run and has no cross-run order short of an asset backfill, which needs the
    dagster-daemon and a run launcher (a fresh code-server process per run); so the order, the skip of what is
    up to date (the ledger) and the two lanes are this scheduler's, and the GPU bound is Dagster's pool. One run
    at a time on a profile's lake: a second gets an ``InputError`` naming the first (``io/run_lock.py``)."""
    profile = get_profile(profile_name)
    from mobipi_pipeline.resources import DataLakeResource

    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise InputError(f"--jobs {jobs}: expected at least 1")
    steps = plan(profile, tasks, scenes)  # (bad tasks or scenes: before the asset graph loads)
    local = _Materializer(profile)
    gpu = 0 if local.remote else gpu_lane(local.instance, gpu_slots)  # (on the stack, queues route GPU steps)
    if gpu:
        from mobipi_pipeline.assets.step_kinds import GPU_POOL

        printer(f"GPU steps: {gpu} at once beside {jobs} CPU steps (Dagster concurrency pool '{GPU_POOL}'; "
                "--gpu-slots or the UI's Concurrency page changes it)")
    lake = DataLakeResource(profile=profile.name).lake()
    ledger = Ledger(lake.root / ".main_job")
    with exclusive_run(ledger.root, f"the {profile.name} lake {lake.root}"):
        return _run_steps(steps, profile, local, lake, ledger, jobs, gpu, printer)


def _fresh_run(profile, queue) -> None:
    """A spawned process's run of the main job: its lines and its outcome go back through ``queue``."""
    from mobipi_pipeline import profiles
    from mobipi_pipeline.process_control import follow_parent, terminate_interrupts

    follow_parent()
    terminate_interrupts()  # the parent's SIGTERM stops the run as Ctrl-C does: runs failed, pools stopped
    profiles.PROFILES.setdefault(profile.name, profile)
    try:
        out = run_profile(profile.name, printer=lambda line: queue.put(("line", str(line))))
        queue.put(("done", {k: str(v) for k, v in out.items()}))
    except BaseException as e:  # (a one-line account: the parent raises it as its own)
        queue.put(("error", f"{type(e).__name__}: {e}"))


def run_profile_fresh(profile_name: str, printer=print) -> dict:
    """``run_profile`` in a spawned process whose asset graph loads at the profile (a process that imported the
    graph at another one, as a Dagster step of the scheduled reruns has, cannot reload it); its progress lines
    come to ``printer``, its failure is raised here, and an interrupt here stops it first."""
    import multiprocessing as mp
    import queue as queue_mod

    profile = get_profile(profile_name)
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    before = os.environ.get("MOBIPI_PROFILE")
    os.environ["MOBIPI_PROFILE"] = profile_ref(profile)  # the child's environment: its graph loads at the profile
    try:
        child = ctx.Process(target=_fresh_run, args=(profile, queue), name=f"mobipi-run-{profile.name}")
        child.start()
    finally:
        if before is None:
            os.environ.pop("MOBIPI_PROFILE", None)
        else:
            os.environ["MOBIPI_PROFILE"] = before
    try:
        while True:
            try:
                kind, value = queue.get(timeout=1.0)
            except queue_mod.Empty:
                if not child.is_alive():
                    raise StepFailed(f"the main job's process for profile {profile.name} exited with "
                                     f"{child.exitcode} before it finished") from None
                continue
            if kind == "line":
                printer(value)
            elif kind == "error":
                raise StepFailed(f"profile {profile.name}: {value}")
            else:
                child.join(60)
                return value
    except BaseException:
        if child.is_alive():
            child.terminate()  # SIGTERM: the child fails its runs and stops its pool
            child.join(120)
            if child.is_alive():
                child.kill()
                child.join(10)
        raise


def _run_steps(steps, profile, local, lake, ledger, jobs, gpu, printer) -> dict:
    import concurrent.futures as cf
    from concurrent.futures.process import BrokenProcessPool
    import multiprocessing as mp

    lanes = {"cpu": jobs, "gpu": gpu}
    index = {(s.asset, s.partition): i for i, s in enumerate(steps, 1)}
    t0 = time.perf_counter()
    done = skipped = 0
    finished: set = set()
    pending = list(steps)
    running: dict = {}   # future -> (step, inputs, started)
    pool = None
    if jobs + gpu > 1:
        threads = max(1, (os.cpu_count() or 1) // (jobs + gpu))
        pool = cf.ProcessPoolExecutor(jobs + gpu, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                      initargs=(profile, local.instance.get_ref(), threads, jobs))

    def lane(step):  # GPU steps take the GPU lane where there is one
        return "gpu" if gpu and local.step_kind(step.asset) == "gpu" else "cpu"

    def label(step):
        return f"[{index[(step.asset, step.partition)]:3d}/{len(steps)}] {step.asset}" + (
            f" {step.partition}" if step.partition else "")

    def finish(step, inputs, ok, run_id, error, started):
        nonlocal done
        if not ok:
            raise StepFailed(f"{label(step)} failed (run {run_id}): {error}; see dagster dev")
        stamp = hashlib.sha256(f"{inputs}|{run_id}".encode()).hexdigest()[:16]
        out = lake.path(step.asset, step.partition)
        ledger.put(step.asset, step.partition, {"inputs": inputs, "stamp": stamp,
                                                "code_version": local.code_version(step.asset), "run_id": run_id,
                                                "seconds": round(time.perf_counter() - started, 1),
                                                "files": manifest(out) if out.exists() else {}})
        done += 1
        finished.add((step.asset, step.partition))
        printer(f"{label(step)}: materialised in {time.perf_counter() - started:.0f} s (run {run_id[:8]}); "
                f"{time.perf_counter() - t0:.0f} s elapsed")

    def next_ready():  # the first pending step whose upstream steps (those in the plan) are done and whose lane has room
        busy = [lane(s) for s, _, _ in running.values()]
        return next((s for s in pending if all(u in finished or u not in index for u in s.upstream)
                     and busy.count(lane(s)) < lanes[lane(s)]), None)

    try:
        while pending or running:
            while (step := next_ready()) is not None:  # start (or skip) what is ready
                pending.remove(step)
                inputs = expected_inputs(step, local.code_version(step.asset), ledger, outside_inputs(profile, step))
                entry = ledger.get(step.asset, step.partition)
                out = lake.path(step.asset, step.partition)
                if entry is not None and inputs is not None and entry.get("inputs") == inputs and out.exists():
                    # (a ledger written before the manifests: its entries are taken as they are)
                    change = first_change(out, entry["files"]) if "files" in entry else None
                    if change is None:
                        skipped += 1
                        finished.add((step.asset, step.partition))
                        printer(f"{label(step)}: up to date")
                        continue
                    printer(f"{label(step)}: {change} since it was made ({out}): materialising it again")
                started = time.perf_counter()
                if pool is None:
                    finish(step, inputs, *local(step.asset, step.partition), started)
                else:
                    running[pool.submit(_worker_step, step.asset, step.partition)] = (step, inputs, started)
            if running:
                ready, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
                for f in ready:
                    step, inputs, started = running.pop(f)
                    try:
                        result = f.result()
                    except BrokenProcessPool as e:
                        raise StepFailed(f"{label(step)}: its worker process died ({e}); rerun with --jobs 1 "
                                           "to see the step fail in this process") from e
                    finish(step, inputs, *result, started)
    except BaseException:
        if pool is not None:
            stop_pool(pool, running)
            pool = None
            _fail_runs_of_stopped_workers(local.instance)
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    report = lake.path("benchmark_report") / "report.md"
    return {"materialised": done, "up_to_date": skipped, "seconds": time.perf_counter() - t0, "report": report,
            "report_html": report.with_suffix(".html"),
            "lake": lake.root, "jobs": jobs, "gpu_slots": gpu}
