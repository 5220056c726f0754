"""Rollout steps in aggregate: W worker processes side by side, each an evaluation episode's env loop (both base
cameras rendered at 128^2 RGB, the policy's observation, and a 7-D arm step; fixed random actions in place of
the policy), one core each, started together. The figure is the env steps/s of all workers together; the limit
beside it is W times one worker alone on the same machine (linear scaling), so the ratio says what running
side by side costs (shared memory bandwidth, the renderer, the GPU where EGL renders on one).

    .venv/bin/python benchmarks/rollout_throughput.py [--workers 1 2] [--steps 200] [--task close_door]

The GL renderer each worker got (llvmpipe, or a GPU's EGL) is printed: on a GPU machine ``MUJOCO_GL=egl``
renders on the GPU where its EGL driver is installed. Issue 33 asks >= 1,000 env steps/s on a 16-core GPU
machine; the policy's inference is not in these steps (``policy_speed.py`` times it).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import platform
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")


def _renderer_name(env) -> str:
    """The GL_RENDERER string of ``env``'s offscreen context ('unknown' where it cannot be read)."""
    try:
        from OpenGL import GL

        env.sim._render_context_offscreen.gl_ctx.make_current()
        return GL.glGetString(GL.GL_RENDERER).decode()
    except Exception:  # noqa: BLE001 - a label on the figure, not the figure
        return "unknown"


def _worker(rank: int, core: int | None, task: str, steps: int, start, results) -> None:
    try:
        if core is not None:
            os.sched_setaffinity(0, {core})
        import numpy as np

        from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
        from mobipi_pipeline.sim.layout import scene_for_key

        env = KitchenTaskEnv(scene_for_key("train-0"), task, camera_names=["agentview_left", "agentview_right"],
                             camera_size=128)
        env.reset_episode(rank)
        actions = np.random.default_rng(rank).uniform(-0.3, 0.3, (steps + 10, 7))
        for a in actions[:10]:
            env.step_arm(a)
        name = _renderer_name(env)
        start.wait()
        t = time.perf_counter()
        for a in actions[10:]:
            env.step_arm(a)
        results.put((rank, time.perf_counter() - t, name, None))
        env.close()
    except Exception as e:  # noqa: BLE001 - reported by the parent, which exits 1
        results.put((rank, None, None, f"{type(e).__name__}: {e}"))


def run(workers: int, task: str, steps: int) -> tuple[float, float, set[str]]:
    """(aggregate env steps/s, the slowest worker's seconds, renderers) of ``workers`` processes at once."""
    ctx = mp.get_context("spawn")  # MuJoCo and EGL break under fork
    cores = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    start, results = ctx.Barrier(workers), ctx.Queue()
    env = {"LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)  # the children's: one rendering and one math thread each
    try:
        procs = [ctx.Process(target=_worker, args=(r, cores[r % len(cores)] if cores else None, task, steps, start,
                                                    results), daemon=True) for r in range(workers)]
        for p in procs:
            p.start()
        got = [results.get(timeout=900) for _ in procs]
        for p in procs:
            p.join(timeout=60)
    finally:
        for k, v in saved.items():
            os.environ.pop(k, None) if v is None else os.environ.__setitem__(k, v)
    errors = [e for *_, e in got if e]
    if errors:
        sys.exit(f"rollout_throughput.py: a worker failed: {errors[0]}")
    slowest = max(s for _, s, _, _ in got)
    return workers * steps / slowest, slowest, {n for _, _, n, _ in got}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, nargs="+", default=None,
                    help="worker counts to time (default: 1 and the cores this process may use)")
    ap.add_argument("--steps", type=int, default=200, help="timed env steps per worker")
    ap.add_argument("--task", default="close_door")
    args = ap.parse_args()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    counts = sorted(set(args.workers or [1, cores]))
    if args.steps < 1 or counts[0] < 1:
        print("rollout_throughput.py: --steps and --workers must be at least 1", file=sys.stderr)
        sys.exit(2)
    print(f"machine: {platform.processor() or platform.machine()}, {cores} cores; {args.steps} steps a worker "
          f"(2 x 128^2 RGB + a 7-D arm step, {args.task})", flush=True)
    one = None
    for w in ([1] if counts[0] != 1 else []) + counts:
        rate, slowest, names = run(w, args.task, args.steps)
        if w == 1 and one is None:
            one = rate
            print(f"  1 worker alone: {rate:8.1f} env steps/s ({1000 / rate:.1f} ms a step; renderer "
                  f"{', '.join(sorted(names))})", flush=True)
            if 1 not in counts[1:]:
                continue
        print(f"  {w:3d} workers: {rate:8.1f} env steps/s in aggregate ({slowest:.1f} s for the slowest); limit "
              f"{w} x 1 worker = {w * one:.1f}/s, ratio {rate / (w * one):.2f}; renderer {', '.join(sorted(names))}",
              flush=True)


if __name__ == "__main__":
    main()
