"""``mobipi stack up|down|status|env``: the distributed stack (PostgreSQL, Redis, an MLflow server, Celery
workers) on this machine, or workers of another machine's stack."""

from __future__ import annotations

import shlex

from mobipi_pipeline.errors import InputError


def add_parsers(sub, parser_class) -> None:
    st = sub.add_parser("stack", help="bring the distributed stack (PostgreSQL, Redis, MLflow server, Celery "
                                      "workers) up or down")
    ssub = st.add_subparsers(dest="action", parser_class=parser_class)
    up = ssub.add_parser("up", help="start the servers and workers (idempotent)")
    up.add_argument("--state", default=None, help="the stack's folder (default $MOBIPI_STACK or <project>/.stack)")
    up.add_argument("--host", default="127.0.0.1", help="address the servers listen on and workers reach them at")
    up.add_argument("--workers", type=int, default=2, help="CPU workers on this machine (default 2)")
    up.add_argument("--gpu-workers", type=int, default=0, help="GPU workers on this machine (default 0)")
    up.add_argument("--stack-profile", dest="stack_profile", default=None,
                    help="the profile the workers serve (default: --profile, else smoke)")
    up.add_argument("--lake", default=None, help="the data lake every worker shares (default: this machine's)")
    up.add_argument("--pg-port", type=int, default=15432)
    up.add_argument("--redis-port", type=int, default=16379)
    up.add_argument("--mlflow-port", type=int, default=15000)
    up.add_argument("--workers-only", action="store_true",
                    help="start workers only, against the servers named in --state (a shared folder)")
    for name, text in (("down", "stop the servers and this machine's workers"), ("status", "what is running"),
                       ("env", "print the shell exports that point mobipi and dagster at the stack")):
        p = ssub.add_parser(name, help=text)
        p.add_argument("--state", default=None, help="the stack's folder (default $MOBIPI_STACK or <project>/.stack)")
        if name == "down":
            p.add_argument("--purge", action="store_true",
                           help="also delete the stack's data (Dagster runs, MLflow records, logs); never the lake")


def cmd_stack(args) -> int:
    from mobipi_pipeline.cluster.services import ServiceError
    from mobipi_pipeline.cluster.stack import Stack, StackConfig
    from mobipi_pipeline.io.data_lake import DataLake
    from mobipi_pipeline.profiles import get_profile, profile_ref

    if args.action is None:
        raise InputError("stack needs an action: up, down, status or env")
    stack = Stack(args.state)
    try:
        if args.action == "up":
            for flag, n in (("--workers", args.workers), ("--gpu-workers", args.gpu_workers)):
                if n < 0:
                    raise InputError(f"{flag} {n}: expected 0 or more")
            for flag, port in (("--pg-port", args.pg_port), ("--redis-port", args.redis_port),
                               ("--mlflow-port", args.mlflow_port)):
                if not 1 <= port <= 65535:
                    raise InputError(f"{flag} {port}: not a port number")
            profile = get_profile(args.stack_profile or args.profile)
            if profile_ref(profile) != profile.name:
                raise InputError(f"--stack-profile {profile_ref(profile)}: the stack's workers serve a built-in profile "
                                 "(its queues are named by it); a profile file runs on the embedded default")
            cfg = None if args.workers_only else StackConfig(
                host=args.host, pg_port=args.pg_port, redis_port=args.redis_port, mlflow_port=args.mlflow_port,
                workers=args.workers, gpu_workers=args.gpu_workers, profile=profile.name,
                lake=str(DataLake(args.lake).root))
            cfg = stack.up(cfg, workers_only=args.workers_only)
            print(f"stack up in {stack.state}; point commands at it with: eval \"$(mobipi stack env"
                  + (f" --state {shlex.quote(str(stack.state))}" if args.state else "") + ')"')
        elif args.action == "down":
            stack.down(purge=args.purge)
        elif args.action == "status":
            for k, v in stack.status().items():
                print(f"{k:14s} {v}")
        elif args.action == "env":
            for k, v in stack.env(stack.load()).items():
                print(f"export {k}={shlex.quote(v)}")
    except ServiceError as e:
        raise InputError(str(e)) from None
    return 0


COMMANDS = {"stack": cmd_stack}
