"""A rollout step on one core, this checkout against another commit: the policy's observation (both base cameras,
128^2 RGB) and a 7-D arm step, as evaluation episodes run them, with a fixed action sequence in place of the
policy. The two codes run in alternating processes (a git worktree of ``--against`` on this venv), so a drift in
the machine's speed falls on both alike; each process is pinned to one core and asks llvmpipe for one thread.

    .venv/bin/python benchmarks/rollout_step.py [--against 156d591] [--pairs 3] [--steps 150]

The limit beside the figure is issue 33's: 2x the steps/s of ``--against`` (its commit 156d591 by default).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

LOOP = r"""
import os, sys, time
os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
import numpy as np
from mobipi_pipeline.sim.kitchen_env import KitchenTaskEnv
from mobipi_pipeline.sim.layout import scene_for_key
import mobipi_pipeline.sim.kitchen_env as k
steps = int(sys.argv[1])
env = KitchenTaskEnv(scene_for_key("train-0"), "close_door", camera_names=["agentview_left", "agentview_right"],
                     camera_size=128)
env.reset_episode(0)
actions = np.random.default_rng(0).uniform(-0.3, 0.3, (steps + 10, 7))
for a in actions[:10]:
    env.step_arm(a)
t = time.perf_counter()
for a in actions[10:]:
    obs, *_ = env.step_arm(a)
print(f"{(time.perf_counter() - t) / steps * 1000:.2f} {k.__file__}")
"""


def one(pythonpath: str, steps: int) -> tuple[float, str]:
    env = {**os.environ, "PYTHONPATH": pythonpath, "LP_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    out = subprocess.run([sys.executable, "-c", LOOP, str(steps)], env=env, capture_output=True, text=True, cwd="/")
    if out.returncode != 0:
        sys.exit(f"rollout_step.py: the loop failed under {pythonpath}: {out.stderr.strip().splitlines()[-1]}")
    ms, where = out.stdout.split()[-2:]
    return float(ms), where


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", default="156d591", help="the commit to compare with (default: issue 33's)")
    ap.add_argument("--pairs", type=int, default=3, help="alternating process pairs")
    ap.add_argument("--steps", type=int, default=150, help="timed steps a process")
    args = ap.parse_args()
    if args.pairs < 1 or args.steps < 1:
        print("rollout_step.py: --pairs and --steps must be at least 1", file=sys.stderr)
        sys.exit(2)
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{args.against}^{{commit}}"],
                         capture_output=True, text=True)
    if rev.returncode != 0:
        print(f"rollout_step.py: --against {args.against}: not a commit of this repository", file=sys.stderr)
        sys.exit(2)
    # SIGTERM unwinds like Ctrl-C: the running loop process is killed, the worktree and the temp folder removed
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    tmp = Path(tempfile.mkdtemp(prefix="mobipi_rollout_step_"))
    base = tmp / "base"
    try:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base), rev.stdout.strip()],
                       check=True)
        print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cpus, one core a process; "
              f"{args.pairs} alternating pairs of {args.steps} steps (2 x 128^2 RGB + a 7-D arm step)")
        here, there = [], []
        for _ in range(args.pairs):
            ms, where = one(str(ROOT), args.steps)
            assert where.startswith(str(ROOT / "mobipi_pipeline")), where
            here.append(ms)
            ms, where = one(str(base), args.steps)
            assert where.startswith(str(base)), where
            there.append(ms)
            print(f"  this checkout {here[-1]:.2f} ms a step, {args.against} {there[-1]:.2f} ms")
        h, t = sorted(here)[len(here) // 2], sorted(there)[len(there) // 2]
        print(f"rollout step: {h:.2f} ms ({1000 / h:.1f} steps/s) against {args.against}'s {t:.2f} ms "
              f"({1000 / t:.1f} steps/s): x{t / h:.2f}, medians; limit (issue 33's target): x2.00, "
              f"ratio {t / h / 2:.2f} of it")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
