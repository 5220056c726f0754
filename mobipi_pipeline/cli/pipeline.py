"""``mobipi run``, ``mobipi materialize`` and ``mobipi home``: the commands that go through the Dagster instance.

Each one first makes the Dagster home and the MLflow store safe for concurrent first use (``store_init``) and
repairs what dead processes left behind (``stale_state``): runs stuck STARTED / RUNNING, orphan temp folders.
"""

from __future__ import annotations

import os
from pathlib import Path

from mobipi_pipeline.errors import InputError, StepFailed, unknown_choice
from mobipi_pipeline.profiles import get_profile, profile_choices, profile_ref


def add_parsers(sub, parser_class) -> None:
    rn = sub.add_parser("run", help="the main job: materialise every asset of a profile through Dagster")
    rn.add_argument("--profile", dest="run_profile", default=None, help=profile_choices())
    rn.add_argument("--jobs", type=int, default=None,
                    help="CPU steps run at once (default: $MOBIPI_JOBS, else a quarter of the cores, at least 2)")
    rn.add_argument("--gpu-slots", type=int, default=None,
                    help="GPU steps at once, beside the CPU steps: the limit of Dagster's concurrency pool 'gpu' "
                         "(default: $MOBIPI_GPU_SLOTS, else the instance's limit, else 4 per GPU; none without CUDA)")
    rn.add_argument("--tasks", nargs="+", default=None, help="only these tasks of the profile (default: all)")
    rn.add_argument("--scenes", nargs="+", default=None,
                    help="only these test scenes of the profile (default: all); the report covers every "
                         "evaluation in the lake, so split runs add up to one report")
    rn.add_argument("--plan", action="store_true",
                    help="print the steps the run would materialise and an estimate of its wall time here and on a "
                         "GPU machine (with the critical path), then stop: nothing runs, no home is touched")
    rn.add_argument("--gpu-cores", type=int, default=16,
                    help="with --plan: the cores of the GPU machine estimated for (default 16)")
    m = sub.add_parser("materialize", help="materialise asset partitions through Dagster (with their checks), one "
                                          "run an asset, in the order given")
    m.add_argument("asset", nargs="+", help="asset keys, e.g. kitchen_scenes scene_scans (each with --partition)")
    m.add_argument("--partition", default=None, help="partition key: a scene (train-0), a task, or scene|task")
    m.add_argument("--profile", dest="run_profile", default=None, help=profile_choices())
    sub.add_parser("home", help="prepare the Dagster home and MLflow store, repair stale runs, print their state")


def _profiles_with_partition(key: str, current: str) -> list[str]:
    """The other profiles whose partitions include ``key`` (a scene, a task or scene|task)."""
    from mobipi_pipeline.profiles import PROFILES
    from mobipi_pipeline.scene_registry import profiles_with

    scene, _, task = key.partition("|")
    if not task and scene in {t for p in PROFILES.values() for t in p.tasks}:
        scene, task = "", scene
    names = [n for n in profiles_with(scene or None, task or None) if n != current]
    if scene and task:  # a scene x task partition is an evaluation room: never a training layout
        names = [n for n in names if scene not in PROFILES[n].train_scenes]
    return names


def prepare(printer=print, new_mlflow_store: bool = True):
    """The Dagster home (``$DAGSTER_HOME``, default ``<project>/.dagster_home``) ready, stale state repaired;
    returns the home's path. ``new_mlflow_store`` False: an embedded MLflow store that does not exist yet is left
    to the first step that logs to it (its resource creates it under the same lock) instead of made here: a
    command that logs nothing (``mobipi materialize kitchen_scenes``) skips MLflow's import and the store's
    schema, ~4 of its ~14 CPU-s on a fresh lake."""
    from mobipi_pipeline.io.data_lake import PROJECT_ROOT, DataLake
    from mobipi_pipeline.resources import MlflowTracking
    from mobipi_pipeline.resources.data_lake import repair_stale_state
    from mobipi_pipeline.resources.store_init import prepare_dagster_home

    os.environ.setdefault("DAGSTER_HOME", str(PROJECT_ROOT / ".dagster_home"))
    home = prepare_dagster_home(os.environ["DAGSTER_HOME"])
    import dagster as dg

    instance = dg.DagsterInstance.get()
    repair_stale_state(instance, DataLake().root, log=printer)
    tracking = MlflowTracking()
    uri = tracking.resolved_uri()
    if new_mlflow_store or not uri.startswith("sqlite:///") or Path(uri[len("sqlite:///"):]).exists():
        tracking._client()  # creates the store once, under its lock; marks dead processes' runs FAILED
    from mobipi_pipeline.resources.ui_links import relink_mlflow

    ui = tracking.ui_base()
    if relinked := relink_mlflow(instance, ui, home):  # the links follow today's MLflow address
        printer(f"MLflow links of {relinked} materialisations now open {ui}")
    return home, instance


def cmd_run(args) -> int:
    profile = get_profile(args.run_profile or args.profile)
    from mobipi_pipeline.main_job import check_subsets

    check_subsets(profile, _split(args.tasks), _split(args.scenes))  # a bad --tasks / --scenes: first, and cheap
    from mobipi_pipeline.main_job import plan, run_profile

    steps = plan(profile, _split(args.tasks), _split(args.scenes))  # (a bad method): before the home is touched
    if args.plan:
        return _print_plan(steps, profile, args)
    home, _ = prepare()
    from mobipi_pipeline.resources import MlflowTracking

    print(f"mobipi run: profile {profile.name} ({profile.description}); Dagster instance {home}")
    out = run_profile(profile.name, jobs=args.jobs, gpu_slots=args.gpu_slots, tasks=_split(args.tasks),
                      scenes=_split(args.scenes))
    lanes = f"{out['jobs']} CPU steps" + (f" + {out['gpu_slots']} GPU steps" if out["gpu_slots"] else "")
    print(f"done in {out['seconds']:.0f} s: {out['materialised']} materialised, {out['up_to_date']} up to date "
          f"({lanes} at a time)")
    print(f"report: {out['report']}")
    print(f"report page: {out['report_html'].as_uri()}  (one self-contained HTML file: tables, chart, maps)")
    print(f"Dagster UI:  DAGSTER_HOME={home} dagster dev -h 127.0.0.1 -p 3000  (then http://127.0.0.1:3000)")
    tracking = MlflowTracking()
    print(f"MLflow UI:   mlflow ui --backend-store-uri {tracking.resolved_uri()} -h 127.0.0.1 -p 5000  "
          f"(then {tracking.experiment_url(f'benchmark-{profile.name}')})")
    return 0


def _print_plan(steps, profile, args) -> int:
    from mobipi_pipeline.plan_estimate import GPU_16CORE, describe, this_machine

    if args.gpu_cores < 1:
        raise InputError(f"--gpu-cores {args.gpu_cores}: expected at least 1")
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: expected at least 1")
    print(f"mobipi run --plan: profile {profile.name} ({profile.description})")
    here = this_machine()
    for line in describe(steps, profile, [here, GPU_16CORE.at(args.gpu_cores)], jobs=args.jobs):
        print(line)
    return 0


def _split(values):
    """``--tasks a b`` and ``--tasks a,b`` alike."""
    return None if values is None else [v for x in values for v in x.split(",") if v]


def cmd_materialize(args) -> int:
    profile = get_profile(args.run_profile or args.profile)
    os.environ["MOBIPI_PROFILE"] = profile_ref(profile)
    home, _ = prepare(new_mlflow_store=False)
    from mobipi_pipeline.main_job import _Materializer
    from mobipi_pipeline.resources import DataLakeResource

    m = _Materializer(profile)
    for asset in args.asset:  # every asset and its partition checked before the first run
        _check_partition(m, asset, args.partition, profile.name)
    lake = DataLakeResource(profile=profile.name).lake()
    for asset in args.asset:
        ok, run_id, error = m(asset, args.partition)
        if not ok:
            raise StepFailed(f"{asset} {args.partition or ''} failed (run {run_id}): {error}; see dagster dev "
                             f"(DAGSTER_HOME={home})")
        print(f"{asset}{' ' + args.partition if args.partition else ''}: materialised (run {run_id[:8]}) -> "
              f"{lake.path(asset, args.partition)}", flush=True)
    return 0


def _check_partition(m, asset: str, partition: str | None, profile: str) -> None:
    """An ``InputError`` unless ``asset`` is one of the graph's and ``partition`` one of its partitions (or
    None for an unpartitioned asset)."""
    if asset not in m.assets:
        raise unknown_choice("asset", asset, sorted(m.assets))
    pdef = m.assets[asset].partitions_def
    if pdef is None and partition is not None:
        raise InputError(f"--partition {partition!r}: asset {asset} is not partitioned")
    if pdef is not None:
        keys = [str(k) for k in pdef.get_partition_keys(dynamic_partitions_store=m.instance)]
        if partition is None:
            raise InputError(f"--partition: asset {asset} needs one; valid: {', '.join(keys[:12])}"
                             + (" ..." if len(keys) > 12 else ""))
        if partition not in keys:
            others = _profiles_with_partition(partition, profile)
            if others:
                raise InputError(f"--partition {partition!r}: not one of profile {profile}'s partitions of "
                                 f"{asset} ({', '.join(keys)}); profiles that have it: {', '.join(others)} "
                                 f"(--profile)")
            raise unknown_choice(f"partition of {asset}", partition, keys)


def cmd_home(args) -> int:
    import dagster as dg

    from mobipi_pipeline.resources import MlflowTracking

    home, instance = prepare()
    counts = {s.value: instance.get_runs_count(dg.RunsFilter(statuses=[s]))
              for s in (dg.DagsterRunStatus.STARTED, dg.DagsterRunStatus.SUCCESS, dg.DagsterRunStatus.FAILURE)}
    print(f"Dagster home {home}: runs {counts}")
    print(f"MLflow store {MlflowTracking().resolved_uri()}: ready")
    return 0


COMMANDS = {"run": cmd_run, "materialize": cmd_materialize, "home": cmd_home}
