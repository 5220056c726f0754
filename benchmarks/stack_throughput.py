"""Simulation episodes per hour through the distributed stack against its worker count: for each count, a fresh
`mobipi stack up --workers N` (PostgreSQL, Redis, MLflow server, N Celery workers on loopback), the smoke
profile's training kitchens, then one `mobipi materialize mimicgen_demos` per task at once. The episodes are the
demo generator's attempts (scripted-expert rollouts with both base cameras and the wrist camera rendered).

    .venv/bin/python benchmarks/stack_throughput.py [--workers 1 2 4] [--tasks close_door turn_on_stove ...]

Each step runs its episodes in one process (MOBIPI_STEP_CORES=1, one math thread), so the workers are the only
parallelism. The limit printed beside each figure: the 1-worker rate times min(workers, cores).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import fail

MOBIPI = str(Path(sys.executable).with_name("mobipi"))
TASKS = ("close_door", "turn_on_stove", "close_drawer", "turn_on_faucet")


def _env(state: Path, base: dict) -> dict:
    """``base`` plus the variables ``mobipi stack env`` would export for the stack in ``state``."""
    from mobipi_pipeline.cluster.stack import Stack

    stack = Stack(state)
    return {**base, **stack.env(stack.load())}


def _materialize_all(env: dict, asset: str, partitions: list[str]) -> float:
    t = time.perf_counter()
    procs = [subprocess.Popen([MOBIPI, "materialize", asset, "--partition", p], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for p in partitions]
    for p, part in zip(procs, partitions):
        out, err = p.communicate()
        if p.returncode != 0:
            raise RuntimeError(f"{asset} {part}: exit {p.returncode}: {err.strip()[-400:]}")
    return time.perf_counter() - t


def measure(workers: int, tasks: list[str], root: Path) -> dict:
    from mobipi_pipeline.cluster.services import free_port
    from mobipi_pipeline.profiles import get_profile

    state, lake = root / f"state-{workers}", root / f"lake-{workers}"
    lake.mkdir(parents=True)
    base = {k: v for k, v in os.environ.items() if not k.startswith(("MOBIPI_", "DAGSTER_"))}
    base.update(MUJOCO_GL="egl", OMP_NUM_THREADS="1", MOBIPI_PROFILE="smoke", MOBIPI_STEP_CORES="1",
                MOBIPI_CACHE=str(root / "cache"))
    up = subprocess.run([MOBIPI, "stack", "up", "--state", str(state), "--workers", str(workers), "--lake", str(lake),
                         "--pg-port", str(free_port()), "--redis-port", str(free_port()),
                         "--mlflow-port", str(free_port())], env=base, capture_output=True, text=True)
    if up.returncode != 0:
        raise RuntimeError(f"stack up: {up.stderr.strip()}")
    try:
        env = _env(state, base)
        kitchens = _materialize_all(env, "kitchen_scenes", list(get_profile("smoke").train_scenes))
        seconds = _materialize_all(env, "mimicgen_demos", tasks)
        attempts = sum(json.loads((lake / "smoke" / "mimicgen_demos" / t / "report.json").read_text())["attempts"]
                       for t in tasks)
    finally:
        subprocess.run([MOBIPI, "stack", "down", "--state", str(state), "--purge"], env=base, capture_output=True)
    return {"workers": workers, "episodes": attempts, "seconds": seconds, "kitchens_s": kitchens,
            "per_hour": attempts / seconds * 3600}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS))
    args = ap.parse_args()
    from mobipi_pipeline.profiles import ALL_TASKS

    for t in args.tasks:
        if t not in ALL_TASKS:
            fail(f"--tasks: unknown task {t!r}; valid: {', '.join(ALL_TASKS)}")
    if any(w < 1 for w in args.workers):
        fail("--workers: expected counts of at least 1")
    cores = os.cpu_count() or 1
    print(f"stack throughput: smoke demos of {len(args.tasks)} tasks at once, {cores} cores; limit = "
          "1-worker rate x min(workers, cores)", flush=True)
    print(f"{'workers':>7s} {'episodes':>8s} {'wall s':>7s} {'episodes/h':>10s} {'limit/h':>8s} {'ratio':>6s}",
          flush=True)
    first = None
    with tempfile.TemporaryDirectory(prefix="mobipi-stack-bench-") as tmp:
        for w in sorted(args.workers):
            r = measure(w, args.tasks, Path(tmp))
            first = first or r["per_hour"] / min(r["workers"], cores)
            limit = first * min(w, cores)
            print(f"{w:7d} {r['episodes']:8d} {r['seconds']:7.0f} {r['per_hour']:10.0f} {limit:8.0f} "
                  f"{r['per_hour'] / limit:6.2f}", flush=True)


if __name__ == "__main__":
    main()
